"""Where jobs run: a local pool (the default) or a Dask cluster; the same rows either way.

An executor takes :class:`~vio_bench.runner.child.JobPayload` objects and yields
``(payload, JobOutcome)`` pairs as jobs finish. It pulls the payloads lazily, one per free
slot (at most :attr:`slots` in flight), because the sweep claims each job only when it is
about to start (:mod:`vio_bench.runner.sweeper`). Both executors call the same
:func:`~vio_bench.runner.job.execute_job`, which starts one child process per job, so a job's
result does not depend on where it ran. Dask is imported only when it is used.

A Dask worker that dies while it runs a job (killed, out of memory, its machine gone) is
replaced by Dask, which runs the job again on another worker; a job whose workers died more
often than Dask allows (``distributed.scheduler.allowed-failures``, 3 by default) comes back
as a failed outcome saying so, and the sweep goes on.
"""

from __future__ import annotations

import logging
import os
import threading
import time
import uuid
from collections.abc import Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ThreadPoolExecutor, wait
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Protocol

from vio_bench.core.errors import ConfigError
from vio_bench.runner.child import RUN_STAGE, ChildResult, JobPayload
from vio_bench.runner.job import JobOutcome, execute_job, kill_running
from vio_bench.runner.store import utc_now

log = logging.getLogger(__name__)

_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


class Executor(Protocol):
    """Runs payloads; ``run`` yields results in completion order.

    Attributes:
        description: for messages.
        slots: jobs at once (the most payloads ``run`` pulls ahead of their results).
        local: whether the jobs run on this machine.
    """

    description: str
    slots: int
    local: bool

    def run(self, payloads: Iterable[JobPayload]) -> Iterator[tuple[JobPayload, JobOutcome]]:
        ...

    def close(self) -> None:
        ...


