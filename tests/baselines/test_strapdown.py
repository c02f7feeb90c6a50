"""Strapdown integration against closed-form motion, and the shared IMU helpers."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vio_bench.baselines.common.integrator import StrapdownIntegrator
from vio_bench.baselines.common.strapdown import (
    ImuBias,
    ImuDelta,
    NavState,
    imu_knots,
    interpolate_imu,
    preintegrate_between,
    propagate,
    propagate_at,
)
from vio_bench.core import GRAVITY_W, ImuSeries, so3
from vio_bench.testing.analytic import SinusoidMotion, analytic_sequence

T0_NS = 1_000_000_000  # motion time 0 of analytic_sequence


def _true_state(motion: SinusoidMotion, t_ns: int) -> NavState:
    t = np.array([(t_ns - T0_NS) / 1e9])
    return NavState(t_ns, motion.rotation(t)[0], motion.position(t)[0], motion.velocity(t)[0])


def _errors(motion: SinusoidMotion, st_: NavState) -> tuple[float, float, float]:
    ref = _true_state(motion, st_.t_ns)
    return (
        float(np.linalg.norm(st_.p_W - ref.p_W)),
        float(so3.angle_between(st_.R_W_I, ref.R_W_I)),
        float(np.linalg.norm(st_.v_W - ref.v_W)),
    )


# the analytic fixture itself ------------------------------------------------------------------


def test_analytic_motion_derivatives_match_finite_differences():
    m = SinusoidMotion.random(3)
    t = np.array([0.2, 1.9, 6.4])
    e = 1e-5
    dR = (m.rotation(t + e) - m.rotation(t - e)) / (2 * e)
    rate_fd = so3.vee(np.swapaxes(m.rotation(t), 1, 2) @ dR)
    np.testing.assert_allclose(rate_fd, m.body_rate(t), atol=1e-8)
    v_fd = (m.position(t + e) - m.position(t - e)) / (2 * e)
    np.testing.assert_allclose(v_fd, m.velocity(t), atol=1e-8)
    a_fd = (m.velocity(t + e) - m.velocity(t - e)) / (2 * e)
    np.testing.assert_allclose(a_fd, m.acceleration(t), atol=1e-8)
    # a body at rest feels the reaction to gravity
    f = m.specific_force(t)
    expect = np.einsum("nji,nj->ni", m.rotation(t), m.acceleration(t) - GRAVITY_W)
    np.testing.assert_allclose(f, expect, atol=1e-12)


# accuracy -----------------------------------------------------------------------------------


def test_ten_seconds_of_noiseless_imu_drift_below_2cm():
    m = SinusoidMotion.default()
    seq = analytic_sequence(m, 10.5)
    t0 = int(seq.camera_t_imu_ns()[0])  # between two IMU samples
    t1 = t0 + 10_000_000_000 + 2_500_000  # also between samples
    out = propagate(_true_state(m, t0), seq.imu, t1, seq.calib.gravity_W)
    assert out.t_ns == t1
    dp, dth, dv = _errors(m, out)
    assert dp < 0.02
    assert dth < 1e-4
    assert dv < 5e-3


@pytest.mark.parametrize("seed", [0, 1])
def test_second_order_convergence(seed):
    m = SinusoidMotion.random(seed)
    errs = []
    for rate in (50.0, 100.0, 200.0):
        seq = analytic_sequence(m, 4.2, imu_rate_hz=rate, camera_phase_ns=7_000_000)
        t0 = T0_NS + 7_000_000
        out = propagate(_true_state(m, t0), seq.imu, t0 + 4_000_000_000, GRAVITY_W)
        errs.append(_errors(m, out))
    errs = np.array(errs)
    ratios = errs[:-1] / errs[1:]
    # a second-order scheme quarters the error when the step halves
    assert np.all(ratios[:, 0] > 3.0), ratios
    assert np.all(ratios[:, 1] > 3.0), ratios


def test_biases_and_gravity_are_taken_from_the_arguments():
    m = SinusoidMotion.default()
    g = np.array([0.3, -0.2, -9.79])
    bg, ba = np.array([0.02, -0.01, 0.03]), np.array([0.2, -0.1, 0.15])
    seq = analytic_sequence(m, 3.0, gravity_W=g, gyro_bias=bg, accel_bias=ba)
    t0, t1 = T0_NS + 12_500_000, T0_NS + 2_987_500_000
    start = _true_state(m, t0)
    good = propagate(start, seq.imu, t1, g, ImuBias(bg, ba))
    assert _errors(m, good)[0] < 2e-3
    no_bias = propagate(start, seq.imu, t1, g)
    wrong_g = propagate(start, seq.imu, t1, GRAVITY_W, ImuBias(bg, ba))
    assert _errors(m, no_bias)[0] > 0.2
    assert _errors(m, wrong_g)[0] > 0.2


def test_rest_and_constant_rotation_are_integrated_exactly():
    t = np.arange(0, 2_000_000_001, 5_000_000, dtype=np.int64)
    n = t.size
    R0 = so3.exp(np.array([0.3, -0.5, 1.1]))
    w = np.array([0.4, -0.7, 1.3])
    # at rest, the accelerometer reads -g in the body frame
    rest = ImuSeries(t, np.zeros((n, 3)), np.tile(R0.T @ -GRAVITY_W, (n, 1)))
    s = NavState(1_234_567, R0, [1.0, 2.0, 3.0], np.zeros(3))
    out = propagate(s, rest, 1_987_654_321, GRAVITY_W)
    np.testing.assert_allclose(out.p_W, s.p_W, atol=1e-12)
    np.testing.assert_allclose(out.v_W, 0.0, atol=1e-12)
    # spinning at a constant rate (no specific force): R(t) = R0 exp(w t), free fall
    spin = ImuSeries(t, np.tile(w, (n, 1)), np.zeros((n, 3)))
    out = propagate(NavState(0, R0, np.zeros(3), np.zeros(3)), spin, 1_500_000_000, GRAVITY_W)
    np.testing.assert_allclose(out.R_W_I, R0 @ so3.exp(w * 1.5), atol=1e-12)
    np.testing.assert_allclose(out.p_W, 0.5 * GRAVITY_W * 1.5**2, atol=1e-12)


# interpolation and intervals ------------------------------------------------------------------


def _imu(n: int = 11, dt: int = 10_000_000) -> ImuSeries:
    t = 5_000_000_000_000_000_000 + np.arange(n, dtype=np.int64) * dt  # large absolute stamps
    k = np.arange(n, dtype=float)[:, None]
    return ImuSeries(t, k * [1.0, 2.0, 3.0], k * [-1.0, 0.5, 0.0] + 9.0)


def test_interpolate_imu_linear_between_samples_held_outside():
    imu = _imu()
    g, a = interpolate_imu(imu, imu.t_ns)
    np.testing.assert_array_equal(g, imu.gyro)
    np.testing.assert_array_equal(a, imu.accel)
    mid = imu.t_ns[3] + 2_500_000  # a quarter of the way to sample 4
    g, a = interpolate_imu(imu, np.array([mid, imu.t_ns[0] - 7, imu.t_ns[-1] + 99]))
    np.testing.assert_allclose(g[0], 3.25 * np.array([1.0, 2.0, 3.0]), rtol=1e-12)
    np.testing.assert_allclose(a[0], 3.25 * np.array([-1.0, 0.5, 0.0]) + 9.0, rtol=1e-12)
    np.testing.assert_array_equal(g[1], imu.gyro[0])
    np.testing.assert_array_equal(g[2], imu.gyro[-1])


def test_imu_knots_have_interpolated_endpoints_and_inner_samples():
    imu = _imu()
    t0, t1 = int(imu.t_ns[2]) + 4_000_000, int(imu.t_ns[6])
    t, g, _ = imu_knots(imu, t0, t1)
    np.testing.assert_array_equal(t, np.concatenate([[t0], imu.t_ns[3:6], [t1]]))
    np.testing.assert_allclose(g[0], 2.4 * np.array([1.0, 2.0, 3.0]), rtol=1e-12)
    np.testing.assert_array_equal(g[-1], imu.gyro[6])
    t, _, _ = imu_knots(imu, t0, t0 + 1)  # no sample inside
    np.testing.assert_array_equal(t, [t0, t0 + 1])
    with pytest.raises(ValueError, match="ends before"):
        imu_knots(imu, t1, t0)


def test_splitting_an_interval_anywhere_changes_nothing():
    m = SinusoidMotion.default()
    seq = analytic_sequence(m, 2.0)
    s0 = _true_state(m, T0_NS + 3_333_333)
    t_mid, t_end = T0_NS + 777_777_777, T0_NS + 1_901_234_567
    whole = propagate(s0, seq.imu, t_end, GRAVITY_W)
    halves = propagate(propagate(s0, seq.imu, t_mid, GRAVITY_W), seq.imu, t_end, GRAVITY_W)
    np.testing.assert_allclose(halves.p_W, whole.p_W, atol=1e-9)
    np.testing.assert_allclose(halves.v_W, whole.v_W, atol=1e-9)
    np.testing.assert_allclose(halves.R_W_I, whole.R_W_I, atol=1e-10)
    # deltas compose the same way
    d1 = preintegrate_between(seq.imu, s0.t_ns, t_mid)
    d2 = preintegrate_between(seq.imu, t_mid, t_end)
    d = d1.compose(d2)
    np.testing.assert_allclose(d.apply(s0, GRAVITY_W).p_W, whole.p_W, atol=1e-9)
    with pytest.raises(ValueError, match="compose"):
        d2.compose(d1)
    with pytest.raises(ValueError, match="delta starts"):
        d2.apply(s0, GRAVITY_W)


def test_propagate_at_many_stamps_matches_one_by_one():
    m = SinusoidMotion.default()
    seq = analytic_sequence(m, 2.0)
    s0 = _true_state(m, T0_NS + 1_000_001)
    tq = np.array([T0_NS + 1_500_000_000, T0_NS + 1_000_001, T0_NS + 333_333_333])
    states = propagate_at(s0, seq.imu, tq, GRAVITY_W)
    assert [s.t_ns for s in states] == list(tq)
    for s, t in zip(states, tq, strict=True):
        one = propagate(s0, seq.imu, int(t), GRAVITY_W)
        np.testing.assert_allclose(s.p_W, one.p_W, atol=1e-9)
        np.testing.assert_allclose(s.R_W_I, one.R_W_I, atol=1e-10)
    with pytest.raises(ValueError, match="before the state"):
        propagate_at(s0, seq.imu, np.array([s0.t_ns - 1]), GRAVITY_W)


def test_identity_delta_and_shape_checks():
    s = NavState(5, np.eye(3), [1, 2, 3], [0.5, 0, 0])
    out = ImuDelta.identity(5).apply(s, GRAVITY_W)
    np.testing.assert_array_equal(out.p_W, s.p_W)
    imu = _imu()
    s = NavState(int(imu.t_ns[2]) + 3, np.eye(3), [1, 2, 3], [0.5, 0, 0])
    same = propagate(s, imu, s.t_ns, GRAVITY_W)
    np.testing.assert_array_equal(same.p_W, s.p_W)
    twice = propagate_at(s, imu, np.array([s.t_ns + 7, s.t_ns + 7]), GRAVITY_W)
    np.testing.assert_array_equal(twice[0].p_W, twice[1].p_W)
    with pytest.raises(ValueError, match="3 elements"):
        NavState(0, np.eye(3), [1, 2], [0, 0, 0])
    with pytest.raises(ValueError, match="3x3"):
        NavState(0, np.eye(4), [1, 2, 3], [0, 0, 0])


# the causal integrator ----------------------------------------------------------------------


@settings(max_examples=25, deadline=None, database=None)
@given(
    start_off=st.integers(0, 4_999_999),
    queries=st.lists(st.integers(0, 2_000_000_000), min_size=1, max_size=6, unique=True),
)
def test_streaming_integrator_equals_batch_on_data_up_to_the_query(start_off, queries):
    m = SinusoidMotion.random(7)
    seq = analytic_sequence(m, 2.2)
    imu = seq.imu
    t_start = int(imu.t_ns[3]) + start_off
    s0 = _true_state(m, t_start)
    integ = StrapdownIntegrator(s0, GRAVITY_W)
    i = 0
    for q in sorted(t_start + np.array(queries)):
        while i < len(imu) and imu.t_ns[i] <= q:
            integ.add_imu(imu.t_ns[i], imu.gyro[i], imu.accel[i])
            i += 1
        got = integ.state_at(int(q))
        ref = propagate(s0, imu.slice_time(None, int(q)), int(q), GRAVITY_W)
        np.testing.assert_allclose(got.p_W, ref.p_W, atol=1e-9)
        np.testing.assert_allclose(got.v_W, ref.v_W, atol=1e-9)
        np.testing.assert_allclose(got.R_W_I, ref.R_W_I, atol=1e-10)


def test_streaming_integrator_rejects_time_going_back():
    imu = _imu()
    integ = StrapdownIntegrator(
        NavState(int(imu.t_ns[0]), np.eye(3), np.zeros(3), np.zeros(3)), GRAVITY_W
    )
    integ.add_imu(imu.t_ns[1], imu.gyro[1], imu.accel[1])
    with pytest.raises(ValueError, match="does not follow"):
        integ.add_imu(imu.t_ns[1], imu.gyro[1], imu.accel[1])
    with pytest.raises(ValueError, match="before the latest"):
        integ.state_at(int(imu.t_ns[0]))


def test_streaming_integrator_without_samples_coasts_at_constant_velocity():
    s0 = NavState(0, np.eye(3), np.zeros(3), [1.0, 0.0, 0.0])
    out = StrapdownIntegrator(s0, GRAVITY_W).state_at(500_000_000)
    np.testing.assert_allclose(out.p_W, [0.5, 0.0, 0.0])
