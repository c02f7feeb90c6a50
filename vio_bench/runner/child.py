"""The inside of one job: load the sequence, perturb it, run the estimator, evaluate.

This module runs in the job's own fresh interpreter (started by :mod:`vio_bench.runner.job`,
which calls :func:`main` with two file paths). It receives a pickled
:class:`JobPayload` — the spec plus, for injected plugins, the registries — so a sequence is
loaded by name inside the child and never pickled across. It writes a pickled
:class:`ChildResult` back. Any failure of the estimator, its output or the metrics becomes a
``failed`` result with a reason; the parent handles time-outs, crashes and the memory limit.

Frames are read lazily while the estimator runs. A frame that cannot be read then (a file
that does not decode, one that has vanished) is an input failure naming the file, not the
estimator's: the job's camera loader is watched (:class:`FrameWatch`), and a run during which
a frame failed to load is ``failed`` with ``failure_stage = "input"``, whatever the estimator
made of the error (it may have wrapped it, or carried on without the frame).

Divergence rule: a finished estimate is ``failed`` ("diverged") when
``ate_posyaw > max(divergence_fraction * path_length, divergence_floor_m)`` — unless the
estimator declares ``divergence_check = False`` (the floors, whose error is the point) — with
``path_length`` the reference path length over the matched poses (defaults 0.1 and 10 m).
"""

from __future__ import annotations

import faulthandler
import logging
import math
import os
import pickle
import platform
import resource
import sys
import threading
import time
import traceback
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from vio_bench.core.errors import ConfigError, DataFormatError, EstimatorFailure
from vio_bench.core.jsonutil import jsonable
from vio_bench.runner.fingerprint import dataset_fingerprint, estimator_fingerprint
from vio_bench.runner.grid import JobSpec
from vio_bench.runner.params import effective_params

log = logging.getLogger(__name__)

DIVERGENCE_FRACTION = 0.1
DIVERGENCE_FLOOR_M = 10.0
#: ``ChildResult.failure_stage`` values: the job's input could not be prepared / the run failed.
INPUT_STAGE, RUN_STAGE = "input", "run"
#: Exit status of a child whose parent went away (it stops rather than run on orphaned).
ORPHAN_EXIT = 70


@dataclass(frozen=True)
class JobPayload:
    """What the parent sends a job's process.

    Attributes:
        spec: the job.
        estimators: an ``EstimatorRegistry`` to use, or ``None`` for the installed plugins.
            Its factories must be importable module-level callables (they are pickled by
            reference).
        datasets: a ``DatasetRegistry``, or ``None`` for the installed plugins.
        divergence_fraction, divergence_floor_m: the divergence rule (module docstring).
        max_memory_mb: the job's memory limit, MiB (``0``: none; ``None``: the default of
            the machine that runs it, :mod:`vio_bench.runner.memory`). Enforced by the
            parent (:func:`vio_bench.runner.job.execute_job`).
        jobs_at_once: jobs that run at once on the machine that runs this one, for the
            default memory limit (``None``: one per CPU core there).
    """

    spec: JobSpec
    estimators: Any = None
    datasets: Any = None
    divergence_fraction: float = DIVERGENCE_FRACTION
    divergence_floor_m: float = DIVERGENCE_FLOOR_M
    max_memory_mb: float | None = None
    jobs_at_once: int | None = None


@dataclass
class ChildResult:
    """What a job's process sends back.

    Attributes:
        status: ``"done"`` or ``"failed"``.
        reason: failure reason ("" when done).
        metrics: ``metrics.evaluate`` row (may be empty on failure).
        t_ns, p, q_xyzw: the estimated trajectory ``T_W_I`` as ``(N,)``, ``(N, 3)``,
            ``(N, 4)`` arrays, or ``None`` when there is none.
        pose_covariance: ``(N, 6, 6)`` covariances of those poses
            (:mod:`vio_bench.core.covariance`), or ``None`` when the estimate has none.
        estimator_time_s: wall time of ``Estimator.run``, s.
        sequence_duration_s: duration of the (perturbed) sequence, s.
        estimator_version: the estimator's ``version``.
        fingerprint: the estimator's fingerprint for the job's parameters
            (:func:`~vio_bench.runner.fingerprint.estimator_fingerprint`).
        data_fingerprint: the dataset's fingerprint of the sequence, if it has one.
        versions: package name -> version.
        extras: the estimator's extras, JSON-ready.
        timing: ``{"harness": {...}, "estimator": {...}}`` named wall times, s.
        perturbation_draws: ``seq.meta["perturbation"]`` after perturbing, JSON-ready.
        peak_rss_mb: peak resident memory of this process, MiB.
        traceback: formatted traceback of an unexpected exception ("" otherwise).
        failure_stage: ``"input"`` when the job failed before the estimator ran (loading the
            sequence, perturbing it, creating the estimator) or the estimator refused its
            parameters (a ``ConfigError`` from ``run``): no result of the estimator, so a
            later sweep runs it again; ``"run"`` for any other failure; ``""`` when done.
    """

    status: str
    reason: str = ""
    metrics: dict[str, Any] = field(default_factory=dict)
    t_ns: np.ndarray | None = None
    p: np.ndarray | None = None
    q_xyzw: np.ndarray | None = None
    pose_covariance: np.ndarray | None = None
    estimator_time_s: float | None = None
    sequence_duration_s: float | None = None
    estimator_version: str | None = None
    fingerprint: str | None = None
    data_fingerprint: str | None = None
    versions: dict[str, str] = field(default_factory=dict)
    extras: dict[str, Any] = field(default_factory=dict)
    timing: dict[str, Any] = field(default_factory=dict)
    perturbation_draws: Any = None
    peak_rss_mb: float | None = None
    traceback: str = ""
    failure_stage: str = ""


