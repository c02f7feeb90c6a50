"""Exit status, as ``vio-bench --help`` and docs/cli.md state it: 0, 1, 2 and 130.

The library calls are replaced by stand-ins here; ``tests/test_cli.py`` runs the real ones
(a sweep with failing estimators exits 0, one whose input fails exits 1).
"""

from __future__ import annotations

from types import SimpleNamespace

import pytest
from typer.testing import CliRunner

from vio_bench import cli

runner = CliRunner()


def summary(**counts: int) -> SimpleNamespace:
    base = {"n_jobs": 2, "n_done": 2, "n_failed": 0, "n_skipped": 0, "n_reevaluated": 0,
            "n_input_failed": 0, "n_elsewhere": 0, "n_elsewhere_running": 0,
            "elsewhere_holders": []}
    return SimpleNamespace(store_path="res/results.sqlite", **{**base, **counts})


def fake_sweep(monkeypatch, result=None, error: BaseException | None = None) -> None:
    def run_sweep(**kwargs):
        if error is not None:
            raise error
        return result

    monkeypatch.setattr("vio_bench.runner.run_sweep", run_sweep)


def test_constants_are_the_documented_codes():
    assert (cli.EXIT_OK, cli.EXIT_INPUT_FAILED, cli.EXIT_BAD_INPUT, cli.EXIT_INTERRUPTED) == (
        0, 1, 2, 130)


def test_run_exits_0_when_estimators_failed(monkeypatch, tmp_path):
    fake_sweep(monkeypatch, summary(n_done=1, n_failed=1))
    result = runner.invoke(cli.app, ["run", "--results", str(tmp_path)])
    assert result.exit_code == 0, result.output
    assert "2 job(s): 1 done, 1 failed" in result.output


def test_run_exits_1_when_some_input_failed(monkeypatch, tmp_path):
    fake_sweep(monkeypatch, summary(n_done=1, n_input_failed=1))
    result = runner.invoke(cli.app, ["run", "--results", str(tmp_path)])
    assert result.exit_code == 1, result.output
    assert "1 job(s) did not run: their input failed" in result.output


def test_run_exits_2_on_bad_input(monkeypatch, tmp_path):
    from vio_bench.core.errors import ConfigError

    fake_sweep(monkeypatch, error=ConfigError("unknown estimator 'x'"))
    result = runner.invoke(cli.app, ["run", "--results", str(tmp_path)])
    assert result.exit_code == 2
    assert result.output.strip() == "error: unknown estimator 'x'"


def test_run_exits_2_when_the_results_cannot_be_written(monkeypatch, tmp_path):
    from vio_bench.runner.store import ResultsWriteError

    fake_sweep(monkeypatch, error=ResultsWriteError("res/results.sqlite: the disk holding the "
                                                    "results store is full"))
    result = runner.invoke(cli.app, ["run", "--results", str(tmp_path)])
    assert result.exit_code == 2
    assert result.output.strip() == ("error: res/results.sqlite: the disk holding the results "
                                     "store is full")


def test_run_exits_130_when_interrupted_and_says_how_to_resume(monkeypatch, tmp_path):
    fake_sweep(monkeypatch, error=KeyboardInterrupt())
    result = runner.invoke(cli.app, ["run", "--results", str(tmp_path)])
    assert result.exit_code == 130
    assert "run the same command again to resume" in result.output


@pytest.mark.parametrize(
    ("args", "target"),
    [
        (["eval", "a.tum", "b.tum"], "vio_bench.runner.trajio.evaluate_files"),
        (["table", "calibration"], "vio_bench.reports.tables.build_table"),
        (["data", "info", "x/y"], "vio_bench.datasets.resolve.load_sequence"),
    ],
)
def test_other_commands_exit_130_when_interrupted(monkeypatch, args, target):
    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(target, interrupted)
    result = runner.invoke(cli.app, args)
    assert result.exit_code == 130, result.output


def test_data_check_exits_1_on_an_error_and_0_on_warnings(monkeypatch, tmp_path):
    finding = SimpleNamespace
    findings = [finding(severity="warning")]
    monkeypatch.setattr("vio_bench.datasets.check.check_sequence_folder", lambda p: findings)
    monkeypatch.setattr("vio_bench.datasets.check.format_findings", lambda f: "findings")
    assert runner.invoke(cli.app, ["data", "check", str(tmp_path)]).exit_code == 0
    findings.append(finding(severity="error"))
    assert runner.invoke(cli.app, ["data", "check", str(tmp_path)]).exit_code == 1


def test_no_command_shows_the_help_and_exits_2():
    result = runner.invoke(cli.app, [])
    assert result.exit_code == 2
    assert "Usage: vio-bench" in result.output
