"""The MSCKF's state, covariance and operations: propagation, cloning, update, marginalisation.

Error-state layout (columns of the covariance)::

    [ IMU: dtheta dp dv dbg dba (15) | extrinsic dphi dp_I_C (6), time offset dtd (1) | clones ]
                                       ^ msckf-calib only                              6 each

Clone ``k`` holds the IMU pose ``[dtheta, dp]`` at its image time; the window is ordered from
the oldest clone. The time offset ``td`` (s) is the camera clock minus the IMU clock, beyond
the nominal calibration: an image stamped ``t`` (IMU clock, nominal) was taken at ``t - td``.
Attitude errors are world-frame (``R_true = Exp(dtheta) R``); see
:mod:`~vio_bench.baselines.msckf.propagation`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from vio_bench.baselines.msckf.propagation import (
    BA,
    BG,
    N_IMU,
    TH,
    ImuState,
    NoiseDensities,
    V,
    propagate,
)
from vio_bench.baselines.msckf.propagation import P as POS
from vio_bench.core import so3
from vio_bench.core.errors import EstimatorFailure
from vio_bench.core.timeutil import sec_to_ns


@dataclass
class Clone:
    """One IMU pose in the window: current estimate and first estimate (at cloning)."""

    clone_id: int
    t_ns: int
    R: np.ndarray
    p: np.ndarray
    R_fej: np.ndarray
    p_fej: np.ndarray


@dataclass
class Extrinsic:
    """Camera-IMU calibration estimate: ``R_I_C``, ``p_I_C`` and the time offset ``td`` (s)."""

    R_I_C: np.ndarray
    p_I_C: np.ndarray
    td: float = 0.0


@dataclass
class UpdateStats:
    """Counts over the run."""

    n_updates: int = 0
    n_features_used: int = 0
    n_features_rejected_chi2: int = 0
    n_features_rejected_geometry: int = 0
    n_zupt: int = 0


class MsckfFilter:
    """State and covariance of the MSCKF.

    Args:
        x: initial IMU state.
        P_imu: ``(15, 15)`` initial IMU covariance.
        extrinsic: the nominal calibration (the start of the estimate).
        P_calib: ``(7, 7)`` initial calibration covariance when it is estimated (``None``:
            the calibration is fixed); the initial cross-covariance with the IMU block is
            ``P_cross`` (``(15, 7)``).
        noise: IMU noise densities.
        g_W: gravity, m/s^2.
        fej: use First-Estimates Jacobians.
    """

    def __init__(
        self,
        x: ImuState,
        P_imu: np.ndarray,
        extrinsic: Extrinsic,
        noise: NoiseDensities,
        g_W: np.ndarray,
        *,
        fej: bool = True,
        P_calib: np.ndarray | None = None,
        P_cross: np.ndarray | None = None,
    ) -> None:
        self.x = x
        self.calib = extrinsic
        self.estimate_calib = P_calib is not None
        self.n_base = N_IMU + (7 if self.estimate_calib else 0)
        self.P = np.zeros((self.n_base, self.n_base))
        self.P[:N_IMU, :N_IMU] = P_imu
        if P_calib is not None:
            self.P[N_IMU:, N_IMU:] = P_calib
            if P_cross is not None:
                self.P[:N_IMU, N_IMU:] = P_cross
                self.P[N_IMU:, :N_IMU] = P_cross.T
        self.noise = noise
        self.g_W = np.asarray(g_W, dtype=float)
        self.fej = fej
        self.clones: list[Clone] = []
        self._next_clone = 0
        self.samples: list[tuple[int, np.ndarray, np.ndarray]] = []
        # first estimates of the IMU position and velocity at x.t_ns
        self.fej_pv = (x.p.copy(), x.v.copy())
        self.omega = np.zeros(3)
        self.stats = UpdateStats()

    # layout -----------------------------------------------------------------------------
    @property
    def dim(self) -> int:
        return self.n_base + 6 * len(self.clones)

    def clone_slice(self, k: int) -> slice:
        """Covariance columns of the window's ``k``-th clone (0 = oldest)."""
        s = self.n_base + 6 * k
        return slice(s, s + 6)

    # IMU --------------------------------------------------------------------------------
    def add_imu(self, t_ns: int, gyro: np.ndarray, accel: np.ndarray) -> None:
        """Queue one sample (it holds until the next one)."""
        self.samples.append((int(t_ns), np.asarray(gyro, float), np.asarray(accel, float)))

    def _held_samples(self) -> list[tuple[int, np.ndarray, np.ndarray]]:
        """The queued samples from the one holding at ``x.t_ns`` on."""
        s = self.samples
        i = 0
        while i + 1 < len(s) and s[i + 1][0] <= self.x.t_ns:
            i += 1
        return s[i:]

    def predict(self, t_ns: int) -> tuple[ImuState, np.ndarray]:
        """The IMU state at ``t_ns`` and the covariance of ``[IMU, extrinsic]`` there (15 or
        21 rows: the time offset and the clones left out), without changing the filter."""
        n = N_IMU + (6 if self.estimate_calib else 0)
        P = self.P[:n, :n].copy()
        if int(t_ns) == self.x.t_ns:
            return self.x, P
        x, Phi, Q, _ = propagate(self.x, self._held_samples(), int(t_ns), self.g_W,
                                 self.noise, self.fej_pv if self.fej else None)
        P[:N_IMU, :N_IMU] = Phi @ P[:N_IMU, :N_IMU] @ Phi.T + Q
        P[:N_IMU, N_IMU:] = Phi @ P[:N_IMU, N_IMU:]
        P[N_IMU:, :N_IMU] = P[:N_IMU, N_IMU:].T
        return x, P

    def propagate_to(self, t_ns: int) -> None:
        """Propagate the state and covariance to ``t_ns`` (``>= x.t_ns``)."""
        t_ns = int(t_ns)
        if t_ns < self.x.t_ns:
            raise ValueError(f"cannot propagate back from {self.x.t_ns} to {t_ns} ns")
        if not self.samples:
            raise EstimatorFailure(f"no IMU sample before t={t_ns} ns")
        held = self._held_samples()
        x, Phi, Q, omega = propagate(self.x, held, t_ns, self.g_W, self.noise,
                                     self.fej_pv if self.fej else None)
        n = N_IMU
        P = self.P
        P[:n, :n] = Phi @ P[:n, :n] @ Phi.T + Q
        if P.shape[0] > n:
            P[:n, n:] = Phi @ P[:n, n:]
            P[n:, :n] = P[:n, n:].T
        self.x = x
        self.omega = omega
        self.fej_pv = (x.p.copy(), x.v.copy())
        # drop samples that no longer hold at or after the new time
        keep = len(self.samples) - len(held)
        i = 0
        while i + 1 < len(held) and held[i + 1][0] <= t_ns:
            i += 1
        del self.samples[: keep + i]

    # window -----------------------------------------------------------------------------
    def clone(self, back_s: float = 0.0) -> Clone:
        """Append the IMU pose to the window (stochastic cloning): the current one, or, with
        ``back_s`` > 0, the one ``back_s`` seconds before, extrapolated with the current
        rates (the start frame of a run whose images are taken before their stamps)."""
        n, D = N_IMU, self.dim
        x = self.x
        omega = self.omega
        R, pos = x.R, x.p
        if back_s > 0.0:
            _, gyro, accel = self._held_samples()[0]
            omega = gyro - x.bg
            a_W = x.R @ (accel - x.ba) + self.g_W
            R = so3.exp(-back_s * (x.R @ omega)) @ x.R
            pos = x.p - back_s * x.v + 0.5 * back_s**2 * a_W
        J = np.zeros((6, D))
        J[0:3, TH] = np.eye(3)
        J[3:6, POS] = np.eye(3)
        if self.estimate_calib:
            # the image was taken at t - td: d(pose)/d(td) = -(rate of the pose)
            J[0:3, n + 6] = -(x.R @ omega)
            J[3:6, n + 6] = -x.v
        P = self.P
        PJ = P @ J.T
        new = np.zeros((D + 6, D + 6))
        new[:D, :D] = P
        new[:D, D:] = PJ
        new[D:, :D] = PJ.T
        new[D:, D:] = J @ PJ
        self.P = new
        t_ns = x.t_ns - int(sec_to_ns(back_s))
        c = Clone(self._next_clone, t_ns, R.copy(), pos.copy(), R.copy(), pos.copy())
        self._next_clone += 1
        self.clones.append(c)
        return c

    def marginalise_oldest(self) -> Clone:
        """Remove the oldest clone from the window and the covariance."""
        keep = np.r_[0:self.n_base, self.n_base + 6:self.dim]
        self.P = self.P[np.ix_(keep, keep)]
        return self.clones.pop(0)

    # update -----------------------------------------------------------------------------
    def mahalanobis2(self, H: np.ndarray, r: np.ndarray, cols: np.ndarray,
                     sigma2: float) -> float:
        """``r^T (H P H^T + sigma2 I)^-1 r`` for ``H`` over the covariance columns ``cols``."""
        Pc = self.P[np.ix_(cols, cols)]
        S = H @ Pc @ H.T
        S[np.diag_indices_from(S)] += sigma2
        try:
            c = scipy.linalg.cho_factor(S, lower=True, check_finite=False)
        except np.linalg.LinAlgError:
            return float("inf")
        return float(r @ scipy.linalg.cho_solve(c, r, check_finite=False))

    def update(self, H: np.ndarray, r: np.ndarray, sigma2: float) -> None:
        """EKF update with ``r = H dx + n``, ``n ~ N(0, sigma2 I)``; ``H`` spans all columns.

        Rows beyond the state dimension are first compressed by a QR decomposition.

        Raises:
            EstimatorFailure: the innovation covariance or the updated covariance is not
                positive definite.
        """
        # the columns H touches (feature rows leave the IMU block out): the QR and the
        # innovation need only those
        nz = np.flatnonzero(np.any(H != 0.0, axis=0))
        Hn = H[:, nz]
        if Hn.shape[0] > Hn.shape[1]:
            Q1, Hn = np.linalg.qr(Hn, mode="reduced")
            r = Q1.T @ r
        P = self.P
        PHt = P[:, nz] @ Hn.T
        S = Hn @ PHt[nz]
        S[np.diag_indices_from(S)] += sigma2
        try:
            c = scipy.linalg.cho_factor(S, lower=True, check_finite=False)
        except np.linalg.LinAlgError as exc:
            raise EstimatorFailure(
                f"t={self.x.t_ns} ns: innovation covariance is not positive definite ({exc})"
            ) from None
        K = scipy.linalg.cho_solve(c, PHt.T, check_finite=False).T
        dx = K @ r
        P = P - K @ PHt.T
        self.P = 0.5 * (P + P.T)
        if np.any(np.diag(self.P) <= 0.0) or not np.all(np.isfinite(self.P)):
            raise EstimatorFailure(
                f"t={self.x.t_ns} ns: the covariance stopped being positive definite")
        self._apply(dx)
        self.stats.n_updates += 1

    def _apply(self, dx: np.ndarray) -> None:
        x = self.x
        x.R = so3.exp(dx[TH]) @ x.R
        x.p = x.p + dx[POS]
        x.v = x.v + dx[V]
        x.bg = x.bg + dx[BG]
        x.ba = x.ba + dx[BA]
        n = N_IMU
        if self.estimate_calib:
            c = self.calib
            c.R_I_C = so3.exp(dx[n:n + 3]) @ c.R_I_C
            c.p_I_C = c.p_I_C + dx[n + 3:n + 6]
            c.td = c.td + float(dx[n + 6])
        if self.clones:
            d = dx[self.n_base:].reshape(-1, 6)
            dR = so3.exp(d[:, :3])
            for k, cl in enumerate(self.clones):
                cl.R = dR[k] @ cl.R
                cl.p = cl.p + d[k, 3:]

    def update_zero_velocity(self, sigma_mps: float, gate_chi2: float) -> bool:
        """Fuse ``v = 0`` with noise ``sigma_mps`` unless its Mahalanobis distance exceeds
        ``gate_chi2``; True when fused."""
        H = np.zeros((3, self.dim))
        H[:, V] = np.eye(3)
        r = -self.x.v
        if self.mahalanobis2(H[:, V], r, np.arange(V.start, V.stop), sigma_mps**2) > gate_chi2:
            return False
        self.update(H, r, sigma_mps**2)
        self.stats.n_zupt += 1
        return True

    # analysis ---------------------------------------------------------------------------
    def unobservable_basis(self) -> np.ndarray:
        """``(dim, 4)``: the directions the system cannot observe, at the first estimates.

        Columns 0-2: a global translation; column 3: a rotation about gravity (yaw) through
        the world origin. With FEJ every measurement Jacobian of the run has them in its null
        space. (For a feature at ``p_f`` the matching feature components are ``I`` and
        ``-[p_f]x g/|g|``.)
        """
        N = np.zeros((self.dim, 4))
        g = self.g_W / np.linalg.norm(self.g_W)
        p0, v0 = self.fej_pv
        N[POS, 0:3] = np.eye(3)
        N[TH, 3] = g
        N[POS, 3] = -np.cross(p0, g)
        N[V, 3] = -np.cross(v0, g)
        for k, cl in enumerate(self.clones):
            s = self.clone_slice(k)
            N[s.start + 3:s.stop, 0:3] = np.eye(3)
            N[s.start:s.start + 3, 3] = g
            N[s.start + 3:s.stop, 3] = -np.cross(cl.p_fej, g)
        return N
