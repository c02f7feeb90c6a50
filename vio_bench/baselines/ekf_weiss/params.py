"""Parameters of ``ekf-weiss`` and ``ekf-weiss-calib``: defaults, meanings, checks, typed views.

The estimator's parameter dict is flat. Its keys, in order: the fields of
:class:`FilterParams`; for ``ekf-weiss-calib`` the fields of :class:`CalibParams` (and the
filter defaults in :data:`CALIB_OVERRIDES`); then the odometry's ``vo_*`` and ``frontend_*``
keys (:mod:`vio_bench.baselines.vo_mono.params`). Each field states its meaning and unit;
comments say why a default is what it is. How the defaults were tuned is in the project log
(``docs/log/*-ekf-weiss-tuning.md``).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields
from typing import Any

from vio_bench.baselines.vo_mono.params import vo_default_params, vo_param_docs
from vio_bench.core.errors import ConfigError
from vio_bench.estimator.initial import DEFAULT_INIT
from vio_bench.estimator.param_docs import INIT_DOC, field_docs, param

MOTION_CONSTRAINTS = ("auto", "none", "nonholonomic")
GROUND_MODES = ("auto", "none", "estimated")
#: Axes of the IMU frame a vehicle may drive along (``vehicle_forward_axis``).
FORWARD_AXES = ("x", "-x", "y", "-y", "z", "-z")


@dataclass(frozen=True)
class FilterParams:
    """Tuning of the filter (both variants). Checked on construction.

    Raises:
        ConfigError: a value out of range (the message names the parameter, not the
            estimator: :meth:`EkfWeiss.check_params` adds that).
    """

    init: str = param(
        DEFAULT_INIT, INIT_DOC + "; with 'groundtruth-pose-only' the velocity and bias sigmas "
        "are raised to at least 1 m/s, 0.01 rad/s and 0.2 m/s^2")
    imu_noise_scale: float = param(1.0, "factor on the calibration's IMU noise sigmas")
    vo_sigma_pos_m: float = param(
        0.03, "noise of a VO position (times the scale in VO units)", "m")
    vo_sigma_rot_deg: float = param(0.5, "noise of a VO rotation", "deg")
    # Odometry errors grow with the distance: a fixed sigma would trust the 10 m a car
    # drives in a second as much as a MAV's 1 m.
    vo_sigma_pos_rel: float = param(
        0.05, "VO position noise as a fraction of the distance moved since the visual frame "
        "was anchored, added in quadrature to vo_sigma_pos_m (0: off)")
    gate_chi2: float = param(
        40.0, "a VO pose whose squared Mahalanobis distance (6 dof) exceeds this is rejected")
    max_consecutive_rejects: int = param(
        10, "rejected VO poses in a row that restart the visual frame (and loosen the scale) "
        "at the current pose")
    scale_rw_rel: float = param(0.01, "random walk of the visual scale, relative",
                                "1/sqrt(s)")
    # The odometry's map, hence its drift, changes at its keyframes: the visual frame's
    # states are widened there by one step of drift.
    kf_scale_drift_rel: float = param(
        0.1, "sigma of the scale drift added at every VO keyframe, relative to the scale")
    kf_rot_drift_deg: float = param(
        0.1, "sigma of the visual frame's rotation drift added at every VO keyframe", "deg")
    kf_pos_drift_m: float = param(
        0.01, "sigma of the visual frame's position drift added at every VO keyframe", "m")
    vw_rot_rw_deg: float = param(0.1, "random walk of the visual frame's rotation",
                                 "deg/sqrt(s)")
    vw_pos_rw_m: float = param(0.01, "random walk of the visual frame's position",
                               "m/sqrt(s)")
    init_sigma_pos_m: float = param(0.01, "initial position sigma", "m")
    init_sigma_vel_mps: float = param(0.05, "initial velocity sigma", "m/s")
    init_sigma_att_deg: float = param(0.5, "initial attitude sigma", "deg")
    # About 20 deg/h, the order of a MEMS IMU's in-run bias instability; a looser sigma lets
    # the odometry's correlated rotation errors pull the bias.
    init_sigma_gyro_bias: float = param(0.0001, "initial gyro-bias sigma", "rad/s")
    init_sigma_accel_bias: float = param(0.05, "initial accelerometer-bias sigma", "m/s^2")
    reanchor_interval_s: float = param(
        1.0, "period of re-anchoring the visual frame at the current pose", "s")
    anchor_sigma_scale_rel: float = param(
        0.2, "prior sigma of a VO session's scale, relative to the scale")
    anchor_min_baseline_m: float = param(
        0.05, "IMU-propagated baseline needed before a VO session's scale is set", "m")
    max_pos_sigma_m: float = param(
        100.0, "position sigma beyond which the run fails as diverged", "m")
    max_vel_sigma_mps: float = param(
        20.0, "velocity sigma beyond which the run fails as diverged", "m/s")
    max_att_sigma_deg: float = param(
        45.0, "attitude sigma beyond which the run fails as diverged", "deg")
    min_scale_ratio: float = param(
        0.05, "the run fails as diverged when the scale falls below this fraction (or rises "
        "above its inverse) of the value its VO session was anchored with")
    vo_gyro_aided: bool = param(False, "seed the tracker with the filter's camera rotation")
    motion_constraint: str = param(
        "auto", "'nonholonomic': fuse, once per frame, a wheeled vehicle's constraint that "
        "its IMU velocity has no component across the forward axis; 'auto': do so when the "
        "dataset declares a ground vehicle; 'none': never")
    vehicle_forward_axis: str = param(
        "auto", "the vehicle's forward axis in the IMU frame: x, -x, y, -y, z or -z; "
        "'auto': the one the dataset declares")
    # It has to cover side slip and, in turns, the lever arm from the rear axle (omega x r).
    nhc_sigma_mps: float = param(
        0.1, "noise of the non-holonomic constraint, per component", "m/s")
    ground_height: str = param(
        "auto", "'estimated': fuse, once per frame, the camera's distance above the road "
        "points the odometry located the frame with, as the scale times the camera's height "
        "above the ground (a state that starts unknown); 'auto': do so on a declared ground "
        "vehicle; 'none': never")
    # Far above one distance's scatter (about 1.5 %): consecutive frames share their road
    # points, so their errors are correlated.
    ground_sigma_rel: float = param(
        0.2, "noise of each road distance, as a fraction of the distance")
    ground_height_rw_m: float = param(
        0.001, "random walk of the camera's height above the ground (load, suspension)",
        "m/sqrt(s)")
    ground_gate_chi2: float = param(
        9.0, "a road distance whose squared Mahalanobis distance exceeds this is skipped")
    ground_min_points: int = param(5, "fewest road points a distance is measured from")
    ground_inlier_rel: float = param(
        0.03, "width of the road cluster: a point's depth below the camera within this "
        "fraction of the cluster's")

    def __post_init__(self) -> None:
        for key in ("vo_sigma_pos_m", "vo_sigma_rot_deg", "gate_chi2", "imu_noise_scale"):
            _positive(key, getattr(self, key))
        if self.motion_constraint not in MOTION_CONSTRAINTS:
            raise ConfigError(f"parameter 'motion_constraint' must be one of "
                              f"{', '.join(MOTION_CONSTRAINTS)}, got {self.motion_constraint!r}")
        if self.vehicle_forward_axis != "auto" and self.vehicle_forward_axis not in FORWARD_AXES:
            raise ConfigError(f"parameter 'vehicle_forward_axis' must be 'auto' or an IMU axis "
                              f"({', '.join(FORWARD_AXES)}), got {self.vehicle_forward_axis!r}")
        _positive("nhc_sigma_mps", self.nhc_sigma_mps)
        if self.ground_height not in GROUND_MODES:
            raise ConfigError(f"parameter 'ground_height' must be one of "
                              f"{', '.join(GROUND_MODES)}, got {self.ground_height!r}")
        for key in ("ground_sigma_rel", "ground_gate_chi2", "ground_inlier_rel"):
            _positive(key, getattr(self, key))
        if not self.ground_height_rw_m >= 0:
            raise ConfigError(f"parameter 'ground_height_rw_m' must be >= 0, got "
                              f"{self.ground_height_rw_m}")
        if not (isinstance(self.ground_min_points, int) and self.ground_min_points >= 3):
            raise ConfigError(f"parameter 'ground_min_points' must be an integer >= 3, got "
                              f"{self.ground_min_points!r}")
        if not self.vo_sigma_pos_rel >= 0:
            raise ConfigError(f"parameter 'vo_sigma_pos_rel' must be >= 0, got "
                              f"{self.vo_sigma_pos_rel}")


def _positive(key: str, value: float) -> None:
    if not value > 0:
        raise ConfigError(f"parameter '{key}' must be > 0, got {value}")


@dataclass(frozen=True)
class CalibParams:
    """Priors and random walks of the camera-IMU calibration (``ekf-weiss-calib`` only)."""

    calib_sigma_rot_deg: float = param(
        10.0, "prior sigma of the camera-IMU rotation (T_I_C)", "deg")
    calib_sigma_trans_m: float = param(
        0.05, "prior sigma of the camera-IMU translation (T_I_C)", "m")
    calib_sigma_td_ms: float = param(
        50.0, "prior sigma of the time offset (camera clock minus IMU clock)", "ms")
    calib_rot_rw_deg: float = param(0.0, "random walk of the camera-IMU rotation",
                                    "deg/sqrt(s)")
    calib_trans_rw_m: float = param(0.0, "random walk of the camera-IMU translation",
                                    "m/sqrt(s)")
    calib_td_rw_ms: float = param(0.0, "random walk of the time offset", "ms/sqrt(s)")


#: Filter defaults of ``ekf-weiss-calib`` that differ from ``ekf-weiss``'s. With the
#: extrinsic rotation free, the tighter gyro-bias prior made its calibration sweep worse; a
#: tight non-holonomic constraint also pulls its extrinsic rotation and time offset.
CALIB_OVERRIDES: dict[str, Any] = {
    "init_sigma_gyro_bias": 0.0003,
    "nhc_sigma_mps": 0.4,
}

_FILTER_KEYS = tuple(f.name for f in fields(FilterParams))
_CALIB_KEYS = tuple(f.name for f in fields(CalibParams))


def default_params(calibrates: bool) -> dict[str, Any]:
    """Flat defaults: filter fields, calibration fields (``calibrates``), odometry keys."""
    if not calibrates:
        return {**asdict(FilterParams()), **vo_default_params()}
    return {**asdict(FilterParams(**CALIB_OVERRIDES)), **asdict(CalibParams()),
            **vo_default_params()}


def param_docs(calibrates: bool) -> dict[str, str]:
    """``key -> meaning [unit]`` for every key of :func:`default_params`, in its order."""
    out = field_docs(FilterParams)
    if calibrates:
        out.update(field_docs(CalibParams))
    out.update(vo_param_docs())
    return out


def split_params(
    merged: Mapping[str, Any], calibrates: bool
) -> tuple[FilterParams, CalibParams | None]:
    """Typed filter and calibration views of a merged flat parameter dict.

    Raises:
        ConfigError: a value out of range (see :class:`FilterParams`).
    """
    filt = FilterParams(**{k: merged[k] for k in _FILTER_KEYS})
    calib = CalibParams(**{k: merged[k] for k in _CALIB_KEYS}) if calibrates else None
    return filt, calib
