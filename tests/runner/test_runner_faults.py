"""Faults below the readers, each injected: a Dask worker killed mid-job, a results disk that
fills up while a trajectory or a row is written, a results store replaced by garbage while a
sweep runs. A broken job is a failed row or a job left to run again, never a lost sweep, and
nothing half-written is taken as done.
"""

from __future__ import annotations

import errno
import json
import shutil
import sqlite3
import subprocess
import sys
import textwrap
from pathlib import Path

import fault_log
import psutil
import pytest
import runner_doubles as doubles

from vio_bench.core.errors import ConfigError
from vio_bench.datasets.tum import read_tum
from vio_bench.runner import ResultsStore, run_sweep
from vio_bench.runner import store as store_module
from vio_bench.runner.store import ResultsWriteError

HERE = Path(__file__).resolve().parent


def _sweep(res, marks, estimators=("noisy-truth",), seeds=3, **kw):
    kw.setdefault("jobs", 2)
    return run_sweep(dataset="tiny", sequences=["walk-0"], estimators=list(estimators),
                     seeds=seeds, results=res, params=[f"marker_dir={marks}"],
                     timeout_s=120, estimator_registry=doubles.fault_estimators(*estimators),
                     dataset_registry=doubles.datasets(), **kw)


def _job_processes() -> list[psutil.Process]:
    """The job processes below this one that are still running."""
    out = []
    for p in psutil.Process().children(recursive=True):
        try:
            if "vio_bench.runner.child" in " ".join(p.cmdline()):
                out.append(p)
        except psutil.Error:
            continue
    return out


def _check_done_rows(res) -> int:
    """Every done row's trajectory file exists and parses; returns how many rows are done."""
    rows = ResultsStore(res).rows(status="done")
    for r in rows:
        traj = read_tum(Path(res) / r["trajectory_path"])
        assert len(traj) == r["metrics"]["n_matched"] > 0, r["job_id"]
    return len(rows)


def test_a_dask_worker_killed_mid_job_is_rerun_or_a_failed_row(tmp_path):
    import dask

    res, marks = tmp_path / "res", tmp_path / "marks"
    marks.mkdir()
    names = ["worker-killer", "worker-killer-always", "noisy-truth"]
    # one worker, so one job in flight: a worker's death counts against that job alone
    with dask.config.set({"distributed.scheduler.allowed-failures": 1}):
        summary = _sweep(res, marks, names, seeds=1, executor="dask", jobs=1)
    assert (summary.n_done, summary.n_failed) == (2, 1)
    rows = {r["estimator"]: r for r in ResultsStore(res).rows()}
    assert rows["worker-killer"]["status"] == "done"  # Dask ran it again on a new worker
    assert len(list(marks.glob("worker-killer-tiny*.kill"))) == 1  # then it ran
    assert len(list(marks.glob("worker-killer-always-*.kill"))) == 2  # 1 + 1 allowed retry
    failed = rows["worker-killer-always"]
    assert (failed["status"], failed["failure_stage"]) == ("failed", "run")
    assert failed["reason"].startswith("Dask worker died while running the job, on every "
                                       "attempt Dask allows")
    assert _check_done_rows(res) == 2
    fault_log.record("Dask worker killed mid-job", "job rerun by Dask, row done")
    fault_log.record("Dask worker killed mid-job", "killed on every attempt: failed row")
    fault_log.record("Dask worker killed mid-job", "killed on every attempt: failed row")


