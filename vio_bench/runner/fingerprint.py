"""Estimator fingerprints: what, besides a job's spec, decides the estimator's result.

A job's id names the dataset, sequence, estimator, parameter overrides, perturbation and seed,
but not the estimator's code or the weights file a learned estimator loads. The fingerprint
closes that gap: it is the estimator's ``version``, or what its optional
``fingerprint(params)`` returns (the learned estimators add the checkpoint's sha256). Each row
records the fingerprint it was made with; a sweep reruns a stored job whose fingerprint
differs from the estimator's current one (a *stale* row) instead of silently keeping it.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable, Mapping
from typing import Any

from vio_bench.runner.grid import JobSpec, canonical_json
from vio_bench.runner.params import effective_params

log = logging.getLogger(__name__)


def estimator_fingerprint(est: Any, params: Mapping[str, Any]) -> str:
    """The estimator's fingerprint for the effective ``params`` of a job.

    Raises:
        whatever the estimator's ``fingerprint`` raises (e.g. a missing checkpoint).
    """
    custom = getattr(est, "fingerprint", None)
    if callable(custom):
        return str(custom(params))
    return str(est.version)


def current_fingerprints(grid: Iterable[JobSpec], estimator_registry: Any = None
                         ) -> dict[str, str | None]:
    """``{job_id: fingerprint}`` of the estimators as installed now.

    One estimator instance per name and one call per distinct parameter set; a job whose
    estimator cannot be created or fingerprinted maps to ``None`` (unknown: its stored row,
    if any, is kept, and the job's own run reports the problem).
    """
    from vio_bench import registry

    reg = estimator_registry or registry.default_estimators()
    made: dict[str, Any] = {}
    by_params: dict[tuple[str, str], str | None] = {}
    out: dict[str, str | None] = {}
    for spec in grid:
        key = (spec.estimator, canonical_json(spec.params_dict()))
        if key not in by_params:
            by_params[key] = _fingerprint_or_none(spec, made, reg)
        out[spec.job_id] = by_params[key]
    return out


def _fingerprint_or_none(spec: JobSpec, made: dict[str, Any], reg: Any) -> str | None:
    try:
        if spec.estimator not in made:
            made[spec.estimator] = reg.create(spec.estimator)
        est = made[spec.estimator]
        return estimator_fingerprint(
            est, effective_params(est.default_params(), spec.params_dict(), spec.seed))
    except Exception as exc:  # noqa: BLE001 - the job itself reports it
        log.debug("no fingerprint for %s: %s", spec.label(), exc)
        return None


def stale_jobs(current: Mapping[str, str | None], stored: Mapping[str, str | None]
               ) -> set[str]:
    """Ids of the stored jobs whose recorded fingerprint differs from the current one.

    ``stored`` maps job ids to the fingerprint their row records (``None`` when the row has
    none, e.g. it failed before the estimator was created: such rows are not stale).
    """
    return {
        job_id for job_id, fp in stored.items()
        if fp is not None and current.get(job_id) is not None and current[job_id] != fp
    }
