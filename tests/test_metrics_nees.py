"""NEES: estimates drawn with a known covariance average 3; wrong conventions do not."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.stats import chi2

from vio_bench.core import Estimate, Trajectory, sec_to_ns, so3
from vio_bench.core.covariance import world_from_body_rotation
from vio_bench.core.jsonutil import jsonable
from vio_bench.metrics import evaluate, nees

N = 2000  # poses; the mean of N chi2(3) values has a standard deviation of sqrt(6 / N)


def truth(n: int = N) -> Trajectory:
    t = np.arange(n) * 0.05
    p = np.c_[3 * np.sin(0.2 * t), 2 * np.cos(0.3 * t), 0.1 * t]
    w = np.c_[0.8 * np.sin(0.1 * t), 0.5 * np.cos(0.07 * t), 0.3 * t]  # attitudes all round
    return Trajectory(sec_to_ns(t), p, so3.rotvec_to_quat(w))


def covariances(rng: np.random.Generator, n: int = N) -> np.ndarray:
    """Anisotropic, correlated 6x6 covariances (rotation sigmas 0.002-0.05 rad, position
    0.01-0.3 m, along random axes; rotation-position correlation 0.5), one per pose."""
    corr = np.block([[np.eye(3), 0.5 * np.eye(3)], [0.5 * np.eye(3), np.eye(3)]])
    out = np.zeros((n, 6, 6))
    for i in range(n):
        D = np.zeros((6, 6))
        for block, (lo, hi) in ((slice(0, 3), (0.002, 0.05)), (slice(3, 6), (0.01, 0.3))):
            D[block, block] = so3.exp(rng.normal(size=3)) @ np.diag(rng.uniform(lo, hi, 3))
        out[i] = D @ corr @ D.T
    return out


def draw_world(gt: Trajectory, cov: np.ndarray, rng: np.random.Generator) -> Trajectory:
    """Estimates with ``R_true = Exp(dtheta_W) R_est``, ``p_true = p_est + dp_W``."""
    xi = np.stack([rng.multivariate_normal(np.zeros(6), c) for c in cov])
    R_true = so3.quat_to_matrix(gt.q_xyzw)
    R_est = so3.exp(-xi[:, :3]) @ R_true
    return Trajectory(gt.t_ns, gt.p - xi[:, 3:], so3.matrix_to_quat(R_est))


def draw_body(gt: Trajectory, cov_B: np.ndarray, rng: np.random.Generator) -> Trajectory:
    """Estimates with ``R_true = R_est Exp(dtheta_B)`` (``dp`` in W)."""
    xi = np.stack([rng.multivariate_normal(np.zeros(6), c) for c in cov_B])
    R_true = so3.quat_to_matrix(gt.q_xyzw)
    R_est = R_true @ so3.exp(-xi[:, :3])
    return Trajectory(gt.t_ns, gt.p - xi[:, 3:], so3.matrix_to_quat(R_est))


def bounds(n: int, p: float = 1e-4) -> tuple[float, float]:
    """Two-sided ``1 - p`` interval of the mean of ``n`` chi2(3) values."""
    return chi2.ppf(p / 2, 3 * n) / n, chi2.ppf(1 - p / 2, 3 * n) / n


@pytest.fixture(scope="module")
def case():
    rng = np.random.default_rng(11)
    gt = truth()
    cov = covariances(rng)
    return gt, cov, draw_world(gt, cov, rng)


def test_estimates_drawn_with_their_covariance_average_three(case):
    gt, cov, est = case
    res = nees(est, gt, cov)
    lo, hi = bounds(N)
    assert lo < res.mean_pos < hi
    assert lo < res.mean_rot < hi
    row = evaluate(Estimate(est, pose_covariance=cov), gt, alignment="none")
    assert row["nees_pos"] == pytest.approx(res.mean_pos)
    assert row["nees_rot"] == pytest.approx(res.mean_rot)


def test_a_wrong_convention_gives_a_clearly_different_value(case):
    gt, cov, est = case
    lo, hi = bounds(N)
    # the estimate's rotation read transposed (error taken on the other side)
    swapped = Trajectory(est.t_ns, est.p, so3.quat_conjugate(est.q_xyzw))
    swapped_gt = Trajectory(gt.t_ns, gt.p, so3.quat_conjugate(gt.q_xyzw))
    assert not lo < nees(swapped, swapped_gt, cov).mean_rot < hi
    # position and rotation blocks exchanged
    perm = np.r_[3:6, 0:3]
    assert not lo < nees(est, gt, cov[:, perm][:, :, perm]).mean_rot < hi
    # body-frame errors with their covariance read as world-frame, and then converted
    rng = np.random.default_rng(5)
    body = draw_body(gt, cov, rng)
    assert not lo < nees(body, gt, cov).mean_rot < hi
    R_est = so3.quat_to_matrix(body.q_xyzw)
    fixed = nees(body, gt, world_from_body_rotation(cov, R_est))
    assert lo < fixed.mean_rot < hi and lo < fixed.mean_pos < hi


def test_poses_are_matched_as_for_ate_and_outside_ones_dropped(case):
    gt, cov, est = case
    inner = gt.select(slice(100, N - 100))  # the reference covers fewer poses
    bad = cov.copy()
    bad[:100] = 0.0  # unusable, but outside the reference: dropped with their poses
    row = evaluate(Estimate(est, pose_covariance=bad), inner)
    assert row["n_dropped"] == 200
    want = nees(est.select(slice(100, N - 100)), inner, cov[100:N - 100])
    assert row["nees_pos"] == pytest.approx(want.mean_pos)
    assert row["nees_rot"] == pytest.approx(want.mean_rot)
    # an explicit covariance argument does the same for a bare trajectory
    assert evaluate(est, inner, pose_covariance=bad)["nees_pos"] == row["nees_pos"]


def test_an_unusable_covariance_gives_nan_never_an_error(case, caplog):
    gt, cov, est = case
    bad = cov.copy()
    bad[7, 3:, 3:] = -np.eye(3)  # not positive definite
    bad[9, :3, :3] = np.nan
    res = nees(est, gt, bad)
    assert math.isnan(res.pos[7]) and math.isfinite(res.rot[7])
    assert math.isnan(res.mean_pos) and math.isnan(res.mean_rot)
    assert "not finite and positive definite" in caplog.text
    row = evaluate(Estimate(est, pose_covariance=bad), gt)
    assert math.isnan(row["nees_pos"]) and math.isfinite(row["ate_posyaw"])


def test_no_covariance_gives_null_in_strict_json(case):
    gt, _, est = case
    row = evaluate(est, gt)
    text = json.dumps(jsonable(row), allow_nan=False)
    back = json.loads(text)
    assert back["nees_pos"] is None and back["nees_rot"] is None
