"""Job leases: a job another live sweeper holds is left to it (or waited for); a lease whose
owner is gone (dead on this machine, silent past the expiry anywhere) is taken over.

The other sweeper is played by this test process through a second :class:`Leases` object
with a run id of its own; its jobs are claimed, finished or released by hand.
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time

import pytest
import runner_doubles as doubles

from vio_bench.runner import ResultRow, ResultsStore, run_sweep
from vio_bench.runner.api import plan_sweep
from vio_bench.runner.lease import (
    CLAIMED,
    FINISHED,
    HELD,
    Heartbeat,
    LeasePolicy,
    Leases,
    Owner,
    machine_id,
    process_started,
)
from vio_bench.runner.store import utc_now

N_SEEDS = 4
FAST = LeasePolicy(heartbeat_s=0.05, expiry_s=60.0, poll_s=0.05)


def _args(res, marks, **kw):
    return {"dataset": "tiny", "sequences": ["walk-0"], "estimators": ["noisy-truth"],
            "seeds": N_SEEDS, "results": res, "jobs": 2, "params": [f"marker_dir={marks}"],
            "timeout_s": 120, "estimator_registry": doubles.estimators(),
            "dataset_registry": doubles.datasets(), "lease_policy": FAST, **kw}


def _grid(marks):
    return plan_sweep(dataset="tiny", sequences=["walk-0"], estimators=["noisy-truth"],
                      seeds=N_SEEDS, params=[f"marker_dir={marks}"], timeout_s=120,
                      estimator_registry=doubles.estimators(),
                      dataset_registry=doubles.datasets())


def _other(store, *, machine=None, pid=None, pid_started=None) -> Leases:
    """Another sweeper: this process by default (alive), or the machine and pid given."""
    me = os.getpid()
    owner = Owner("other-run", "other-host", machine or machine_id(), pid or me,
                  process_started(me) if pid is None else pid_started)
    return Leases(store, owner, FAST)


def _ran(marks) -> list[str]:
    return [m.split("|")[2] for m in doubles.markers(marks)]  # "seed=K" per invocation


def _set_heartbeat(store, job_id, when):
    with store.transaction() as con:
        con.execute("UPDATE leases SET heartbeat = ? WHERE job_id = ?", (when, job_id))


@pytest.mark.parametrize("executor", ["local", "dask"])
def test_jobs_a_live_sweeper_holds_are_left_to_it_and_reported(tmp_path, executor):
    res, marks = tmp_path / "res", tmp_path / "marks"
    marks.mkdir()
    store = ResultsStore(res)
    grid = _grid(marks)
    other = _other(store)
    assert [other.claim(spec, None).state for spec in grid[:2]] == [CLAIMED, CLAIMED]

    summary = run_sweep(**_args(res, marks, executor=executor))
    assert (summary.n_done, summary.n_failed, summary.n_skipped) == (2, 0, 0)
    assert (summary.n_elsewhere, summary.n_elsewhere_running) == (2, 2)
    assert summary.elsewhere_holders == [f"run other-run on host other-host, pid {os.getpid()}"]
    assert sorted(_ran(marks)) == ["seed=2", "seed=3"]  # the held jobs did not run here
    rows = {r["job_id"]: r for r in store.rows()}
    assert {rows[s.job_id]["status"] for s in grid[:2]} == {"started"}  # still the other's
    with store.transaction() as con:  # this sweep released only its own leases
        owners = con.execute("SELECT job_id, owner FROM leases").fetchall()
    assert sorted(tuple(r) for r in owners) == sorted((s.job_id, "other-run") for s in grid[:2])

    # the other sweeper finishes one job and gives up the other (interrupted)
    store.record(ResultRow(grid[0], "done", metrics={"ate_posyaw": 0.1}, run_id="other-run",
                           finished_at=utc_now()))
    other.release(grid[0].job_id)
    other.release(grid[1].job_id)
    again = run_sweep(**_args(res, marks))
    assert (again.n_done, again.n_skipped, again.n_elsewhere) == (1, 3, 0)
    assert sorted(_ran(marks)) == ["seed=1", "seed=2", "seed=3"]


def test_a_lease_silent_past_its_expiry_is_taken_over_and_a_fresh_one_is_not(tmp_path):
    res, marks = tmp_path / "res", tmp_path / "marks"
    marks.mkdir()
    store = ResultsStore(res)
    grid = _grid(marks)
    # a sweeper on another machine: its pid means nothing here, only its heartbeat counts
    far = _other(store, machine="another-machine/boot/pidns:1", pid=4242, pid_started=1.0)
    assert far.claim(grid[0], None).state == CLAIMED
    assert far.claim(grid[1], None).state == CLAIMED
    _set_heartbeat(store, grid[0].job_id, time.time() - 10 * FAST.expiry_s)

    summary = run_sweep(**_args(res, marks))
    assert (summary.n_done, summary.n_elsewhere, summary.n_elsewhere_running) == (3, 1, 1)
    assert "seed=0" in _ran(marks) and "seed=1" not in _ran(marks)


@pytest.mark.parametrize("how", ["exited", "zombie", "pid reused"])
def test_a_dead_owner_on_this_machine_is_taken_over_at_once(tmp_path, how):
    res, marks = tmp_path / "res", tmp_path / "marks"
    marks.mkdir()
    store = ResultsStore(res)
    grid = _grid(marks)
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    try:
        if how == "exited":
            proc.wait()
            pid, started = proc.pid, 1.0
        elif how == "zombie":  # exited, not yet reaped by its parent
            while process_started(proc.pid) is not None:
                time.sleep(0.01)
            pid, started = proc.pid, 1.0
        else:  # a live process whose pid once belonged to the owner
            pid, started = os.getpid(), process_started(os.getpid()) - 1000.0
        dead = _other(store, pid=pid, pid_started=started)
        assert dead.claim(grid[0], None).state == CLAIMED  # heartbeat fresh: not expired
        summary = run_sweep(**_args(res, marks))
    finally:
        proc.wait()
    assert (summary.n_done, summary.n_elsewhere) == (N_SEEDS, 0)
    assert "seed=0" in _ran(marks)


def test_claims_see_a_job_another_sweeper_finished_since_planning(tmp_path):
    res, marks = tmp_path / "res", tmp_path / "marks"
    store = ResultsStore(res)
    spec = _grid(marks)[0]
    me = Leases(store, Owner.this_process("me"), FAST)
    store.record(ResultRow(spec, "failed", reason="lost tracking", run_id="old",
                           finished_at="2020-01-01T00:00:00+00:00"))
    seen = store.snapshot()[spec.job_id][1]
    # a rerun of a failed job that nobody touched since: claimed
    assert me.claim(spec, seen).state == CLAIMED
    me.release(spec.job_id)
    store.record(ResultRow(spec, "done", run_id="other", finished_at=utc_now()))
    assert me.claim(spec, seen).state == FINISHED  # another sweeper redid it meanwhile
    other = _other(store)
    fresh = _grid(marks)[1]
    assert other.claim(fresh, None).state == CLAIMED
    claim = me.claim(fresh, None)
    assert claim.state == HELD and claim.holder.run_id == "other-run"


@pytest.mark.parametrize("finish", [True, False])
def test_wait_waits_for_the_other_sweeper(tmp_path, finish):
    """With ``wait``: a job the other sweeper finishes is counted as finished there; one it
    gives up is run here."""
    res, marks = tmp_path / "res", tmp_path / "marks"
    marks.mkdir()
    store = ResultsStore(res)
    grid = _grid(marks)
    other = _other(store)
    assert other.claim(grid[0], None).state == CLAIMED
    events = []
    waiting = threading.Event()

    def progress(event):
        events.append(event)
        if event.kind == "waiting":
            waiting.set()

    def other_sweeper():  # runs its job until this sweep waits for it
        assert waiting.wait(60)
        if finish:
            store.record(ResultRow(grid[0], "done", run_id="other-run", finished_at=utc_now()))
        other.release(grid[0].job_id)

    thread = threading.Thread(target=other_sweeper, daemon=True)
    thread.start()
    summary = run_sweep(**_args(res, marks, wait=True), progress=progress)
    thread.join(30)
    assert any(e.kind == "waiting" and e.held == 1 and "other-run" in e.reason
               for e in events)
    assert summary.n_elsewhere_running == 0
    if finish:
        assert (summary.n_done, summary.n_elsewhere) == (N_SEEDS - 1, 1)
        assert "seed=0" not in _ran(marks)
        assert [e.kind for e in events].count("elsewhere") == 1
    else:
        assert (summary.n_done, summary.n_elsewhere) == (N_SEEDS, 0)
        assert "seed=0" in _ran(marks)
    assert {r["status"] for r in store.rows()} == {"done"}


def test_heartbeats_renew_leases_and_a_sweep_releases_all_of_its_own(tmp_path):
    res, marks = tmp_path / "res", tmp_path / "marks"
    store = ResultsStore(res)
    spec = _grid(marks)[0]
    me = Leases(store, Owner.this_process("me"), FAST)
    me.claim(spec, None)
    _set_heartbeat(store, spec.job_id, 1.0)
    with Heartbeat(me):
        deadline = time.monotonic() + 30
        while _heartbeat(store, spec.job_id) == 1.0:
            assert time.monotonic() < deadline, "no heartbeat"
            time.sleep(0.02)
    assert _heartbeat(store, spec.job_id) > time.time() - 60
    me.release_all()
    assert _heartbeat(store, spec.job_id) is None

    marks.mkdir()
    run_sweep(**_args(res, marks))
    with store.transaction() as con:
        assert con.execute("SELECT COUNT(*) FROM leases").fetchone()[0] == 0


def _heartbeat(store, job_id):
    with store.transaction() as con:
        row = con.execute("SELECT heartbeat FROM leases WHERE job_id = ?", (job_id,)).fetchone()
    return None if row is None else row[0]


def test_lease_policy_checks_its_numbers():
    with pytest.raises(ValueError, match="heartbeat_s"):
        LeasePolicy(heartbeat_s=10, expiry_s=5)
    with pytest.raises(ValueError, match="poll_s"):
        LeasePolicy(poll_s=0)


def test_vio_bench_run_says_how_many_jobs_it_left_to_another_sweeper(tmp_path):
    res, marks = tmp_path / "res", tmp_path / "marks"
    marks.mkdir()
    store = ResultsStore(res)
    other = _other(store)
    for spec in _grid(marks)[:2]:
        other.claim(spec, None)
    env = doubles.plugin_env(tmp_path / "site", {"noisy-truth": "runner_doubles:NoisyTruth"})
    out = subprocess.run(
        [sys.executable, "-m", "vio_bench.cli", "run", "--dataset", "tiny", "--sequences",
         "walk-0", "--estimators", "noisy-truth", "--seeds", str(N_SEEDS), "--param",
         f"marker_dir={marks}", "--timeout", "120", "--jobs", "2", "--results", str(res)],
        env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert ("4 job(s): 2 done, 0 failed, 0 already in the store, 2 left to another sweeper"
            in out.stdout)
    assert (f"2 of them still running there (run other-run on host other-host, pid "
            f"{os.getpid()}): their rows are written when it finishes them") in out.stdout
