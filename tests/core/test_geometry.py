"""Property tests for SO(3)/SE(3): round-trips, group laws, agreement with scipy."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation

from vio_bench.core import se3, so3

finite = st.floats(-10.0, 10.0, allow_nan=False, allow_infinity=False)
vec3 = arrays(np.float64, (3,), elements=finite)
batch3 = st.integers(1, 8).flatmap(lambda n: arrays(np.float64, (n, 3), elements=finite))
batch6 = st.integers(1, 8).flatmap(lambda n: arrays(np.float64, (n, 6), elements=finite))


def _wrap(w: np.ndarray) -> np.ndarray:
    """Rotation vectors with angle below pi (where log inverts exp uniquely)."""
    n = np.linalg.norm(w, axis=-1, keepdims=True)
    return np.where(n > 3.0, w / np.maximum(n, 1e-12) * 3.0, w)


@given(batch3)
def test_so3_exp_matches_scipy(w):
    np.testing.assert_allclose(so3.exp(w), Rotation.from_rotvec(w).as_matrix(), atol=1e-12)


@given(batch3)
def test_so3_log_inverts_exp(w):
    w = _wrap(w)
    np.testing.assert_allclose(so3.log(so3.exp(w)), w, atol=1e-9)


@given(batch3)
def test_quaternion_matrix_round_trip(w):
    R = so3.exp(w)
    q = so3.matrix_to_quat(R)
    assert np.all(q[..., 3] >= 0)
    np.testing.assert_allclose(so3.quat_to_matrix(q), R, atol=1e-12)
    ref = Rotation.from_matrix(R).as_quat()
    np.testing.assert_allclose(np.abs(np.sum(q * ref, axis=-1)), 1.0, atol=1e-12)


@given(batch3, batch3)
def test_quaternion_product_is_matrix_product(a, b):
    n = min(len(a), len(b))
    qa, qb = so3.rotvec_to_quat(a[:n]), so3.rotvec_to_quat(b[:n])
    R = so3.quat_to_matrix(so3.quat_multiply(qa, qb))
    np.testing.assert_allclose(R, so3.exp(a[:n]) @ so3.exp(b[:n]), atol=1e-12)


def test_log_near_pi_is_stable():
    axis = np.array([0.3, -0.5, 0.81])
    axis /= np.linalg.norm(axis)
    for angle in (np.pi - 1e-9, np.pi - 1e-6, np.pi):
        w = so3.log(so3.exp(axis * angle))
        assert abs(np.linalg.norm(w) - angle) < 1e-6
        np.testing.assert_allclose(so3.exp(w), so3.exp(axis * angle), atol=1e-9)


def test_wxyz_reorder_round_trip():
    q = so3.rotvec_to_quat(np.array([[0.1, 0.2, 0.3]]))
    wxyz = so3.quat_xyzw_to_wxyz(q)
    assert wxyz[0, 0] == q[0, 3]
    np.testing.assert_array_equal(so3.quat_wxyz_to_xyzw(wxyz), q)


@given(batch6)
def test_se3_log_inverts_exp(xi):
    xi = xi.copy()
    xi[:, :3] = _wrap(xi[:, :3])
    np.testing.assert_allclose(se3.log(se3.exp(xi)), xi, atol=1e-7)


@given(batch6, batch6)
@settings(max_examples=50)
def test_se3_group_laws(a, b):
    n = min(len(a), len(b))
    A, B = se3.exp(a[:n]), se3.exp(b[:n])
    np.testing.assert_allclose(se3.compose(A, se3.inverse(A)), np.broadcast_to(np.eye(4), A.shape),
                               atol=1e-9)
    np.testing.assert_allclose(se3.inverse(se3.compose(A, B)),
                               se3.compose(se3.inverse(B), se3.inverse(A)), atol=1e-9)
    np.testing.assert_allclose(se3.relative(A, B), np.linalg.inv(A) @ B, atol=1e-9)


def test_se3_exp_matches_gtsam_ordering():
    """(omega, v) ordering, as GTSAM's Pose3.Expmap."""
    gtsam = pytest.importorskip("gtsam")
    rng = np.random.default_rng(0)
    for xi in rng.normal(size=(20, 6)):
        np.testing.assert_allclose(se3.exp(xi), gtsam.Pose3.Expmap(xi).matrix(), atol=1e-12)
        np.testing.assert_allclose(se3.log(gtsam.Pose3.Expmap(xi).matrix()),
                                   gtsam.Pose3.Logmap(gtsam.Pose3.Expmap(xi)), atol=1e-9)


@given(vec3)
def test_hat_vee(w):
    np.testing.assert_array_equal(so3.vee(so3.hat(w)), w)
    v = np.array([0.3, -1.0, 2.0])
    np.testing.assert_allclose(so3.hat(w) @ v, np.cross(w, v), atol=1e-12)


def test_slerp_endpoints_and_midpoint():
    q0 = so3.rotvec_to_quat(np.array([[0.0, 0.0, 0.0]]))
    q1 = so3.rotvec_to_quat(np.array([[0.0, 0.0, 1.0]]))
    for s, angle in ((0.0, 0.0), (0.5, 0.5), (1.0, 1.0)):
        q = so3.slerp(q0, q1, np.array([s]))
        np.testing.assert_allclose(so3.quat_to_rotvec(q)[0], [0, 0, angle], atol=1e-12)
    # the shorter arc is taken when the second quaternion has the other sign
    q = so3.slerp(q0, -q1, np.array([0.5]))
    np.testing.assert_allclose(so3.quat_to_rotvec(q)[0], [0, 0, 0.5], atol=1e-12)


def test_project_to_so3_and_is_rotation():
    rng = np.random.default_rng(1)
    R = so3.exp(rng.normal(size=3))
    assert so3.is_rotation(R)
    noisy = R + 1e-3 * rng.normal(size=(3, 3))
    assert not so3.is_rotation(noisy)
    assert so3.is_rotation(so3.project_to_so3(noisy))
    assert not so3.is_rotation(np.diag([1.0, 1.0, -1.0]))
def test_rotation_between_turns_one_vector_onto_another_by_the_smallest_angle():
    rng = np.random.default_rng(4)
    for _ in range(20):
        a, b = rng.normal(size=3), rng.normal(size=3)
        R = so3.rotation_between(a, 2.5 * b)
        assert so3.is_rotation(R)
        assert np.allclose(R @ a / np.linalg.norm(a), b / np.linalg.norm(b), atol=1e-12)
        cos = a @ b / np.linalg.norm(a) / np.linalg.norm(b)
        assert np.linalg.norm(so3.log(R)) == pytest.approx(np.arccos(cos), abs=1e-9)
        assert np.allclose(R @ np.cross(a, b), np.cross(a, b), atol=1e-9)  # about a x b
    assert np.allclose(so3.rotation_between([0, 0, 2.0], [0, 0, 1.0]), np.eye(3))
    flip = so3.rotation_between([1.0, 0, 0], [-3.0, 0, 0])
    assert np.allclose(flip @ [1.0, 0, 0], [-1.0, 0, 0]) and so3.is_rotation(flip)
