"""Two sweeps on one store, as real processes: together they run each job once; one of them
SIGKILLed mid-run leaves nothing that the other does not finish.

The jobs use the ``slow`` double, which leaves one marker file per invocation, so the tests
count how often each job really ran.
"""

from __future__ import annotations

import collections
import multiprocessing
import os
import re
import signal
import subprocess
import sys
import time
from typing import Any

import fault_log
import runner_doubles as doubles
import sweep_process

from vio_bench.runner import ResultsStore

N_SEEDS = 4  # x 2 sequences = 8 jobs, as in the report that two sweeps each ran all 8
SUMMARY = re.compile(r"(\d+) job\(s\): (\d+) done, (\d+) failed, (\d+) already in the store"
                     r"(?:, (\d+) left to another sweeper)?")


def _per_job(marks) -> collections.Counter[str]:
    return collections.Counter(doubles.markers(marks))


def test_two_vio_bench_runs_started_together_run_each_job_once(tmp_path):
    res, marks = tmp_path / "res", tmp_path / "marks"
    marks.mkdir()
    env = doubles.plugin_env(tmp_path / "site", {"slow": "runner_doubles:Slow"})
    args = [sys.executable, "-m", "vio_bench.cli", "run", "--dataset", "tiny", "--estimators",
            "slow", "--seeds", str(N_SEEDS), "--param", f"marker_dir={marks}", "--jobs", "2",
            "--timeout", "120", "--results", str(res)]
    procs = [subprocess.Popen(args, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True) for _ in range(2)]
    outs = [p.communicate(timeout=300) for p in procs]
    for p, (_out, err) in zip(procs, outs, strict=True):
        assert p.returncode == 0, err
    counts = [tuple(int(x or 0) for x in SUMMARY.search(out).groups()) for out, _ in outs]
    for total, done, failed, already, elsewhere in counts:
        assert (total, failed) == (8, 0)
        assert done + already + elsewhere == 8
    assert sum(c[1] for c in counts) == 8  # 8 jobs run in all, between the two
    runs = _per_job(marks)
    assert len(runs) == 8 and set(runs.values()) == {1}, runs  # each job once
    rows = ResultsStore(res).rows()
    assert len(rows) == 8 and {r["status"] for r in rows} == {"done"}


def test_a_sweep_killed_beside_another_leaves_nothing_the_other_does_not_finish(tmp_path):
    res, marks = tmp_path / "res", tmp_path / "marks"
    marks.mkdir()
    kwargs = {"dataset": "tiny", "estimators": ["slow"], "seeds": 5, "results": str(res),
              "jobs": 1, "params": [f"marker_dir={marks}", "sleep_s=0.6"], "timeout_s": 120,
              "lease_policy": {"heartbeat_s": 0.5, "expiry_s": 60.0, "poll_s": 0.1}}
    killed = sweep_process.start(tmp_path / "a.log", **kwargs)
    other = sweep_process.start(tmp_path / "b.log", **kwargs, wait=True)
    try:
        store = None
        deadline = time.monotonic() + 120
        while True:  # until the first sweep has finished a job and is in the middle of one
            assert killed.poll() is None, (tmp_path / "a.log").read_text()
            assert time.monotonic() < deadline, "the sweeps made no progress"
            if store is None and (res / "results.sqlite").exists():
                store = ResultsStore(res)
            if store is not None and _mid_job(store, killed.pid):
                break
            time.sleep(0.05)
        os.kill(killed.pid, signal.SIGKILL)
        killed.wait(10)
        done_at_kill = {r["job_id"] for r in store.rows(status="done")}
        assert other.wait(300) == 0, (tmp_path / "b.log").read_text()
    finally:
        for p in (killed, other):
            if p.poll() is None:
                p.kill()
    after = sweep_process.summary(tmp_path / "b.log")
    rows = store.rows()
    assert len(rows) == 10 and {r["status"] for r in rows} == {"done"}
    assert after["n_elsewhere_running"] == 0
    runs = _per_job(marks)
    assert len(runs) == 10
    # one job at a time each: at most the killed sweep's job in flight ran twice
    assert sum(runs.values()) - 10 in (0, 1), runs
    for r in rows:
        if r["job_id"] in done_at_kill:
            key = f"slow|tiny/{r['sequence']}|seed={r['seed']}|noise=0.02"
            assert runs[key] == 1, key
    fault_log.record("SIGKILL of one of two sweeps on one store",
                     "the other finished every job")


def _mid_job(store: ResultsStore, pid: int) -> bool:
    """Whether the sweep of process ``pid`` has a done row and holds a job now."""
    with store.transaction() as con:
        try:
            held = con.execute("SELECT owner FROM leases WHERE pid = ?", (pid,)).fetchall()
        except Exception:  # the leases table is not made yet
            return False
        if not held:
            return False
        run_id = held[0]["owner"]
        done = con.execute("SELECT COUNT(*) FROM jobs WHERE status = 'done' AND run_id = ?",
                           (run_id,)).fetchone()[0]
    return done >= 1


def _open_store(path: str, barrier: Any, results: Any) -> None:
    barrier.wait()
    try:
        ResultsStore(path)
        results.put("ok")
    except Exception as exc:  # the assertion below shows it
        results.put(f"{type(exc).__name__}: {exc}")


def test_sweepers_creating_one_new_store_at_once_all_open_it(tmp_path):
    """Six processes open the same new store at the same instant, ten times over. Switching
    a new store to WAL needs the file to itself; SQLite answers "database is locked" at once
    to all but one of them, so the others must wait for it rather than fail."""
    ctx = multiprocessing.get_context("fork")
    outcomes = []
    for k in range(10):
        folder = tmp_path / f"store-{k}"
        barrier, results = ctx.Barrier(6), ctx.Queue()
        procs = [ctx.Process(target=_open_store, args=(str(folder), barrier, results))
                 for _ in range(6)]
        for p in procs:
            p.start()
        for p in procs:
            p.join(120)
        outcomes += [results.get(timeout=10) for _ in procs]
    assert outcomes == ["ok"] * 60, [o for o in outcomes if o != "ok"][:3]
