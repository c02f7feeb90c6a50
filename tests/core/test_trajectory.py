"""Trajectory type: validation, interpolation, slicing, composition; time association."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from vio_bench.core import Trajectory, associate, se3, so3
from vio_bench.core.timeutil import ns_to_sec, sec_to_ns


def _traj(n: int = 20, seed: int = 0) -> Trajectory:
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.integers(1, 10**8, size=n)).astype(np.int64)
    return Trajectory(t, rng.normal(size=(n, 3)), so3.rotvec_to_quat(rng.normal(size=(n, 3))))


def test_validation_errors():
    with pytest.raises(ValueError, match="length mismatch"):
        Trajectory(np.arange(3), np.zeros((2, 3)), np.tile([0, 0, 0, 1.0], (3, 1)))
    with pytest.raises(ValueError, match="not strictly increasing at index 2"):
        Trajectory(np.array([0, 5, 5]), np.zeros((3, 3)), np.tile([0, 0, 0, 1.0], (3, 1)))
    with pytest.raises(ValueError, match="integer nanoseconds"):
        Trajectory(np.array([0.0, 1.0]), np.zeros((2, 3)), np.tile([0, 0, 0, 1.0], (2, 1)))


def test_arrays_are_read_only_and_normalised():
    tr = Trajectory(np.array([0, 1]), np.zeros((2, 3)), np.array([[0, 0, 0, 2.0], [0, 0, 1, 1.0]]))
    with pytest.raises(ValueError):
        tr.p[0, 0] = 1.0
    np.testing.assert_allclose(np.linalg.norm(tr.q_xyzw, axis=1), 1.0)


def test_interpolate_at_samples_is_identity_and_midpoint_is_between():
    tr = _traj()
    same = tr.interpolate(tr.t_ns)
    np.testing.assert_allclose(same.p, tr.p, atol=1e-12)
    np.testing.assert_allclose(np.abs(np.sum(same.q_xyzw * tr.q_xyzw, axis=1)), 1.0, atol=1e-12)
    mid = (tr.t_ns[:-1] + tr.t_ns[1:]) // 2
    s = ((mid - tr.t_ns[:-1]) / np.diff(tr.t_ns))[:, None]
    np.testing.assert_allclose(tr.interpolate(mid).p, tr.p[:-1] + s * np.diff(tr.p, axis=0))


def test_interpolate_outside_span_raises():
    tr = _traj()
    with pytest.raises(ValueError, match="outside"):
        tr.interpolate(np.array([tr.t_ns[-1] + 1]))
    assert not tr.covers(np.array([tr.t_ns[0] - 1]))[0]


def test_matrix_round_trip_and_relative_to_first():
    tr = _traj()
    back = Trajectory.from_matrices(tr.t_ns, tr.as_matrices())
    np.testing.assert_allclose(back.as_matrices(), tr.as_matrices(), atol=1e-12)
    rel = tr.relative_to_first()
    np.testing.assert_allclose(rel.as_matrices()[0], np.eye(4), atol=1e-12)
    T = tr.as_matrices()
    np.testing.assert_allclose(rel.as_matrices()[5], se3.inverse(T[0]) @ T[5], atol=1e-12)


def test_transform_left_right():
    tr = _traj()
    A = se3.exp(np.array([0.1, 0.2, 0.3, 1.0, 2.0, 3.0]))
    np.testing.assert_allclose(tr.transform_left(A).as_matrices(), A @ tr.as_matrices(), atol=1e-12)
    np.testing.assert_allclose(tr.transform_right(A).as_matrices(), tr.as_matrices() @ A,
                               atol=1e-12)


def test_slice_and_shift():
    tr = _traj()
    part = tr.slice_time(tr.t_ns[3], tr.t_ns[7])
    assert len(part) == 5 and part.t_ns[0] == tr.t_ns[3]
    assert tr.shift_time(-5).t_ns[0] == tr.t_ns[0] - 5


@given(st.integers(0, 10**18))
def test_ns_seconds_round_trip_below_precision_limit(t):
    # float64 seconds keep ns exactly only up to 2**51 ns (~26 days): from 2**52 ns on the
    # product seconds * 1e9 is itself spaced 1 ns apart, and the round trip can miss by 1 ns
    t = t % (2**51)
    assert int(sec_to_ns(ns_to_sec(np.int64(t)))) == t


def test_associate_nearest_unique():
    a = np.array([0, 10, 20, 30, 41], dtype=np.int64)
    b = np.array([1, 19, 21, 33, 100], dtype=np.int64)
    ia, ib = associate(a, b, max_diff_ns=3)
    # a tie (20 between 19 and 21) goes to the earlier stamp
    assert ia.tolist() == [0, 2, 3] and ib.tolist() == [0, 1, 3]
    ia, ib = associate(a, b, max_diff_ns=0)
    assert ia.size == 0
