"""Closed-form smooth motion with its exact IMU signal, for checking integrators and estimators.

Positions and ZYX Euler angles are sums of sinusoids, so pose, velocity, acceleration and body
rate are all analytic. :func:`analytic_sequence` wraps one into a :class:`Sequence` with blank
(all-zero) frames: enough for IMU-driven estimators and contract checks, not for vision.

Convention: ``R_W_I = Rz(yaw) @ Ry(pitch) @ Rx(roll)``; the IMU measures the body rate and the
specific force ``R_W_I.T @ (a_W - gravity_W)`` in I.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vio_bench.core import so3
from vio_bench.core.timeutil import NS_PER_S, ns_to_sec
from vio_bench.core.trajectory import Trajectory
from vio_bench.core.types import (
    GRAVITY_W,
    Calibration,
    CameraStream,
    GroundTruth,
    ImuSeries,
    PinholeCamera,
    Sequence,
)


@dataclass(frozen=True, eq=False)
class SinusoidMotion:
    """Each of the 6 coordinates is ``offset + sum_j amp[j] * sin(freq[j] * t + phase[j])``.

    Attributes:
        offset: ``(6,)`` ``(x, y, z [m], roll, pitch, yaw [rad])``.
        amp: ``(6, J)`` amplitudes (m or rad).
        freq: ``(6, J)`` angular frequencies, rad/s.
        phase: ``(6, J)`` phases, rad.
    """

    offset: np.ndarray
    amp: np.ndarray
    freq: np.ndarray
    phase: np.ndarray

    @classmethod
    def default(cls) -> SinusoidMotion:
        """A MAV-like motion in a room: about 1 m sway, 2-4 m/s^2, tens of degrees of rotation."""
        amp = np.array([[1.2, 0.3], [0.9, 0.25], [0.4, 0.1], [0.25, 0.05], [0.2, 0.06], [0.8, 0.2]])
        freq = (
            2
            * np.pi
            * np.array(
                [[0.21, 0.53], [0.17, 0.61], [0.29, 0.77], [0.31, 0.9], [0.23, 0.83], [0.13, 0.47]]
            )
        )
        phase = np.array([[0.1, 1.0], [1.3, 0.2], [0.7, 2.1], [0.4, 1.7], [2.2, 0.5], [0.0, 0.9]])
        offset = np.array([0.5, -0.3, 1.5, 0.0, 0.0, 0.3])
        return cls(offset, amp, freq, phase)

    @classmethod
    def random(cls, seed: int, n_terms: int = 2) -> SinusoidMotion:
        """A seeded motion of the same scale as :meth:`default`."""
        rng = np.random.default_rng(seed)
        scale = np.array([1.0, 1.0, 0.3, 0.2, 0.2, 0.6])[:, None]
        amp = scale * rng.uniform(0.3, 1.0, (6, n_terms)) / np.arange(1, n_terms + 1)
        freq = 2 * np.pi * rng.uniform(0.1, 0.8, (6, n_terms))
        phase = rng.uniform(0, 2 * np.pi, (6, n_terms))
        offset = np.concatenate([rng.uniform(-1, 1, 3), np.zeros(3)])
        return cls(offset, amp, freq, phase)

    def _coords(self, t_s: np.ndarray, order: int) -> np.ndarray:
        """``order``-th time derivative of the 6 coordinates, ``(N, 6)``."""
        t = np.asarray(t_s, dtype=np.float64).reshape(-1, 1, 1)
        arg = self.freq * t + self.phase
        # d^k/dt^k sin(x) = sin(x + k pi / 2)
        terms = self.amp * self.freq**order * np.sin(arg + order * np.pi / 2)
        out = terms.sum(axis=-1)
        if order == 0:
            out = out + self.offset
        return out

    def position(self, t_s: np.ndarray) -> np.ndarray:
        """``(N, 3)`` position of I in W, m."""
        return self._coords(t_s, 0)[:, :3]

    def velocity(self, t_s: np.ndarray) -> np.ndarray:
        """``(N, 3)`` velocity in W, m/s."""
        return self._coords(t_s, 1)[:, :3]

    def acceleration(self, t_s: np.ndarray) -> np.ndarray:
        """``(N, 3)`` acceleration in W, m/s^2."""
        return self._coords(t_s, 2)[:, :3]

    def rotation(self, t_s: np.ndarray) -> np.ndarray:
        """``(N, 3, 3)`` orientation ``R_W_I``."""
        roll, pitch, yaw = self._coords(t_s, 0)[:, 3:].T
        return _rz(yaw) @ _ry(pitch) @ _rx(roll)

    def body_rate(self, t_s: np.ndarray) -> np.ndarray:
        """``(N, 3)`` angular rate of I in I, rad/s (what a gyro measures)."""
        roll, pitch, _ = self._coords(t_s, 0)[:, 3:].T
        droll, dpitch, dyaw = self._coords(t_s, 1)[:, 3:].T
        # R^T dR/dt = (Ry Rx)^T hat(e_z) yaw' (Ry Rx) + Rx^T hat(e_y) pitch' Rx + hat(e_x) roll'
        RyRx = _ry(pitch) @ _rx(roll)
        Rx = _rx(roll)
        ez = np.einsum("nji,j->ni", RyRx, np.array([0.0, 0.0, 1.0]))
        ey = np.einsum("nji,j->ni", Rx, np.array([0.0, 1.0, 0.0]))
        ex = np.broadcast_to(np.array([1.0, 0.0, 0.0]), ez.shape)
        return dyaw[:, None] * ez + dpitch[:, None] * ey + droll[:, None] * ex

    def specific_force(self, t_s: np.ndarray, gravity_W: np.ndarray = GRAVITY_W) -> np.ndarray:
        """``(N, 3)`` specific force in I, m/s^2 (what an accelerometer measures)."""
        R = self.rotation(t_s)
        f_W = self.acceleration(t_s) - np.asarray(gravity_W, dtype=np.float64)
        return np.einsum("nji,nj->ni", R, f_W)

    def trajectory(self, t_ns: np.ndarray, t_origin_ns: int = 0) -> Trajectory:
        """Poses ``T_W_I`` at ``t_ns``; motion time is ``(t_ns - t_origin_ns)`` in seconds."""
        t_s = ns_to_sec(np.asarray(t_ns, dtype=np.int64) - np.int64(t_origin_ns))
        return Trajectory(t_ns, self.position(t_s), so3.matrix_to_quat(self.rotation(t_s)))


def _rx(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    R = np.zeros(np.shape(a) + (3, 3))
    R[..., 0, 0] = 1.0
    R[..., 1, 1], R[..., 1, 2], R[..., 2, 1], R[..., 2, 2] = c, -s, s, c
    return R


def _ry(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    R = np.zeros(np.shape(a) + (3, 3))
    R[..., 1, 1] = 1.0
    R[..., 0, 0], R[..., 0, 2], R[..., 2, 0], R[..., 2, 2] = c, s, -s, c
    return R


def _rz(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    R = np.zeros(np.shape(a) + (3, 3))
    R[..., 2, 2] = 1.0
    R[..., 0, 0], R[..., 0, 1], R[..., 1, 0], R[..., 1, 1] = c, -s, s, c
    return R


def analytic_sequence(
    motion: SinusoidMotion | None = None,
    duration_s: float = 3.0,
    *,
    imu_rate_hz: float = 200.0,
    camera_rate_hz: float = 20.0,
    t0_ns: int = 1_000_000_000,
    camera_phase_ns: int = 12_500_000,
    gravity_W: np.ndarray = GRAVITY_W,
    gyro_bias: np.ndarray = (0.0, 0.0, 0.0),
    accel_bias: np.ndarray = (0.0, 0.0, 0.0),
    t_offset_ns: int = 0,
    resolution: tuple[int, int] = (32, 24),
    seq_id: str = "analytic/sinusoid",
) -> Sequence:
    """A noiseless sequence of closed-form motion with blank frames.

    Args:
        motion: the motion (default: :meth:`SinusoidMotion.default`).
        duration_s: length of the IMU record, s.
        imu_rate_hz, camera_rate_hz: sample rates.
        t0_ns: first IMU stamp (motion time 0), IMU clock.
        camera_phase_ns: first frame time after ``t0_ns`` (IMU clock); a value that is not a
            multiple of the IMU period puts every frame between two IMU samples.
        gravity_W: ``(3,)`` gravity used to make the accelerometer readings and told in the
            calibration.
        gyro_bias, accel_bias: ``(3,)`` constant biases added to the readings (and recorded in
            the ground truth).
        t_offset_ns: camera clock minus IMU clock; camera stamps are recorded in the camera
            clock.
        resolution: ``(width, height)`` of the blank frames.
        seq_id: sequence id.

    Returns:
        Sequence with IMU, blank frames (zeros, uint8), calibration and ground truth (pose,
        velocity, biases) at the IMU stamps.
    """
    motion = motion or SinusoidMotion.default()
    imu_dt = int(round(NS_PER_S / imu_rate_hz))
    cam_dt = int(round(NS_PER_S / camera_rate_hz))
    dur_ns = int(round(duration_s * NS_PER_S))
    t_imu = t0_ns + np.arange(0, dur_ns + 1, imu_dt, dtype=np.int64)
    t_frame = t0_ns + np.arange(camera_phase_ns, dur_ns - imu_dt + 1, cam_dt, dtype=np.int64)
    t_s = ns_to_sec(t_imu - t0_ns)
    bg = np.asarray(gyro_bias, dtype=np.float64)
    ba = np.asarray(accel_bias, dtype=np.float64)
    imu = ImuSeries(
        t_imu,
        motion.body_rate(t_s) + bg,
        motion.specific_force(t_s, gravity_W) + ba,
    )
    w, h = resolution
    blank = np.zeros((h, w), dtype=np.uint8)
    blank.setflags(write=False)
    camera = CameraStream(t_frame + np.int64(t_offset_ns), lambda k: blank, w, h)
    cam_model = PinholeCamera(w, h, 0.6 * w, 0.6 * w, (w - 1) / 2, (h - 1) / 2)
    calib = Calibration(
        np.eye(4),
        cam_model,
        t_offset_ns=t_offset_ns,
        imu_rate_hz=imu_rate_hz,
        camera_rate_hz=camera_rate_hz,
        gravity_W=np.asarray(gravity_W, dtype=np.float64),
    )
    n = t_imu.size
    gt = GroundTruth(
        motion.trajectory(t_imu, t0_ns),
        motion.velocity(t_s),
        np.tile(bg, (n, 1)),
        np.tile(ba, (n, 1)),
    )
    meta = {"dataset": "analytic", "motion": "sinusoid", "duration_s": duration_s}
    return Sequence(seq_id, imu, camera, calib, gt, meta)