def peak_rss_mb() -> float:
    """Peak resident memory of this process (and its waited-for children), MiB."""
    scale = 1.0 / 1024.0 if sys.platform != "darwin" else 1.0 / (1024.0 * 1024.0)
    own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    kids = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    return max(own, kids) * scale


_LIBRARIES = (
    ("numpy", "numpy"),
    ("scipy", "scipy"),
    ("torch", "torch"),
    ("gtsam", "gtsam"),
    ("cv2", "opencv"),
    ("filterpy", "filterpy"),
)


def _distribution_version(name: str) -> str:
    """The installed version of distribution ``name`` (for modules without ``__version__``,
    such as gtsam's), or ``"unknown"``."""
    from importlib import metadata

    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return "unknown"


def package_versions(estimator: object | None = None) -> dict[str, str]:
    """Versions of vio-bench, Python, the numeric libraries loaded and the estimator's
    distribution (when it comes from another package)."""
    from importlib import metadata

    import vio_bench

    out = {"vio-bench": vio_bench.__version__, "python": platform.python_version()}
    for module, name in _LIBRARIES:
        mod = sys.modules.get(module)
        if mod is not None:
            out[name] = str(getattr(mod, "__version__", "") or _distribution_version(name))
    if estimator is not None:
        top = type(estimator).__module__.split(".")[0]
        if top != "vio_bench":
            for dist in metadata.packages_distributions().get(top, []):
                try:
                    out[dist] = metadata.version(dist)
                except metadata.PackageNotFoundError:
                    continue
    return out


def _failed(reason: str, **kw: Any) -> ChildResult:
    kw.setdefault("failure_stage", RUN_STAGE)
    return ChildResult(status="failed", reason=reason, **kw)


class FrameWatch:
    """A camera loader that remembers the first frame it failed to load (and re-raises).

    Args:
        loader: the sequence's loader, ``loader(k) -> (H, W) uint8``.

    Attributes:
        fault: ``(k, error)`` of the first frame that failed to load, or ``None``.
    """

    def __init__(self, loader: Any) -> None:
        self.loader = loader
        self.fault: tuple[int, BaseException] | None = None

    def __call__(self, k: int) -> np.ndarray:
        try:
            return self.loader(k)
        except (DataFormatError, OSError) as exc:
            if self.fault is None:
                self.fault = (int(k), exc)
            raise

    def reason(self, seq_id: str) -> str:
        """The failure reason of a run during which a frame failed to load."""
        assert self.fault is not None
        k, exc = self.fault
        text = str(exc) if isinstance(exc, DataFormatError) else (
            f"{getattr(exc, 'filename', None) or 'a frame file'}: {_describe(exc)}")
        return f"reading frame {k} of {seq_id}: {text}"


def _watched(seq: Any) -> tuple[Any, FrameWatch | None]:
    """``seq`` with its camera loader watched (and the watch), or unchanged when it has no
    camera."""
    camera = getattr(seq, "camera", None)
    if camera is None or not callable(getattr(camera, "loader", None)):
        return seq, None
    watch = FrameWatch(camera.loader)
    try:
        return replace(seq, camera=replace(camera, loader=watch)), watch
    except TypeError:  # a plugin's own sequence type: not watched
        return seq, None


