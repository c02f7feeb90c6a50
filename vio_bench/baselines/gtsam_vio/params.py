"""Parameters of the GTSAM VIO estimators: the documented defaults and the typed back-end view.

The estimator's parameter dict is flat: the front-end keys are the field names of
:class:`~vio_bench.baselines.frontend.params.FrontendParams`, the back-end keys those of
:class:`BackendParams`. :func:`default_params` returns both with the shared ``init`` key;
:func:`param_docs` says what each means, from the fields' own metadata.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields
from typing import Any

from vio_bench.baselines.frontend.params import FrontendParams
from vio_bench.core.errors import ConfigError
from vio_bench.estimator.initial import DEFAULT_INIT
from vio_bench.estimator.param_docs import INIT_DOC, field_docs, param

ROBUST_KERNELS = ("huber", "cauchy", "none")


@dataclass(frozen=True)
class BackendParams:
    """Tuning of the sliding-window smoother; each field states its meaning and unit."""

    window_keyframes: int = param(
        8, "keyframes kept in the sliding window; older ones are marginalised")
    lm_max_iterations: int = param(6, "Levenberg-Marquardt iterations per keyframe")
    pixel_sigma_px: float = param(1.0, "reprojection noise (undistorted image)", "px")
    robust_kernel: str = param("huber", "reprojection robust loss: 'huber', 'cauchy' or 'none'")
    robust_threshold: float = param(1.345, "robust kernel threshold, in units of pixel_sigma_px")
    landmark_min_observations: int = param(
        3, "keyframe observations needed to triangulate a landmark")
    landmark_min_parallax_deg: float = param(1.0, "minimum ray angle for triangulation", "deg")
    landmark_min_depth_m: float = param(
        0.1, "landmarks nearer than this to a camera are rejected", "m")
    landmark_max_depth_m: float = param(200.0, "landmarks farther than this are rejected", "m")
    max_reprojection_px: float = param(
        4.0, "observations with a larger reprojection error after optimisation are removed",
        "px")
    imu_noise_scale: float = param(
        1.0, "factor on all four IMU noise parameters (after overrides)")
    gyro_noise_density: float = param(
        0.0, "gyro noise density override; 0: from the calibration", "rad/s/sqrt(Hz)")
    accel_noise_density: float = param(
        0.0, "accelerometer noise density override; 0: from the calibration", "m/s^2/sqrt(Hz)")
    gyro_random_walk: float = param(
        0.0, "gyro bias random walk override; 0: from the calibration", "rad/s^2/sqrt(Hz)")
    accel_random_walk: float = param(
        0.0, "accelerometer bias random walk override; 0: from the calibration",
        "m/s^3/sqrt(Hz)")
    integration_sigma: float = param(
        1.0e-4, "preintegration position integration noise, a m/sqrt(Hz)-like sigma (GTSAM's "
        "integration covariance is its square)")
    prior_rot_sigma_deg: float = param(
        0.5, "start attitude prior (calib variant: of the camera)", "deg")
    prior_pos_sigma_m: float = param(
        0.005, "start position prior (calib variant: of the camera)", "m")
    prior_vel_sigma_mps: float = param(0.05, "initial velocity prior", "m/s")
    prior_gyro_bias_sigma: float = param(0.005, "initial gyro bias prior", "rad/s")
    unknown_vel_sigma_mps: float = param(
        2.0, "start velocity prior when init='groundtruth-pose-only' (the velocity is then "
        "unknown)", "m/s")
    prior_accel_bias_sigma: float = param(0.05, "initial accelerometer bias prior", "m/s^2")
    zupt: bool = param(True, "add zero-velocity constraints when the images show no motion")
    zupt_max_parallax_px: float = param(
        0.5, "rotation-compensated parallax to the last keyframe below which the platform "
        "counts as standing still", "px")
    zupt_vel_sigma_mps: float = param(0.01, "zero-velocity constraint sigma", "m/s")
    zupt_pos_sigma_m: float = param(
        0.002, "no-translation constraint sigma between standing keyframes", "m")
    extrinsic_rot_sigma_deg: float = param(
        20.0, "calib variant: prior sigma of the T_I_C rotation", "deg")
    extrinsic_trans_sigma_m: float = param(
        0.05, "calib variant: prior sigma of the T_I_C translation", "m")
    estimate_extrinsic_translation: bool = param(
        True, "calib variant: also estimate the T_I_C translation")
    use_gyro_prediction: bool = param(
        True, "seed KLT with the gyro-predicted feature positions")
    startup_s: float = param(2.0, "length of the start-up phase with dense keyframes", "s")
    startup_keyframe_interval_s: float = param(
        0.1, "keyframe spacing during start-up (at most)", "s")
    min_tracked_features: int = param(10, "a frame with fewer features counts as lost")
    max_lost_frames: int = param(
        20, "consecutive lost frames before the run fails (lost tracking)")
    max_no_landmark_s: float = param(
        5.0, "moving this long without one triangulated landmark fails the run (degenerate "
        "geometry)", "s")
    consistency_window_kf: int = param(
        10, "keyframes over which the outlier ratio is averaged for the divergence check "
        "(0: off)")
    max_outlier_ratio: float = param(
        0.2, "mean fraction of observations rejected as outliers over that window beyond "
        "which the run fails as diverged")
    max_speed_mps: float = param(50.0, "speed beyond this is divergence", "m/s")
    max_gyro_bias: float = param(1.0, "gyro bias norm beyond this is divergence", "rad/s")
    max_accel_bias: float = param(
        3.0, "accelerometer bias norm beyond this is divergence", "m/s^2")
    max_position_m: float = param(
        1.0e4, "distance from the start beyond this is divergence", "m")

    def __post_init__(self) -> None:
        if self.window_keyframes < 2:
            raise ConfigError(f"window_keyframes must be >= 2, got {self.window_keyframes}")
        if self.robust_kernel not in ROBUST_KERNELS:
            raise ConfigError(
                f"robust_kernel must be one of {ROBUST_KERNELS}, got '{self.robust_kernel}'"
            )
        if self.landmark_min_observations < 2:
            raise ConfigError("landmark_min_observations must be >= 2")
        if self.pixel_sigma_px <= 0 or self.imu_noise_scale <= 0:
            raise ConfigError("pixel_sigma_px and imu_noise_scale must be > 0")
        if self.lm_max_iterations < 1:
            raise ConfigError("lm_max_iterations must be >= 1")


#: ``key -> meaning [unit]`` of the back-end's and the front-end's fields.
BACKEND_DOCS: dict[str, str] = field_docs(BackendParams)
FRONTEND_DOCS: dict[str, str] = field_docs(FrontendParams)


# Keyframes further apart than the front-end's generic defaults: the window then spans more
# time for the same cost, which lowers drift (tuned on synthetic tracks).
FRONTEND_OVERRIDES: dict[str, Any] = {
    "keyframe_max_interval_s": 0.5,
    "keyframe_min_parallax_px": 20.0,
}


def default_params() -> dict[str, Any]:
    """Flat defaults: ``init`` + front-end fields (with :data:`FRONTEND_OVERRIDES`) +
    back-end fields."""
    out: dict[str, Any] = {"init": DEFAULT_INIT}
    out.update(asdict(FrontendParams(**FRONTEND_OVERRIDES)))
    out.update(asdict(BackendParams()))
    return out


def split_params(merged: Mapping[str, Any]) -> tuple[FrontendParams, BackendParams]:
    """Typed front-end and back-end views of a merged flat parameter dict.

    Raises:
        ConfigError: a value outside its valid range.
    """
    fe = FrontendParams.from_mapping(merged)
    be_fields = {f.name for f in fields(BackendParams)}
    be = BackendParams(**{k: v for k, v in merged.items() if k in be_fields})
    return fe, be


def param_docs() -> dict[str, str]:
    """``key -> meaning [unit]`` for every key of :func:`default_params`, in its order."""
    return {"init": INIT_DOC, **FRONTEND_DOCS, **BACKEND_DOCS}


def params_doc() -> str:
    """One line per parameter, ``key (type, default): meaning [unit]`` (for docstrings and
    --help)."""
    docs = param_docs()
    return "\n".join(
        f"{k} ({type(v).__name__}, {v!r}): {docs[k]}" for k, v in default_params().items()
    )
