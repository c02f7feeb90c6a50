"""Running a sweep's jobs on an executor, claiming each one first (:mod:`vio_bench.runner.lease`).

The executor pulls jobs one at a time, when it has a free slot; each is claimed just then, so
two sweepers on one store share the grid between them instead of each running all of it. A
job another live sweeper holds is put aside; once everything else has run, those are looked
at again: a job whose owner is gone is taken over, one finished meanwhile is counted as
finished elsewhere, and one still held is left to its owner, or, with ``wait``, looked at
again every ``policy.poll_s`` until it is finished or free.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from vio_bench.core.errors import ConfigError
from vio_bench.runner.child import INPUT_STAGE, JobPayload
from vio_bench.runner.executors import Executor, make_executor
from vio_bench.runner.grid import JobSpec
from vio_bench.runner.job import JobOutcome
from vio_bench.runner.lease import CLAIMED, HELD, Heartbeat, LeasePolicy, Leases, Owner
from vio_bench.runner.memory import default_max_memory_mb
from vio_bench.runner.store import DONE, ResultRow, ResultsStore

log = logging.getLogger(__name__)


@dataclass
class Elsewhere:
    """The jobs of a sweep that another sweeper ran.

    Attributes:
        finished: ids of the jobs another sweeper finished while this one ran.
        running: ``{job_id: owner}`` of the jobs another live sweeper still held when this
            one stopped looking.
        waited: whether this sweep waited for them.
    """

    finished: set[str] = field(default_factory=set)
    running: dict[str, Owner] = field(default_factory=dict)
    waited: bool = False

    def __len__(self) -> int:
        return len(self.finished) + len(self.running)

    def holders(self) -> list[str]:
        """The sweepers that still hold jobs, described once each."""
        return sorted({o.describe() for o in self.running.values()})


@dataclass(frozen=True)
class SweepEvent:
    """A progress report from :func:`~vio_bench.runner.api.run_sweep`.

    Attributes:
        kind: ``"plan"`` (once, before running), ``"finished"`` (per job run),
            ``"elsewhere"`` (per job found finished by another sweeper), ``"waiting"`` (before
            each wait for the jobs other sweepers hold; ``reason`` names them).
        total: jobs to run in this invocation.
        finished: jobs finished so far (here or, found so, by another sweeper).
        skipped: jobs skipped because the store has them.
        spec: the job (``"finished"`` only).
        status: ``"done"``/``"failed"`` (``"finished"`` only).
        reason: failure reason.
        wall_time_s: job wall time, s.
        executor: executor description (``"plan"`` only).
        stale: jobs to run because their stored row was made by another version of the
            estimator (``"plan"`` only; counted in ``total``).
        held: jobs another live sweeper holds (``"waiting"`` only).
    """

    kind: str
    total: int
    finished: int = 0
    skipped: int = 0
    spec: JobSpec | None = None
    status: str = ""
    reason: str = ""
    wall_time_s: float | None = None
    executor: str = ""
    stale: int = 0
    held: int = 0


@dataclass
class Tally:
    """What :func:`run_todo` did.

    Attributes:
        n_done, n_failed: jobs run here, by outcome.
        n_input_failed: of ``n_failed``, the input failures.
        failures: ``(job label, reason)`` of the jobs that failed here.
        elsewhere: the jobs another sweeper ran.
        max_memory_mb: the memory limit the jobs ran with (``None``: each remote worker's
            default).
    """

    n_done: int = 0
    n_failed: int = 0
    n_input_failed: int = 0
    failures: list[tuple[str, str]] = field(default_factory=list)
    elsewhere: Elsewhere = field(default_factory=Elsewhere)
    max_memory_mb: float | None = None

    def accounted(self) -> int:
        """Jobs finished here or found finished by another sweeper."""
        return self.n_done + self.n_failed + len(self.elsewhere.finished)


def run_todo(
    todo: Sequence[JobSpec],
    *,
    store: ResultsStore,
    run_id: str,
    executor: str,
    jobs: int | None,
    seen: Mapping[str, str | None],
    make_payload: Callable[[JobSpec, float | None, int | None], JobPayload],
    record: Callable[[JobSpec, JobOutcome], ResultRow],
    max_memory_mb: float | None = None,
    wait: bool = False,
    lease_policy: LeasePolicy | None = None,
    progress: Callable[[SweepEvent], None] | None = None,
    skipped: int = 0,
    stale: int = 0,
) -> Tally:
    """Run a sweep's jobs: make the executor and this sweeper's leases, claim and run the
    jobs (:func:`run_claimed`), record each outcome, report progress; every lease is given up
    at the end, whatever happens.

    Args:
        todo: the jobs to run.
        store, run_id: the results store and this sweep's run id.
        executor, jobs: the ``--executor`` and ``--jobs`` values.
        seen: ``{job_id: finished_at}`` of the rows finished when the sweep was planned.
        make_payload: ``(spec, max_memory_mb, jobs_at_once) -> payload``.
        record: writes a job's outcome; returns its row.
        max_memory_mb: the per-job memory limit (``None``: the machine's default; ``0``:
            none).
        wait: wait for the jobs other live sweepers hold.
        lease_policy: heartbeat, expiry and polling of the leases.
        progress: called with each :class:`SweepEvent`.
        skipped, stale: counts for the progress reports.
    """
    tally = Tally(max_memory_mb=max_memory_mb)

    def report(kind: str, **kw: Any) -> None:
        if progress:
            progress(SweepEvent(kind, len(todo), tally.accounted(), skipped, **kw))

    if not todo:
        report("plan")
        return tally
    ex = make_executor(executor, jobs, store.folder / "dask-scratch")
    leases: Leases | None = None
    try:
        leases = Leases(store, Owner.this_process(run_id), lease_policy)
        at_once = ex.slots if ex.local else None
        if max_memory_mb is None and ex.local:
            tally.max_memory_mb = default_max_memory_mb(at_once)

        def on_outcome(payload: JobPayload, outcome: JobOutcome) -> None:
            row = record(payload.spec, outcome)
            if row.status == DONE:
                tally.n_done += 1
            else:
                tally.n_failed += 1
                tally.n_input_failed += row.failure_stage == INPUT_STAGE
                tally.failures.append((payload.spec.label(), row.reason))
                log.info("failed: %s: %s", payload.spec.label(), row.reason)
            report("finished", spec=payload.spec, status=row.status, reason=row.reason,
                   wall_time_s=row.wall_time_s)

        def on_elsewhere(spec: JobSpec) -> None:
            log.info("finished by another sweeper: %s", spec.label())
            report("elsewhere", spec=spec)

        def on_wait(state: Elsewhere) -> None:
            report("waiting", reason="; ".join(state.holders()), held=len(state.running))

        report("plan", stale=stale, executor=ex.description)
        with Heartbeat(leases):
            run_claimed(todo, executor=ex, leases=leases, seen=seen,
                        make_payload=lambda spec: make_payload(spec, tally.max_memory_mb,
                                                               at_once),
                        on_outcome=on_outcome, on_elsewhere=on_elsewhere, on_wait=on_wait,
                        wait=wait, result=tally.elsewhere)
    finally:
        try:
            ex.close()
        finally:
            if leases is not None:
                _release(leases)
    if tally.elsewhere.running:
        log.info("%d job(s) left to another sweeper that still runs them: %s",
                 len(tally.elsewhere.running), "; ".join(tally.elsewhere.holders()))
    return tally


def _release(leases: Leases) -> None:
    """Give up every lease of the sweep; a store that cannot be written any more (the error
    that stopped the sweep) is only logged: its leases expire or die with this process."""
    try:
        leases.release_all()
    except ConfigError as exc:
        log.warning("could not release this sweep's job leases: %s", exc)



def run_claimed(
    todo: Sequence[JobSpec],
    *,
    executor: Executor,
    leases: Leases,
    seen: Mapping[str, str | None],
    make_payload: Callable[[JobSpec], JobPayload],
    on_outcome: Callable[[JobPayload, JobOutcome], None],
    on_elsewhere: Callable[[JobSpec], None] | None = None,
    on_wait: Callable[[Elsewhere], None] | None = None,
    wait: bool = False,
    result: Elsewhere | None = None,
) -> Elsewhere:
    """Claim and run ``todo`` on ``executor``; returns what another sweeper ran.

    Args:
        todo: the jobs to run, in order.
        executor: where they run; it must pull jobs lazily (one per free slot).
        leases: this sweeper's leases; a job's lease is released after ``on_outcome``.
        seen: ``{job_id: finished_at}`` of the rows finished when the sweep was planned.
        make_payload: the payload of a claimed job.
        on_outcome: records a job's outcome (its row); an exception stops the sweep.
        on_elsewhere: called for each job found finished by another sweeper.
        on_wait: called before each wait for the jobs other sweepers hold (``wait`` only).
        wait: wait for the jobs other live sweepers hold instead of leaving them to them.
        result: where to keep what another sweeper ran (default: a new one, returned).
    """
    result = result if result is not None else Elsewhere()
    result.waited = wait
    pending: list[JobSpec] = list(todo)
    looked_again = False
    while pending:
        held: list[JobSpec] = []
        runs = executor.run(_claims(pending, leases, seen, make_payload, held, result,
                                    on_elsewhere))
        try:
            for payload, outcome in runs:
                on_outcome(payload, outcome)
                leases.release(payload.spec.job_id)
        finally:  # on an error, the jobs still running are stopped now, not when collected
            close = getattr(runs, "close", None)
            if close is not None:
                close()
        pending = held
        if not pending:
            break
        if looked_again and not wait:
            break
        if looked_again:
            if on_wait is not None:
                on_wait(result)
            time.sleep(leases.policy.poll_s)
        looked_again = True
    return result


def _claims(
    specs: Sequence[JobSpec], leases: Leases, seen: Mapping[str, str | None],
    make_payload: Callable[[JobSpec], JobPayload], held: list[JobSpec], result: Elsewhere,
    on_elsewhere: Callable[[JobSpec], None] | None,
) -> Iterator[JobPayload]:
    """The payloads of the jobs of ``specs`` this sweeper claims, as the executor asks for
    them; the jobs held elsewhere go to ``held``, and what is known of them to ``result``."""
    for spec in specs:
        claim = leases.claim(spec, seen.get(spec.job_id))
        if claim.state == CLAIMED:
            result.running.pop(spec.job_id, None)
            yield make_payload(spec)
        elif claim.state == HELD:
            assert claim.holder is not None
            held.append(spec)
            result.running[spec.job_id] = claim.holder
        else:
            result.running.pop(spec.job_id, None)
            result.finished.add(spec.job_id)
            if on_elsewhere is not None:
                on_elsewhere(spec)
