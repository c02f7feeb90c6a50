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

from vio_bench.runner.child import JobPayload
from vio_bench.runner.executors import Executor
from vio_bench.runner.grid import JobSpec
from vio_bench.runner.job import JobOutcome
from vio_bench.runner.lease import CLAIMED, HELD, Leases, Owner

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
    """
    result = Elsewhere(waited=wait)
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
