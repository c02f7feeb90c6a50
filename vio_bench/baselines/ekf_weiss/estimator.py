"""``ekf-weiss`` and ``ekf-weiss-calib``: monocular VO loosely coupled with the IMU in an EKF.

After Weiss & Siegwart (ICRA 2012) and the VINet paper's KITTI baseline ("LIBVISO2 pose
estimates fused with inertial data using an EKF"): the odometry
(:class:`~vio_bench.baselines.vo_mono.MonoVo`, vision only) reports camera poses in its own
frame and unit; the filter (:class:`~vio_bench.baselines.ekf_weiss.filter.WeissEkf`)
propagates with the IMU and fuses each pose as a measurement of the camera pose, estimating
the visual scale and the drift of the visual frame. ``ekf-weiss-calib`` also estimates the
camera-IMU rotation, translation and time offset online, starting from the nominal
calibration.

Visual frame and scale: when the odometry starts a session (at start-up, or after losing
track) the filter sets the scale from the ratio of the session's VO baseline to its own
IMU-propagated estimate of that baseline, and anchors the visual frame at the first pose
(:meth:`~vio_bench.baselines.ekf_weiss.filter.WeissEkf.anchor_at_pose`: the frame's states
become a clone of the current camera pose). Monocular odometry drifts in scale and frame, so
the frame is re-anchored every ``reanchor_interval_s`` and its states are widened by one
step of drift at every VO keyframe (the map, hence the drift, changes only there); in
between, poses are fused as measurements relative to the last anchor. On a declared ground
vehicle two more measurements come in once per frame: its non-holonomic constraint
(:mod:`~vio_bench.baselines.ekf_weiss.nonholonomic`) and the camera's height above the road
(:mod:`~vio_bench.baselines.ekf_weiss.ground`). No ground truth is used after the initial
state.

Reported poses: one per frame at the frame time (IMU clock), the posterior after that frame's
update, so no pose uses later data. They are of the *nominal* body frame, the one the
ground truth describes: ``T_W_C @ inv(T_I_C_nominal)``, which for ``ekf-weiss`` is the
filter's IMU pose and for ``ekf-weiss-calib`` is what its camera estimate implies through
the nominal calibration (the physical IMU may sit elsewhere when the calibration is wrong).
Each pose carries the filter's covariance of it, mapped to that body frame to first order
(:mod:`~vio_bench.baselines.ekf_weiss.posecov`), so the row has the NEES.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Mapping
from typing import Any

import numpy as np

from vio_bench.baselines.ekf_weiss.filter import DriftNoise, HealthLimits, WeissEkf
from vio_bench.baselines.ekf_weiss.ground import ground_distance, up_in_camera
from vio_bench.baselines.ekf_weiss.lie import log3
from vio_bench.baselines.ekf_weiss.nonholonomic import cross_basis_in_camera
from vio_bench.baselines.ekf_weiss.params import (
    FORWARD_AXES,
    FilterParams,
    default_params,
    param_docs,
    split_params,
)
from vio_bench.baselines.ekf_weiss.posecov import reported_pose_covariance
from vio_bench.baselines.ekf_weiss.propagation import ImuNoiseDiag
from vio_bench.baselines.ekf_weiss.state import NominalState, StateLayout
from vio_bench.baselines.vo_mono.params import build_vo, check_vo_params
from vio_bench.core import se3, so3
from vio_bench.core.errors import ConfigError
from vio_bench.core.events import FrameEvent, ImuEvent, event_stream
from vio_bench.core.types import Estimate, Sequence
from vio_bench.estimator.initial import check_init_mode, initialise
from vio_bench.estimator.output import PoseCollector
from vio_bench.estimator.params import merge_params

log = logging.getLogger(__name__)

# unit vector of each IMU axis a vehicle may drive along (vehicle_forward_axis)
_AXES = {a: (-1.0 if a.startswith("-") else 1.0) * np.eye(3)["xyz".index(a[-1])]
         for a in FORWARD_AXES}


class EkfWeiss:
    """Loosely coupled VO + IMU error-state EKF with the visual scale as a state."""

    name = "ekf-weiss"
    version = "1.6.0"
    calibrates = False

    def default_params(self) -> dict[str, Any]:
        """Parameters and their defaults, in this order: the filter's
        (:class:`~vio_bench.baselines.ekf_weiss.params.FilterParams`); for
        ``ekf-weiss-calib`` the calibration's
        (:class:`~vio_bench.baselines.ekf_weiss.params.CalibParams`); the odometry's
        ``vo_*`` and ``frontend_*`` (as in ``vo-mono``). :meth:`describe_params` says what
        each means, with its unit.
        """
        return default_params(self.calibrates)

    def describe_params(self) -> dict[str, str]:
        """``key -> meaning [unit]`` for every key of :meth:`default_params`."""
        return param_docs(self.calibrates)

    def check_params(self, params: Mapping[str, Any]) -> dict[str, Any]:
        """The defaults merged with ``params``, checked.

        Raises:
            ConfigError: an unknown key or an invalid value.
        """
        p = merge_params(self.default_params(), params, self.name)
        try:
            split_params(p, self.calibrates)
        except ConfigError as exc:
            raise ConfigError(f"{self.name}: {exc}") from None
        check_init_mode(p["init"])
        check_vo_params(p)
        return p

    def run(self, seq: Sequence, params: Mapping[str, Any]) -> Estimate:
        """Estimate the trajectory of ``seq``.

        Args:
            seq: the sequence (ground truth is used only for the initial state).
            params: overrides of :meth:`default_params`.

        Returns:
            ``T_W_I`` at every frame from the start frame (IMU clock). Extras:
            ``initial_state``, ``scale`` (final, VO units per metre), ``n_vo_sessions``,
            ``n_updates``, ``n_rejected``, ``n_reanchors``, ``n_frames_without_vo``,
            ``motion_constraint``, ``ground_height`` (``"estimated"`` or ``"none"``; when
            estimated also ``ground_height_est_m``, ``n_ground_updates``,
            ``n_ground_rejected``); with
            calibration also ``calib_rot_change_deg``, ``calib_trans_change_m``,
            ``t_offset_est_ms`` (camera minus IMU clock, the calibration's convention),
            ``calib_rot_est_q_xyzw``, ``calib_trans_est_m``. Timing (s): ``image_load``, ``vo``
            (tracking and geometry), ``filter`` (propagation, updates, bookkeeping).

        Raises:
            EstimatorFailure: divergence (NaN, covariance blow-up, scale collapse), or no
                ground truth for the initial state.
            ConfigError: invalid parameters.
        """
        return _Run(self, seq, self.check_params(params)).execute()


class EkfWeissCalib(EkfWeiss):
    """``ekf-weiss`` that also estimates the camera-IMU extrinsic and time offset online."""

    name = "ekf-weiss-calib"
    version = "1.5.0"
    calibrates = True


def _constraint_basis(seq: Sequence, p: FilterParams, T_I_C: np.ndarray
                      ) -> np.ndarray | None:
    """The non-holonomic constraint's basis in the camera frame, or ``None`` when it is off.

    Raises:
        ConfigError: ``motion_constraint="nonholonomic"`` with no forward axis declared by
            the dataset or given as ``vehicle_forward_axis``.
    """
    declared = seq.vehicle_forward_axis()
    mode = p.motion_constraint
    if mode == "none" or (mode == "auto" and declared is None):
        return None
    if p.vehicle_forward_axis != "auto":
        forward = _AXES[p.vehicle_forward_axis]
    elif declared is not None:
        forward = declared
    else:
        raise ConfigError(f"{seq.id}: motion_constraint='nonholonomic' needs the vehicle's "
                          "forward axis, which this dataset does not declare: pass "
                          "vehicle_forward_axis (x, -x, y, -y, z or -z of the IMU frame)")
    return cross_basis_in_camera(forward, T_I_C[:3, :3])


class _Run:
    """One run of the estimator over one sequence (keeps the loop's state together)."""

    def __init__(self, est: EkfWeiss, seq: Sequence, merged: dict[str, Any]) -> None:
        """``merged``: the flat parameters checked by :meth:`EkfWeiss.check_params`."""
        self.est, self.seq = est, seq
        self.p, self.calib_p = split_params(merged, est.calibrates)
        p = self.p
        self.init = initialise(seq, p.init)
        self.ground = p.ground_height == "estimated" or (
            p.ground_height == "auto" and seq.vehicle_forward_axis() is not None
        )
        self.layout = StateLayout(calib=est.calibrates, ground=self.ground)
        self.T_I_C_nom = np.asarray(seq.calib.T_I_C)
        self.ekf = self._make_filter()
        self.vo = build_vo(seq, merged)
        self.nhc_basis = _constraint_basis(seq, p, self.T_I_C_nom)
        self.n_ground = self.n_ground_rejected = 0
        self.history: dict[int, np.ndarray] = {}  # frame index -> estimated T_W_C
        self.session = -1
        self.anchored = False
        self.anchor_t_ns = 0
        self.n_reanchors = 0
        self.n_consecutive_rejects = 0
        self.n_no_vo = 0
        self.timing = {"image_load": 0.0, "vo": 0.0, "filter": 0.0}

    def _make_filter(self) -> WeissEkf:
        p, L, st = self.p, self.layout, self.init.state
        T = np.asarray(st.T_W_I)
        x0 = NominalState(st.t_ns, T[:3, 3], st.v_W, T[:3, :3], st.gyro_bias, st.accel_bias,
                          self.T_I_C_nom)
        P0 = np.zeros((L.dim, L.dim))

        def block(s: slice, sigma: float) -> None:
            P0[s, s] = np.eye(s.stop - s.start) * sigma**2

        s_v, s_bg, s_ba = (
            p.init_sigma_vel_mps, p.init_sigma_gyro_bias, p.init_sigma_accel_bias
        )
        if self.init.mode != "groundtruth":  # velocity and biases were not given
            s_v, s_bg, s_ba = max(s_v, 1.0), max(s_bg, 0.01), max(s_ba, 0.2)
        block(L.P, p.init_sigma_pos_m)
        block(L.V, s_v)
        block(L.TH, np.radians(p.init_sigma_att_deg))
        block(L.BG, s_bg)
        block(L.BA, s_ba)
        block(L.LAM, 1.0)
        block(L.TH_VW, 1.0)
        block(L.P_VW, 1.0)
        drift = DriftNoise(p.scale_rw_rel, np.radians(p.vw_rot_rw_deg), p.vw_pos_rw_m,
                           ground_h=p.ground_height_rw_m)
        c = self.calib_p
        if L.calib and c is not None:
            s_rot = np.radians(c.calib_sigma_rot_deg)
            s_tr = c.calib_sigma_trans_m
            R_I_C = self.T_I_C_nom[:3, :3]
            R_W_I = T[:3, :3]
            # The initial state fixes the camera pose; how it splits into IMU pose and
            # extrinsic is uncertain: dtheta_IC = -R_C_I dtheta, dp_W = -R_W_I dp_IC.
            P0[L.TH, L.TH] += np.eye(3) * s_rot**2
            block(L.TH_IC, s_rot)
            P0[L.TH, L.TH_IC] = -(s_rot**2) * R_I_C
            P0[L.TH_IC, L.TH] = P0[L.TH, L.TH_IC].T
            P0[L.P, L.P] += np.eye(3) * s_tr**2
            block(L.P_IC, s_tr)
            P0[L.P, L.P_IC] = -(s_tr**2) * R_W_I
            P0[L.P_IC, L.P] = P0[L.P, L.P_IC].T
            block(L.TD, c.calib_sigma_td_ms * 1e-3)
            drift = DriftNoise(
                drift.scale_rel, drift.vw_rot, drift.vw_pos,
                np.radians(c.calib_rot_rw_deg), c.calib_trans_rw_m,
                c.calib_td_rw_ms * 1e-3, drift.ground_h,
            )
        limits = HealthLimits(p.max_pos_sigma_m, p.max_vel_sigma_mps,
                              np.radians(p.max_att_sigma_deg), p.min_scale_ratio)
        noise = ImuNoiseDiag.from_imu_noise(self.seq.calib.imu_noise, p.imu_noise_scale)
        return WeissEkf(L, x0, P0, noise, drift, self.seq.calib.gravity_W, limits)

    # main loop --------------------------------------------------------------------------
    def execute(self) -> Estimate:
        out = PoseCollector()
        T_C_I_nom = se3.inverse(self.T_I_C_nom)
        k0 = self.init.frame_index
        ekf = self.ekf
        R_W_C_prev: np.ndarray | None = None
        t_last = int(self.seq.camera_t_imu_ns()[-1])
        for ev in event_stream(self.seq, t_end_ns=t_last):
            if isinstance(ev, ImuEvent):
                tic = time.perf_counter()
                ekf.add_imu(ev.t_ns, ev.gyro, ev.accel)
                self.timing["filter"] += time.perf_counter() - tic
                continue
            if not isinstance(ev, FrameEvent) or ev.index < k0:
                continue
            tic = time.perf_counter()
            ekf.propagate_to(ev.t_ns)
            if self.nhc_basis is not None:
                ekf.update_cross_velocity(self.nhc_basis, self.p.nhc_sigma_mps)
            T_W_C_pred = ekf.x.T_W_C()
            self.timing["filter"] += time.perf_counter() - tic
            hint = None
            if self.p.vo_gyro_aided and R_W_C_prev is not None:
                hint = T_W_C_pred[:3, :3].T @ R_W_C_prev
            tic = time.perf_counter()
            image = ev.image()
            toc = time.perf_counter()
            res = self.vo.process(image, ev.t_ns, ev.index, R_cur_prev=hint)
            self.timing["image_load"] += toc - tic
            self.timing["vo"] += time.perf_counter() - toc
            tic = time.perf_counter()
            if res.T_V_C is None:
                self.n_no_vo += 1
            else:
                self._fuse(res, ev.t_ns)
                if self.ground and self.anchored and res.session == self.session:
                    self._fuse_ground(res.points_C)
            ekf.check_health()
            T_W_C = ekf.x.T_W_C()
            self.history[ev.index] = T_W_C
            self.history.pop(ev.index - 4 * self.vo.params.init_max_frames, None)
            R_W_C_prev = T_W_C[:3, :3]
            T_W_B = T_W_C @ T_C_I_nom
            cov = reported_pose_covariance(ekf.x, ekf.kf.P, self.layout, self.T_I_C_nom)
            out.add(ev.t_ns, T_W_B[:3, :3], T_W_B[:3, 3], cov=cov)
            self.timing["filter"] += time.perf_counter() - tic
        if ekf.n_updates == 0:
            log.warning("%s: no odometry pose was fused (%d frames without one, %d rejected): "
                        "the estimate is the IMU propagation alone (extras: n_updates = 0)",
                        self.seq.id, self.n_no_vo, ekf.n_rejected)
        return out.estimate(self._extras(), self.timing)

    def _fuse(self, res: Any, t_ns: int) -> None:
        p, ekf = self.p, self.ekf
        z_p, z_R = res.T_V_C[:3, 3], res.T_V_C[:3, :3]
        s_pos, s_rot = p.vo_sigma_pos_m, np.radians(p.vo_sigma_rot_deg)
        if p.vo_sigma_pos_rel > 0 and self.anchored and res.session == self.session:
            moved_m = float(np.linalg.norm(z_p - ekf.x.p_V_0)) / ekf.x.lam
            s_pos = float(np.hypot(s_pos, p.vo_sigma_pos_rel * moved_m))
        if res.session != self.session:
            self.session = res.session
            self.anchored = False
        if res.keyframe and self.anchored:
            ekf.add_drift(p.kf_scale_drift_rel, np.radians(p.kf_rot_drift_deg),
                          p.kf_pos_drift_m)
        if not self.anchored:
            if self._start_session(res):
                ekf.anchor_at_pose(z_p, z_R, s_pos, s_rot)
                self._anchored_at(t_ns)
            return
        due = (t_ns - self.anchor_t_ns) * 1e-9 >= p.reanchor_interval_s
        if due:
            # move the visual frame here, if this pose agrees with the prediction
            if ekf.mahalanobis2(z_p, z_R, s_pos, s_rot) <= p.gate_chi2:
                ekf.anchor_at_pose(z_p, z_R, s_pos, s_rot)
                self._anchored_at(t_ns)
                return
            ekf.n_rejected += 1
            ok = False
        else:
            ok, _ = ekf.update_pose(z_p, z_R, s_pos, s_rot, p.gate_chi2)
        if ok:
            self.n_consecutive_rejects = 0
            return
        self.n_consecutive_rejects += 1
        if self.n_consecutive_rejects >= p.max_consecutive_rejects:
            # the odometry jumped: restart its frame (and loosen its scale) at this pose
            ekf.set_scale(ekf.x.lam, p.anchor_sigma_scale_rel)
            ekf.anchor_at_pose(z_p, z_R, s_pos, s_rot)
            self._anchored_at(t_ns)
            self.n_reanchors += 1
            log.debug("visual frame restarted after %d rejected poses",
                      p.max_consecutive_rejects)

    def _fuse_ground(self, points_C: np.ndarray) -> None:
        """Fuse the camera's distance above the road points the frame was located with."""
        p, ekf = self.p, self.ekf
        up = up_in_camera(ekf.x.T_W_C()[:3, :3], self.seq.calib.gravity_W)
        fit = ground_distance(points_C, up, p.ground_min_points, p.ground_inlier_rel)
        if fit is None:
            return
        if ekf.x.h <= 0.0:
            ekf.init_ground(fit.distance, p.ground_sigma_rel)
        elif ekf.update_ground(fit, p.ground_sigma_rel, p.ground_gate_chi2):
            self.n_ground += 1
        else:
            self.n_ground_rejected += 1

    def _anchored_at(self, t_ns: int) -> None:
        self.anchored = True
        self.anchor_t_ns = int(t_ns)
        self.n_consecutive_rejects = 0

    def _start_session(self, res: Any) -> bool:
        """Set a new session's scale from its VO baseline and the filter's; False to wait.

        The odometry's unit is its baseline from the session's reference keyframe; the
        filter's own estimate of the camera there (kept per frame) gives that baseline in
        metres.
        """
        T_W_C0 = self.history.get(res.ref_index)
        if T_W_C0 is None:
            T_W_C0 = self.ekf.x.T_W_C()
        baseline = float(np.linalg.norm(self.ekf.x.T_W_C()[:3, 3] - T_W_C0[:3, 3]))
        if baseline < self.p.anchor_min_baseline_m:
            return False
        lam = float(np.linalg.norm(res.T_V_C[:3, 3])) / baseline
        self.ekf.set_scale(lam, self.p.anchor_sigma_scale_rel)
        log.debug("VO session %d: scale %.4g units/m", res.session, lam)
        return True

    def _extras(self) -> dict[str, Any]:
        ekf, x = self.ekf, self.ekf.x
        extras: dict[str, Any] = {
            "initial_state": self.init.as_extras(),
            "scale": float(x.lam),
            "n_vo_sessions": int(self.session + 1),
            "n_updates": int(ekf.n_updates),
            "n_rejected": int(ekf.n_rejected),
            "n_reanchors": int(self.n_reanchors),
            "n_frames_without_vo": int(self.n_no_vo),
            "motion_constraint": "none" if self.nhc_basis is None else "nonholonomic",
            "ground_height": "estimated" if self.ground else "none",
            "final_bias_gyro": [float(v) for v in x.bg],
            "final_bias_accel": [float(v) for v in x.ba],
        }
        if self.layout.calib:
            R_nom = self.T_I_C_nom[:3, :3]
            extras["calib_rot_change_deg"] = float(
                np.degrees(np.linalg.norm(log3(R_nom.T @ x.R_I_C)))
            )
            extras["calib_trans_change_m"] = float(
                np.linalg.norm(x.p_I_C - self.T_I_C_nom[:3, 3])
            )
            extras["t_offset_est_ms"] = float(self.seq.calib.t_offset_ns * 1e-6 + x.t_d * 1e3)
            extras["calib_rot_est_q_xyzw"] = [float(v) for v in so3.matrix_to_quat(x.R_I_C)]
            extras["calib_trans_est_m"] = [float(v) for v in x.p_I_C]
        if self.ground:
            extras["ground_height_est_m"] = float(x.h)
            extras["n_ground_updates"] = int(self.n_ground)
            extras["n_ground_rejected"] = int(self.n_ground_rejected)
        return extras
