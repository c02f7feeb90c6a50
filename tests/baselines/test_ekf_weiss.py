"""The Weiss-style error-state EKF and the ``ekf-weiss`` / ``ekf-weiss-calib`` estimators.

The filter algebra is checked on in-code analytic trajectories
(:class:`~vio_bench.testing.analytic.SinusoidMotion`: exact IMU readings, plus white
noise where stated) with synthetic noisy VO pose measurements made from the true motion
through a known visual frame, scale, extrinsic and time offset. Jacobians are checked against
finite differences. The estimators run on short simulated sequences (the long target runs
are marked slow) and on the real EuRoC V1_01 segment.
"""

from __future__ import annotations

import numpy as np
import pytest

from vio_bench.baselines.ekf_weiss import (
    DriftNoise,
    EkfWeiss,
    EkfWeissCalib,
    NominalState,
    StateLayout,
    WeissEkf,
)
from vio_bench.baselines.ekf_weiss.lie import exp3, log3
from vio_bench.baselines.ekf_weiss.measurement import pose_jacobian, pose_residual
from vio_bench.baselines.ekf_weiss.propagation import ImuNoiseDiag, propagate_interval
from vio_bench.core import se3
from vio_bench.core.errors import ConfigError, EstimatorFailure
from vio_bench.core.types import GRAVITY_W, ImuNoise
from vio_bench.testing.analytic import SinusoidMotion

G = np.asarray(GRAVITY_W)
# a forward-looking camera on a MAV-like rig: z_C along x_I, small lever arm
T_I_C = se3.make(exp3(np.array([0.0, 0.0, -np.pi / 2])) @ exp3(np.array([-np.pi / 2, 0, 0])),
                 np.array([0.06, -0.01, 0.02]))
T_V_W = se3.make(exp3(np.array([0.1, -0.2, 0.5])), np.array([0.3, -0.1, 0.2]))


# helpers --------------------------------------------------------------------------------
def retract(x: NominalState, L: StateLayout, dx: np.ndarray) -> NominalState:
    """The nominal state moved by an error vector (right perturbations for rotations)."""
    y = x.copy()
    y.p_W = y.p_W + dx[L.P]
    y.v_W = y.v_W + dx[L.V]
    y.R_W_I = y.R_W_I @ exp3(dx[L.TH])
    y.bg = y.bg + dx[L.BG]
    y.ba = y.ba + dx[L.BA]
    y.lam = y.lam + dx[L.LAM][0]
    y.R_V_W = y.R_V_W @ exp3(dx[L.TH_VW])
    y.p_V_W = y.p_V_W + dx[L.P_VW]
    if L.calib:
        y.p_I_C = y.p_I_C + dx[L.P_IC]
        y.R_I_C = y.R_I_C @ exp3(dx[L.TH_IC])
        y.t_d = y.t_d + dx[L.TD][0]
    return y


def state_diff(a: NominalState, b: NominalState) -> np.ndarray:
    """The 15 IMU error states taking ``b`` to ``a``."""
    return np.concatenate([a.p_W - b.p_W, a.v_W - b.v_W, log3(b.R_W_I.T @ a.R_W_I),
                           a.bg - b.bg, a.ba - b.ba])


def random_state(rng: np.random.Generator, calib: bool) -> NominalState:
    x = NominalState(0, rng.normal(size=3), rng.normal(size=3), exp3(rng.normal(size=3)),
                     0.01 * rng.normal(size=3), 0.1 * rng.normal(size=3), T_I_C)
    x.lam = 1.7
    x.R_V_W = exp3(rng.normal(size=3))
    x.p_V_W = rng.normal(size=3)
    x.c_W = rng.normal(size=3)
    x.p_V_0 = rng.normal(size=3)
    if calib:
        x.t_d = 0.03
    return x


def imu_samples(motion: SinusoidMotion, t_s: np.ndarray, bg, ba, rng=None, noise=None):
    gyro = motion.body_rate(t_s) + bg
    accel = motion.specific_force(t_s, G) + ba
    if rng is not None:
        dt = float(t_s[1] - t_s[0])
        gyro = gyro + rng.normal(0, noise.gyro_noise_density / np.sqrt(dt), gyro.shape)
        accel = accel + rng.normal(0, noise.accel_noise_density / np.sqrt(dt), accel.shape)
    return gyro, accel


def true_state(motion: SinusoidMotion, t: float, bg, ba) -> NominalState:
    ts = np.array([t])
    return NominalState(int(round(t * 1e9)), motion.position(ts)[0], motion.velocity(ts)[0],
                        motion.rotation(ts)[0], bg, ba, T_I_C)


