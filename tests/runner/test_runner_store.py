"""The SQLite results store: upserts, status transitions, concurrent writers."""

from __future__ import annotations

import json
import sqlite3
import threading

import pytest

from vio_bench.core.errors import ConfigError
from vio_bench.runner.grid import JobSpec
from vio_bench.runner.store import ResultRow, ResultsStore


def _spec(seed: int = 0, est: str = "e") -> JobSpec:
    return JobSpec("tiny", "walk-0", est, {"k": 1}, "rot=5deg", seed)


def test_folder_or_file_path(tmp_path):
    a = ResultsStore(tmp_path / "res")
    assert a.path == tmp_path / "res" / "results.sqlite" and a.path.is_file()
    b = ResultsStore(tmp_path / "other.sqlite")
    assert b.path == tmp_path / "other.sqlite"
    assert ResultsStore(a.path).path == a.path
    with pytest.raises(ConfigError, match="no results store"):
        ResultsStore(tmp_path / "missing", create=False)
    with sqlite3.connect(a.path) as con:
        assert con.execute("PRAGMA journal_mode").fetchone()[0] == "wal"


def test_started_then_done_with_all_columns(tmp_path):
    store = ResultsStore(tmp_path)
    spec = _spec()
    assert store.mark_started(spec, "run-1")
    assert store.statuses() == {spec.job_id: "started"}
    store.record(ResultRow(
        spec, "done", metrics={"ate_posyaw": 0.5, "ate_se3": float("nan"), "n_matched": 10},
        wall_time_s=1.5, estimator_time_s=1.0, realtime_factor=4.0, sequence_duration_s=4.0,
        peak_rss_mb=100.0, estimator_version="2.0", versions={"numpy": "2"}, git_rev=None,
        run_id="run-1", started_at="t0", trajectory_path="trajectories/x.tum",
        extras={"T_I_C": [[1, 0], [0, 1]]}, timing={"harness": {"run_s": 1.0}},
        perturbation_draws={"spec": "rot=5deg"},
    ))
    (row,) = store.rows()
    assert row["status"] == "done" and row["reason"] is None
    assert row["ate_posyaw"] == 0.5 and row["ate_se3"] is None and row["n_matched"] == 10
    assert row["metrics"] == {"ate_posyaw": 0.5, "ate_se3": None, "n_matched": 10}
    assert row["spec"]["seed"] == 0 and row["params"] == {"k": 1}
    assert (row["estimator"], row["dataset"], row["sequence"], row["perturbation"],
            row["seed"]) == ("e", "tiny", "walk-0", "rot=5deg", 0)
    assert row["extras"] == {"T_I_C": [[1, 0], [0, 1]]}
    assert row["perturbation_draws"] == {"spec": "rot=5deg"}
    assert row["versions"] == {"numpy": "2"} and row["estimator_version"] == "2.0"
    assert row["attempts"] == 1 and row["finished_at"]
    assert JobSpec.from_json(json.dumps(row["spec"])) == spec


def test_upserts_never_duplicate_and_done_is_final(tmp_path):
    store = ResultsStore(tmp_path)
    spec = _spec()
    store.mark_started(spec, "r1")
    store.record(ResultRow(spec, "failed", reason="timeout after 1 s", run_id="r1"))
    assert store.statuses()[spec.job_id] == "failed"
    assert store.mark_started(spec, "r2")  # a retry
    store.record(ResultRow(spec, "done", metrics={"ate_posyaw": 1.0}, run_id="r2"))
    assert not store.mark_started(spec, "r3")  # a done row is not restarted ...
    store.record(ResultRow(spec, "failed", reason="late", run_id="r3"))  # ... nor replaced
    (row,) = store.rows()
    assert row["status"] == "done" and row["run_id"] == "r2" and row["attempts"] == 2
    assert store.count() == 1 and store.count("done") == 1


def test_row_status_must_be_final():
    with pytest.raises(ValueError):
        ResultRow(_spec(), "started")


def test_runs_table(tmp_path):
    store = ResultsStore(tmp_path)
    store.begin_run("r1", {"estimators": ["a"], "timeout_s": 3.0})
    store.end_run("r1", {"n_done": 2})
    (run,) = store.runs()
    assert run["config"] == {"estimators": ["a"], "timeout_s": 3.0}
    assert run["summary"] == {"n_done": 2} and run["finished_at"]


def test_concurrent_writers_from_threads_and_instances(tmp_path):
    n_threads, per_thread = 4, 15

    def write(k: int) -> None:
        store = ResultsStore(tmp_path)  # one instance per writer, like separate processes
        for i in range(per_thread):
            spec = _spec(seed=k * 100 + i)
            store.mark_started(spec, f"r{k}")
            store.record(ResultRow(spec, "done", metrics={"ate_posyaw": float(i)}))
            store.record(ResultRow(_spec(seed=i), "done"))  # shared ids, contended upserts

    threads = [threading.Thread(target=write, args=(k,)) for k in range(n_threads)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    store = ResultsStore(tmp_path)
    ids = [r["job_id"] for r in store.rows()]
    assert len(ids) == len(set(ids)) == n_threads * per_thread  # shared ids: writer 0's
    assert set(store.statuses().values()) == {"done"}


def test_other_schema_versions_are_refused(tmp_path):
    path = tmp_path / "results.sqlite"
    with sqlite3.connect(path) as con:
        con.execute("PRAGMA user_version=99")
    with pytest.raises(ConfigError, match="schema version 99"):
        ResultsStore(path)


def test_library_versions_come_from_the_distribution_when_the_module_has_none():
    from importlib import metadata

    import gtsam

    from vio_bench.runner.child import package_versions

    want = getattr(gtsam, "__version__", "") or metadata.version("gtsam")  # 4.3 has none
    assert package_versions()["gtsam"] == want != "unknown"
