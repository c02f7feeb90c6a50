"""The per-job memory limit (``--max-memory``): a job over it is a failed row "out of memory"
and the sweep goes on; its grammar and its default (a share of the machine per job)."""

from __future__ import annotations

import subprocess
import sys

import fault_log
import pytest
import runner_doubles as doubles

from vio_bench.core.errors import ConfigError
from vio_bench.runner import ResultsStore, run_sweep
from vio_bench.runner.memory import (
    DEFAULT_SHARE,
    default_max_memory_mb,
    parse_memory,
    total_memory_mb,
)


def _sweep(res, estimators, params=(), **kw):
    return run_sweep(dataset="tiny", sequences=["walk-0"], estimators=list(estimators),
                     results=res, jobs=2, params=list(params), timeout_s=120,
                     estimator_registry=doubles.fault_estimators(*estimators),
                     dataset_registry=doubles.datasets(), **kw)


def test_a_job_over_the_limit_is_a_failed_row_out_of_memory(tmp_path):
    res = tmp_path / "res"
    summary = _sweep(res, ["hog", "unseeded"], ["hog.hog_mb=2048"], max_memory_mb=300)
    assert (summary.n_done, summary.n_failed, summary.n_input_failed) == (1, 1, 0)
    assert summary.max_memory_mb == 300
    rows = {r["estimator"]: r for r in ResultsStore(res).rows()}
    hog = rows["hog"]
    assert (hog["status"], hog["failure_stage"]) == ("failed", "run")
    assert hog["reason"].startswith("out of memory: the job's processes used ")
    assert hog["reason"].endswith(", over the limit of 300 MiB (--max-memory)")
    assert hog["peak_rss_mb"] > 300  # it was on its way to 2 GiB when it was stopped
    assert rows["unseeded"]["status"] == "done"  # a job under the limit is untouched
    fault_log.record("job over --max-memory", "failed row 'out of memory', sweep went on")


def test_no_limit_lets_a_big_job_finish(tmp_path):
    summary = _sweep(tmp_path / "res", ["hog"], ["hog.hog_mb=400"], max_memory_mb=0)
    assert (summary.n_done, summary.max_memory_mb) == (1, 0)


def test_the_default_limit_is_a_share_of_the_machine_per_job(tmp_path):
    summary = _sweep(tmp_path / "res", ["unseeded"])
    assert summary.max_memory_mb == pytest.approx(DEFAULT_SHARE * total_memory_mb() / 2)
    assert default_max_memory_mb(4) == pytest.approx(DEFAULT_SHARE * total_memory_mb() / 4)


def test_a_memory_error_inside_the_estimator_is_out_of_memory(tmp_path):
    res = tmp_path / "res"
    _sweep(res, ["no-memory"])
    [row] = ResultsStore(res).rows()
    assert row["reason"] == ("out of memory: MemoryError: Unable to allocate 80.0 GiB for an "
                             "array with shape (10737418240,)")
    fault_log.record("MemoryError in an estimator", "failed row 'out of memory'")


@pytest.mark.parametrize(("text", "mb"), [
    ("512M", 512.0), ("512", 512.0), ("4G", 4096.0), ("2.5GiB", 2560.0), ("1t", 1048576.0),
    ("65536k", 64.0), ("none", 0.0), ("off", 0.0), ("0", 0.0), (" 8 GB ", 8192.0),
])
def test_max_memory_grammar(text, mb):
    assert parse_memory(text) == mb


@pytest.mark.parametrize(("text", "message"), [
    ("lots", "expected a size such as 512M"), ("-1G", "expected a size"),
    ("4X", "expected a size"), ("8", "no job runs in less than 16 MiB"),
])
def test_bad_max_memory_values_are_refused(text, message):
    with pytest.raises(ConfigError, match=message):
        parse_memory(text)


def test_vio_bench_run_takes_max_memory(tmp_path):
    env = doubles.plugin_env(tmp_path / "site", {"hog": "runner_doubles:Hog"})
    base = [sys.executable, "-m", "vio_bench.cli", "run", "--dataset", "tiny", "--sequences",
            "walk-0", "--estimators", "hog", "--param", "hog_mb=2048", "--timeout", "120",
            "--results", str(tmp_path / "res")]
    bad = subprocess.run([*base, "--max-memory", "lots"], env=env, capture_output=True,
                         text=True, timeout=300)
    assert bad.returncode == 2
    assert bad.stderr.strip().startswith("error: --max-memory 'lots': expected a size")
    run = subprocess.run([*base, "--max-memory", "300M"], env=env, capture_output=True,
                         text=True, timeout=300)
    assert run.returncode == 0, run.stderr  # an estimator's failure is a result
    assert "1 job(s): 0 done, 1 failed" in run.stdout
    assert "out of memory: the job's processes used" in run.stderr