def _fail_writes_of_record(monkeypatch):
    """Make the store's row writes hit a full disk: the connections that ``record`` opens get
    ``max_page_count`` = the file's size, so SQLite itself answers SQLITE_FULL ("database or
    disk is full"), as on a full disk. The other writes (claims, leases) still go through."""
    real_connect = sqlite3.connect
    state = {"armed": False, "hits": 0}

    def connect(*args, **kwargs):
        con = real_connect(*args, **kwargs)
        if state["armed"]:
            pages = con.execute("PRAGMA page_count").fetchone()[0]
            con.execute(f"PRAGMA max_page_count = {pages}")
            state["hits"] += 1
        return con

    real_record = store_module.ResultsStore.record

    def record(self, row, **kw):
        state["armed"] = True
        try:
            return real_record(self, row, **kw)
        except ResultsWriteError:
            state["refused"] = row.spec.job_id
            raise
        finally:
            state["armed"] = False

    monkeypatch.setattr(store_module.sqlite3, "connect", connect)
    monkeypatch.setattr(store_module.ResultsStore, "record", record)
    return state


def _small_pages(res):
    """Create the store with 512-byte pages, so that every finished row needs new pages."""
    res.mkdir(parents=True)
    con = sqlite3.connect(res / "results.sqlite")
    con.execute("PRAGMA page_size = 512")
    con.execute("VACUUM")
    con.close()


def test_a_full_disk_while_writing_a_row_stops_the_sweep_and_keeps_nothing_half_written(
        tmp_path, monkeypatch):
    res, marks = tmp_path / "res", tmp_path / "marks"
    marks.mkdir()
    _small_pages(res)
    state = _fail_writes_of_record(monkeypatch)
    with pytest.raises(ResultsWriteError, match="the disk holding the results store is full "
                       r"\(database or disk is full\); nothing of this write was kept"):
        _sweep(res, marks)
    assert state["hits"] >= 1
    store = ResultsStore(res)
    rows = {r["job_id"]: r for r in store.rows()}
    assert rows[state["refused"]]["status"] == "started"  # not taken as done
    assert _check_done_rows(res) < 3
    with store.transaction() as con:  # the stopped sweep gave its leases up
        assert con.execute("SELECT COUNT(*) FROM leases").fetchone()[0] == 0
    assert _job_processes() == []  # no job process left running
    monkeypatch.undo()  # space freed
    again = _sweep(res, marks)
    assert again.n_done + again.n_skipped == 3 and again.n_failed == 0
    assert _check_done_rows(res) == 3
    fault_log.record("disk full writing a row", "sweep stopped, nothing kept, rerun completed")


