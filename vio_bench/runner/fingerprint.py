"""Fingerprints: what, besides a job's spec, decides its result.

A job's id names the dataset, sequence, estimator, parameter overrides, perturbation and seed,
but not the estimator's code, the weights file a learned estimator loads, or the code that
simulates a synthetic sequence. Fingerprints close that gap:

- the estimator's: its ``version``, or what its optional ``fingerprint(params)`` returns (the
  learned estimators add the checkpoint's sha256);
- the data's: what the dataset's optional ``fingerprint(name)`` returns (the simulator's code
  hash; datasets read from disk have none);
- the harness's: the versions of the metric code and, for a perturbed job, of the perturbation
  code (:data:`vio_bench.metrics.METRICS_VERSION`, :data:`vio_bench.perturb.PERTURBATION_VERSION`),
  e.g. ``metrics.1+perturb.1``.

Each row records all three; a sweep reruns a stored job whose fingerprint differs from the
current one (a *stale* row) instead of silently keeping it (a row stale only in the metric
code is evaluated again from its trajectory: :mod:`vio_bench.runner.reevaluate`). An unknown
fingerprint (none recorded, or none computable now) never makes a row stale.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

from vio_bench.runner.grid import JobSpec, canonical_json
from vio_bench.runner.params import effective_params

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Fingerprint:
    """A job's fingerprints; ``None`` where unknown."""

    estimator: str | None = None
    data: str | None = None
    harness: str | None = None

    def differs(self, other: Fingerprint) -> bool:
        """True when a fingerprint known on both sides differs."""
        pairs = ((self.estimator, other.estimator), (self.data, other.data),
                 (self.harness, other.harness))
        return any(a is not None and b is not None and a != b for a, b in pairs)

    def describe(self) -> str:
        parts = [self.estimator or "unknown version"]
        if self.data:
            parts.append(f"data {self.data}")
        if self.harness:
            parts.append(self.harness)
        return ", ".join(parts)


def harness_fingerprint(perturbation: str) -> str:
    """``metrics.<METRICS_VERSION>``, plus ``+perturb.<PERTURBATION_VERSION>`` for a job whose
    perturbation is not ``"none"``: the harness code that decides the job's numbers."""
    from vio_bench.metrics import METRICS_VERSION
    from vio_bench.perturb import PERTURBATION_VERSION

    out = f"metrics.{METRICS_VERSION}"
    if perturbation != "none":
        out += f"+perturb.{PERTURBATION_VERSION}"
    return out


def estimator_fingerprint(est: Any, params: Mapping[str, Any]) -> str:
    """The estimator's fingerprint for the effective ``params`` of a job.

    Raises:
        whatever the estimator's ``fingerprint`` raises (e.g. a missing checkpoint).
    """
    custom = getattr(est, "fingerprint", None)
    if callable(custom):
        return str(custom(params))
    return str(est.version)


def dataset_fingerprint(dataset: Any, name: str) -> str | None:
    """The dataset's fingerprint of sequence ``name``, ``None`` when it offers none.

    Raises:
        whatever the dataset's ``fingerprint`` raises (e.g. an unknown sequence).
    """
    custom = getattr(dataset, "fingerprint", None)
    return str(custom(name)) if callable(custom) else None


def current_fingerprints(grid: Iterable[JobSpec], estimator_registry: Any = None,
                         dataset_registry: Any = None) -> dict[str, Fingerprint]:
    """``{job_id: fingerprint}`` of the estimators and datasets as installed now.

    One estimator (dataset) instance per name (spec) and one call per distinct parameter set
    (sequence); what cannot be created or fingerprinted is unknown (``None``): its stored row,
    if any, is kept, and the job's own run reports the problem.
    """
    from vio_bench import registry

    est_reg = estimator_registry or registry.default_estimators()
    ds_reg = dataset_registry or registry.default_datasets()
    made: dict[str, Any] = {}
    opened: dict[str, Any] = {}
    by_params: dict[tuple[str, str], str | None] = {}
    by_sequence: dict[tuple[str, str], str | None] = {}
    out: dict[str, Fingerprint] = {}
    for spec in grid:
        key = (spec.estimator, canonical_json(spec.params_dict()))
        if key not in by_params:
            by_params[key] = _or_none(spec, lambda s=spec: _estimator(s, made, est_reg))
        seq = (spec.dataset, spec.sequence)
        if seq not in by_sequence:
            by_sequence[seq] = _or_none(spec, lambda s=spec: _data(s, opened, ds_reg))
        out[spec.job_id] = Fingerprint(by_params[key], by_sequence[seq],
                                       harness_fingerprint(spec.perturbation))
    return out


def _estimator(spec: JobSpec, made: dict[str, Any], reg: Any) -> str:
    if spec.estimator not in made:
        made[spec.estimator] = reg.create(spec.estimator)
    est = made[spec.estimator]
    return estimator_fingerprint(
        est, effective_params(est.default_params(), spec.params_dict(), spec.seed))


def _data(spec: JobSpec, opened: dict[str, Any], reg: Any) -> str | None:
    if spec.dataset not in opened:
        opened[spec.dataset] = reg.open(spec.dataset)
    return dataset_fingerprint(opened[spec.dataset], spec.sequence)


def _or_none(spec: JobSpec, compute: Any) -> str | None:
    try:
        return compute()
    except Exception as exc:  # noqa: BLE001 - the job itself reports it
        log.debug("no fingerprint for %s: %s", spec.label(), exc)
        return None


def stale_jobs(current: Mapping[str, Fingerprint], stored: Mapping[str, Fingerprint]
               ) -> set[str]:
    """Ids of the stored jobs whose recorded fingerprint differs from the current one."""
    return {job_id for job_id, fp in stored.items()
            if job_id in current and current[job_id].differs(fp)}