def run_filter(
    calib: bool,
    duration_s: float,
    *,
    lam_true: float = 2.0,
    lam_start: float = 2.5,
    dR_IC: np.ndarray | None = None,
    t_d_true: float = 0.0,
    seed: int = 3,
):
    """Run the filter on the default sinusoid with noisy 20 Hz poses; returns (ekf, errors)."""
    rng = np.random.default_rng(seed)
    motion = SinusoidMotion.default()
    noise = ImuNoise()
    bg = np.array([0.004, -0.003, 0.006])
    ba = np.array([0.05, -0.04, 0.03])
    T_I_C_true = T_I_C.copy()
    if dR_IC is not None:
        T_I_C_true[:3, :3] = dR_IC @ T_I_C[:3, :3]
    L = StateLayout(calib=calib)
    x0 = true_state(motion, 0.0, bg, ba)
    x0.lam = lam_start
    x0.R_V_W = T_V_W[:3, :3] @ exp3(np.radians([0.5, -0.5, 1.0]))
    x0.p_V_W = T_V_W[:3, 3] + 0.02
    sig = [0.01] * 3 + [0.05] * 3 + [np.radians(0.5)] * 3 + [0.01] * 3 + [0.1] * 3
    sig += [0.3 * lam_start] + [np.radians(2)] * 3 + [0.05] * 3
    if calib:
        sig += [0.03] * 3 + [np.radians(8)] * 3 + [0.05]
    ekf = WeissEkf(L, x0, np.diag(np.square(sig)), ImuNoiseDiag.from_imu_noise(noise),
                   DriftNoise(), G)
    dt = 0.005
    n = int(round(duration_s / dt))
    t_s = np.arange(n + 1) * dt
    gyro, accel = imu_samples(motion, t_s, bg, ba, rng, noise)
    errors = []
    for i in range(n + 1):
        t_ns = int(round(t_s[i] * 1e9))
        ekf.add_imu(t_ns, gyro[i], accel[i])
        if i % 10 or i == 0:
            continue
        ekf.propagate_to(t_ns)
        # the camera was exposed t_d_true before the frame's stamp
        tc = np.array([t_s[i] - t_d_true])
        T_W_C = se3.make(motion.rotation(tc)[0], motion.position(tc)[0]) @ T_I_C_true
        T_V_C = T_V_W @ T_W_C
        p_meas = lam_true * T_V_C[:3, 3] + rng.normal(0, 0.01 * lam_true, 3)
        R_meas = T_V_C[:3, :3] @ exp3(rng.normal(0, np.radians(0.3), 3))
        ekf.update_pose(p_meas, R_meas, 0.01, np.radians(0.3), gate_chi2=60.0)
        ekf.check_health()
        truth = true_state(motion, t_s[i], bg, ba)
        errors.append(state_diff(ekf.x, truth))
    return ekf, np.array(errors)


# algebra --------------------------------------------------------------------------------
@pytest.mark.parametrize("calib", [False, True])
def test_pose_jacobian_matches_finite_differences(calib):
    from vio_bench.baselines.ekf_weiss.measurement import predict_pose

    rng = np.random.default_rng(0)
    L = StateLayout(calib=calib)
    x = random_state(rng, calib)
    gyro = np.array([0.4, -0.3, 0.8])  # raw reading; the body rate is gyro - bg

    def residual(y, p_m, R_m):
        return pose_residual(y, gyro - y.bg, p_m, R_m)

    H = pose_jacobian(x, L, gyro - x.bg)
    # at a measurement equal to the prediction the rotation residual's Jacobian is exact
    p_hat, R_hat = predict_pose(x, gyro - x.bg)
    eps = 1e-6
    num = np.zeros((6, L.dim))
    for p_m, R_m in ((p_hat, R_hat), (p_hat + 0.3, R_hat @ exp3(np.array([0.0, 0.0, 0.02])))):
        r0 = residual(x, p_m, R_m)
        for j in range(L.dim):
            d = np.zeros(L.dim)
            d[j] = eps
            # residual = z - h(x): its change is -H dx
            num[:, j] = -(residual(retract(x, L, d), p_m, R_m) - r0) / eps
        # position rows are linear in the measurement; rotation rows hold to first order in
        # the residual and (calib) in t_d * w, about 0.03 rad here
        np.testing.assert_allclose(num[:3], H[:3], atol=1e-4)
        np.testing.assert_allclose(num[3:], H[3:], atol=2e-2 if calib else 2e-2)
        if p_m is p_hat:
            np.testing.assert_allclose(num[3:], H[3:], atol=3e-3 if calib else 1e-5)


