"""The Estimator Protocol: what the harness calls, and what it may optionally ask."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Protocol, runtime_checkable

from vio_bench.core.types import Estimate, Sequence


@runtime_checkable
class Estimator(Protocol):
    """A VIO estimator.

    ``run`` must be causal (the pose at time t uses no data after t), start from
    ``seq.initial_state()`` unless a parameter says otherwise
    (:func:`~vio_bench.estimator.initial.initialise`), and return one pose per camera frame it
    processed, stamped in the IMU clock (:class:`~vio_bench.estimator.output.PoseCollector`).
    It may raise :class:`~vio_bench.core.errors.EstimatorFailure` with a reason; anything else
    it raises is also recorded as a failure by the harness.

    Optional members, each looked up with ``getattr``:

    - ``reads_images = False``: the estimator never looks at the frames, so the runner
      prepares no frame cache for it.
    - ``run_by_default = False`` (on the factory): a sweep that names no estimators skips it.
    - ``check_params(params)``: raise :class:`~vio_bench.core.errors.ConfigError` for values
      ``run`` would refuse. A sweep calls it with every job's parameters before any job starts
      (values only, not files: a job may run on another machine).
    - ``fingerprint(params) -> str``: when something besides ``version`` decides the results
      (a learned estimator's weights). Stored rows made with another fingerprint are rerun
      (:mod:`vio_bench.runner.fingerprint`; default: ``version``).
    - ``describe_params() -> Mapping[str, str]``: what each parameter means, with its unit;
      ``vio-bench estimators`` prints it (:mod:`vio_bench.estimator.param_docs` builds it from
      documented dataclass fields).
    - ``divergence_check = False``: the sweep's divergence rule does not fail its rows (the
      floor rows, whose error is the point).
    - ``causal = False``: its poses come from elsewhere; the contract test skips the causality
      check (``external``).
    """

    name: str
    version: str

    def default_params(self) -> dict[str, Any]:
        """Parameters with their defaults; every key is settable with ``--param key=value``."""
        ...

    def run(self, seq: Sequence, params: Mapping[str, Any]) -> Estimate:
        """Estimate the IMU trajectory ``T_W_I`` of ``seq``."""
        ...
