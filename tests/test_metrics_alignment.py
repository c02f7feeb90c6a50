"""Alignment: posyaw recovers 4-DoF transforms, Umeyama recovers Sim(3), invariance properties."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vio_bench.core import Trajectory, sec_to_ns, so3
from vio_bench.metrics import Alignment, MetricError, align, apply_similarity, ate
from vio_bench.metrics.alignment import rot_z, yaw_alignment


def smooth_trajectory(seed: int, n: int = 400) -> Trajectory:
    rng = np.random.default_rng(seed)
    t = np.arange(n) / 20.0
    p = np.zeros((n, 3))
    w = np.zeros((n, 3))
    for _ in range(3):
        f = rng.uniform(0.01, 0.1, 3)
        p += rng.uniform(2, 10, 3) * np.sin(2 * np.pi * f * t[:, None] + rng.uniform(0, 6, 3))
        w += rng.uniform(0.1, 0.6, 3) * np.sin(2 * np.pi * f * t[:, None] + rng.uniform(0, 6, 3))
    return Trajectory(sec_to_ns(t), p, so3.rotvec_to_quat(w))


def noisy(ref: Trajectory, seed: int, sigma: float = 0.3) -> Trajectory:
    rng = np.random.default_rng(seed)
    n = len(ref)
    p = ref.p + np.cumsum(rng.normal(0, 0.05, (n, 3)), axis=0) + rng.normal(0, sigma, (n, 3))
    q = so3.quat_multiply(ref.q_xyzw, so3.rotvec_to_quat(rng.normal(0, 0.02, (n, 3))))
    return Trajectory(ref.t_ns, p, q)


REF = smooth_trajectory(11)
EST = noisy(REF, 12)


def test_alignment_parse():
    assert Alignment.parse("PosYaw") is Alignment.POSYAW
    assert Alignment.parse(Alignment.SIM3) is Alignment.SIM3
    assert Alignment.parse(" se3 ") is Alignment.SE3
    with pytest.raises(MetricError, match="posyaw"):
        Alignment.parse("6dof")


def test_posyaw_recovers_a_4dof_transform_exactly():
    R, t = rot_z(1.234), np.array([3.0, -7.0, 2.5])
    est = apply_similarity(REF, R, t)  # the reference seen from a yawed, shifted world
    res = ate(est, REF, alignment="posyaw")
    assert res.trans.rmse < 1e-9
    assert res.rot.max < 1e-6
    np.testing.assert_allclose(res.alignment.R, R.T, atol=1e-12)
    np.testing.assert_allclose(res.alignment.t, -R.T @ t, atol=1e-9)
    assert res.alignment.scale == 1.0


def test_posyaw_cannot_undo_roll_but_se3_can():
    R = so3.exp(np.array([0.3, 0.0, 0.0])) @ rot_z(0.5)
    est = apply_similarity(REF, R, np.array([1.0, 2.0, 3.0]))
    assert ate(est, REF, alignment="se3").trans.rmse < 1e-9
    assert ate(est, REF, alignment="posyaw").trans.rmse > 0.1


@pytest.mark.parametrize("seed", [1, 2, 3, 4])
def test_posyaw_is_never_better_than_se3(seed):
    ref = smooth_trajectory(seed)
    tilt = so3.exp(np.array([0.05, -0.04, 2.0]))
    est = apply_similarity(noisy(ref, seed + 100), tilt, np.ones(3))
    e_posyaw = ate(est, ref, alignment="posyaw").trans.rmse
    e_se3 = ate(est, ref, alignment="se3").trans.rmse
    e_sim3 = ate(est, ref, alignment="sim3").trans.rmse
    assert e_posyaw >= e_se3 - 1e-12
    assert e_se3 >= e_sim3 - 1e-12
    assert e_posyaw > e_se3  # roll/pitch misalignment costs something here


def test_umeyama_sim3_recovers_a_similarity():
    R, t, s = so3.exp(np.array([0.4, -1.0, 0.7])), np.array([10.0, 0.0, -4.0]), 0.37
    est = apply_similarity(REF, R, t, s)
    res = align(est, REF, "sim3")
    assert abs(res.scale * s - 1.0) < 1e-12
    np.testing.assert_allclose(res.trajectory.p, REF.p, atol=1e-9)
    T = res.T_ref_est
    np.testing.assert_allclose(est.p @ T[:3, :3].T + T[:3, 3], REF.p, atol=1e-9)


def test_align_returns_new_trajectory_and_leaves_input_alone():
    p_before = np.array(EST.p)
    res = align(EST, REF, "sim3")
    assert res.trajectory is not EST
    assert not np.allclose(res.trajectory.p, EST.p)
    np.testing.assert_array_equal(EST.p, p_before)
    none = align(EST, REF, "none")
    np.testing.assert_array_equal(none.trajectory.p, EST.p)
    np.testing.assert_array_equal(none.T_ref_est, np.eye(4))


def test_n_to_align_uses_only_the_first_poses():
    # corrupt the tail: an alignment on the first 100 poses must not see it
    p = np.array(EST.p)
    p[100:] += 50.0
    est = Trajectory(EST.t_ns, p, EST.q_xyzw)
    head = align(est, REF, "se3", n_to_align=100)
    ref_head = align(EST.select(slice(0, 100)), REF.select(slice(0, 100)), "se3")
    np.testing.assert_allclose(head.R, ref_head.R, atol=1e-12)
    assert head.n_used == 100
    assert align(est, REF, "se3", n_to_align=-1).n_used == len(est)
    with pytest.raises(MetricError, match="n_to_align"):
        align(est, REF, "se3", n_to_align=0)


def test_single_pose_alignment_maps_the_first_pose():
    R, t = so3.exp(np.array([0.2, 0.1, 1.0])), np.array([5.0, 6.0, 7.0])
    est = apply_similarity(EST, R, t)
    first = align(est, REF, "se3", n_to_align=1).trajectory
    np.testing.assert_allclose(first.p[0], REF.p[0], atol=1e-9)
    assert np.abs(np.sum(first.q_xyzw[0] * REF.q_xyzw[0])) > 1 - 1e-12
    yawed = apply_similarity(EST, rot_z(-2.0), t)
    first_yaw = align(yawed, EST, "posyaw", n_to_align=1)
    np.testing.assert_allclose(first_yaw.R, rot_z(2.0), atol=1e-9)
    with pytest.raises(MetricError, match="at least 3"):
        align(est, REF, "sim3", n_to_align=1)


def test_degenerate_geometry_raises():
    n = 50
    p = np.c_[np.arange(n), np.zeros(n), np.zeros(n)]
    line = Trajectory(np.arange(n) * 10**8, p, np.tile([0, 0, 0, 1.0], (n, 1)))
    with pytest.raises(MetricError, match="collinear"):
        align(line, line, "se3")
    # no horizontal motion: every yaw fits equally, posyaw keeps the heading and fits the offset
    vertical = Trajectory(line.t_ns, line.p[:, [1, 2, 0]], line.q_xyzw)
    res = align(vertical, vertical, "posyaw")
    np.testing.assert_allclose(res.R, np.eye(3))
    shifted = Trajectory(line.t_ns, vertical.p + [1.0, 2.0, 3.0], line.q_xyzw)
    np.testing.assert_allclose(align(shifted, vertical, "posyaw").trajectory.p, vertical.p,
                               atol=1e-12)
    with pytest.raises(MetricError, match="associate"):
        align(line, line.select(slice(0, 10)), "se3")


# properties ---------------------------------------------------------------------------------
rotvecs = st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3).map(np.array)
translations = st.lists(st.floats(-1e3, 1e3), min_size=3, max_size=3).map(np.array)


@settings(max_examples=30, deadline=None)
@given(w=rotvecs, t=translations)
def test_se3_ate_is_invariant_to_a_rigid_transform_of_the_estimate(w, t):
    moved = apply_similarity(EST, so3.exp(w), t)
    base = ate(EST, REF, alignment="se3")
    res = ate(moved, REF, alignment="se3")
    assert abs(res.trans.rmse - base.trans.rmse) < 1e-7
    assert abs(res.rot.rmse - base.rot.rmse) < 1e-6


@settings(max_examples=30, deadline=None)
@given(w=rotvecs, t=translations, log_s=st.floats(-3.0, 3.0))
def test_sim3_ate_is_invariant_to_a_similarity_of_the_estimate(w, t, log_s):
    moved = apply_similarity(EST, so3.exp(w), t, float(np.exp(log_s)))
    base = ate(EST, REF, alignment="sim3")
    res = ate(moved, REF, alignment="sim3")
    assert abs(res.trans.rmse - base.trans.rmse) < 1e-7
    assert abs(res.alignment.scale * np.exp(log_s) - base.alignment.scale) < 1e-9


@settings(max_examples=30, deadline=None)
@given(yaw=st.floats(-np.pi, np.pi), t=translations)
def test_posyaw_ate_is_invariant_to_a_4dof_transform_of_the_estimate(yaw, t):
    moved = apply_similarity(EST, rot_z(yaw), t)
    base = ate(EST, REF, alignment="posyaw").trans.rmse
    assert abs(ate(moved, REF, alignment="posyaw").trans.rmse - base) < 1e-7


def test_posyaw_of_a_constant_estimate_is_translation_only():
    """The zero-motion floor never moves: every yaw fits equally, so only the offset is fitted."""
    from vio_bench.core import Trajectory
    from vio_bench.metrics import ate

    rng = np.random.default_rng(3)
    t = np.arange(50, dtype=np.int64) * 50_000_000
    p_ref = np.cumsum(rng.normal(size=(50, 3)) * 0.1, axis=0)
    q = np.tile([0.0, 0.0, 0.0, 1.0], (50, 1))
    ref = Trajectory(t, p_ref, q)
    est = Trajectory(t, np.tile(p_ref[0], (50, 1)), q)
    res = ate(est, ref, alignment="posyaw")
    spread = np.sqrt(np.mean(np.sum((p_ref - p_ref.mean(axis=0)) ** 2, axis=1)))
    assert res.trans.rmse == pytest.approx(spread, rel=1e-12)


def test_a_hovering_reference_does_not_fix_the_posyaw_yaw(caplog):
    # 95 frames of a vehicle standing still (as the first seconds of EuRoC V1_01): the
    # reference jitters by millimetres, the estimate drifts by centimetres in one direction
    from vio_bench.metrics import evaluate

    n = 95
    t_ns = sec_to_ns(np.arange(n) / 20.0)
    q = so3.rotvec_to_quat(np.tile([0.0, 0.0, 0.4], (n, 1)))
    drift = np.linspace(0, 1, n)[:, None] * np.array([0.05, 0.02, 0.0])
    fitted_yaw_deg = []
    for seed in range(6):
        rng = np.random.default_rng(seed)
        ref = Trajectory(t_ns, np.array([1.0, 2.0, 0.8]) + rng.normal(0, 0.003, (n, 3)), q)
        est = Trajectory(t_ns, ref.p + drift + rng.normal(0, 0.003, (n, 3)), q)
        caplog.clear()
        with caplog.at_level("WARNING", logger="vio_bench.metrics.alignment"):
            m = evaluate(est, ref)
        assert "under the 0.10 m needed to fix the yaw" in caplog.text
        assert m["are_posyaw_deg"] == pytest.approx(0.0, abs=1e-9)  # the headings agree
        centred = (est.p - est.p.mean(0)) - (ref.p - ref.p.mean(0))
        assert m["ate_posyaw"] == pytest.approx(np.sqrt(np.mean(np.sum(centred**2, axis=1))))
        R_fit, _ = yaw_alignment(est.p, ref.p, min_spread_m=0.0)
        fitted_yaw_deg.append(np.degrees(np.arctan2(R_fit[1, 0], R_fit[0, 0])))
    # fitting the yaw on such positions turns the estimate by whatever the noise says
    assert np.ptp(fitted_yaw_deg) > 10.0, fitted_yaw_deg


def test_a_reference_that_moves_enough_fits_the_yaw(caplog):
    ref = Trajectory(REF.t_ns, 0.02 * REF.p, REF.q_xyzw)  # a few decimetres of motion
    est = apply_similarity(ref, rot_z(0.3), np.array([1.0, -2.0, 0.5]))
    with caplog.at_level("WARNING", logger="vio_bench.metrics.alignment"):
        res = align(est, ref, Alignment.POSYAW)
    assert "needed to fix the yaw" not in caplog.text
    np.testing.assert_allclose(res.trajectory.p, ref.p, atol=1e-9)
