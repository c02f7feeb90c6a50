"""The estimator SDK: what every estimator, built in or plugged in, is made of.

- :class:`Estimator`, the Protocol the harness calls;
- :func:`initialise`, the initial-state policy (ground truth at the first usable frame);
- :class:`PoseCollector`, one pose per frame into an :class:`~vio_bench.core.types.Estimate`;
- :func:`check_divergence`, non-finite states and runaway positions as failures;
- :func:`merge_params`, user values over the defaults in the one ``KEY=VALUE`` grammar.

It depends on :mod:`vio_bench.core` only; the estimator families (``baselines``, ``learned``)
and plugins build on it and never on each other.
"""

from vio_bench.estimator.initial import (
    DEFAULT_INIT,
    INIT_MODES,
    Initialisation,
    check_init_mode,
    initialise,
)
from vio_bench.estimator.output import PoseCollector, check_divergence
from vio_bench.estimator.params import merge_params
from vio_bench.estimator.protocol import Estimator

__all__ = [
    "DEFAULT_INIT",
    "INIT_MODES",
    "Estimator",
    "Initialisation",
    "PoseCollector",
    "check_divergence",
    "check_init_mode",
    "initialise",
    "merge_params",
]