def test_a_full_disk_while_writing_a_trajectory_keeps_no_half_file(tmp_path, monkeypatch):
    from vio_bench.datasets import tum

    res, marks = tmp_path / "res", tmp_path / "marks"
    marks.mkdir()
    real_write = tum.write_tum
    written = []

    def write_half_then_fail(path, traj):
        real_write(path, traj)
        text = Path(path).read_bytes()
        Path(path).write_bytes(text[: len(text) // 2])
        written.append(Path(path))
        raise OSError(errno.ENOSPC, "No space left on device", str(path))

    monkeypatch.setattr(tum, "write_tum", write_half_then_fail)
    with pytest.raises(ResultsWriteError, match=r"\.tum: the disk is full \(No space left on "
                       r"device\); the result of noisy-truth walk-0 none seed=\d was not kept"):
        _sweep(res, marks)
    assert written and not any(p.exists() for p in written)  # the half file is gone
    assert list((res / "trajectories").glob("*")) == []
    store = ResultsStore(res)
    assert store.count("done") == 0 and store.count("started") >= 1
    monkeypatch.undo()
    again = _sweep(res, marks)
    assert again.n_done == 3 and _check_done_rows(res) == 3
    fault_log.record("disk full writing a trajectory",
                     "sweep stopped, no half file, rerun completed")


_TMPFS_DRIVER = textwrap.dedent("""
    import json, subprocess, sys
    sys.path.insert(0, sys.argv[1])
    import runner_doubles as d
    from pathlib import Path
    from vio_bench.runner import ResultsStore, run_sweep
    from vio_bench.runner.store import ResultsWriteError

    res, marks = Path(sys.argv[2]), sys.argv[3]
    subprocess.run(["mount", "-t", "tmpfs", "-o", "size=16m", "tmpfs", str(res)], check=True)

    def sweep(seeds):
        return run_sweep(dataset="tiny", sequences=["walk-0", "walk-1"],
                         estimators=["noisy-truth"], seeds=seeds, results=res, jobs=2,
                         params=[f"marker_dir={marks}"], timeout_s=120,
                         estimator_registry=d.fault_estimators("noisy-truth"),
                         dataset_registry=d.datasets())

    sweep(1)  # the store exists and holds two rows; then the disk is made nearly full
    used = sum(p.stat().st_size for p in res.rglob("*") if p.is_file())
    subprocess.run(["mount", "-o", f"remount,size={used // 1024 + 128}k", str(res)], check=True)
    out = {}
    try:
        sweep(12)
        out["error"] = None
    except ResultsWriteError as exc:
        out["error"] = str(exc)
    store = ResultsStore(res)  # it opens and reads on the full disk
    out["full"] = {"done": store.count("done"), "readable": len(store.rows()) > 0}
    subprocess.run(["mount", "-o", "remount,size=64m", str(res)], check=True)
    again = sweep(12)
    out["again"] = {"done": again.n_done, "skipped": again.n_skipped,
                    "failed": again.n_failed}
    rows = store.rows()
    out["rows"] = [(r["status"], r["trajectory_path"]) for r in rows]
    out["parsed"] = []
    from vio_bench.datasets.tum import read_tum
    for r in rows:
        out["parsed"].append(len(read_tum(res / r["trajectory_path"])))
    print("RESULT " + json.dumps(out))
""")


def test_a_real_full_tmpfs_mid_sweep_then_freed_space_completes_the_sweep(tmp_path):
    """A tiny tmpfs as the results disk, in a user namespace (skipped where the system does
    not allow one): the disk fills while the sweep writes, then is made larger."""
    if shutil.which("unshare") is None:
        pytest.skip("no unshare command")
    probe = subprocess.run(["unshare", "-Urm", "true"], capture_output=True)
    if probe.returncode != 0:
        pytest.skip("user namespaces are not available: " + probe.stderr.decode()[-200:])
    res, marks = tmp_path / "res", tmp_path / "marks"
    res.mkdir()
    marks.mkdir()
    out = subprocess.run(["unshare", "-Urm", sys.executable, "-c", _TMPFS_DRIVER, str(HERE),
                          str(res), str(marks)], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    line = next(ln for ln in out.stdout.splitlines() if ln.startswith("RESULT "))
    got = json.loads(line[len("RESULT "):])
    assert got["error"] is not None and "full" in got["error"], got
    assert 2 <= got["full"]["done"] < 24 and got["full"]["readable"]
    assert got["again"]["failed"] == 0
    assert got["again"]["done"] + got["again"]["skipped"] == 24
    assert len(got["rows"]) == 24 and {s for s, _ in got["rows"]} == {"done"}
    assert all(n > 0 for n in got["parsed"])
    fault_log.record("real full disk (tmpfs) mid-sweep",
                     "sweep stopped with a clear error, rerun completed")


def test_a_results_store_replaced_by_garbage_mid_sweep_stops_it_with_a_clear_error(tmp_path):
    res, marks = tmp_path / "res", tmp_path / "marks"
    marks.mkdir()
    path = res / "results.sqlite"

    def vandal(event):
        if event.kind == "finished" and event.finished == 1:
            garbage = res / "garbage"
            garbage.write_bytes(b"\x00not a database\xff" * 512)
            garbage.replace(path)

    with pytest.raises(ConfigError, match=f"{path}: not an SQLite results store .* Restore it"):
        _sweep(res, marks, ("slow",), seeds=4, progress=vandal)
    assert _job_processes() == []  # its jobs were stopped
    fault_log.record("results store replaced by garbage mid-sweep",
                     "sweep stopped with an error naming the file")
