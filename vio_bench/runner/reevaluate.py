"""Re-evaluation: rows stale only because the metric code changed are evaluated again.

A row's metrics come from its estimated trajectory, which the store keeps as a lossless TUM
file (``trajectories/<job_id>.tum``, with the pose covariances of the NEES beside it in
``<job_id>.cov.npz`` when the estimate has them), and the sequence's ground truth. When the
only thing that differs between a stored row's fingerprints and the current ones is the metric
code's version (:data:`vio_bench.metrics.METRICS_VERSION`), running the estimator again would give
the same trajectory; the sweep instead evaluates the stored trajectory with the current
metric code and replaces the row's metrics and the outcome they decide (``done``, or failed
as diverged / non-finite), keeping everything the run recorded. A failed row whose reason
does not come from the metrics keeps its outcome and gets the current fingerprint. A row that
cannot be evaluated again (no trajectory file, a covariance file that does not match it, a
sequence that no longer loads) is run again as any stale row.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from vio_bench.runner.child import METRIC_FAILURE_PREFIXES, metric_failure
from vio_bench.runner.fingerprint import Fingerprint
from vio_bench.runner.grid import JobSpec
from vio_bench.runner.posecov import covariance_path, read_pose_covariance
from vio_bench.runner.store import DONE, FAILED, ResultsStore

log = logging.getLogger(__name__)


def _parts(harness: str | None) -> dict[str, str]:
    """``"metrics.1+perturb.1"`` -> ``{"metrics": "metrics.1", "perturb": "perturb.1"}``."""
    out = {}
    for part in (harness or "").split("+"):
        if part:
            out[part.partition(".")[0]] = part
    return out


def metrics_only_change(current: Fingerprint, stored: Fingerprint) -> bool:
    """True when the two differ in the metric code's version and in nothing else known."""
    if any(a is not None and b is not None and a != b
           for a, b in ((current.estimator, stored.estimator), (current.data, stored.data))):
        return False
    if current.harness is None or stored.harness is None:
        return False
    now, then = _parts(current.harness), _parts(stored.harness)
    if now.get("metrics") == then.get("metrics"):
        return False
    rest = set(now) | set(then)
    return all(now.get(k) == then.get(k) for k in rest - {"metrics"})


def reevaluate(
    store: ResultsStore,
    specs: Iterable[JobSpec],
    current: Mapping[str, Fingerprint],
    *,
    divergence_fraction: float,
    divergence_floor_m: float,
    estimator_registry: Any = None,
    dataset_registry: Any = None,
) -> tuple[int, set[str]]:
    """Evaluate the stored trajectories of ``specs`` again with the current metric code.

    Args:
        store: the results store holding the rows.
        specs: jobs whose rows are stale only in the metric code's version.
        current: their current fingerprints (the harness part is recorded).
        divergence_fraction, divergence_floor_m: the sweep's divergence rule.
        estimator_registry, dataset_registry: as for :func:`~vio_bench.runner.run_sweep`.

    Returns:
        ``(rows updated, ids of the jobs that could not be and must be run again)``.
    """
    from vio_bench import registry
    from vio_bench.datasets.tum import read_tum
    from vio_bench.metrics import evaluate

    specs = list(specs)
    if not specs:
        return 0, set()
    est_reg = estimator_registry or registry.default_estimators()
    ds_reg = dataset_registry or registry.default_datasets()
    rows = {r["job_id"]: r for r in store.rows()}
    truths: dict[tuple[str, str], Any] = {}
    checks: dict[str, bool] = {}
    kept: dict[str, str] = {}
    rerun: set[str] = set()
    n_updated = 0
    for spec in specs:
        row = rows.get(spec.job_id)
        harness = current[spec.job_id].harness
        if row is None or harness is None:
            rerun.add(spec.job_id)
            continue
        reason = row.get("reason") or ""
        if row["status"] == FAILED and not reason.startswith(METRIC_FAILURE_PREFIXES):
            kept[spec.job_id] = harness  # an outcome no metric decided
            continue
        if row["status"] == DONE and not row.get("metrics"):
            kept[spec.job_id] = harness  # no ground truth, no metrics
            continue
        try:
            path = Path(store.folder) / str(row.get("trajectory_path") or "")
            if not row.get("trajectory_path") or not path.is_file():
                raise FileNotFoundError(f"no stored trajectory ({path})")
            key = (spec.dataset, spec.sequence)
            if key not in truths:
                truths[key] = ds_reg.open(spec.dataset).load(spec.sequence).groundtruth
            if truths[key] is None:
                raise ValueError("the sequence has no ground truth now")
            if spec.estimator not in checks:
                est = est_reg.create(spec.estimator)
                checks[spec.estimator] = bool(getattr(est, "divergence_check", True))
            traj = read_tum(path)
            cov_file = covariance_path(path)
            cov = read_pose_covariance(cov_file, traj.t_ns) if cov_file.is_file() else None
            values = evaluate(traj, truths[key].trajectory, alignment="posyaw",
                              pose_covariance=cov)
        except Exception as exc:  # noqa: BLE001 - the job is run again instead
            log.info("cannot re-evaluate %s (%s): running it again", spec.label(), exc)
            rerun.add(spec.job_id)
            continue
        values = {k: (v.item() if hasattr(v, "item") else v) for k, v in values.items()}
        failure = metric_failure(values, divergence_fraction, divergence_floor_m,
                                 checks[spec.estimator])
        store.update_evaluation(spec.job_id, status=FAILED if failure else DONE,
                                reason=failure or "", metrics=values,
                                harness_fingerprint=harness)
        n_updated += 1
    store.set_harness_fingerprints(kept)
    return n_updated + len(kept), rerun