@pytest.mark.parametrize("calib", [False, True])
def test_reported_pose_covariance_jacobian_matches_finite_differences(calib):
    from vio_bench.baselines.ekf_weiss.posecov import pose_jacobian as reported_jacobian

    rng = np.random.default_rng(1)
    L = StateLayout(calib=calib)
    x = random_state(rng, calib)
    if calib:  # an extrinsic away from the nominal one, so every term is exercised
        x.R_I_C = x.R_I_C @ exp3(np.array([0.1, -0.2, 0.15]))
        x.p_I_C = x.p_I_C + np.array([0.02, -0.03, 0.01])

    def reported(y):  # T_W_I @ T_I_C @ inv(T_I_C_nominal), as the estimator reports it
        return y.T_W_I() @ y.T_I_C() @ se3.inverse(T_I_C)

    T0 = reported(x)
    J = reported_jacobian(x, L, T_I_C)
    eps = 1e-6
    num = np.zeros((6, L.dim))
    for j in range(L.dim):
        d = np.zeros(L.dim)
        d[j] = eps
        T = reported(retract(x, L, d))
        # world-frame error of the convention: R = Exp(dtheta_W) R0, p = p0 + dp_W
        num[:3, j] = log3(T[:3, :3] @ T0[:3, :3].T) / eps
        num[3:, j] = (T[:3, 3] - T0[:3, 3]) / eps
    np.testing.assert_allclose(num, J, atol=1e-5)


@pytest.mark.parametrize("calib", [False, True])
def test_cross_velocity_jacobian_matches_finite_differences(calib):
    from vio_bench.baselines.ekf_weiss.nonholonomic import (
        cross_basis_in_camera,
        cross_velocity,
        cross_velocity_jacobian,
    )

    rng = np.random.default_rng(1)
    L = StateLayout(calib=calib)
    x = random_state(rng, calib)
    x.v_W = np.array([8.0, -3.0, 0.5])
    B = cross_basis_in_camera(np.array([1.0, 0.0, 0.0]), T_I_C[:3, :3])
    H = cross_velocity_jacobian(x, L, B)
    eps = 1e-7
    num = np.zeros_like(H)
    for j in range(L.dim):
        d = np.zeros(L.dim)
        d[j] = eps
        num[:, j] = (cross_velocity(retract(x, L, d), B) - cross_velocity(x, B)) / eps
    np.testing.assert_allclose(num, H, atol=1e-5)
    assert np.abs(H[:, L.TH]).max() > 1.0  # the attitude matters at speed
    if calib:
        assert np.abs(H[:, L.TH_IC]).max() > 1.0


def test_cross_basis_spans_the_plane_across_the_forward_axis():
    from vio_bench.baselines.ekf_weiss.nonholonomic import cross_basis_in_camera, orthogonal_basis

    for axis in (np.array([1.0, 0, 0]), np.array([0, 0, -1.0]), np.array([0.3, -0.5, 0.8])):
        B = orthogonal_basis(axis)
        np.testing.assert_allclose(B @ B.T, np.eye(2), atol=1e-12)
        np.testing.assert_allclose(B @ axis, 0.0, atol=1e-12)
    # expressed in the camera frame: the IMU's forward axis maps to zero
    B_C = cross_basis_in_camera(np.array([1.0, 0, 0]), T_I_C[:3, :3])
    np.testing.assert_allclose(B_C @ T_I_C[:3, :3].T @ np.array([1.0, 0, 0]), 0.0, atol=1e-12)


def _constrained_filter(v_I: np.ndarray, calib: bool = False) -> WeissEkf:
    L = StateLayout(calib=calib)
    R = exp3(np.array([0.02, -0.01, 0.7]))
    x = NominalState(0, np.zeros(3), R @ v_I, R, np.zeros(3), np.zeros(3), T_I_C)
    sig = [0.01] * 3 + [0.5] * 3 + [np.radians(1.0)] * 3 + [0.001] * 3 + [0.05] * 3
    sig += [0.1] + [0.01] * 3 + [0.01] * 3 + ([0.01] * 3 + [0.01] * 3 + [0.01] if calib else [])
    return WeissEkf(L, x, np.diag(np.square(sig)), ImuNoiseDiag.from_imu_noise(ImuNoise()),
                    DriftNoise(), G)


