"""The CLI's own lists of choices equal the library's; --help shows them and --version works."""

from __future__ import annotations

from importlib.metadata import version

import pytest
from typer.testing import CliRunner

from vio_bench import cli

runner = CliRunner()


def help_text(*args: str) -> str:
    """``--help`` of a command, on one wide line (no wrapping, box borders removed)."""
    result = runner.invoke(cli.app, [*args, "--help"], env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output
    return " ".join(result.output.replace("│", " ").split())


def _values(choice: type) -> set[str]:
    return {m.value for m in choice}


def test_table_choices_equal_the_reports_library():
    from vio_bench.reports import tables

    kinds = tables.TABLE_KINDS
    assert _values(cli.TableKind) == set(kinds)
    assert _values(cli.TableFormat) == set(tables.FORMATS)


def test_other_choices_equal_the_library():
    from vio_bench.datasets import export
    from vio_bench.datasets.synthetic import PRESETS
    from vio_bench.metrics import Alignment, DeltaUnit

    assert _values(cli.AlignChoice) == {a.value for a in Alignment}
    assert _values(cli.ExportFormat) == set(export.FORMATS)
    assert _values(cli.SyntheticPreset) == set(PRESETS)
    # "m" is evo's spelling; the library reads it as meters
    assert {DeltaUnit.parse(u) for u in _values(cli.DeltaUnitChoice)} == set(DeltaUnit)


def test_version_prints_the_installed_version():
    result = runner.invoke(cli.app, ["--version"])
    assert result.exit_code == 0, result.output
    assert result.output.strip() == f"vio-bench {version('vio-bench')}"


@pytest.mark.parametrize(
    ("args", "shown"),
    [
        (["table"], ["calibration|sync|translation|consistency", "md|csv|csv-num|tex|html"]),
        (["estimators"], ["text|json"]),
        (["eval"], ["posyaw|se3|sim3|none", "frames|m", "text|json"]),
        (["data", "info"], ["text|json"]),
        (["data", "export"], ["euroc|tum"]),
        (["data", "make"], ["synthetic", "euroc-like|kitti-like"]),
    ],
)
def test_help_lists_the_choices(args, shown):
    text = help_text(*args)
    for choices in shown:
        assert choices in text


@pytest.mark.parametrize(
    ("args", "default"),
    [
        (["run"], "CPU cores"),
        (["run"], "all of the dataset"),
        (["run"], "every registered one that runs by default"),
        (["table"], "the one dataset with runs for this table"),
        (["eval"], "default: posyaw"),
        (["data", "make"], "the preset's test split's"),
    ],
)
def test_help_shows_the_true_defaults(args, default):
    assert default in help_text(*args)


def test_help_states_the_exit_codes():
    text = help_text()
    for code in ("0: done", "1: run: some job's input failed", "2: bad usage",
                 "130: interrupted"):
        assert code in text