def _describe(exc: BaseException) -> str:
    if isinstance(exc, EstimatorFailure):
        return exc.reason
    text = str(exc).strip()
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def _installed(kind: str, name: str) -> Any:
    """A registry holding only the installed plugin ``name`` (the other plugins' modules are
    not imported: a job pays only for its own estimator and dataset)."""
    from importlib.metadata import entry_points

    from vio_bench import registry

    if kind == "estimator":
        reg: Any = registry.EstimatorRegistry()
        group = registry.ESTIMATOR_GROUP
    else:
        reg = registry.DatasetRegistry()
        group = registry.DATASET_GROUP
    for ep in entry_points(group=group):
        if ep.name == name:
            reg.register(ep.name, ep.load(), ep.value)
            break
    return reg


def run_payload(payload: JobPayload) -> ChildResult:
    """Do one job in this process and describe the outcome (never raises for job errors).

    Args:
        payload: the job and its plugins.

    Returns:
        The result; ``status == "failed"`` with a reason for anything that went wrong.
    """
    spec = payload.spec
    harness: dict[str, float] = {}
    t_start = time.perf_counter()

    try:
        t0 = time.perf_counter()
        ds_reg = payload.datasets or _installed("dataset", spec.dataset.partition(":")[0])
        dataset = ds_reg.open(spec.dataset)
        seq = dataset.load(spec.sequence)
        harness["load_s"] = time.perf_counter() - t0
    except Exception as exc:  # every error becomes the row's reason
        return _failed(f"loading {spec.dataset} {spec.sequence}: {_describe(exc)}",
                       failure_stage=INPUT_STAGE,
                       traceback=traceback.format_exc())

    draws = None
    if spec.perturbation != "none":
        try:
            from vio_bench import perturb

            t0 = time.perf_counter()
            seq = perturb.apply(seq, perturb.parse(spec.perturbation), seed=spec.seed)
            harness["perturb_s"] = time.perf_counter() - t0
            draws = jsonable(seq.meta.get("perturbation"))
        except Exception as exc:
            return _failed(f"perturbing with '{spec.perturbation}': {_describe(exc)}",
                           failure_stage=INPUT_STAGE,
                           traceback=traceback.format_exc())
    duration = float(seq.duration_s)
    common: dict[str, Any] = {"sequence_duration_s": duration, "perturbation_draws": draws}
    try:
        common["data_fingerprint"] = dataset_fingerprint(dataset, spec.sequence)
    except Exception as exc:  # it loaded, so this is only a missing record
        log.debug("no data fingerprint for %s: %s", spec.label(), exc)

    try:
        t0 = time.perf_counter()
        est_reg = payload.estimators or _installed("estimator", spec.estimator)
        est = est_reg.create(spec.estimator)
        version = str(est.version)
        params = effective_params(est.default_params(), spec.params_dict(), spec.seed)
        harness["create_s"] = time.perf_counter() - t0
    except Exception as exc:
        return _failed(f"creating estimator '{spec.estimator}': {_describe(exc)}",
                       failure_stage=INPUT_STAGE,
                       traceback=traceback.format_exc(), **common)
    common["estimator_version"] = version
    try:
        common["fingerprint"] = estimator_fingerprint(est, params)
    except Exception as exc:  # e.g. a missing weights file: the run says so in full
        log.debug("no fingerprint for %s: %s", spec.label(), exc)

    seq, frames = _watched(seq)
    t0 = time.perf_counter()
    try:
        estimate = est.run(seq, params)
    except (Exception, SystemExit) as exc:  # sys.exit() inside a plugin is its failure too
        elapsed = time.perf_counter() - t0
        tb = "" if isinstance(exc, EstimatorFailure | ConfigError) else traceback.format_exc()
        # a ConfigError is a parameter (or checkpoint) the estimator refuses: no result
        stage = INPUT_STAGE if isinstance(exc, ConfigError) else RUN_STAGE
        reason = _describe(exc)
        if frames is not None and frames.fault is not None:
            stage, reason = INPUT_STAGE, frames.reason(seq.id)
        elif isinstance(exc, MemoryError):
            reason = f"out of memory: {reason}"
        return _failed(reason, traceback=tb, estimator_time_s=elapsed,
                       failure_stage=stage,
                       versions=package_versions(est), timing={"harness": harness}, **common)
    if frames is not None and frames.fault is not None:  # it carried on without the frame
        return _failed(frames.reason(seq.id), failure_stage=INPUT_STAGE,
                       estimator_time_s=time.perf_counter() - t0,
                       versions=package_versions(est), timing={"harness": harness}, **common)
    est_time = time.perf_counter() - t0
    harness["run_s"] = est_time
    common.update(estimator_time_s=est_time, versions=package_versions(est))

    traj = getattr(estimate, "trajectory", None)
    if traj is None or not hasattr(traj, "t_ns"):
        return _failed(f"estimator returned {type(estimate).__name__}, not an Estimate",
                       **common)
    cov = getattr(estimate, "pose_covariance", None)
    common.update(
        t_ns=np.asarray(traj.t_ns), p=np.asarray(traj.p), q_xyzw=np.asarray(traj.q_xyzw),
        pose_covariance=None if cov is None else np.asarray(cov),
        extras=jsonable(dict(getattr(estimate, "extras", {}) or {})),
        timing={"harness": harness,
                "estimator": jsonable(dict(getattr(estimate, "timing", {}) or {}))},
    )
    if getattr(estimate, "status", "ok") != "ok":
        return _failed(estimate.reason or f"estimator reported status '{estimate.status}'",
                       **common)
    if len(traj) == 0:
        return _failed("estimate has no poses", **common)
    finite = np.isfinite(traj.p).all(axis=1) & np.isfinite(traj.q_xyzw).all(axis=1)
    if not finite.all():
        first = int(np.flatnonzero(~finite)[0])
        return _failed(
            f"estimate has {int((~finite).sum())} non-finite pose(s) of {len(traj)} "
            f"(first at index {first})", **common)
    if seq.groundtruth is None:
        log.warning("sequence %s has no ground truth; no metrics", seq.id)
        return ChildResult(status="done", **common)

    try:
        from vio_bench import metrics

        t0 = time.perf_counter()
        row = metrics.evaluate(traj, seq.groundtruth.trajectory, alignment="posyaw",
                               pose_covariance=common["pose_covariance"])
        harness["evaluate_s"] = time.perf_counter() - t0
    except Exception as exc:
        return _failed(f"metrics: {_describe(exc)}", **common)
    harness["child_total_s"] = time.perf_counter() - t_start
    values = {k: (v.item() if isinstance(v, np.generic) else v) for k, v in row.items()}
    common["metrics"] = values
    reason = metric_failure(values, payload.divergence_fraction, payload.divergence_floor_m,
                            getattr(est, "divergence_check", True))
    if reason:
        return _failed(reason, **common)
    return ChildResult(status="done", **common)


