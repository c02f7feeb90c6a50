"""A cell's statistics from store rows: values, failures, missing metrics, ids."""

from __future__ import annotations

import math

import pytest

from vio_bench.reports.tables.query import mixed_fingerprints, mixed_harness, one_per_experiment
from vio_bench.reports.tables.stats import Cell, cell_of_rows


def _row(job, status="done", metrics=None, run=None, seq="s0", seed=0, at="t1", **kw):
    return {"job_id": job, "status": status, "metrics": metrics, "run_id": run,
            "sequence": seq, "seed": seed, "params": {}, "finished_at": at, **kw}


def test_cell_of_rows_counts_values_failures_and_missing():
    rows = [_row("j1", metrics={"ate": 1.0}, run="r2"), _row("j2", metrics={"ate": 3}),
            _row("j3", status="failed", run="r1"), _row("j4", metrics={"ate": math.nan}),
            _row("j5", metrics={"ate": True}), _row("j6", metrics=None, run="r2")]
    cell = cell_of_rows(rows, "ate")
    assert cell.values == (1.0, 3.0) and cell.n_failed == 1 and cell.n_missing == 3
    assert cell.n_runs == 6 and not cell.fails
    assert cell.job_ids == ("j1", "j2", "j3", "j4", "j5", "j6")
    assert cell.run_ids == ("r1", "r2")
    assert cell.mean == pytest.approx(2.0) and cell.std == pytest.approx(math.sqrt(2.0))
    assert cell.text(1) == "2.0 ± 1.4 (1/6 failed)"


def test_fails_rule_is_more_than_half():
    assert not Cell((1.0, 1.0), n_failed=2).fails
    assert Cell((1.0, 1.0), n_failed=3).fails
    assert Cell((1.0,), n_failed=3).text(counts=True) == "FAILS (3/4 failed)"


def test_one_row_per_experiment_the_latest():
    rows = [_row("a", at="t1"), _row("b", at="t3"), _row("c", at="t2"), _row("d", seed=1)]
    assert [r["job_id"] for r in one_per_experiment(rows)] == ["b", "d"]


def test_mixed_versions():
    rows = [_row("a", estimator="e", fingerprint="1+w.a", harness_fingerprint="metrics.1"),
            _row("b", estimator="e", fingerprint="1+w.b",
                 harness_fingerprint="metrics.2+perturb.1"),
            _row("c", estimator="f", estimator_version="1")]
    assert mixed_fingerprints(rows) == {"e": ("1+w.a", "1+w.b")}
    assert mixed_harness(rows) == ("metrics.1", "metrics.2")
