"""The hand-eye alignment of ``msckf-calib``: camera rotations against gyro rotations.

In-code geometry: a camera on a rotating, swaying rig sees a fixed point cloud; its frames are
stamped ``td`` after they were taken. The aligner must find the camera-IMU rotation and the
offset from the tracked points and the gyro readings alone.
"""

from __future__ import annotations

import numpy as np
import pytest

from vio_bench.baselines.frontend import TrackedFrame, TrackingStats, relative_rotation
from vio_bench.baselines.msckf.alignment import RotationAligner, kabsch
from vio_bench.core import so3

FOCAL = 300.0
R_I_C = so3.exp(np.radians([10.0, -8.0, 6.0])) @ so3.exp(np.array([0.0, 0.0, -np.pi / 2]))


def _rate(t: np.ndarray) -> np.ndarray:
    """Body angular rate, rad/s: sinusoids on all three axes."""
    t = np.asarray(t, float)[..., None]
    amp, freq, phase = np.array([0.5, 0.4, 0.6]), np.array([1.7, 2.3, 1.1]), np.array([0, 1, 2])
    return amp * np.sin(freq * t + phase)


def _attitudes(t_end: float, dt: float = 1e-4) -> tuple[np.ndarray, np.ndarray]:
    """``R_W_I`` on a fine grid (integrated with the midpoint rule)."""
    t = np.arange(0.0, t_end, dt)
    steps = so3.exp(_rate(t[:-1] + 0.5 * dt) * dt)
    R = np.empty((len(t), 3, 3))
    R[0] = np.eye(3)
    for i, S in enumerate(steps):
        R[i + 1] = R[i] @ S
    return t, R


def _stats(n: int) -> TrackingStats:
    return TrackingStats(n, n, 0, 0, 0, 0, 1.0, 0.0)


def _aligner_on_rig(td_s: float, noise_px: float, duration_s: float = 8.0, seed: int = 0):
    rng = np.random.default_rng(seed)
    t, R_W_I = _attitudes(duration_s + 0.5)
    aligner = RotationAligner(np.zeros(3), FOCAL)
    for tk in np.arange(0.0, duration_s, 0.005):
        aligner.add_imu(int(round(tk * 1e9)), _rate(tk))
    # points in front of the first camera
    n = 400
    z = rng.uniform(3.0, 8.0, n)
    X_C0 = np.column_stack([rng.uniform(-1.5, 1.5, n) * z, rng.uniform(-1.2, 1.2, n) * z, z])
    X_W = X_C0 @ (R_W_I[0] @ R_I_C).T
    ids = np.arange(n)
    for k, stamp in enumerate(np.arange(0.2, duration_s - 0.2, 0.05)):
        taken = stamp - td_s
        i = int(round(taken / (t[1] - t[0])))
        R_W_C = R_W_I[i] @ R_I_C
        p_W_C = 0.3 * np.array([np.sin(0.9 * taken), np.cos(0.7 * taken), 0.2 * taken])
        Xc = (X_W - p_W_C) @ R_W_C
        seen = (Xc[:, 2] > 0.5) & (np.abs(Xc[:, 0] / Xc[:, 2]) < 1.0) & (
            np.abs(Xc[:, 1] / Xc[:, 2]) < 0.8)
        norm = Xc[seen, :2] / Xc[seen, 2:3] + rng.normal(0.0, noise_px / FOCAL, (seen.sum(), 2))
        frame = TrackedFrame(int(round(stamp * 1e9)), k, ids[seen], norm * FOCAL, norm,
                             np.zeros(seen.sum(), np.int64), _stats(int(seen.sum())))
        aligner.add_frame(frame.t_ns, frame)
    return aligner


def test_kabsch_finds_the_rotation_between_two_point_sets():
    rng = np.random.default_rng(1)
    R = so3.exp(rng.normal(0, 1, 3))
    b = rng.normal(0, 1, (20, 3))
    assert np.allclose(kabsch(b @ R.T, b), R, atol=1e-10)


def test_relative_rotation_of_two_views():
    rng = np.random.default_rng(2)
    X = np.column_stack([rng.uniform(-2, 2, 200), rng.uniform(-2, 2, 200), rng.uniform(3, 8, 200)])
    R = so3.exp(np.radians([3.0, -5.0, 2.0]))
    X1 = X @ R.T + np.array([0.2, 0.0, 0.05])
    f0 = TrackedFrame(0, 0, np.arange(200), X[:, :2] / X[:, 2:], X[:, :2] / X[:, 2:],
                      np.zeros(200, np.int64), _stats(200))
    f1 = TrackedFrame(1, 1, np.arange(200), X1[:, :2] / X1[:, 2:], X1[:, :2] / X1[:, 2:],
                      np.zeros(200, np.int64), _stats(200))
    assert np.degrees(so3.angle_between(relative_rotation(f0, f1, FOCAL), R)) < 0.01
    assert relative_rotation(f0, f1, FOCAL, min_points=300) is None


@pytest.mark.parametrize("td_s", [0.0, 0.03, -0.06])
def test_the_aligner_recovers_rotation_and_offset(td_s):
    aligner = _aligner_on_rig(td_s, noise_px=0.5)
    found = aligner.solve()
    assert found is not None
    rot_err = so3.angle_between(found.R_I_C, R_I_C)
    # within 0.5 deg and 3 ms, and within three of the sigmas it reports
    assert np.degrees(rot_err) < 0.5
    assert rot_err < 3 * found.sigma_rot_rad
    assert abs(found.td_s - td_s) < min(0.003, 3 * found.sigma_td_s)


def test_the_aligner_waits_for_enough_pairs():
    aligner = _aligner_on_rig(0.0, noise_px=0.5, duration_s=1.0)
    assert aligner.solve() is None
