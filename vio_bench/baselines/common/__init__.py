"""IMU integration the classical estimators share: strapdown propagation and preintegration.

What every estimator shares (initialisation, pose collection, divergence checks, parameters)
is the estimator SDK, :mod:`vio_bench.estimator`.
"""

from vio_bench.baselines.common.integrator import StrapdownIntegrator
from vio_bench.baselines.common.strapdown import (
    DeltaTrack,
    ImuBias,
    ImuDelta,
    NavState,
    imu_knots,
    interpolate_imu,
    preintegrate,
    preintegrate_between,
    preintegrate_track,
    propagate,
    propagate_at,
)

__all__ = [
    "DeltaTrack",
    "ImuBias",
    "ImuDelta",
    "NavState",
    "StrapdownIntegrator",
    "imu_knots",
    "interpolate_imu",
    "preintegrate",
    "preintegrate_between",
    "preintegrate_track",
    "propagate",
    "propagate_at",
]
