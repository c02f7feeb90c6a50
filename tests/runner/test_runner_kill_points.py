"""A real sweep SIGKILLed at 20 seeded random points, resumed after each: no finished job is
lost, none runs again, every row's trajectory file is there and parses.

Each round starts the same sweep (the resume of the one before) in a process of its own and
kills it after a random number of further jobs (0 to 2) plus a random delay, so the kills land
while it starts, claims, runs, writes a trajectory or a row. The jobs are the ``zero-motion``
and ``imu-only`` floors and the ``noisy-truth`` double (which leaves a marker per invocation)
on two 2-second sequences. After the 20 kills, one more resume must finish the grid.
"""

from __future__ import annotations

import collections
import os
import random
import signal
import sqlite3
import time
from pathlib import Path

import fault_log
import runner_doubles as doubles
import sweep_process

from vio_bench.datasets.tum import read_tum
from vio_bench.runner import ResultsStore, run_sweep

SEED = 34
N_KILLS = 20
ESTIMATORS = ["zero-motion", "imu-only", "noisy-truth"]
N_SEEDS = 16  # x 2 sequences x 3 estimators = 96 jobs: more than 20 rounds finish on a fast machine
N_JOBS = 2 * len(ESTIMATORS) * N_SEEDS


def _kwargs(res: Path, marks: Path) -> dict:
    return {"dataset": "tiny:2", "estimators": ESTIMATORS, "seeds": N_SEEDS,
            "results": str(res), "jobs": 2, "params": [f"marker_dir={marks}"],
            "timeout_s": 120}


def _read(res: Path, sql: str, args: tuple = ()) -> list[tuple]:
    """Rows of a read-only query (nothing written, so it never competes with the sweep)."""
    path = res / "results.sqlite"
    if not path.exists():
        return []
    con = sqlite3.connect(f"file:{path}?mode=ro", uri=True, timeout=60)
    try:
        return con.execute(sql, args).fetchall()
    except sqlite3.OperationalError:  # the file or a table is not made yet
        return []
    finally:
        con.close()


def _count(res: Path, table: str) -> int:
    rows = _read(res, f"SELECT COUNT(*) FROM {table}")
    return rows[0][0] if rows else 0


def _n_done(res: Path) -> int:
    rows = _read(res, "SELECT COUNT(*) FROM jobs WHERE status = 'done'")
    return rows[0][0] if rows else 0


def _marker_key(row: dict) -> str:
    return f"noisy-truth|tiny/{row['sequence']}|seed={row['seed']}|noise=0.02"


class Invariants:
    """What must hold after every kill and every resume, against what was seen before."""

    def __init__(self, res: Path, marks: Path) -> None:
        self.res, self.marks = res, marks
        self.done: dict[str, tuple] = {}  # job id -> (run id, finished at, attempts)
        self.runs_when_done: dict[str, int] = {}  # marker key -> invocations when done

    def check(self) -> None:
        assert _read(self.res, "PRAGMA integrity_check") == [("ok",)]
        store = ResultsStore(self.res, create=False)
        rows = {r["job_id"]: r for r in store.rows()}
        runs = collections.Counter(doubles.markers(self.marks))
        for job_id, was in self.done.items():  # no finished job lost or run again
            r = rows[job_id]
            assert (r["status"], r["run_id"], r["finished_at"], r["attempts"]) == (
                "done", *was), job_id
        for key, n in self.runs_when_done.items():
            assert runs[key] == n, key  # its estimator never ran again
        for job_id, r in rows.items():
            if r["status"] != "done":
                continue
            traj = read_tum(self.res / r["trajectory_path"])  # there, and parses
            assert len(traj) == r["metrics"]["n_matched"] > 0, job_id
            if job_id not in self.done:
                self.done[job_id] = (r["run_id"], r["finished_at"], r["attempts"])
                if r["estimator"] == "noisy-truth":
                    self.runs_when_done[_marker_key(r)] = runs[_marker_key(r)]


def test_a_sweep_sigkilled_at_20_random_points_resumes_without_loss_or_rerun(tmp_path):
    rng = random.Random(SEED)
    res, marks = tmp_path / "res", tmp_path / "marks"
    marks.mkdir()
    seen = Invariants(res, marks)
    in_flight_at_kills = 0
    outcomes: collections.Counter[str] = collections.Counter()
    for k in range(N_KILLS):
        more = rng.randint(0, 2)
        delay = rng.uniform(0.0, 0.3) if more else rng.uniform(0.0, 1.0)
        log = tmp_path / f"sweep-{k}.log"
        target = _n_done(res) + more
        n_runs = _count(res, "runs")
        proc = sweep_process.start(log, **_kwargs(res, marks))
        try:
            deadline = time.monotonic() + 120
            while _n_done(res) < target and proc.poll() is None:
                assert time.monotonic() < deadline, "the sweep made no progress"
                time.sleep(0.02)
            time.sleep(delay)
            finished_first = proc.poll() is not None
            if not finished_first:
                os.kill(proc.pid, signal.SIGKILL)
            proc.wait(30)
        finally:
            if proc.poll() is None:
                proc.kill()
        assert not finished_first, "the grid is too small for the kills: " + log.read_text()
        held = _read(res, "SELECT COUNT(*) FROM leases WHERE pid = ?", (proc.pid,))
        n_held = held[0][0] if held else 0
        in_flight_at_kills += n_held
        if n_held:
            outcomes["killed holding jobs (claimed or running)"] += 1
        elif _count(res, "runs") > n_runs:
            outcomes["killed after planning, holding no job"] += 1
        else:
            outcomes["killed while starting (before it planned)"] += 1
        seen.check()  # after the kill, and (from the second round on) after a resume

    summary = run_sweep(estimator_registry=doubles.fault_estimators(*ESTIMATORS),
                        dataset_registry=doubles.datasets(), **_kwargs(res, marks))
    seen.check()
    assert summary.n_failed == 0 and summary.n_done + summary.n_skipped == N_JOBS
    assert len(seen.done) == N_JOBS
    assert _read(res, "SELECT COUNT(*) FROM leases") == [(0,)]
    runs = collections.Counter(doubles.markers(marks))
    assert len(runs) == N_JOBS // len(ESTIMATORS)
    # an estimator ran more than once only for a job its sweep held when it was killed
    assert sum(runs.values()) - len(runs) <= in_flight_at_kills
    for what, n in outcomes.items():
        for _ in range(n):
            fault_log.record("SIGKILL of a sweep at a random point", what + "; resumed intact")
    assert sum(outcomes.values()) == N_KILLS
