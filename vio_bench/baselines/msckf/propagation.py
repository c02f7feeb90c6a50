"""IMU propagation of the MSCKF's nominal IMU state and of its error-state transition.

Error convention (world frame): ``R_true = Exp(dtheta) R``, ``p_true = p + dp``,
``v_true = v + dv``, biases additive; the IMU error state is
``[dtheta, dp, dv, dbg, dba]`` (15). Between two samples the readings are interpolated
linearly (each step uses the value at its middle); after the last sample stamped at or before
the target time its reading is held, so propagating to a time ``t`` uses samples stamped up to
``t`` only.

With world-frame attitude errors the attitude row of the transition does not depend on the
attitude, and over an interval ``[t0, t1]`` the blocks that couple attitude into velocity and
position are exactly (to first order) ``-[v1 - v0 - g dt]x`` and
``-[p1 - p0 - v0 dt - g dt^2 / 2]x``. With First-Estimates Jacobians ``p0`` and ``v0`` are the
first estimates at ``t0`` (before any update there), which keeps yaw and global position in
the null space of the linearised system (Huang, Mourikis & Roumeliotis, 2010).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vio_bench.core import so3
from vio_bench.core.timeutil import NS_PER_S
from vio_bench.core.types import ImuNoise

TH, P, V, BG, BA = (slice(3 * i, 3 * i + 3) for i in range(5))
N_IMU = 15


@dataclass
class ImuState:
    """Nominal IMU state at ``t_ns``: ``R`` (``R_W_I``), ``p``, ``v`` in the world frame,
    gyro and accelerometer biases (rad/s, m/s^2)."""

    t_ns: int
    R: np.ndarray
    p: np.ndarray
    v: np.ndarray
    bg: np.ndarray
    ba: np.ndarray

    def copy(self) -> ImuState:
        return ImuState(self.t_ns, self.R.copy(), self.p.copy(), self.v.copy(),
                        self.bg.copy(), self.ba.copy())


@dataclass(frozen=True)
class NoiseDensities:
    """Continuous-time IMU noise (squared densities) used by the propagation."""

    gyro2: float
    accel2: float
    gyro_rw2: float
    accel_rw2: float

    @classmethod
    def from_imu_noise(cls, noise: ImuNoise, scale: float) -> NoiseDensities:
        s2 = scale * scale
        return cls(s2 * noise.gyro_noise_density**2, s2 * noise.accel_noise_density**2,
                   s2 * noise.gyro_random_walk**2, s2 * noise.accel_random_walk**2)


def _exp(w: np.ndarray) -> np.ndarray:
    """Rodrigues' formula for one rotation vector (the hot loop's cheap ``so3.exp``)."""
    x, y, z = float(w[0]), float(w[1]), float(w[2])
    t2 = x * x + y * y + z * z
    if t2 < 1e-10:
        a, b = 1.0 - t2 / 6.0, 0.5 - t2 / 24.0
    else:
        t = math.sqrt(t2)
        a, b = math.sin(t) / t, (1.0 - math.cos(t)) / t2
    return np.array([
        [1.0 - b * (y * y + z * z), b * x * y - a * z, b * x * z + a * y],
        [b * x * y + a * z, 1.0 - b * (x * x + z * z), b * y * z - a * x],
        [b * x * z - a * y, b * y * z + a * x, 1.0 - b * (x * x + y * y)],
    ])


def _hat(v: np.ndarray) -> np.ndarray:
    x, y, z = float(v[0]), float(v[1]), float(v[2])
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


_EYE3 = np.eye(3)
_EYE15 = np.eye(N_IMU)


def _step_noise(noise: NoiseDensities, dt: float) -> np.ndarray:
    """Discrete process noise of one sample interval ``dt`` (s)."""
    Qd = np.zeros((N_IMU, N_IMU))
    Qd[TH, TH] = _EYE3 * (noise.gyro2 * dt)
    Qd[V, V] = _EYE3 * (noise.accel2 * dt)
    Qd[P, V] = Qd[V, P] = _EYE3 * (noise.accel2 * dt * dt / 2)
    Qd[P, P] = _EYE3 * (noise.accel2 * dt**3 / 3)
    Qd[BG, BG] = _EYE3 * (noise.gyro_rw2 * dt)
    Qd[BA, BA] = _EYE3 * (noise.accel_rw2 * dt)
    return Qd


def propagate(
    x: ImuState,
    samples: list[tuple[int, np.ndarray, np.ndarray]],
    t_end_ns: int,
    g_W: np.ndarray,
    noise: NoiseDensities,
    fej_start: tuple[np.ndarray, np.ndarray] | None,
) -> tuple[ImuState, np.ndarray, np.ndarray, np.ndarray]:
    """Propagate ``x`` to ``t_end_ns`` with the held samples.

    Args:
        x: the state at ``x.t_ns`` (not modified).
        samples: ``(t_ns, gyro, accel)`` in time order; the first one holds from ``x.t_ns``
            (it is stamped at or before it), the others from their stamps.
        t_end_ns: the target time, ``>= x.t_ns``.
        g_W: gravity in the world frame, m/s^2.
        noise: IMU noise densities.
        fej_start: ``(p0, v0)`` first estimates at ``x.t_ns`` for the attitude coupling
            blocks, or ``None`` to use ``x``'s own values.

    Returns:
        ``(state, Phi, Q, omega)``: the state at ``t_end_ns``, the 15x15 transition and
        process noise of the interval, and the bias-corrected angular rate at the end (IMU
        frame, rad/s).
    """
    R, p, v = x.R.copy(), x.p.copy(), x.v.copy()
    bg, ba = x.bg, x.ba
    Phi = _EYE15.copy()
    Q = np.zeros((N_IMU, N_IMU))
    omega = np.zeros(3)
    noise_by_dt: dict[int, np.ndarray] = {}
    F = _EYE15.copy()
    t = x.t_ns
    for j, (t_s, gyro, accel) in enumerate(samples):
        following = samples[j + 1] if j + 1 < len(samples) else None
        if following is not None and following[0] > t_end_ns:
            following = None  # not used: the result depends on samples up to t_end only
        t_next = t_end_ns if following is None else following[0]
        omega = gyro - bg
        if t_next <= t:
            continue
        step_ns = t_next - t
        dt = step_ns / NS_PER_S
        if following is None:
            w, a = gyro, accel  # held until the next sample arrives
        else:
            # the samples' linear interpolation at the middle of the step
            s = ((t + t_next) / 2 - t_s) / (following[0] - t_s)
            w = gyro + s * (following[1] - gyro)
            a = accel + s * (following[2] - accel)
        w = w - bg
        acc = a - ba
        dR = _exp(w * dt)
        R_next = R @ dR
        Ra = (0.5 * (R + R_next)) @ acc
        # one step's transition, applied to the accumulated one (F's other blocks stay
        # identity and zero)
        Rdt = R * dt
        F[TH, BG] = -Rdt
        F[V, TH] = -_hat(Ra) * dt
        F[V, BA] = -Rdt
        F[P, V] = _EYE3 * dt
        F[P, TH] = F[V, TH] * (0.5 * dt)
        F[P, BA] = Rdt * (-0.5 * dt)
        # the gyro bias also turns the acceleration within the step (the mid-step rotation)
        F[V, BG] = R_next @ _hat(acc) * (0.5 * dt * dt)
        F[P, BG] = F[V, BG] * (0.5 * dt)
        Phi = F @ Phi
        Qd = noise_by_dt.get(step_ns)
        if Qd is None:
            Qd = noise_by_dt[step_ns] = _step_noise(noise, dt)
        Q = F @ Q @ F.T + Qd
        acc_W = g_W + Ra
        p = p + v * dt + (0.5 * dt * dt) * acc_W
        v = v + acc_W * dt
        R = R_next
        t = t_next
    if t_end_ns != x.t_ns:
        R = so3.project_to_so3(R)
    out = ImuState(int(t_end_ns), R, p, v, bg.copy(), ba.copy())
    T = (t_end_ns - x.t_ns) / NS_PER_S
    p0, v0 = fej_start if fej_start is not None else (x.p, x.v)
    Phi[V, TH] = -_hat(v - v0 - g_W * T)
    Phi[P, TH] = -_hat(p - p0 - v0 * T - 0.5 * g_W * T * T)
    return out, Phi, Q, omega
