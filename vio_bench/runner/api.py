"""``run_sweep``: the one library function behind ``vio-bench run``.

It expands the grid and skips the jobs the store already has as done, by the estimator and on
the data as they are now (a row made by another version of the estimator or its weights, on
other simulated data, or by another version of the metric or perturbation code, is *stale*
and is run again: :mod:`vio_bench.runner.fingerprint`; one made by other metric code alone is
evaluated again from its stored trajectory: :mod:`vio_bench.runner.reevaluate`), and,
unless asked, those that failed (a job whose input failed to load has no result and always
runs again). It runs the rest on an executor and writes one row per job plus the estimated
trajectory as a TUM file (``RESULTS/trajectories/<job_id>.tum``, with its pose covariances
in ``<job_id>.cov.npz`` when the estimate has them) and the job's output
(``RESULTS/logs/<job_id>.log``). Registries can be injected, so tests and other programs can
run their own plugins without installing entry points.

Several sweeps may share a store: each job is claimed just before it runs
(:mod:`vio_bench.runner.lease`, :mod:`vio_bench.runner.sweeper`), so no job runs twice, and a
job another live sweeper holds is left to it (or waited for). A job is killed when its
processes use more memory than ``max_memory_mb`` (:mod:`vio_bench.runner.memory`). A
trajectory is written to a temporary file and renamed into place before its row is written;
a write the disk refuses stops the sweep with :class:`~vio_bench.runner.store.ResultsWriteError`
and leaves the job to be run again.
"""

from __future__ import annotations

import logging
import subprocess
import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from vio_bench.core.errors import ConfigError
from vio_bench.runner.child import DIVERGENCE_FLOOR_M, DIVERGENCE_FRACTION, JobPayload
from vio_bench.runner.fingerprint import current_fingerprints, harness_fingerprint, stale_jobs
from vio_bench.runner.grid import (
    DEFAULT_TIMEOUT_S,
    JobSpec,
    expand_grid,
    perturbation_list,
    seed_list,
)
from vio_bench.runner.job import JobOutcome
from vio_bench.runner.lease import LeasePolicy
from vio_bench.runner.params import effective_params, resolve_params
from vio_bench.runner.reevaluate import metrics_only_change, reevaluate
from vio_bench.runner.store import DONE, FAILED, ResultRow, ResultsStore, ResultsWriteError
from vio_bench.runner.sweeper import SweepEvent, run_todo

log = logging.getLogger(__name__)

DEFAULT_DATASET = "synthetic:euroc-like"
DEFAULT_RESULTS = Path("vio-bench-results")
TRAJECTORY_DIR = "trajectories"
LOG_DIR = "logs"


@dataclass(frozen=True)
class SweepSummary:
    """What a sweep did.

    Attributes:
        run_id: this invocation's id (the ``run_id`` of the rows it wrote).
        store_path: the SQLite file.
        n_jobs: jobs in the grid.
        n_skipped: jobs not run because the store had them (done, or failed without
            ``rerun_failed``).
        n_done, n_failed: jobs run now, by outcome.
        n_stale: jobs run now because their stored row was stale (counted in ``n_done`` or
            ``n_failed`` too).
        n_input_failed: of ``n_failed``, the jobs whose input failed before the estimator ran
            (the sequence did not load, the perturbation or the estimator could not be made);
            such rows are not results, and the next sweep runs them again.
        failures: ``(job label, reason)`` of the jobs that failed now.
        job_ids: ids of every job in the grid, in grid order.
        n_reevaluated: stored rows, stale only because the metric code changed, that were
            evaluated again from their trajectories instead of run (counted in ``n_skipped``;
            :mod:`vio_bench.runner.reevaluate`).
        n_elsewhere: jobs to run that another sweeper on the same store ran instead (it
            finished them while this sweep ran, or still held them when it ended); not
            counted as done or failed here.
        n_elsewhere_running: of ``n_elsewhere``, the jobs another sweeper still held when this
            sweep ended (their rows come when it finishes them).
        elsewhere_holders: the sweepers that held those, described.
        max_memory_mb: the per-job memory limit applied, MiB (``0``: none; ``None``: each
            remote worker's own default).
    """

    run_id: str
    store_path: Path
    n_jobs: int
    n_skipped: int
    n_done: int
    n_failed: int
    failures: list[tuple[str, str]] = field(default_factory=list)
    job_ids: list[str] = field(default_factory=list)
    n_stale: int = 0
    n_input_failed: int = 0
    n_reevaluated: int = 0
    n_elsewhere: int = 0
    n_elsewhere_running: int = 0
    elsewhere_holders: list[str] = field(default_factory=list)
    max_memory_mb: float | None = None


