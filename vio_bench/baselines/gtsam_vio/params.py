"""Parameters of the GTSAM VIO estimators: the documented defaults and the typed back-end view.

The estimator's parameter dict is flat: the front-end keys are the field names of
:class:`~vio_bench.baselines.frontend.params.FrontendParams`, the back-end keys are listed in
:data:`BACKEND_DOCS`. :func:`default_params` returns both with the shared ``init`` key.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields
from typing import Any

from vio_bench.baselines.frontend.params import FrontendParams
from vio_bench.core.errors import ConfigError
from vio_bench.estimator.initial import DEFAULT_INIT

ROBUST_KERNELS = ("huber", "cauchy", "none")


@dataclass(frozen=True)
class BackendParams:
    """Tuning of the sliding-window smoother (see :data:`BACKEND_DOCS` for each field)."""

    window_keyframes: int = 8
    lm_max_iterations: int = 6
    pixel_sigma_px: float = 1.0
    robust_kernel: str = "huber"
    robust_threshold: float = 1.345
    landmark_min_observations: int = 3
    landmark_min_parallax_deg: float = 1.0
    landmark_min_depth_m: float = 0.1
    landmark_max_depth_m: float = 200.0
    max_reprojection_px: float = 4.0
    imu_noise_scale: float = 1.0
    gyro_noise_density: float = 0.0
    accel_noise_density: float = 0.0
    gyro_random_walk: float = 0.0
    accel_random_walk: float = 0.0
    integration_sigma: float = 1.0e-4
    prior_rot_sigma_deg: float = 0.5
    prior_pos_sigma_m: float = 0.005
    prior_vel_sigma_mps: float = 0.05
    prior_gyro_bias_sigma: float = 0.005
    unknown_vel_sigma_mps: float = 2.0
    prior_accel_bias_sigma: float = 0.05
    zupt: bool = True
    zupt_max_parallax_px: float = 0.5
    zupt_vel_sigma_mps: float = 0.01
    zupt_pos_sigma_m: float = 0.002
    extrinsic_rot_sigma_deg: float = 20.0
    extrinsic_trans_sigma_m: float = 0.05
    estimate_extrinsic_translation: bool = True
    use_gyro_prediction: bool = True
    startup_s: float = 2.0
    startup_keyframe_interval_s: float = 0.1
    min_tracked_features: int = 10
    max_lost_frames: int = 20
    max_no_landmark_s: float = 5.0
    consistency_window_kf: int = 10
    max_outlier_ratio: float = 0.2
    max_speed_mps: float = 50.0
    max_gyro_bias: float = 1.0
    max_accel_bias: float = 3.0
    max_position_m: float = 1.0e4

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


BACKEND_DOCS: dict[str, str] = {
    "window_keyframes": "keyframes kept in the sliding window; older ones are marginalised",
    "lm_max_iterations": "Levenberg-Marquardt iterations per keyframe",
    "pixel_sigma_px": "reprojection noise, pixels (undistorted image)",
    "robust_kernel": "reprojection robust loss: 'huber', 'cauchy' or 'none'",
    "robust_threshold": "robust kernel threshold, in units of pixel_sigma_px",
    "landmark_min_observations": "keyframe observations needed to triangulate a landmark",
    "landmark_min_parallax_deg": "minimum ray angle for triangulation, degrees",
    "landmark_min_depth_m": "landmarks nearer than this to a camera are rejected, m",
    "landmark_max_depth_m": "landmarks farther than this are rejected, m",
    "max_reprojection_px": "observations with a larger reprojection error after optimisation "
    "are removed, pixels",
    "imu_noise_scale": "factor on all four IMU noise parameters (after overrides)",
    "gyro_noise_density": "override, rad/s/sqrt(Hz); 0 = from the calibration",
    "accel_noise_density": "override, m/s^2/sqrt(Hz); 0 = from the calibration",
    "gyro_random_walk": "override, rad/s^2/sqrt(Hz); 0 = from the calibration",
    "accel_random_walk": "override, m/s^3/sqrt(Hz); 0 = from the calibration",
    "integration_sigma": "preintegration position integration noise, m/sqrt(Hz)-like sigma",
    "prior_rot_sigma_deg": "start attitude prior, degrees (calib variant: of the camera)",
    "prior_pos_sigma_m": "start position prior, m (calib variant: of the camera)",
    "prior_vel_sigma_mps": "initial velocity prior, m/s",
    "unknown_vel_sigma_mps": "start velocity prior when init='groundtruth-pose-only' (the "
    "velocity is then unknown), m/s",
    "prior_gyro_bias_sigma": "initial gyro bias prior, rad/s",
    "prior_accel_bias_sigma": "initial accelerometer bias prior, m/s^2",
    "zupt": "add zero-velocity constraints when the images show no motion",
    "zupt_max_parallax_px": "rotation-compensated parallax to the last keyframe below which "
    "the platform counts as standing still, pixels",
    "zupt_vel_sigma_mps": "zero-velocity constraint sigma, m/s",
    "zupt_pos_sigma_m": "no-translation constraint sigma between standing keyframes, m",
    "extrinsic_rot_sigma_deg": "calib variant: prior sigma of T_I_C rotation, degrees",
    "extrinsic_trans_sigma_m": "calib variant: prior sigma of T_I_C translation, m",
    "estimate_extrinsic_translation": "calib variant: also estimate the T_I_C translation",
    "startup_s": "length of the start-up phase with dense keyframes, s",
    "startup_keyframe_interval_s": "keyframe spacing during start-up (at most), s",
    "use_gyro_prediction": "seed KLT with the gyro-predicted feature positions",
    "min_tracked_features": "a frame with fewer features counts as lost",
    "max_lost_frames": "consecutive lost frames before the run fails (lost tracking)",
    "max_no_landmark_s": "moving this long without one triangulated landmark fails the run "
    "(degenerate geometry), s",
    "consistency_window_kf": "keyframes over which the outlier ratio is averaged for the "
    "divergence check (0: off)",
    "max_outlier_ratio": "mean fraction of observations rejected as outliers over that "
    "window beyond which the run fails as diverged",
    "max_speed_mps": "speed beyond this is divergence, m/s",
    "max_gyro_bias": "gyro bias norm beyond this is divergence, rad/s",
    "max_accel_bias": "accelerometer bias norm beyond this is divergence, m/s^2",
    "max_position_m": "distance from the start beyond this is divergence, m",
}

FRONTEND_DOCS: dict[str, str] = {
    "max_features": "feature budget",
    "min_distance_px": "minimum distance between features, pixels",
    "quality_level": "Shi-Tomasi quality level relative to the best corner",
    "grid_rows": "detection bucketing grid rows",
    "grid_cols": "detection bucketing grid columns",
    "redetect_ratio": "re-detect when live tracks < ratio * max_features",
    "detector": "'shi-tomasi' or 'fast'",
    "fast_threshold": "FAST threshold",
    "klt_window_px": "KLT window side, pixels",
    "klt_levels": "KLT pyramid levels",
    "klt_max_iterations": "KLT iterations",
    "klt_epsilon": "KLT convergence epsilon",
    "fb_check_px": "forward-backward KLT check threshold, pixels (<= 0 off)",
    "ransac_threshold_px": "essential-matrix RANSAC threshold, pixels (<= 0 off)",
    "ransac_confidence": "RANSAC confidence",
    "gyro_check_px": "reject tracks this far from the gyro prediction, pixels (<= 0 off)",
    "border_px": "features this close to the border are dropped, pixels",
    "keyframe_min_parallax_px": "rotation-compensated parallax making a keyframe, pixels",
    "keyframe_min_interval_s": "minimum time between keyframes, s",
    "keyframe_max_interval_s": "maximum time between keyframes, s",
    "keyframe_min_track_ratio": "keyframe when fewer of the last keyframe's tracks survive",
}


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


def params_doc() -> str:
    """One line per parameter, ``key (type, default): meaning`` (for docstrings and --help)."""
    d = default_params()
    docs = {"init": "initial-state policy ('groundtruth' or 'groundtruth-pose-only')"}
    docs.update(FRONTEND_DOCS)
    docs.update(BACKEND_DOCS)
    return "\n".join(
        f"{k} ({type(v).__name__}, {v!r}): {docs.get(k, '')}" for k, v in d.items()
    )
