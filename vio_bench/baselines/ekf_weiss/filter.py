"""The error-state EKF: IMU propagation, scaled-pose updates, injection and reset, health checks.

Filter algebra (covariance prediction, gain, Joseph-form update) is filterpy's
``KalmanFilter``: its state ``x`` is the *error* state, which is zero before every prediction
and update, so ``predict(F, Q)`` propagates only the covariance and ``update(r, R, H)`` with
the residual ``r`` as "measurement" gives the error estimate. The error-state specific steps
filterpy has no notion of — folding the error into the nominal state (rotations
multiplicatively), zeroing it, and the covariance reset Jacobian — are done here after each
update.

The visual frame's states are managed by three operations: :meth:`WeissEkf.set_scale`
(a new odometry session), :meth:`WeissEkf.anchor_at_pose` (the frame becomes a clone of the
current camera pose, so later poses measure the motion since) and :meth:`WeissEkf.add_drift`
(one step of odometry drift). :meth:`WeissEkf.update_cross_velocity` fuses a ground
vehicle's non-holonomic constraint (:mod:`~vio_bench.baselines.ekf_weiss.nonholonomic`),
:meth:`WeissEkf.update_ground` its camera height above the road
(:mod:`~vio_bench.baselines.ekf_weiss.ground`).

filterpy is imported when a filter is made, not with this module (it loads scipy.stats).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vio_bench.baselines.ekf_weiss.ground import GroundFit, ground_jacobian
from vio_bench.baselines.ekf_weiss.lie import exp3, orthonormalize, skew
from vio_bench.baselines.ekf_weiss.measurement import pose_jacobian, pose_residual
from vio_bench.baselines.ekf_weiss.nonholonomic import cross_velocity, cross_velocity_jacobian
from vio_bench.baselines.ekf_weiss.propagation import ImuNoiseDiag, propagate_interval
from vio_bench.baselines.ekf_weiss.state import NominalState, StateLayout
from vio_bench.core.errors import EstimatorFailure


@dataclass(frozen=True)
class DriftNoise:
    """Random-walk densities of the slowly varying states (per sqrt(second)).

    Attributes:
        scale_rel: relative visual scale drift, 1/sqrt(s) (``sigma_lambda = lambda * scale_rel``).
        vw_rot: visual-frame rotation drift, rad/sqrt(s).
        vw_pos: visual-frame translation drift, m/sqrt(s).
        ic_rot, ic_pos, td: extrinsic rotation (rad), translation (m) and time offset (s)
            random walks of the calibrating variant.
        ground_h: random walk of the camera's height above the ground, m/sqrt(s).
    """

    scale_rel: float = 0.01
    vw_rot: float = 0.002
    vw_pos: float = 0.01
    ic_rot: float = 0.0
    ic_pos: float = 0.0
    td: float = 0.0
    ground_h: float = 0.0


@dataclass(frozen=True)
class HealthLimits:
    """Thresholds beyond which the filter declares divergence.

    Attributes:
        max_pos_sigma: m.  max_vel_sigma: m/s.  max_att_sigma: rad.
        min_scale_ratio: smallest allowed ``lambda / lambda_anchor`` (and 1 / largest).
    """

    max_pos_sigma: float = 100.0
    max_vel_sigma: float = 20.0
    max_att_sigma: float = 1.0
    min_scale_ratio: float = 0.05


class WeissEkf:
    """Loosely coupled error-state EKF fusing IMU samples with scaled VO poses.

    Args:
        layout: which states exist (``StateLayout(calib=True)`` adds extrinsic and time offset).
        x0: nominal state at the start (copied).
        P0: ``(layout.dim, layout.dim)`` initial error covariance.
        imu_noise: IMU noise densities.
        drift: random walks of the scale, visual-frame and calibration states.
        gravity_W: ``(3,)`` gravity in W, m/s^2.
        limits: divergence thresholds.
    """

    def __init__(
        self,
        layout: StateLayout,
        x0: NominalState,
        P0: np.ndarray,
        imu_noise: ImuNoiseDiag,
        drift: DriftNoise,
        gravity_W: np.ndarray,
        limits: HealthLimits | None = None,
    ) -> None:
        self.layout = layout
        self.x = x0.copy()
        self.imu_noise = imu_noise
        self.drift = drift
        self.gravity_W = np.asarray(gravity_W, dtype=float)
        self.limits = limits or HealthLimits()
        from filterpy.kalman import KalmanFilter  # lazy: filterpy pulls in scipy.stats

        n = layout.dim
        self.kf = KalmanFilter(dim_x=n, dim_z=6)
        self.kf.x = np.zeros((n, 1))
        self.kf.P = np.array(P0, dtype=float)
        if self.kf.P.shape != (n, n):
            raise ValueError(f"P0 must be ({n}, {n}), got {self.kf.P.shape}")
        self._before: tuple[int, np.ndarray, np.ndarray] | None = None  # last sample <= t
        self._pending: list[tuple[int, np.ndarray, np.ndarray]] = []
        self.lam_anchor = x0.lam
        self.n_updates = 0
        self.n_rejected = 0

    # propagation ------------------------------------------------------------------------
    def add_imu(self, t_ns: int, gyro: np.ndarray, accel: np.ndarray) -> None:
        """Queue one raw IMU sample (IMU clock); it is integrated by :meth:`propagate_to`."""
        sample = (int(t_ns), np.asarray(gyro, dtype=float), np.asarray(accel, dtype=float))
        last = self._pending[-1][0] if self._pending else (
            self._before[0] if self._before is not None else None
        )
        if last is not None and sample[0] <= last:
            raise ValueError(f"IMU stamp {sample[0]} ns does not follow {last} ns")
        if sample[0] <= self.x.t_ns:
            self._before = sample
        else:
            self._pending.append(sample)

    def propagate_to(self, t_ns: int) -> None:
        """Propagate nominal state and covariance to ``t_ns`` with the samples queued so far.

        The IMU signal is linear between samples; the start value is interpolated between the
        samples around the current state time, and past the last queued sample the last
        reading is held, so no sample after ``t_ns`` is ever needed.

        Raises:
            EstimatorFailure: when no IMU sample has arrived yet.
        """
        t_ns = int(t_ns)
        if t_ns <= self.x.t_ns:
            return
        use = [s for s in self._pending if s[0] <= t_ns]
        rest = self._pending[len(use):]
        b = self._before
        if b is None and not use:
            raise EstimatorFailure(f"no IMU sample before t={t_ns} ns to propagate with")
        t0 = self.x.t_ns
        if b is not None and b[0] == t0:
            g0, a0 = b[1], b[2]
        elif b is not None and use:
            s = (t0 - b[0]) / (use[0][0] - b[0])
            g0 = b[1] + s * (use[0][1] - b[1])
            a0 = b[2] + s * (use[0][2] - b[2])
        elif use:
            g0, a0 = use[0][1], use[0][2]
        else:
            g0, a0 = b[1], b[2]
        knots = [(t0, g0, a0)] + use
        last = use[-1] if use else b
        if knots[-1][0] < t_ns:
            knots.append((t_ns, last[1], last[2]))
        t = np.array([k[0] for k in knots], dtype=np.int64)
        gyro = np.array([k[1] for k in knots])
        accel = np.array([k[2] for k in knots])
        Phi, Qd = propagate_interval(self.x, t, gyro, accel, self.gravity_W, self.imu_noise)
        self._predict(Phi, Qd, (t_ns - t0) * 1e-9)
        self._before = last
        self._pending = rest

    def body_rate(self) -> np.ndarray:
        """``(3,)`` bias-corrected angular rate of the latest consumed sample, rad/s."""
        if self._before is None:
            return np.zeros(3)
        return self._before[1] - self.x.bg

    def _predict(self, Phi: np.ndarray, Qd: np.ndarray, dt: float) -> None:
        """``kf.predict`` with the IMU block's transition and the drift random walks."""
        L, n = self.layout, self.layout.dim
        F = np.eye(n)
        F[:15, :15] = Phi
        Q = np.zeros((n, n))
        Q[:15, :15] = Qd
        d = self.drift
        Q[L.LAM, L.LAM] = (d.scale_rel * self.x.lam) ** 2 * dt
        Q[L.TH_VW, L.TH_VW] = np.eye(3) * d.vw_rot**2 * dt
        Q[L.P_VW, L.P_VW] = np.eye(3) * d.vw_pos**2 * dt
        if L.calib:
            Q[L.P_IC, L.P_IC] = np.eye(3) * d.ic_pos**2 * dt
            Q[L.TH_IC, L.TH_IC] = np.eye(3) * d.ic_rot**2 * dt
            Q[L.TD, L.TD] = d.td**2 * dt
        if L.ground:
            Q[L.GH, L.GH] = d.ground_h**2 * dt
        self.kf.predict(F=F, Q=Q)
        self.kf.P = 0.5 * (self.kf.P + self.kf.P.T)

    # update -----------------------------------------------------------------------------
    def _linearise(
        self, p_V_C: np.ndarray, R_V_C: np.ndarray, sigma_pos_m: float, sigma_rot_rad: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """Residual, Jacobian, noise and squared Mahalanobis distance of one VO pose."""
        w = self.body_rate()
        r = pose_residual(self.x, w, p_V_C, R_V_C)
        H = pose_jacobian(self.x, self.layout, w)
        sp = sigma_pos_m * self.x.lam
        Rm = np.diag([sp * sp] * 3 + [sigma_rot_rad**2] * 3)
        S = H @ self.kf.P @ H.T + Rm
        try:
            d2 = float(r @ np.linalg.solve(S, r))
        except np.linalg.LinAlgError as exc:
            raise EstimatorFailure(f"singular innovation covariance: {exc}") from exc
        if not np.isfinite(d2):
            raise EstimatorFailure("numerical failure: NaN or inf in the filter state "
                                   "(innovation of a visual pose)")
        return r, H, Rm, d2

    def mahalanobis2(
        self, p_V_C: np.ndarray, R_V_C: np.ndarray, sigma_pos_m: float, sigma_rot_rad: float
    ) -> float:
        """Squared Mahalanobis distance of a VO pose from the prediction (no update)."""
        return self._linearise(p_V_C, R_V_C, sigma_pos_m, sigma_rot_rad)[3]

    def update_pose(
        self,
        p_V_C: np.ndarray,
        R_V_C: np.ndarray,
        sigma_pos_m: float,
        sigma_rot_rad: float,
        gate_chi2: float | None = None,
    ) -> tuple[bool, float]:
        """Fuse one VO pose (the state must have been propagated to the frame time).

        Args:
            p_V_C: ``(3,)`` camera position in V, VO units.
            R_V_C: ``(3, 3)`` camera orientation in V.
            sigma_pos_m: position noise in metres (scaled by ``lambda`` into VO units).
            sigma_rot_rad: rotation noise, rad.
            gate_chi2: reject the pose when its squared Mahalanobis distance exceeds this.

        Returns:
            ``(accepted, mahalanobis^2)``.
        """
        r, H, Rm, d2 = self._linearise(p_V_C, R_V_C, sigma_pos_m, sigma_rot_rad)
        if gate_chi2 is not None and d2 > gate_chi2:
            self.n_rejected += 1
            return False, d2
        self.kf.update(r.reshape(6, 1), R=Rm, H=H)
        self._inject(self.kf.x[:, 0])
        self.n_updates += 1
        return True, d2

    def update_cross_velocity(self, B_C: np.ndarray, sigma_mps: float) -> None:
        """Fuse the non-holonomic constraint: no velocity across the vehicle's forward axis.

        Args:
            B_C: ``(2, 3)`` constraint basis in the camera frame
                (:func:`~vio_bench.baselines.ekf_weiss.nonholonomic.cross_basis_in_camera`).
            sigma_mps: noise of each component, m/s.
        """
        r = -cross_velocity(self.x, B_C)
        H = cross_velocity_jacobian(self.x, self.layout, B_C)
        if not np.all(np.isfinite(r)):
            raise EstimatorFailure("numerical failure: NaN or inf in the filter state "
                                   "(velocity before the motion constraint)")
        self.kf.update(r.reshape(2, 1), R=np.eye(2) * sigma_mps**2, H=H)
        self._inject(self.kf.x[:, 0])

    def init_ground(self, distance: float, sigma_rel: float) -> None:
        """Start the ground-height state from a first ground distance (VO units).

        ``h = distance / lambda``; its error follows from the measurement's and the scale's
        (``dh = dd / lambda - h dlambda / lambda``), so ``h`` starts correlated with the
        scale, as a clone of this moment's scale would be.
        """
        L, x = self.layout, self.x
        if not L.ground:
            raise ValueError("the filter has no ground-height state")
        h = float(distance) / x.lam
        J = np.zeros(L.dim)
        J[L.LAM] = -h / x.lam
        P = self.kf.P
        P[L.GH, :] = 0.0
        P[:, L.GH] = 0.0
        row = J @ P
        P[L.GH.start, :] = row
        P[:, L.GH.start] = row
        P[L.GH.start, L.GH.start] = float(row @ J) + (sigma_rel * h) ** 2
        self.kf.P = 0.5 * (P + P.T)
        x.h = h

    def update_ground(self, fit: GroundFit, sigma_rel: float, gate_chi2: float) -> bool:
        """Fuse one ground distance ``d = lambda * h`` (VO units); False when gated out.

        Args:
            fit: the distance and the cluster it came from, measured along this filter's up
                direction (:func:`~vio_bench.baselines.ekf_weiss.ground.ground_distance`).
            sigma_rel: the distance's noise as a fraction of it.
            gate_chi2: largest squared Mahalanobis distance (1 dof) accepted.
        """
        x = self.x
        r = float(fit.distance) - x.lam * x.h
        H = ground_jacobian(x, self.layout, fit.centroid_C,
                            -self.gravity_W / np.linalg.norm(self.gravity_W))
        Rm = np.array([[(sigma_rel * float(fit.distance)) ** 2]])
        S = float((H @ self.kf.P @ H.T)[0, 0]) + Rm[0, 0]
        if not np.isfinite(r) or not S > 0:
            raise EstimatorFailure("numerical failure: NaN or inf in the filter state "
                                   "(ground height)")
        if r * r / S > gate_chi2:
            return False
        self.kf.update(np.array([[r]]), R=Rm, H=H)
        self._inject(self.kf.x[:, 0])
        return True

    def _inject(self, dx: np.ndarray) -> None:
        """Fold the error estimate into the nominal state, zero it, reset the covariance."""
        L, x = self.layout, self.x
        x.p_W = x.p_W + dx[L.P]
        x.v_W = x.v_W + dx[L.V]
        x.R_W_I = orthonormalize(x.R_W_I @ exp3(dx[L.TH]))
        x.bg = x.bg + dx[L.BG]
        x.ba = x.ba + dx[L.BA]
        x.lam = x.lam + float(dx[L.LAM][0])
        x.R_V_W = orthonormalize(x.R_V_W @ exp3(dx[L.TH_VW]))
        x.p_V_W = x.p_V_W + dx[L.P_VW]
        if L.calib:
            x.p_I_C = x.p_I_C + dx[L.P_IC]
            x.R_I_C = orthonormalize(x.R_I_C @ exp3(dx[L.TH_IC]))
            x.t_d = x.t_d + float(dx[L.TD][0])
        if L.ground:
            x.h = x.h + float(dx[L.GH][0])
        # reset Jacobian: the new error of a rotation block is Exp(-dtheta) applied to the old
        G = np.eye(L.dim)
        for b in L.rotation_blocks():
            G[b, b] = np.eye(3) - 0.5 * skew(dx[b])
        self.kf.P = G @ self.kf.P @ G.T
        self.kf.P = 0.5 * (self.kf.P + self.kf.P.T)
        self.kf.x = np.zeros((L.dim, 1))

    # visual frame -----------------------------------------------------------------------
    def set_scale(self, lam: float, sigma_rel: float) -> None:
        """Restart the scale: ``lambda = lam`` with prior sigma ``sigma_rel * lam``, uncorrelated.

        Raises:
            EstimatorFailure: for a non-positive or non-finite ``lam``.
        """
        if not (lam > 0 and np.isfinite(lam)):
            raise EstimatorFailure(f"cannot set the visual scale to {lam}")
        L = self.layout
        self.x.lam = float(lam)
        self.lam_anchor = float(lam)
        P = self.kf.P
        P[L.LAM, :] = 0.0
        P[:, L.LAM] = 0.0
        P[L.LAM, L.LAM] = (sigma_rel * lam) ** 2
        self.kf.P = P

    def add_drift(self, scale_rel: float, rot_rad: float, pos_m: float) -> None:
        """Widen the visual frame's states by one step of odometry drift.

        A monocular odometry changes its scale and frame when its map changes, i.e. at its
        keyframes; this adds that step's variance to ``lambda`` (``(scale_rel * lambda)^2``),
        ``R_V_W`` (``rot_rad^2`` per axis) and ``p_V_W`` (``pos_m^2`` per axis).
        """
        L, P = self.layout, self.kf.P
        P[L.LAM, L.LAM] += (scale_rel * self.x.lam) ** 2
        P[L.TH_VW, L.TH_VW] += np.eye(3) * rot_rad**2
        P[L.P_VW, L.P_VW] += np.eye(3) * pos_m**2
        self.kf.P = P

    def anchor_at_pose(
        self, p_V_C: np.ndarray, R_V_C: np.ndarray, sigma_pos_m: float, sigma_rot_rad: float
    ) -> None:
        """Re-define the visual frame so that this VO pose agrees exactly with the estimate.

        The frame's states ``(R_V_W, p_V_W)`` become a function of the current state and of the
        pose: with the measurement model ``z = h(x, V)`` linearised as
        ``H_x dx + H_V dV = n``, the new frame error is ``dV = H_V^-1 (n - H_x dx)``, and the
        covariance is mapped exactly through that (the frame becomes a *clone* of the current
        camera pose). Later poses of the same odometry frame then act as measurements of the
        motion since this one, so odometry drift before it no longer matters. The anchor
        constants ``(c_W, p_V_0)`` become the camera position and this VO position, so the
        frame's scale and rotation act on the motion from here. The pose itself is used up by
        this; it is not also fused as an update.
        """
        L, x = self.layout, self.x
        w = self.body_rate()
        # nominal frame from the camera pose predicted at the capture time, anchored there
        tau = -x.t_d
        wxp = np.cross(w, x.p_I_C)
        p_W_C = x.p_W + x.R_W_I @ x.p_I_C + tau * (x.v_W + x.R_W_I @ wxp)
        R_W_C = x.R_W_I @ x.R_I_C @ exp3(tau * (x.R_I_C.T @ w))
        x.R_V_W = orthonormalize(R_V_C @ R_W_C.T)
        x.c_W = p_W_C
        x.p_V_0 = np.array(p_V_C, dtype=float)
        x.p_V_W = np.zeros(3)
        # covariance: linearised at the new nominal frame
        H = pose_jacobian(x, L, w)
        v_idx = np.r_[L.TH_VW, L.P_VW]
        o_idx = np.setdiff1d(np.arange(L.dim), v_idx)
        H_V_inv = np.linalg.inv(H[:, v_idx])
        A = np.eye(L.dim)
        A[v_idx, :] = 0.0
        A[np.ix_(v_idx, o_idx)] = -H_V_inv @ H[:, o_idx]
        B = np.zeros((L.dim, 6))
        B[v_idx, :] = H_V_inv
        sp = sigma_pos_m * x.lam
        Rm = np.diag([sp * sp] * 3 + [sigma_rot_rad**2] * 3)
        P = A @ self.kf.P @ A.T + B @ Rm @ B.T
        self.kf.P = 0.5 * (P + P.T)

    # health -----------------------------------------------------------------------------
    def sigmas(self) -> np.ndarray:
        """``(dim,)`` standard deviations of the error state."""
        return np.sqrt(np.maximum(np.diag(self.kf.P), 0.0))

    def check_health(self) -> None:
        """Raise :class:`EstimatorFailure` on NaN, covariance blow-up or scale collapse."""
        L, x = self.layout, self.x
        if not (np.all(np.isfinite(x.as_vector())) and np.all(np.isfinite(self.kf.P))):
            raise EstimatorFailure("numerical failure: NaN or inf in the filter state")
        d = np.diag(self.kf.P)
        if np.any(d < -1e-9):
            raise EstimatorFailure("numerical failure: negative covariance diagonal")
        s = self.sigmas()
        lim = self.limits
        if s[L.P].max() > lim.max_pos_sigma:
            raise EstimatorFailure(f"covariance blow-up: position sigma {s[L.P].max():.3g} m")
        if s[L.V].max() > lim.max_vel_sigma:
            raise EstimatorFailure(f"covariance blow-up: velocity sigma {s[L.V].max():.3g} m/s")
        if s[L.TH].max() > lim.max_att_sigma:
            raise EstimatorFailure(f"covariance blow-up: attitude sigma {s[L.TH].max():.3g} rad")
        ratio = x.lam / self.lam_anchor
        if not (lim.min_scale_ratio < ratio < 1.0 / lim.min_scale_ratio):
            raise EstimatorFailure(
                f"scale collapse: lambda {x.lam:.4g} is {ratio:.3g} x its anchored value"
            )
