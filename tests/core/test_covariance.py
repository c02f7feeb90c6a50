"""The pose-covariance convention: body-to-world conversions checked by sampling, shapes."""

from __future__ import annotations

import numpy as np
import pytest

from vio_bench.core import Estimate, Trajectory, so3
from vio_bench.core.covariance import (
    pose_covariance_array,
    world_from_body_pose,
    world_from_body_rotation,
)


def random_spd(rng: np.random.Generator, scale: float = 1.0) -> np.ndarray:
    A = rng.normal(size=(6, 6)) * scale
    return A @ A.T + 1e-3 * np.eye(6)


def world_errors(R_est: np.ndarray, p_est: np.ndarray, R_true: np.ndarray,
                 p_true: np.ndarray) -> np.ndarray:
    """``[dtheta_W, dp_W]`` of the convention, ``(M, 6)``."""
    return np.c_[so3.log(R_true @ R_est.T), p_true - p_est]


@pytest.mark.parametrize("body_position", [False, True])
def test_the_conversion_matches_the_sample_covariance_of_world_errors(body_position):
    rng = np.random.default_rng(3)
    R_est = so3.exp(np.array([1.2, -0.3, 0.5]))  # turns the z axis well away from z
    p_est = np.array([1.0, 2.0, 3.0])
    # anisotropic (sigma 0.08 along z, 0.01 across) and correlated, small: first order holds
    cov_B = np.diag([1e-4, 1e-4, 6.4e-3, 1e-4, 1e-4, 6.4e-3]) + 0.1 * random_spd(rng, 0.01)
    xi = rng.multivariate_normal(np.zeros(6), cov_B, size=40_000)
    R_true = R_est @ so3.exp(xi[:, :3])  # right (body-frame) rotation error
    p_true = p_est + (xi[:, 3:] @ R_est.T if body_position else xi[:, 3:])
    e = world_errors(R_est, p_est, R_true, p_true)
    sample = np.cov(e.T)
    convert = world_from_body_pose if body_position else world_from_body_rotation
    want = convert(cov_B, R_est)
    np.testing.assert_allclose(sample, want, atol=0.03 * np.abs(want).max())
    # the other conversion (or none) is clearly wrong for this rotation
    other = world_from_body_rotation if body_position else world_from_body_pose
    for wrong in (other(cov_B, R_est), cov_B):
        assert np.abs(sample - wrong).max() > 0.2 * np.abs(want).max()


def test_conversions_are_batched():
    rng = np.random.default_rng(0)
    R = so3.exp(rng.normal(size=(5, 3)))
    cov = np.stack([random_spd(rng) for _ in range(5)])
    out = world_from_body_pose(cov, R)
    assert out.shape == (5, 6, 6)
    np.testing.assert_allclose(out[2], world_from_body_pose(cov[2], R[2]))
    np.testing.assert_allclose(world_from_body_rotation(cov, R)[:, 3:, 3:], cov[:, 3:, 3:])


def test_estimate_checks_the_covariance_shape_and_symmetrises_it():
    traj = Trajectory(np.array([0, 1]), np.zeros((2, 3)), np.tile([0, 0, 0, 1.0], (2, 1)))
    cov = np.tile(np.eye(6), (2, 1, 1))
    cov[1, 0, 1] = 0.2
    est = Estimate(traj, pose_covariance=cov)
    assert est.pose_covariance[1, 0, 1] == est.pose_covariance[1, 1, 0] == pytest.approx(0.1)
    assert not est.pose_covariance.flags.writeable
    assert Estimate(traj).pose_covariance is None
    with pytest.raises(ValueError, match="3 matrices for 2 poses"):
        Estimate(traj, pose_covariance=np.tile(np.eye(6), (3, 1, 1)))
    with pytest.raises(ValueError, match=r"must be \(N, 6, 6\)"):
        pose_covariance_array(np.zeros((2, 3, 3)))


def test_gtsam_pose3_tangent_converts_with_world_from_body_pose():
    """GTSAM's ``Pose3`` marginals are over its tangent ``[omega, v]`` at the estimate
    (rotation first, both in the body frame): sampled through ``Pose3.retract`` their world
    errors have the covariance ``world_from_body_pose`` gives."""
    gtsam = pytest.importorskip("gtsam")
    rng = np.random.default_rng(8)
    R_est = so3.exp(np.array([1.2, -0.3, 0.5]))
    p_est = np.array([0.5, -2.0, 1.0])
    pose = gtsam.Pose3(gtsam.Rot3(R_est), p_est)
    cov_B = np.diag([1e-4, 1e-4, 6.4e-3, 1e-4, 1e-4, 6.4e-3]) + 0.1 * random_spd(rng, 0.01)
    xi = rng.multivariate_normal(np.zeros(6), cov_B, size=20_000)
    R_true, p_true = np.empty((len(xi), 3, 3)), np.empty((len(xi), 3))
    for i, x in enumerate(xi):
        T = pose.retract(x)
        R_true[i], p_true[i] = T.rotation().matrix(), T.translation()
    sample = np.cov(world_errors(R_est, p_est, R_true, p_true).T)
    want = world_from_body_pose(cov_B, R_est)
    np.testing.assert_allclose(sample, want, atol=0.03 * np.abs(want).max())
    assert np.abs(sample - world_from_body_rotation(cov_B, R_est)).max() > 0.2 * np.abs(
        want).max()