def git_revision(path: Path | None = None) -> str | None:
    """``git rev-parse HEAD`` of the tree holding ``path`` (default: this package's source),
    or ``None`` when it is not a git checkout (or git is missing)."""
    import vio_bench

    where = path or Path(vio_bench.__file__).resolve().parent
    try:
        out = subprocess.run(["git", "-C", str(where), "rev-parse", "HEAD"],
                             capture_output=True, text=True, timeout=10, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    rev = out.stdout.strip()
    return rev if out.returncode == 0 and rev else None


def new_run_id() -> str:
    """A sortable unique run id: UTC time plus 8 random hex digits."""
    return datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ") + "-" + uuid.uuid4().hex[:8]


def plan_sweep(
    *,
    dataset: str = DEFAULT_DATASET,
    sequences: Sequence[str] | None = None,
    estimators: Sequence[str] | None = None,
    perturb: str | None = None,
    sweeps: Sequence[str] = (),
    seeds: int | Sequence[int] = 1,
    params: Sequence[str] = (),
    timeout_s: float = DEFAULT_TIMEOUT_S,
    estimator_registry: Any = None,
    dataset_registry: Any = None,
) -> list[JobSpec]:
    """The grid of a sweep (see :func:`run_sweep` for the arguments), validated: estimators
    exist, ``--param`` keys and values fit (types, and the values an estimator's optional
    ``check_params`` refuses), perturbation specs parse, the sequences given exist."""
    from vio_bench import registry

    # cheap checks first: creating estimators may import torch or GTSAM
    seed_values = seed_list(n_seeds=seeds) if isinstance(seeds, int) else seed_list(seeds=seeds)
    perturbations = perturbation_list(perturb, sweeps)
    est_reg = estimator_registry or registry.default_estimators()
    ds_reg = dataset_registry or registry.default_datasets()
    names = list(estimators) if estimators else est_reg.default_names()
    if not names:
        raise ConfigError("no estimators registered (is vio-bench installed?)")
    defaults: dict[str, dict[str, Any]] = {}
    made: dict[str, Any] = {}
    for name in names:
        made[name] = est_reg.create(name)  # PluginError if unknown or malformed
        defaults[name] = dict(made[name].default_params())
    overrides = resolve_params(params, defaults)
    for name, est in made.items():  # values the estimator refuses (optional hook)
        check = getattr(est, "check_params", None)
        if callable(check):
            try:
                check(effective_params(defaults[name], overrides.get(name, {}), seed_values[0]))
            except ConfigError as exc:
                text = str(exc)
                raise ConfigError(text if text.startswith(f"{name}:") else f"{name}: {text}"
                                  ) from None
            except Exception as exc:  # noqa: BLE001 - a plugin's bug: its jobs say what
                log.warning("%s: check_params raised %s: %s (its jobs run and report it)",
                            name, type(exc).__name__, exc)
    if sequences:
        seq_names = list(sequences)
        check = getattr(ds_reg.open(dataset), "check_name", None)
        if callable(check):
            for name in seq_names:
                check(name)  # ConfigError for a name no job could load
    else:
        seq_names = list(ds_reg.open(dataset).sequence_names())
        if not seq_names:
            raise ConfigError(f"dataset '{dataset}' offers no sequences")
    return expand_grid(dataset, seq_names, names, perturbations, seed_values, overrides,
                       timeout_s)


def run_sweep(
    *,
    dataset: str = DEFAULT_DATASET,
    sequences: Sequence[str] | None = None,
    estimators: Sequence[str] | None = None,
    perturb: str | None = None,
    sweeps: Sequence[str] = (),
    seeds: int | Sequence[int] = 1,
    params: Sequence[str] = (),
    results: str | Path = DEFAULT_RESULTS,
    jobs: int | None = None,
    executor: str = "local",
    timeout_s: float = DEFAULT_TIMEOUT_S,
    rerun_failed: bool = False,
    keep_stale: bool = False,
    divergence_fraction: float = DIVERGENCE_FRACTION,
    divergence_floor_m: float = DIVERGENCE_FLOOR_M,
    frame_cache: bool = True,
    max_memory_mb: float | None = None,
    wait: bool = False,
    lease_policy: LeasePolicy | None = None,
    estimator_registry: Any = None,
    dataset_registry: Any = None,
    progress: Callable[[SweepEvent], None] | None = None,
) -> SweepSummary:
    """Run a grid of jobs (estimators x sequences x perturbations x seeds) into a store.

    Args:
        dataset: dataset spec ``name[:arg]``.
        sequences: sequence names (default: all the dataset offers).
        estimators: estimator names (default: every registered one).
        perturb: fixed perturbation spec, combined with every sweep value.
        sweeps: sweep specs ``KEY=V1,V2,..UNIT`` (several: their cartesian product).
        seeds: a number of seeds (``0..N-1``) or an explicit list.
        params: ``est.key=value`` or ``key=value`` overrides.
        results: results folder (the store is ``results.sqlite`` inside) or a ``.sqlite`` file.
        jobs: concurrent jobs (default: the number of cores).
        executor: ``local``, ``dask`` or ``dask://HOST:PORT``.
        timeout_s: per-job wall-clock limit, s.
        rerun_failed: run jobs again whose stored row is ``failed``.
        keep_stale: keep stored rows made by another version of the estimator (another
            ``version``, or for a learned estimator other weights) or on other simulated data
            (another version of the simulator) instead of running those jobs again; by
            default they are run again and their rows replaced, whatever the new outcome.
        divergence_fraction, divergence_floor_m: a finished job fails as diverged when
            ``ate_posyaw > max(divergence_fraction * path_length, divergence_floor_m)``.
        frame_cache: before running, let the dataset prepare every sequence that two or more
            jobs will read (:func:`prepare_sequences`; the simulator renders its frames once
            into the on-disk cache); not with a remote ``dask://`` scheduler.
        max_memory_mb: per-job limit on the resident memory of the job's processes, MiB; a
            job over it is killed and fails with ``out of memory: ...``. ``None``: 90 % of the
            machine's memory divided by the jobs at once (on a remote scheduler, each worker
            machine's memory divided by its cores); ``0``: no limit.
        wait: wait for the jobs that another live sweeper on the same store holds, instead
            of leaving them to it (they are reported in ``n_elsewhere_running``).
        lease_policy: heartbeat, expiry and polling of the job leases (default
            :class:`~vio_bench.runner.lease.LeasePolicy`).
        estimator_registry, dataset_registry: registries to use instead of the installed
            plugins; their factories must be importable module-level callables.
        progress: called with a :class:`SweepEvent` before running and after each job.

    Returns:
        The summary; the rows are in the store.

    Raises:
        ConfigError, PerturbSpecError, PluginError: for bad arguments, before anything runs.
        ResultsWriteError: the results disk is full or cannot be written; the jobs whose
            results were not written are run again by the next sweep.
    """
    if not (divergence_fraction >= 0 and divergence_floor_m >= 0):
        raise ConfigError("divergence thresholds must be non-negative")
    if max_memory_mb is not None and not max_memory_mb >= 0:
        raise ConfigError(f"max_memory_mb must be >= 0 (0: no limit), got {max_memory_mb}")
    grid = plan_sweep(
        dataset=dataset, sequences=sequences, estimators=estimators, perturb=perturb,
        sweeps=sweeps, seeds=seeds, params=params, timeout_s=timeout_s,
        estimator_registry=estimator_registry, dataset_registry=dataset_registry,
    )
    store = ResultsStore(results)
    # status and finished_at in one read: a row that another sweeper finishes after this
    # plan has another finished_at when this sweep comes to claim it
    snapshot = store.snapshot(j.job_id for j in grid)
    stored = {k: status for k, (status, _) in snapshot.items()}
    seen = {k: at for k, (status, at) in snapshot.items() if status in (DONE, FAILED)}
    skip = {DONE} | (set() if rerun_failed else {FAILED})
    stale: set[str] = set()
    n_reevaluated = 0
    if stored and not keep_stale:
        kept = [j for j in grid if j.job_id in stored]
        current = current_fingerprints(kept, estimator_registry, dataset_registry)
        old = store.fingerprints(stored)
        stale = stale_jobs(current, old)
        # only the metric code changed: evaluate the stored trajectories instead of running
        metric_only = {j for j in stale if metrics_only_change(current[j], old[j])}
        if metric_only:
            n_reevaluated, rerun = reevaluate(
                store, [j for j in kept if j.job_id in metric_only], current,
                divergence_fraction=divergence_fraction, divergence_floor_m=divergence_floor_m,
                estimator_registry=estimator_registry, dataset_registry=dataset_registry)
            stale -= metric_only - rerun
            log.warning("%d stored row(s) evaluated again from their trajectories: the metric "
                        "code changed (%s)", n_reevaluated, harness_fingerprint("none"))
        _log_stale(stale, grid, store)
    # a job whose input failed (the sequence did not load, ...) has no result: run it again
    retry = store.input_failures(stored) if stored else set()
    todo = [j for j in grid
            if stored.get(j.job_id) not in skip or j.job_id in stale or j.job_id in retry]
    run_id = new_run_id()
    git_rev = git_revision()
    store.begin_run(run_id, {
        "dataset": dataset, "sequences": list(sequences or []),
        "estimators": sorted({j.estimator for j in grid}), "perturb": perturb,
        "sweeps": list(sweeps), "seeds": seeds if isinstance(seeds, int) else list(seeds),
        "params": list(params), "executor": executor, "jobs": jobs, "timeout_s": timeout_s,
        "rerun_failed": rerun_failed, "keep_stale": keep_stale, "n_stale": len(stale),
        "n_reevaluated": n_reevaluated, "divergence_fraction": divergence_fraction,
        "divergence_floor_m": divergence_floor_m, "n_jobs": len(grid), "n_todo": len(todo),
        "git_rev": git_rev,
    })
    n_skipped = len(grid) - len(todo)
    log.info("run %s: %d job(s), %d to run, %d already in %s",
             run_id, len(grid), len(todo), n_skipped, store.path)

    # (the workers of a remote cluster have their own disks)
    if todo and frame_cache and not executor.startswith("dask://"):
        readers = _image_readers({j.estimator for j in todo}, estimator_registry)
        prepare_sequences(dataset, [j for j in todo if j.estimator in readers],
                          dataset_registry)

    def make_payload(spec: JobSpec, max_mb: float | None, at_once: int | None) -> JobPayload:
        return JobPayload(spec, estimator_registry, dataset_registry, divergence_fraction,
                          divergence_floor_m, max_mb, at_once)

    def record(spec: JobSpec, outcome: JobOutcome) -> ResultRow:
        return _store_outcome(store, spec, outcome, run_id, git_rev,
                              replace_done=spec.job_id in stale)

    tally = run_todo(todo, store=store, run_id=run_id, executor=executor, jobs=jobs,
                     seen=seen, make_payload=make_payload, record=record,
                     max_memory_mb=max_memory_mb, wait=wait, lease_policy=lease_policy,
                     progress=progress, skipped=n_skipped, stale=len(stale))
    elsewhere = tally.elsewhere
    summary = SweepSummary(run_id, store.path, len(grid), n_skipped, tally.n_done,
                           tally.n_failed, tally.failures, [j.job_id for j in grid], len(stale),
                           tally.n_input_failed, n_reevaluated, len(elsewhere),
                           len(elsewhere.running), elsewhere.holders(), tally.max_memory_mb)
    store.end_run(run_id, {"n_done": tally.n_done, "n_failed": tally.n_failed,
                           "n_skipped": n_skipped, "n_elsewhere": len(elsewhere),
                           "n_elsewhere_running": len(elsewhere.running),
                           "max_memory_mb": tally.max_memory_mb})
    return summary


def _image_readers(names: set[str], estimator_registry: Any = None) -> set[str]:
    """The estimators among ``names`` that may read frames (all but ``reads_images = False``)."""
    from vio_bench import registry

    reg = estimator_registry or registry.default_estimators()
    out = set()
    for name in names:
        try:
            reads = getattr(reg.create(name), "reads_images", True)
        except Exception:  # its jobs report why; assume it reads
            reads = True
        if reads:
            out.add(name)
    return out


def prepare_sequences(dataset: str, todo: Sequence[JobSpec], dataset_registry: Any = None,
                      min_jobs: int = 2) -> list[str]:
    """Call the dataset's optional ``prepare(name)`` for each sequence at least ``min_jobs``
    of ``todo`` read; returns the names it prepared. A sequence that fails to prepare is
    left to its jobs, which then fail with the reason in their rows."""
    from collections import Counter

    from vio_bench import registry

    counts = Counter(j.sequence for j in todo)
    wanted = [name for name, n in counts.items() if n >= min_jobs]
    if not wanted:
        return []
    try:
        ds = (dataset_registry or registry.default_datasets()).open(dataset)
    except Exception as exc:  # the jobs report it, one row each
        log.warning("cannot open dataset %s to prepare it: %s", dataset, exc)
        return []
    prepare = getattr(ds, "prepare", None)
    if not callable(prepare):
        return []
    done = []
    for name in wanted:
        try:
            if prepare(name):
                done.append(name)
        except Exception as exc:
            log.warning("could not prepare %s/%s: %s", dataset, name, exc)
    if done:
        log.info("prepared %d sequence(s) of %s for %d job(s)", len(done), dataset,
                 sum(counts[n] for n in done))
    return done


def _log_stale(stale: set[str], grid: Sequence[JobSpec], store: ResultsStore) -> None:
    """One line per estimator whose stored rows are stale: how many, and the versions."""
    if not stale:
        return
    from collections import Counter

    stored = store.fingerprints(stale)
    per: Counter[tuple[str, str]] = Counter(
        (j.estimator, stored[j.job_id].describe()) for j in grid if j.job_id in stale)
    for (name, old), n in sorted(per.items()):
        log.warning("%s: %d stored row(s) made by %s, not what is installed now; running "
                    "them again (--keep-stale keeps them)", name, n, old)


def _store_outcome(
    store: ResultsStore, spec: JobSpec, outcome: JobOutcome, run_id: str, git_rev: str | None,
    *, replace_done: bool = False,
) -> ResultRow:
    """Write the job's trajectory, log and row (replacing a stale ``done`` row when
    ``replace_done``); returns the row.

    Raises:
        ResultsWriteError: a file or the row could not be written (the disk is full); the
            job's row is left as it was (``started``), so the next sweep runs it again.
    """
    res = outcome.result
    traj_rel = None
    if res.t_ns is not None and len(res.t_ns):
        try:
            traj_rel = _write_trajectory(store.folder, spec.job_id, res)
        except OSError as exc:
            raise _write_error(store.folder / TRAJECTORY_DIR / f"{spec.job_id}.tum", spec,
                               exc) from exc
    text = outcome.log + ("\n" + res.traceback if res.traceback else "")
    if text.strip():
        log_path = store.folder / LOG_DIR / f"{spec.job_id}.log"
        try:
            log_path.parent.mkdir(parents=True, exist_ok=True)
            log_path.write_text(text, encoding="utf-8")
        except OSError as exc:
            raise _write_error(log_path, spec, exc) from exc
    rtf = None
    if res.estimator_time_s and res.sequence_duration_s is not None and res.estimator_time_s > 0:
        rtf = res.sequence_duration_s / res.estimator_time_s
    row = ResultRow(
        spec=spec,
        status=res.status,
        reason=res.reason,
        metrics=res.metrics,
        wall_time_s=outcome.wall_time_s,
        estimator_time_s=res.estimator_time_s,
        realtime_factor=rtf,
        sequence_duration_s=res.sequence_duration_s,
        peak_rss_mb=outcome.peak_rss_mb,
        estimator_version=res.estimator_version,
        fingerprint=res.fingerprint,
        data_fingerprint=res.data_fingerprint,
        harness_fingerprint=harness_fingerprint(spec.perturbation),
        versions=res.versions,
        git_rev=git_rev,
        run_id=run_id,
        started_at=outcome.started_at,
        finished_at=outcome.finished_at,
        trajectory_path=traj_rel,
        extras=res.extras,
        timing=res.timing,
        perturbation_draws=res.perturbation_draws,
        failure_stage=res.failure_stage or None,
    )
    store.record(row, replace_done=replace_done)
    return row


def _write_error(path: Path, spec: JobSpec, exc: OSError) -> ResultsWriteError:
    """The error that stops a sweep whose results file ``path`` could not be written."""
    import errno

    full = exc.errno in (errno.ENOSPC, errno.EDQUOT)
    why = "the disk is full" if full else "it cannot be written"
    return ResultsWriteError(
        f"{path}: {why} ({exc.strerror or exc}); the result of {spec.label()} was not kept "
        "and the sweep stopped. Free space (or fix the folder) and run the same command "
        "again: finished jobs are kept, this one runs again")


def _write_trajectory(folder: Path, job_id: str, res: Any) -> str | None:
    """The estimate as ``trajectories/<job_id>.tum`` (relative path), or ``None`` when it has
    a non-finite pose or is not a valid trajectory; its pose covariances, if any, go to
    ``trajectories/<job_id>.cov.npz`` (:mod:`vio_bench.runner.posecov`).

    Each file is written under a temporary name and renamed into place, so a file under the
    final name is always complete.

    Raises:
        OSError: a file could not be written (the temporary trajectory file is removed).
    """
    import os

    import numpy as np

    from vio_bench.core.trajectory import Trajectory
    from vio_bench.datasets.tum import write_tum
    from vio_bench.runner.posecov import covariance_path, write_pose_covariance

    if not (np.isfinite(res.p).all() and np.isfinite(res.q_xyzw).all()):
        return None
    try:
        traj = Trajectory(res.t_ns, res.p, res.q_xyzw)
    except ValueError as exc:
        log.warning("not a valid trajectory from job %s: %s", job_id, exc)
        return None
    rel = f"{TRAJECTORY_DIR}/{job_id}.tum"
    final = folder / rel
    tmp = final.with_name(f".{final.name}.{os.getpid()}.tmp")
    try:
        write_tum(tmp, traj)
        os.replace(tmp, final)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    cov_path = folder / covariance_path(rel)
    if res.pose_covariance is not None:
        write_pose_covariance(cov_path, res.t_ns, res.pose_covariance)
    else:
        cov_path.unlink(missing_ok=True)  # a rerun's estimate has none: no stale file
    return rel