def test_motion_constraint_leaves_a_forward_motion_alone_and_removes_side_slip():
    from vio_bench.baselines.ekf_weiss.nonholonomic import cross_basis_in_camera

    B = cross_basis_in_camera(np.array([1.0, 0, 0]), T_I_C[:3, :3])
    ekf = _constrained_filter(np.array([10.0, 0.0, 0.0]))
    before = ekf.x.copy()
    P_before = ekf.kf.P.copy()
    ekf.update_cross_velocity(B, 0.1)
    np.testing.assert_allclose(ekf.x.v_W, before.v_W, atol=1e-12)
    np.testing.assert_allclose(ekf.x.R_W_I, before.R_W_I, atol=1e-12)
    assert ekf.kf.P[ekf.layout.V, ekf.layout.V].trace() < P_before[ekf.layout.V,
                                                                   ekf.layout.V].trace()
    slip = _constrained_filter(np.array([10.0, 0.8, -0.4]))
    for _ in range(5):
        slip.update_cross_velocity(B, 0.05)
    u = slip.x.R_W_I.T @ slip.x.v_W
    assert np.abs(u[1:]).max() < 0.1 and u[0] == pytest.approx(10.0, abs=0.2)


def test_propagation_transition_matches_finite_differences():
    rng = np.random.default_rng(1)
    motion = SinusoidMotion.default()
    L = StateLayout()
    t_s = np.arange(0.0, 0.1001, 0.005)
    t_ns = np.round(t_s * 1e9).astype(np.int64)
    gyro, accel = imu_samples(motion, t_s, np.zeros(3), np.zeros(3))
    x = true_state(motion, 0.0, 0.01 * rng.normal(size=3), 0.1 * rng.normal(size=3))
    noise = ImuNoiseDiag.from_imu_noise(ImuNoise())
    ref = x.copy()
    Phi, Qd = propagate_interval(ref, t_ns, gyro, accel, G, noise)
    for j in range(15):
        d = np.zeros(L.dim)
        d[j] = 1e-6
        y = retract(x, L, d)
        propagate_interval(y, t_ns, gyro, accel, G, noise)
        col = state_diff(y, ref) / 1e-6
        np.testing.assert_allclose(col, Phi[:, j], atol=2e-3, rtol=2e-2)
    assert np.all(np.linalg.eigvalsh(Qd) > 0)


def test_noise_free_propagation_follows_the_analytic_motion():
    motion = SinusoidMotion.default()
    t_s = np.arange(0.0, 2.0001, 0.005)
    gyro, accel = imu_samples(motion, t_s, np.zeros(3), np.zeros(3))
    L = StateLayout()
    ekf = WeissEkf(L, true_state(motion, 0.0, np.zeros(3), np.zeros(3)), np.eye(L.dim) * 1e-6,
                   ImuNoiseDiag.from_imu_noise(ImuNoise()), DriftNoise(), G)
    for i, (t, g, a) in enumerate(zip(t_s, gyro, accel, strict=True)):
        ekf.add_imu(int(round(t * 1e9)), g, a)
        if i % 10 == 0 and t < 1.99:
            # 20 Hz frames between two samples: the filter holds the last reading up to each
            ekf.propagate_to(int(round((t + 0.0025) * 1e9)))
    ekf.propagate_to(int(round(2.0 * 1e9)))
    truth = true_state(motion, 2.0, np.zeros(3), np.zeros(3))
    err = state_diff(ekf.x, truth)
    assert np.linalg.norm(err[0:3]) < 1e-3
    assert np.linalg.norm(err[3:6]) < 1e-3
    assert np.linalg.norm(err[6:9]) < 1e-4


def test_injection_is_multiplicative_and_resets_the_error():
    L = StateLayout()
    rng = np.random.default_rng(2)
    x = random_state(rng, False)
    ekf = WeissEkf(L, x, np.eye(L.dim) * 1e-2, ImuNoiseDiag.from_imu_noise(ImuNoise()),
                   DriftNoise(), G)
    dx = np.zeros(L.dim)
    dx[L.TH] = [0.1, -0.2, 0.05]
    dx[L.TH_VW] = [0.0, 0.3, 0.0]
    dx[L.LAM] = 0.1
    ekf._inject(dx)
    np.testing.assert_allclose(ekf.x.R_W_I, x.R_W_I @ exp3(dx[L.TH]), atol=1e-12)
    np.testing.assert_allclose(ekf.x.R_V_W, x.R_V_W @ exp3(dx[L.TH_VW]), atol=1e-12)
    assert ekf.x.lam == pytest.approx(x.lam + 0.1)
    assert np.all(ekf.kf.x == 0)
    assert np.all(np.linalg.eigvalsh(ekf.kf.P) > 0)


