"""Smooth (C^4) trajectories: quintic B-splines of position and yaw/pitch/roll, with analytic
velocity, acceleration, angular rate and angular acceleration.

Convention: the spline describes a "flight" frame F (x forward, y left, z up) by ZYX Euler
angles ``R_W_F = Rz(yaw) Ry(pitch) Rx(roll)``; the IMU/body frame is ``R_W_I = R_W_F R_F_I``
with a constant ``R_F_I``, and ``p`` is the position of I's origin in W. Positive pitch tips
the x axis down. With ``heading_yaw`` the yaw is the heading of the horizontal velocity plus
the yaw spline (a car looks where it goes).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import BSpline

from vio_bench.core import se3
from vio_bench.core.timeutil import ns_to_sec
from vio_bench.core.trajectory import Trajectory

DEGREE = 5


def uniform_bspline(ctrl: np.ndarray, knot_dt: float, degree: int = DEGREE) -> BSpline:
    """B-spline with uniform knots spaced ``knot_dt`` whose valid domain starts at 0.

    Args:
        ctrl: ``(n, d)`` control points.

    Returns:
        a spline valid on ``[0, (n - degree) * knot_dt]``.
    """
    ctrl = np.asarray(ctrl, dtype=float)
    n = ctrl.shape[0]
    knots = (np.arange(n + degree + 1) - degree) * float(knot_dt)
    return BSpline(knots, ctrl, degree, extrapolate=False)


def domain_end(spl: BSpline) -> float:
    """Last time at which ``spl`` is valid."""
    return float(spl.t[len(spl.t) - spl.k - 1])


@dataclass(frozen=True, eq=False)
class Kinematics:
    """Exact motion of the IMU frame at a set of times.

    Attributes:
        t_s: ``(N,)`` seconds.
        p_W, v_W, a_W: ``(N, 3)`` position, velocity, acceleration of I's origin in W.
        R_W_I: ``(N, 3, 3)`` orientation.
        omega_I: ``(N, 3)`` angular rate of I relative to W, in I, rad/s.
        omega_dot_I: ``(N, 3)`` its time derivative (also in I), rad/s^2.
    """

    t_s: np.ndarray
    p_W: np.ndarray
    v_W: np.ndarray
    a_W: np.ndarray
    R_W_I: np.ndarray
    omega_I: np.ndarray
    omega_dot_I: np.ndarray


def euler_zyx(angles: np.ndarray) -> np.ndarray:
    """``Rz(yaw) Ry(pitch) Rx(roll)`` for ``(N, 3)`` angles ordered (yaw, pitch, roll)."""
    y, p, r = angles[:, 0], angles[:, 1], angles[:, 2]
    cy, sy, cp, sp, cr, sr = np.cos(y), np.sin(y), np.cos(p), np.sin(p), np.cos(r), np.sin(r)
    R = np.empty((angles.shape[0], 3, 3))
    R[:, 0, 0] = cy * cp
    R[:, 0, 1] = cy * sp * sr - sy * cr
    R[:, 0, 2] = cy * sp * cr + sy * sr
    R[:, 1, 0] = sy * cp
    R[:, 1, 1] = sy * sp * sr + cy * cr
    R[:, 1, 2] = sy * sp * cr - cy * sr
    R[:, 2, 0] = -sp
    R[:, 2, 1] = cp * sr
    R[:, 2, 2] = cp * cr
    return R


def euler_rates(ang: np.ndarray, d1: np.ndarray, d2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Body angular rate and its derivative from ZYX angles and their derivatives.

    Args:
        ang, d1, d2: ``(N, 3)`` (yaw, pitch, roll), first and second time derivatives.

    Returns:
        ``(omega_F, omega_dot_F)``, each ``(N, 3)``, in the rotated frame F.
    """
    p, r = ang[:, 1], ang[:, 2]
    yd, pd, rd = d1[:, 0], d1[:, 1], d1[:, 2]
    ydd, pdd, rdd = d2[:, 0], d2[:, 1], d2[:, 2]
    cp, sp, cr, sr = np.cos(p), np.sin(p), np.cos(r), np.sin(r)
    w = np.stack([rd - yd * sp, pd * cr + yd * cp * sr, -pd * sr + yd * cp * cr], axis=1)
    wd = np.stack(
        [
            rdd - ydd * sp - yd * pd * cp,
            pdd * cr - pd * rd * sr + ydd * cp * sr - yd * pd * sp * sr + yd * rd * cp * cr,
            -pdd * sr - pd * rd * cr + ydd * cp * cr - yd * pd * sp * cr - yd * rd * cp * sr,
        ],
        axis=1,
    )
    return w, wd