def cpu_count() -> int:
    """CPU cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def thread_limits(jobs: int) -> dict[str, str]:
    """Environment that stops ``jobs`` parallel children from each spawning a BLAS/OpenMP thread
    per core (unset variables only; a user's own setting wins)."""
    per_job = str(max(1, cpu_count() // max(1, jobs)))
    return {v: per_job for v in _THREAD_VARS if v not in os.environ}


class LocalExecutor:
    """A pool of ``jobs`` worker threads, each waiting on one job process at a time.

    Args:
        jobs: concurrent jobs (default: the number of CPU cores).
    """

    def __init__(self, jobs: int | None = None) -> None:
        self.jobs = cpu_count() if jobs is None else int(jobs)
        if self.jobs < 1:
            raise ConfigError(f"--jobs must be at least 1, got {self.jobs}")
        self.description = f"local pool, {self.jobs} job(s) at a time"
        self.slots = self.jobs
        self.local = True
        self._pool = ThreadPoolExecutor(max_workers=self.jobs, thread_name_prefix="vio-job")
        self._env = thread_limits(self.jobs) if self.jobs > 1 else {}
        self._stopping = threading.Event()

    def _run_one(self, payload: JobPayload) -> JobOutcome | None:
        if self._stopping.is_set():
            return None
        return execute_job(payload, env=self._env)

    def run(self, payloads: Iterable[JobPayload]) -> Iterator[tuple[JobPayload, JobOutcome]]:
        source = iter(payloads)
        pending: dict[Future[JobOutcome | None], JobPayload] = {}

        def fill() -> None:
            while len(pending) < self.jobs and not self._stopping.is_set():
                payload = next(source, None)
                if payload is None:
                    return
                pending[self._pool.submit(self._run_one, payload)] = payload

        try:
            fill()
            while pending:
                finished, _ = wait(pending, return_when=FIRST_COMPLETED)
                done = [(pending.pop(fut), fut.result()) for fut in finished]
                fill()  # the next jobs start before these are recorded
                for payload, outcome in done:
                    if outcome is not None:
                        yield payload, outcome
        finally:
            if pending:  # stopped early (Ctrl-C or an error): nothing may go on running
                self._stop(list(pending))

    def _stop(self, futures: list[Future[JobOutcome | None]]) -> None:
        self._stopping.set()
        for fut in futures:
            fut.cancel()
        deadline = time.monotonic() + 30.0
        while any(not f.done() for f in futures) and time.monotonic() < deadline:
            kill_running()
            wait(futures, timeout=0.1)

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)


class DaskExecutor:
    """Jobs as Dask tasks: on a new ``LocalCluster`` or on a running scheduler.

    Args:
        address: scheduler address (``tcp://host:port``); ``None`` starts a local cluster of
            ``jobs`` single-threaded worker processes.
        jobs: workers of the local cluster (default: the number of CPU cores).
        local_dir: scratch folder of the local cluster's workers.

    Each task starts the job's own child process on the worker, so the workers need the
    datasets and plugins but no access to the results folder: results come back to this
    process, which writes the store.
    """

    def __init__(
        self, address: str | None = None, jobs: int | None = None, local_dir: Path | None = None
    ) -> None:
        try:
            from distributed import Client, LocalCluster
        except ImportError as exc:  # pragma: no cover - dask is a declared dependency
            raise ConfigError(f"the Dask executor needs dask[distributed]: {exc}") from exc
        # Dask logs every worker start and stop at INFO: follow the application's level
        level = max(logging.getLogger().getEffectiveLevel(), logging.WARNING)
        logging.getLogger("distributed").setLevel(level)
        self._cluster: Any = None
        if address is None:
            n = cpu_count() if jobs is None else int(jobs)
            if n < 1:
                raise ConfigError(f"--jobs must be at least 1, got {n}")
            if local_dir is not None:
                local_dir.mkdir(parents=True, exist_ok=True)
            # worker processes read their log level from the environment when they start
            with _env("DASK_LOGGING__DISTRIBUTED", logging.getLevelName(level).lower()):
                self._cluster = LocalCluster(
                    n_workers=n, threads_per_worker=1, processes=True,
                    dashboard_address=None, local_directory=str(local_dir) if local_dir else None,
                    silence_logs=level,
                )
            self._client = Client(self._cluster)
            self.description = f"Dask local cluster, {n} worker(s)"
            self.slots = n
            self.local = True
        else:
            try:
                self._client = Client(address, timeout="20s")
            except OSError as exc:
                raise ConfigError(f"cannot reach Dask scheduler at {address}: {exc}") from exc
            self.description = f"Dask scheduler {address}"
            self.local = False
            self.slots = self._remote_slots()

    def _remote_slots(self) -> int:
        """Threads of the scheduler's workers now (at least 1)."""
        try:
            return max(1, sum(self._client.nthreads().values()))
        except Exception:  # noqa: BLE001 - no workers yet, or an old scheduler
            return 1

    def run(self, payloads: Iterable[JobPayload]) -> Iterator[tuple[JobPayload, JobOutcome]]:
        from distributed import as_completed

        source = iter(payloads)
        futures: dict[Any, JobPayload] = {}
        queue = as_completed()
        slots = self.slots if self.local else self._remote_slots()

        def submit() -> bool:
            payload = next(source, None)
            if payload is None:
                return False
            # a fresh key per submission: a result cached under an old key is never reused
            fut = self._client.submit(
                execute_job, payload, pure=False,
                key=f"vio-bench-job-{payload.spec.job_id}-{uuid.uuid4().hex[:8]}")
            futures[fut] = payload
            queue.add(fut)
            return True

        try:
            while len(futures) < slots and submit():
                pass
            while futures:
                fut = next(queue)
                payload = futures.pop(fut)
                submit()
                yield payload, _dask_outcome(fut, payload)
        finally:
            if futures:
                self._client.cancel(list(futures))

    def close(self) -> None:
        if self._cluster is not None:
            self._client.retire_workers(close_workers=True)
            self._client.close()
            self._cluster.close()
        else:
            self._client.close()


def _dask_outcome(fut: Any, payload: JobPayload) -> JobOutcome:
    """The outcome of a finished Dask future; a task that Dask gave up on (its workers died,
    or it could not run there) is a failed outcome with the reason."""
    try:
        return fut.result()
    except Exception as exc:  # noqa: BLE001 - becomes the job's failed row
        from distributed.scheduler import KilledWorker

        if isinstance(exc, KilledWorker):
            reason = ("Dask worker died while running the job, on every attempt Dask allows "
                      f"(distributed.scheduler.allowed-failures): {exc}")
        else:
            reason = f"Dask could not run the job: {type(exc).__name__}: {exc}"
        log.warning("%s: %s", payload.spec.label(), reason)
        now = utc_now()
        return JobOutcome(ChildResult(status="failed", reason=reason, failure_stage=RUN_STAGE),
                          0.0, None, now, now, "", None)


@contextmanager
def _env(name: str, value: str) -> Iterator[None]:
    old = os.environ.get(name)
    os.environ[name] = value
    try:
        yield
    finally:
        if old is None:
            os.environ.pop(name, None)
        else:
            os.environ[name] = old


def make_executor(spec: str = "local", jobs: int | None = None,
                  scratch_dir: Path | None = None) -> Executor:
    """An executor from a ``--executor`` value.

    Args:
        spec: ``local``, ``dask`` (a new local cluster) or ``dask://HOST:PORT`` (also
            ``tcp://HOST:PORT``) for a running scheduler.
        jobs: concurrent jobs (local pool size or local cluster workers).
        scratch_dir: scratch folder for a local Dask cluster.

    Raises:
        ConfigError: for an unknown executor.
    """
    s = spec.strip()
    if s == "local":
        return LocalExecutor(jobs)
    if s == "dask":
        return DaskExecutor(None, jobs, scratch_dir)
    for prefix in ("dask://", "tcp://"):
        if s.startswith(prefix):
            hostport = s[len(prefix):]
            if not hostport or ":" not in hostport:
                raise ConfigError(f"--executor '{spec}': expected dask://HOST:PORT")
            return DaskExecutor(f"tcp://{hostport}", jobs)
    raise ConfigError(f"--executor '{spec}': expected local, dask or dask://HOST:PORT")
