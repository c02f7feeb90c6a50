"""``METRICS_VERSION`` guards the metric values: stored rows record it and are run again when it
changes, so any change of a metric's value must bump it.

The recorded row is what each version computes for a fixed pair made in code: a smooth 3-D
ground truth (200 Hz, 60 s, 245 m) and a 20 Hz estimate of it with a 2 % scale error, random-walk
position and attitude drift and a similarity offset, starting and ending outside the ground
truth, with a fixed pose covariance per pose (for the NEES keys). When this test fails after an
intended change, bump ``vio_bench.metrics.METRICS_VERSION`` and record the new row under it;
when it fails after an unintended one, that is a bug. Agreement with evo is checked in
``test_metrics_evo.py``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from vio_bench.core import Estimate, Trajectory, sec_to_ns, so3
from vio_bench.metrics import METRIC_KEYS, METRICS_VERSION, apply_similarity, evaluate
from vio_bench.metrics.alignment import rot_z

V1 = {
    "ate_posyaw": 1.45189004076735,
    "ate_se3": 1.4210392658677258,
    "ate_sim3": 0.45414034517853535,
    "ate_none": 24.733077850276764,
    "are_posyaw_deg": 7.421460794810582,
    "ate_rmse": 1.45189004076735,
    "ate_mean": 1.3834397012430537,
    "ate_median": 1.4716472863658465,
    "ate_std": 0.4405443036789231,
    "ate_max": 2.489722492855945,
    "are_rmse_deg": 7.421460794810582,
    "are_mean_deg": 6.584115161538977,
    "are_max_deg": 12.108435523048742,
    "sim3_scale": 0.9754018901074117,
    "rpe_trans": 4.228816785378396,
    "rpe_trans_pct": 6.746731528209447,
    "rpe_rot": 6.543049057712236,
    "kitti_t_pct": 4.309691344395124,
    "kitti_r_deg_per_100m": 7.886230815090187,
    "kitti_n_segments": 90,
    "final_position_error": 3.3450672175006027,
    "final_position_error_pct": 1.3674306119655142,
    "path_length": 244.62427476977993,
    "n_matched": 1201,
    "n_dropped": 40,
    "duration_s": 60.0,
}

RECORDED = {
    1: V1,
    # version 2 added the NEES keys; every other value is version 1's
    2: {**V1, "nees_pos": 22.177121410433745, "nees_rot": 25.276416912291815},
}


def curve(rate_hz: float, t0_s: float, t1_s: float) -> Trajectory:
    t = np.arange(t0_s, t1_s + 1e-9, 1.0 / rate_hz)
    p = np.c_[90 * np.sin(0.05 * t), 60 * np.sin(0.07 * t + 1), 2 * np.sin(0.2 * t) + 0.1 * t]
    w = np.c_[0.1 * np.sin(0.3 * t), 0.1 * np.cos(0.2 * t), 0.04 * t]
    return Trajectory(sec_to_ns(t), p, so3.rotvec_to_quat(w))


@pytest.fixture(scope="module")
def row() -> dict:
    truth = curve(20.0, -1.0, 61.0)
    rng = np.random.default_rng(7)
    n = len(truth)
    p = 1.02 * truth.p + np.cumsum(rng.normal(0, 0.03, (n, 3)), axis=0)
    drift = so3.rotvec_to_quat(np.cumsum(rng.normal(0, 0.002, (n, 3)), axis=0))
    est = Trajectory(truth.t_ns, p, so3.quat_multiply(truth.q_xyzw, drift))
    est = apply_similarity(est, rot_z(0.3), np.array([1.0, 2.0, 0.5]))
    return evaluate(Estimate(est, pose_covariance=covariance(n)), curve(200.0, 0.0, 60.0))


def covariance(n: int) -> np.ndarray:
    """A fixed ``(n, 6, 6)`` covariance: growing position and attitude sigmas, correlated."""
    s = np.linspace(0.5, 3.0, n)
    A = np.array([[1.0, 0.2, 0.0], [0.2, 1.0, 0.1], [0.0, 0.1, 1.0]])
    cov = np.zeros((n, 6, 6))
    cov[:, :3, :3] = (0.05 * s)[:, None, None] ** 2 * A
    cov[:, 3:, 3:] = (4.0 * s)[:, None, None] ** 2 * A
    cov[:, :3, 3:] = cov[:, 3:, :3] = 0.01 * np.eye(3)
    return cov


def test_the_current_version_has_a_recorded_row_of_every_key():
    assert METRICS_VERSION in RECORDED, (
        f"record the row of METRICS_VERSION {METRICS_VERSION} here")
    assert tuple(RECORDED[METRICS_VERSION]) == METRIC_KEYS
    assert all(math.isfinite(v) for v in RECORDED[METRICS_VERSION].values())


@pytest.mark.parametrize("key", METRIC_KEYS)
def test_metric_values_are_what_this_version_recorded(row, key):
    want = RECORDED[METRICS_VERSION][key]
    assert row[key] == pytest.approx(want, rel=1e-9, abs=1e-12), (
        f"'{key}' differs from METRICS_VERSION {METRICS_VERSION}: bump it "
        "(stored rows are then rerun)")