def test_anchoring_clones_the_camera_pose_into_the_visual_frame():
    from vio_bench.baselines.ekf_weiss.measurement import predict_pose

    rng = np.random.default_rng(4)
    L = StateLayout(calib=True)
    x = random_state(rng, True)
    ekf = WeissEkf(L, x, np.diag(rng.uniform(1e-4, 1e-2, L.dim)),
                   ImuNoiseDiag.from_imu_noise(ImuNoise()), DriftNoise(), G)
    ekf.add_imu(0, np.array([0.2, -0.1, 0.3]), -G)
    z_p, z_R = np.array([0.4, -1.0, 2.0]), exp3(np.array([0.3, 0.2, -0.1]))
    ekf.anchor_at_pose(z_p, z_R, 0.02, np.radians(0.5))
    p_hat, R_hat = predict_pose(ekf.x, ekf.body_rate())
    np.testing.assert_allclose(p_hat, z_p, atol=1e-9)
    np.testing.assert_allclose(R_hat, z_R, atol=1e-9)
    P = ekf.kf.P
    assert np.all(np.linalg.eigvalsh(P) > -1e-12)
    # the frame now moves with the attitude: its rotation error is correlated with it
    assert np.abs(P[L.TH_VW, L.TH]).max() > 0.1 * P[L.TH, L.TH].max()
    # the same pose again carries no new information: zero residual
    assert ekf.mahalanobis2(z_p, z_R, 0.02, np.radians(0.5)) < 1e-12


def test_after_anchoring_scale_and_frame_rotation_act_on_the_motion_since():
    """Far from the origins the frame's scale and rotation must not act as a position offset:
    right after anchoring the pose does not depend on them, and later only through the
    displacement since the anchor."""
    rng = np.random.default_rng(6)
    L = StateLayout()
    x = random_state(rng, False)
    x.p_W = np.array([480.0, -120.0, 3.0])  # a car half a kilometre from where it started
    ekf = WeissEkf(L, x, np.eye(L.dim) * 1e-3, ImuNoiseDiag.from_imu_noise(ImuNoise()),
                   DriftNoise(), G)
    ekf.add_imu(0, np.zeros(3), -G)
    z_p = np.array([95.0, 20.0, -4.0])  # the odometry's own far-away coordinates
    ekf.anchor_at_pose(z_p, exp3(np.array([0.1, 0.2, 0.3])), 0.02, np.radians(0.5))
    H = pose_jacobian(ekf.x, L, ekf.body_rate())
    np.testing.assert_allclose(H[0:3, L.LAM], 0.0, atol=1e-9)
    np.testing.assert_allclose(H[0:3, L.TH_VW], 0.0, atol=1e-9)
    step = np.array([2.0, -1.0, 0.5])
    ekf.x.p_W = ekf.x.p_W + step
    H = pose_jacobian(ekf.x, L, ekf.body_rate())
    np.testing.assert_allclose(H[0:3, L.LAM][:, 0], ekf.x.R_V_W @ step, atol=1e-9)


def test_scale_restart_and_drift_widen_only_their_states():
    rng = np.random.default_rng(5)
    L = StateLayout()
    ekf = WeissEkf(L, random_state(rng, False), np.eye(L.dim) * 1e-3,
                   ImuNoiseDiag.from_imu_noise(ImuNoise()), DriftNoise(), G)
    before = ekf.kf.P.copy()
    ekf.set_scale(3.0, 0.2)
    assert ekf.x.lam == 3.0 and ekf.kf.P[L.LAM, L.LAM][0, 0] == pytest.approx(0.36)
    ekf.add_drift(0.1, 0.01, 0.02)
    d = np.diag(ekf.kf.P) - np.diag(before)
    others = np.setdiff1d(np.arange(L.dim), np.r_[L.LAM, L.TH_VW, L.P_VW])
    np.testing.assert_allclose(d[others], 0.0)
    assert ekf.kf.P[L.LAM, L.LAM][0, 0] == pytest.approx(0.36 + 0.09)
    np.testing.assert_allclose(d[L.TH_VW], 1e-4)
    with pytest.raises(EstimatorFailure):
        ekf.set_scale(-1.0, 0.2)