class _Poses:
    """Poses from a trajectory's ``kinematics``; times checked against its span."""

    t_end_s: float

    def kinematics(self, t_s: np.ndarray) -> Kinematics:
        raise NotImplementedError

    def _inside(self, t_s: np.ndarray) -> np.ndarray:
        """``t_s`` as ``(N,)`` floats in ``[0, t_end_s]``; ValueError beyond rounding."""
        t = np.asarray(t_s, dtype=float).reshape(-1)
        if t.size and (t.min() < 0 or t.max() > self.t_end_s + 1e-9):
            raise ValueError(f"times outside the trajectory's span [0, {self.t_end_s}] s")
        return np.clip(t, 0.0, self.t_end_s)

    def poses(self, t_ns: np.ndarray) -> Trajectory:
        """``T_W_I`` at stamps ``t_ns`` (int64 ns, seconds measured from 0)."""
        k = self.kinematics(ns_to_sec(t_ns))
        return Trajectory.from_matrices(np.asarray(t_ns), se3.make(k.R_W_I, k.p_W))

    def camera_poses(self, t_ns: np.ndarray, T_I_C: np.ndarray) -> np.ndarray:
        """``(N, 4, 4)`` camera poses ``T_W_C = T_W_I T_I_C`` at stamps ``t_ns``."""
        k = self.kinematics(ns_to_sec(t_ns))
        return se3.make(k.R_W_I, k.p_W) @ np.asarray(T_I_C, dtype=float)


@dataclass(frozen=True, eq=False)
class SplineTrajectory(_Poses):
    """A C^4 trajectory of the IMU frame (see module docstring).

    Attributes:
        position: spline of ``p_W`` (3 components).
        angles: spline of (yaw, pitch, roll) of F, rad.
        R_F_I: ``(3, 3)`` constant body rotation in F.
        heading_yaw: yaw = heading of the horizontal velocity + ``angles``' yaw.
    """

    position: BSpline
    angles: BSpline
    R_F_I: np.ndarray
    heading_yaw: bool = False

    @property
    def t_end_s(self) -> float:
        return min(domain_end(self.position), domain_end(self.angles))

    def kinematics(self, t_s: np.ndarray) -> Kinematics:
        """Exact kinematics at ``t_s`` (``(N,)`` seconds inside ``[0, t_end_s]``)."""
        t = self._inside(t_s)
        p = self.position(t)
        v = self.position(t, 1)
        a = self.position(t, 2)
        ang = self.angles(t)
        d1 = self.angles(t, 1)
        d2 = self.angles(t, 2)
        if self.heading_yaw:
            j = self.position(t, 3)
            vx, vy, ax, ay, jx, jy = v[:, 0], v[:, 1], a[:, 0], a[:, 1], j[:, 0], j[:, 1]
            D = vx * vx + vy * vy
            N = vx * ay - vy * ax
            dN = vx * jy - vy * jx
            dD = 2.0 * (vx * ax + vy * ay)
            ang = ang.copy()
            d1 = d1.copy()
            d2 = d2.copy()
            ang[:, 0] += np.arctan2(vy, vx)
            d1[:, 0] += N / D
            d2[:, 0] += (dN * D - N * dD) / (D * D)
        R_W_F = euler_zyx(ang)
        w_F, wd_F = euler_rates(ang, d1, d2)
        return Kinematics(
            t_s=t,
            p_W=p,
            v_W=v,
            a_W=a,
            R_W_I=R_W_F @ self.R_F_I,
            omega_I=w_F @ self.R_F_I,  # R_F_I^T w_F, row-wise
            omega_dot_I=wd_F @ self.R_F_I,
        )


@dataclass(frozen=True, eq=False)
class WarpedTrajectory(_Poses):
    """``base`` on a slower clock: at time ``t`` it is where ``base`` is at ``τ(t)``.

    ``τ(0) = 0`` and ``dτ/dt = rate(t)`` in ``[0, 1]``: 1 runs as ``base``, 0 stands still.
    The path and the orientation along it are ``base``'s (a car stopped at a light still looks
    along the street); speeds and angular rates scale by the rate, and the chain rule gives the
    accelerations: ``a = a_base rate² + v_base rate'``, ``ω̇ = ω̇_base rate² + ω_base rate'``.

    Attributes:
        base: the trajectory on its own clock.
        rate: 1-D spline of ``dτ/dt``, valid on ``[0, t_end_s]``, with values in ``[0, 1]``
            (so that ``τ`` never leaves ``base``'s span).
    """

    base: SplineTrajectory
    rate: BSpline

    @property
    def t_end_s(self) -> float:
        return min(domain_end(self.rate), self.base.t_end_s)

    @functools.cached_property
    def _integral(self) -> BSpline:
        return self.rate.antiderivative()

    def tau(self, t_s: np.ndarray) -> np.ndarray:
        """``τ(t)``: ``base``'s time at ``t_s``."""
        return self._integral(np.asarray(t_s, dtype=float)) - self._integral(0.0)

    def kinematics(self, t_s: np.ndarray) -> Kinematics:
        """Exact kinematics at ``t_s`` (``(N,)`` seconds inside ``[0, t_end_s]``)."""
        t = self._inside(t_s)
        r = self.rate(t)[:, None]
        rd = self.rate(t, 1)[:, None]
        k = self.base.kinematics(np.clip(self.tau(t), 0.0, self.base.t_end_s))
        return Kinematics(
            t_s=t,
            p_W=k.p_W,
            v_W=k.v_W * r,
            a_W=k.a_W * r * r + k.v_W * rd,
            R_W_I=k.R_W_I,
            omega_I=k.omega_I * r,
            omega_dot_I=k.omega_dot_I * r * r + k.omega_I * rd,
        )