# reasons of the failures that the metric row decides (re-evaluation recomputes them)
METRIC_FAILURE_PREFIXES = ("ate_posyaw is not finite", "diverged: ", "metrics: ")


def metric_failure(values: dict[str, Any], divergence_fraction: float,
                   divergence_floor_m: float, divergence_check: bool = True) -> str | None:
    """The failure reason a metric row implies, or ``None``: a non-finite ``ate_posyaw``, or
    divergence (ATE above ``max(divergence_fraction * path length, divergence_floor_m)``,
    unless ``divergence_check`` is off: a floor row such as ``zero-motion`` is a reference
    level, not an estimate that can diverge)."""
    raw = values.get("ate_posyaw")
    ate = math.nan if raw is None else float(raw)
    if not math.isfinite(ate):
        return "ate_posyaw is not finite"
    limit = max(divergence_fraction * float(values.get("path_length", 0.0) or 0.0),
                divergence_floor_m)
    if ate > limit and divergence_check:
        return f"diverged: ate_posyaw {ate:.3g} m > limit {limit:.3g} m"
    return None


def _watch_parent(ppid: int, period_s: float = 0.5) -> None:
    """Exit when the parent process is gone (a killed sweep leaves no orphans running)."""
    while True:
        time.sleep(period_s)
        if os.getppid() != ppid:
            os._exit(ORPHAN_EXIT)


def _prefer_as_oom_victim(score: int = 500) -> None:
    """Ask the kernel to pick this job before its sweep when memory runs out (Linux): the
    sweep survives and records the job as killed."""
    try:
        with open("/proc/self/oom_score_adj", "w") as f:
            f.write(str(score))
    except OSError:
        pass


def main(argv: list[str] | None = None) -> int:
    """Child entry point: read the payload file, run the job, write the result file."""
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 2:
        print("usage: child PAYLOAD RESULT", file=sys.stderr)
        return 2
    payload_path, result_path = args
    ppid = os.getppid()
    threading.Thread(target=_watch_parent, args=(ppid,), daemon=True).start()
    faulthandler.enable()  # a native crash leaves a Python traceback in the job's log
    _prefer_as_oom_victim()
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    with open(payload_path, "rb") as f:
        payload = pickle.load(f)
    try:
        result = run_payload(payload)
    except BaseException as exc:  # a bug in the harness itself: still report it
        result = _failed(f"harness error: {_describe(exc)}", traceback=traceback.format_exc())
    result.peak_rss_mb = peak_rss_mb()
    tmp = result_path + ".tmp"
    with open(tmp, "wb") as f:
        pickle.dump(result, f, protocol=pickle.HIGHEST_PROTOCOL)
    os.replace(tmp, result_path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