# convergence on an analytic trajectory ----------------------------------------------------
def test_filter_estimates_scale_and_tracks_the_motion():
    ekf, err = run_filter(False, 20.0, lam_true=2.0, lam_start=2.5)
    assert ekf.x.lam == pytest.approx(2.0, rel=0.02)
    # the position error includes the visual frame's unobservable offset (started 2-3 cm off)
    late = err[len(err) // 2:]
    assert np.sqrt(np.mean(np.sum(late[:, 0:3] ** 2, axis=1))) < 0.08
    assert np.degrees(np.max(np.linalg.norm(late[:, 6:9], axis=1))) < 2.0
    lam_sigma = ekf.sigmas()[StateLayout().LAM][0]
    assert abs(ekf.x.lam - 2.0) < 4 * lam_sigma + 0.005
    assert ekf.n_rejected == 0


def test_calibrating_filter_recovers_extrinsic_rotation_and_time_offset():
    dR = exp3(np.radians(5.0) * np.array([0.6, 0.0, 0.8]))
    ekf, _ = run_filter(True, 20.0, dR_IC=dR, t_d_true=0.03, lam_start=2.2)
    R_true = dR @ T_I_C[:3, :3]
    rot_err = np.degrees(np.linalg.norm(log3(ekf.x.R_I_C.T @ R_true)))
    assert rot_err < 1.0
    assert ekf.x.t_d == pytest.approx(0.03, abs=0.005)
    assert ekf.x.lam == pytest.approx(2.0, rel=0.02)


def test_without_calibration_states_a_rotation_error_hurts():
    """The same 5 deg extrinsic error left unmodelled: worse attitude than when estimated."""
    dR = exp3(np.radians(5.0) * np.array([0.6, 0.0, 0.8]))
    _, err_plain = run_filter(False, 10.0, dR_IC=dR)
    _, err_calib = run_filter(True, 10.0, dR_IC=dR)
    late = slice(len(err_plain) // 2, None)
    att = lambda e: np.degrees(np.mean(np.linalg.norm(e[late, 6:9], axis=1)))  # noqa: E731
    assert att(err_plain) > 2.0 * att(err_calib)


# health checks -----------------------------------------------------------------------------
def _small_filter() -> WeissEkf:
    L = StateLayout()
    motion = SinusoidMotion.default()
    return WeissEkf(L, true_state(motion, 0.0, np.zeros(3), np.zeros(3)), np.eye(L.dim) * 1e-4,
                    ImuNoiseDiag.from_imu_noise(ImuNoise()), DriftNoise(), G)


def test_nan_is_a_failure():
    ekf = _small_filter()
    ekf.x.v_W[1] = np.nan
    with pytest.raises(EstimatorFailure, match="NaN"):
        ekf.check_health()


def test_scale_collapse_is_a_failure():
    ekf = _small_filter()
    ekf.x.lam = 0.01 * ekf.lam_anchor
    with pytest.raises(EstimatorFailure, match="scale collapse"):
        ekf.check_health()


def test_covariance_blow_up_is_a_failure():
    ekf = _small_filter()
    ekf.imu_noise = ImuNoiseDiag(1e-2, 10.0, 1e-4, 1.0)  # a hopeless IMU
    ekf.check_health()
    ekf.add_imu(0, np.zeros(3), -G)
    with pytest.raises(EstimatorFailure, match="blow-up"):
        for k in range(1, 400):
            ekf.add_imu(k * 50_000_000, np.zeros(3), -G)
            ekf.propagate_to(k * 50_000_000)
            ekf.check_health()


def test_propagation_without_imu_is_a_failure():
    ekf = _small_filter()
    with pytest.raises(EstimatorFailure, match="no IMU"):
        ekf.propagate_to(10_000_000)


# plugins --------------------------------------------------------------------------------
def test_plugins_are_registered():
    from vio_bench.registry import default_estimators

    reg = default_estimators()
    for name in ("ekf-weiss", "ekf-weiss-calib", "vo-mono"):
        assert name in reg
        assert reg.create(name).name == name


def test_params_are_documented_and_checked():
    plain, calib = EkfWeiss().default_params(), EkfWeissCalib().default_params()
    assert set(plain) < set(calib)
    assert {"calib_sigma_rot_deg", "calib_sigma_td_ms"} <= set(calib) - set(plain)
    assert list(EkfWeissCalib().describe_params()) == list(calib)
    assert list(EkfWeiss().describe_params()) == list(plain)
    with pytest.raises(ConfigError, match="unknown parameter"):
        EkfWeiss().run(None, {"no_such_param": 1})  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="vo_sigma_pos_rel"):
        EkfWeiss().run(None, {"vo_sigma_pos_rel": -0.1})  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="motion_constraint.*auto, none, nonholonomic"):
        EkfWeiss().run(None, {"motion_constraint": "car"})  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="vehicle_forward_axis.*-x"):
        EkfWeiss().run(None, {"vehicle_forward_axis": "forward"})  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="nhc_sigma_mps"):
        EkfWeiss().run(None, {"nhc_sigma_mps": 0})  # type: ignore[arg-type]


def test_real_euroc_segment_gives_a_pose_per_frame(euroc_v101, caplog):
    from vio_bench.datasets.euroc import read_euroc

    seq = read_euroc(euroc_v101, groundtruth="groundtruth/vicon2gt_20hz.csv")
    for est in (EkfWeiss(), EkfWeissCalib()):
        caplog.clear()
        with caplog.at_level("WARNING"):
            out = est.run(seq, {})
        # the MAV sits still: the odometry never starts, and the log says what that means
        assert out.extras["n_updates"] == 0
        assert "the estimate is the IMU propagation alone" in caplog.text
        assert out.status == "ok"
        np.testing.assert_array_equal(out.trajectory.t_ns, seq.camera_t_imu_ns())
        assert out.trajectory.is_finite()
        assert out.timing["vo"] > 0 and out.timing["filter"] > 0


# estimators on simulated flights ---------------------------------------------------------
def _simulated(tmp_path_factory, preset: str, seed: int, duration_s: float):
    """A simulated sequence with its frames rendered once (the estimators here run it often)."""
    from vio_bench.core.types import CameraStream
    from vio_bench.datasets.synthetic import simulate

    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("VIO_BENCH_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "sim-cache"))
        seq = simulate(preset, seed, duration_s)
        frames = np.stack([seq.camera.frame(k) for k in range(len(seq.camera))])
    frames.setflags(write=False)
    cam = CameraStream(seq.camera.t_ns, frames.__getitem__, seq.camera.width, seq.camera.height)
    return seq.with_(camera=cam)


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    """20 s of the euroc-like preset (seed 7) and the plain filter's estimate on it."""
    seq = _simulated(tmp_path_factory, "euroc-like", 7, 20.0)
    return seq, EkfWeiss().run(seq, {})


def test_fusion_beats_dead_reckoning_on_a_short_flight(flight):
    from vio_bench.baselines.imu_only import ImuOnly
    from vio_bench.metrics import evaluate

    seq, est = flight
    np.testing.assert_array_equal(est.trajectory.t_ns, seq.camera_t_imu_ns())
    ekf = evaluate(est, seq.groundtruth)["ate_posyaw"]
    imu = evaluate(ImuOnly().run(seq, {}), seq.groundtruth)["ate_posyaw"]
    # measured: 0.15 m against 0.31 m; the 60 s test split checks the targets
    assert ekf < 0.25, ekf
    assert ekf < 0.7 * imu, (ekf, imu)
    ex = est.extras
    assert ex["n_vo_sessions"] >= 1 and ex["n_updates"] > 200
    assert ex["initial_state"]["source"] == "groundtruth"
    assert est.timing["vo"] > 0 and est.timing["filter"] > 0


def test_every_pose_has_a_covariance_and_the_nees_is_finite(flight):
    from vio_bench.metrics import evaluate

    seq, est = flight
    cov = est.pose_covariance
    assert cov.shape == (len(est.trajectory), 6, 6)
    assert np.all(np.linalg.eigvalsh(cov) > 0)
    row = evaluate(est, seq.groundtruth)
    # measured on this flight: 0.18 (position) and 0.98 (orientation), both conservative
    for key in ("nees_pos", "nees_rot"):
        assert np.isfinite(row[key]) and 0.05 < row[key] < 50.0, (key, row[key])


def test_motion_constraint_follows_the_platform(flight):
    from vio_bench.core.types import VEHICLE_FORWARD_KEY

    seq, est = flight
    assert seq.vehicle_forward_axis() is None  # a MAV
    assert est.extras["motion_constraint"] == "none"
    short = seq.with_(imu=seq.imu.slice_time(None, int(seq.camera_t_imu_ns()[20])),
                      camera=seq.camera.select(np.arange(len(seq.camera)) <= 20))
    with pytest.raises(ConfigError, match="does not declare.*vehicle_forward_axis"):
        EkfWeiss().run(short, {"motion_constraint": "nonholonomic"})
    forced = EkfWeiss().run(short, {"motion_constraint": "nonholonomic",
                                    "vehicle_forward_axis": "x"})
    assert forced.extras["motion_constraint"] == "nonholonomic"
    declared = short.with_(meta={**short.meta, VEHICLE_FORWARD_KEY: [1.0, 0.0, 0.0]})
    assert EkfWeiss().run(declared, {}).extras["motion_constraint"] == "nonholonomic"
    assert EkfWeiss().run(declared, {"motion_constraint": "none"}).extras[
        "motion_constraint"] == "none"


def test_poses_use_no_later_data(flight):
    seq, full = flight
    t_cut = int(seq.camera_t_imu_ns()[120])
    keep = seq.camera_t_imu_ns() <= t_cut
    short = seq.with_(
        imu=seq.imu.slice_time(None, t_cut),
        camera=seq.camera.select(keep),
        groundtruth=seq.groundtruth.select(seq.groundtruth.trajectory.t_ns <= t_cut),
    )
    part = EkfWeiss().run(short, {})
    n = len(part.trajectory)
    assert n == int(keep.sum())
    np.testing.assert_allclose(part.trajectory.p, full.trajectory.p[:n], atol=1e-9)
    np.testing.assert_allclose(part.trajectory.q_xyzw, full.trajectory.q_xyzw[:n], atol=1e-9)


def test_a_corrupt_imu_stream_ends_the_run_as_a_failure(flight):
    from vio_bench.core.types import ImuSeries

    seq, _ = flight
    accel = seq.imu.accel.copy()
    accel[1000:] = np.nan  # a broken driver from 5 s on
    bad = seq.with_(imu=ImuSeries(seq.imu.t_ns, seq.imu.gyro, accel))
    with pytest.raises(EstimatorFailure, match="NaN"):
        EkfWeiss().run(bad, {})


@pytest.fixture(scope="module")
def test_split(tmp_path_factory):
    return {
        preset: [_simulated(tmp_path_factory, preset, 3_000_000 + k, 60.0) for k in range(2)]
        for preset in ("euroc-like", "kitti-like")
    }


def _ate(est_cls, seq, key="ate_posyaw", params=None):
    from vio_bench.metrics import evaluate

    return evaluate(est_cls().run(seq, params or {}), seq.groundtruth)[key]


@pytest.mark.slow
def test_euroc_like_test_split_beats_dead_reckoning_fivefold(test_split):
    from vio_bench.baselines.imu_only import ImuOnly

    for seq in test_split["euroc-like"]:
        ekf, imu = _ate(EkfWeiss, seq), _ate(ImuOnly, seq)
        # measured: 0.26 and 0.14 m
        assert ekf * 5 <= imu, (seq.id, ekf, imu)
        assert ekf <= 0.6, (seq.id, ekf)


@pytest.mark.slow
def test_euroc_like_test_split_meets_the_ate_target(test_split):
    # measured 0.26 m and 0.14 m (the four val sequences: 0.16, 0.21, 0.25, 0.14 m)
    for seq in test_split["euroc-like"]:
        assert _ate(EkfWeiss, seq) <= 0.30, seq.id


@pytest.mark.slow
def test_kitti_like_test_split_meets_the_kitti_target(test_split):
    # measured 0.16 % (test-0) and 0.22 % (test-1); 0.33 / 0.29 % without the ground height,
    # 0.37 / 0.81 % without the motion constraint as well
    for seq in test_split["kitti-like"]:
        ekf = _ate(EkfWeiss, seq, "kitti_t_pct")
        assert ekf <= 3.0, (seq.id, ekf)


@pytest.mark.slow
def test_kitti_like_test_split_beats_dead_reckoning_fivefold(test_split):
    # measured 0.16 % against dead reckoning's 1.17 % (7.1x) and 0.22 % against 4.54 % (20x);
    # without the ground height 3.5x on test-0
    from vio_bench.baselines.imu_only import ImuOnly

    for seq in test_split["kitti-like"]:
        ekf = _ate(EkfWeiss, seq, "kitti_t_pct")
        assert ekf * 5 <= _ate(ImuOnly, seq, "kitti_t_pct"), (seq.id, ekf)


@pytest.mark.slow
def test_kitti_like_heading_stays_near_the_gyros(test_split):
    # the filter's heading should come from the gyro, not from the odometry's drifting
    # rotation; measured 0.052 / 0.058 deg/100 m against dead reckoning's 0.057 / 0.0295
    # (0.056 / 0.050 without the ground height, whose Jacobian reaches the attitude)
    # (without the motion constraint 0.048 / 0.051; with a fixed VO position sigma too:
    # 0.129 / 0.253)
    from vio_bench.baselines.imu_only import ImuOnly

    for seq in test_split["kitti-like"]:
        ekf = _ate(EkfWeiss, seq, "kitti_r_deg_per_100m")
        imu = _ate(ImuOnly, seq, "kitti_r_deg_per_100m")
        assert ekf <= 2.0 * imu, (seq.id, ekf, imu)


@pytest.mark.slow
@pytest.mark.parametrize("spec", ["rot=10deg", "dt=50ms"])
def test_calibrating_filter_absorbs_calibration_errors(test_split, spec):
    from vio_bench.metrics import evaluate
    from vio_bench.perturb import apply

    seq = test_split["euroc-like"][0]
    ate0 = _ate(EkfWeissCalib, seq)
    pert = apply(seq, spec, 0)
    est = EkfWeissCalib().run(pert, {})
    ate = evaluate(est, pert.groundtruth)["ate_posyaw"]
    assert ate <= 2.0 * ate0, (spec, ate0, ate)
    if spec.startswith("rot"):
        assert est.extras["calib_rot_change_deg"] == pytest.approx(10.0, abs=2.0)
    else:
        assert est.extras["t_offset_est_ms"] == pytest.approx(50.0, abs=15.0)
