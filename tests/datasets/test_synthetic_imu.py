"""Simulated IMU: analytic, consistent with ground truth, correct noise, exact rig deviations."""

from __future__ import annotations

import numpy as np
import pytest

from vio_bench.core import so3
from vio_bench.datasets.synthetic import SensorTruth, preset_trajectory, simulate
from vio_bench.datasets.synthetic.presets import get_preset

SEED = 3_000_000  # test-0


@pytest.fixture(scope="module")
def cache_env(tmp_path_factory):
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("VIO_BENCH_CACHE_DIR", str(tmp_path_factory.mktemp("imu-cache")))
        yield


@pytest.fixture(scope="module")
def noiseless(cache_env):
    return simulate("euroc-like", SEED, 10.0, imu_noise=False)


def _rk4_strapdown(seq):
    """Integrate gyro/accel with RK4 over steps of two samples (the middle one is the
    midpoint), from the true initial state. Returns positions and rotations at even samples."""
    gt = seq.groundtruth
    g_W = seq.calib.gravity_W
    q = gt.trajectory.q_xyzw[0].copy()
    p = gt.trajectory.p[0].copy()
    v = gt.v_W[0].copy()
    t = seq.imu.t_ns / 1e9
    w, a = seq.imu.gyro, seq.imu.accel

    def deriv(q, v, w_b, a_b):
        dq = 0.5 * so3.quat_multiply(q, np.append(w_b, 0.0))
        return dq, v, so3.quat_to_matrix(q) @ a_b + g_W

    ps, qs, idx = [p.copy()], [q.copy()], [0]
    for k in range(0, len(t) - 2, 2):
        h = t[k + 2] - t[k]
        k1 = deriv(q, v, w[k], a[k])
        k2 = deriv(q + h / 2 * k1[0], v + h / 2 * k1[2], w[k + 1], a[k + 1])
        k3 = deriv(q + h / 2 * k2[0], v + h / 2 * k2[2], w[k + 1], a[k + 1])
        k4 = deriv(q + h * k3[0], v + h * k3[2], w[k + 2], a[k + 2])
        q = q + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        q /= np.linalg.norm(q)
        p = p + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        v = v + h / 6 * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2])
        ps.append(p.copy())
        qs.append(q.copy())
        idx.append(k + 2)
    return np.array(idx), np.array(ps), np.array(qs)


def test_noiseless_imu_integrates_to_groundtruth(noiseless):
    seq = noiseless
    assert len(seq.imu) == 2001 and seq.imu.rate_hz() == pytest.approx(200.0)
    idx, p, q = _rk4_strapdown(seq)
    gt = seq.groundtruth.trajectory
    pos_err = np.linalg.norm(p - gt.p[idx], axis=1)
    rot_err = so3.angle_between(so3.quat_to_matrix(q), so3.quat_to_matrix(gt.q_xyzw[idx]))
    assert gt.path_length() > 3.0  # the MAV really moves
    assert pos_err.max() < 0.02
    assert np.degrees(rot_err.max()) < 0.01


def test_groundtruth_velocity_is_derivative_of_position(noiseless):
    gt = noiseless.groundtruth
    t = gt.trajectory.t_ns / 1e9
    fd = np.gradient(gt.trajectory.p, t, axis=0)
    assert np.abs(fd[1:-1] - gt.v_W[1:-1]).max() < 1e-3


def test_white_noise_and_bias_random_walk_statistics(cache_env):
    p = get_preset("euroc-like")
    noisy = simulate("euroc-like", SEED, 60.0)
    clean = simulate("euroc-like", SEED, 60.0, imu_noise=False)
    gt = noisy.groundtruth
    for meas, ideal, bias, density, walk in (
        (noisy.imu.gyro, clean.imu.gyro, gt.gyro_bias, p.imu_noise.gyro_noise_density,
         p.imu_noise.gyro_random_walk),
        (noisy.imu.accel, clean.imu.accel, gt.accel_bias, p.imu_noise.accel_noise_density,
         p.imu_noise.accel_random_walk),
    ):
        white = meas - ideal - bias
        assert np.std(white, axis=0) == pytest.approx([density * np.sqrt(200.0)] * 3, rel=0.05)
        steps = np.diff(bias, axis=0)
        assert np.std(steps, axis=0) == pytest.approx([walk * np.sqrt(1 / 200.0)] * 3, rel=0.05)
        assert np.abs(white.mean(axis=0)).max() < 5 * density * np.sqrt(200.0) / np.sqrt(len(white))
    assert np.abs(gt.gyro_bias[0]).max() > 0  # biases start away from zero
    assert np.all(clean.groundtruth.gyro_bias == 0) and np.all(clean.groundtruth.accel_bias == 0)


def test_default_truth_is_the_nominal_rig(cache_env):
    explicit = SensorTruth(np.eye(3), np.zeros(3), 0)
    assert explicit == SensorTruth() and explicit.is_nominal
    a = simulate("euroc-like", SEED, 2.0)
    b = simulate("euroc-like", SEED, 2.0, truth=explicit)
    assert a.id == b.id
    assert np.array_equal(a.imu.accel, b.imu.accel) and np.array_equal(a.imu.gyro, b.imu.gyro)
    assert np.array_equal(a.camera.t_ns, b.camera.t_ns)


def test_rotated_sensor_equals_rotated_samples(cache_env):
    """Re-simulating under a rotated IMU equals rotating the nominal samples (noise included);
    images, ground truth and the handed-over calibration do not change."""
    R = so3.exp(np.radians([4.0, -8.0, 5.0]))
    nominal = simulate("euroc-like", SEED, 3.0)
    rotated = simulate("euroc-like", SEED, 3.0, truth=SensorTruth(R_I_S=R))
    assert rotated.id != nominal.id
    np.testing.assert_allclose(rotated.imu.gyro, nominal.imu.gyro @ R, atol=1e-12)
    np.testing.assert_allclose(rotated.imu.accel, nominal.imu.accel @ R, atol=1e-12)
    assert not np.allclose(rotated.imu.accel, nominal.imu.accel, atol=1e-3)
    assert np.array_equal(rotated.groundtruth.trajectory.p, nominal.groundtruth.trajectory.p)
    assert np.array_equal(rotated.groundtruth.trajectory.q_xyzw,
                          nominal.groundtruth.trajectory.q_xyzw)
    assert np.array_equal(rotated.camera.t_ns, nominal.camera.t_ns)
    assert np.array_equal(rotated.calib.T_I_C, nominal.calib.T_I_C)
    for k in (0, 30):
        assert np.array_equal(rotated.camera.frame(k), nominal.camera.frame(k))
    assert rotated.meta["truth"]["R_I_S"] == R.tolist()


def test_lever_arm_adds_exactly_the_rigid_body_acceleration(cache_env):
    """The sensor at p_I_S reads the specific force of that point: checked against a finite
    difference of the point's world trajectory, independently of the analytic formula."""
    lever = np.array([0.05, -0.03, 0.10])
    nominal = simulate("euroc-like", SEED, 3.0, imu_noise=False)
    moved = simulate("euroc-like", SEED, 3.0, imu_noise=False, truth=SensorTruth(p_I_S=lever))
    assert np.array_equal(moved.imu.gyro, nominal.imu.gyro)
    assert np.abs(moved.imu.accel - nominal.imu.accel).max() > 1e-3  # the effect is visible
    traj = preset_trajectory("euroc-like", SEED, 60.0)
    t = moved.imu.t_ns[100:500:37] / 1e9
    h = 1e-3
    pts = []
    for dt in (-h, 0.0, h):
        k = traj.kinematics(t + dt)
        pts.append(k.p_W + k.R_W_I @ lever)
    a_point = (pts[0] - 2 * pts[1] + pts[2]) / h**2
    k0 = traj.kinematics(t)
    expected = np.einsum("nji,nj->ni", k0.R_W_I, a_point - moved.calib.gravity_W)
    np.testing.assert_allclose(moved.imu.accel[100:500:37], expected, atol=2e-5)
    assert np.array_equal(moved.groundtruth.trajectory.p, nominal.groundtruth.trajectory.p)


def test_camera_time_shift_moves_only_the_stamps(cache_env):
    shift = 7_000_000
    nominal = simulate("euroc-like", SEED, 3.0)
    shifted = simulate("euroc-like", SEED, 3.0, truth=SensorTruth(camera_dt_ns=shift))
    assert np.array_equal(shifted.camera.t_ns, nominal.camera.t_ns + shift)
    assert shifted.calib.t_offset_ns == 0
    assert np.array_equal(shifted.imu.accel, nominal.imu.accel)
    assert np.array_equal(shifted.imu.t_ns, nominal.imu.t_ns)
    for k in (0, 17):
        assert np.array_equal(shifted.camera.frame(k), nominal.camera.frame(k))


def test_sensor_truth_rejects_bad_values():
    with pytest.raises(ValueError):
        SensorTruth(R_I_S=np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(ValueError):
        SensorTruth(p_I_S=[0.0, 0.0])
    with pytest.raises(ValueError):
        SensorTruth(camera_dt_ns=1.5)
    t = SensorTruth(R_I_S=so3.exp(np.array([0.1, 0.0, 0.0])), p_I_S=[0.1, 0.2, 0.3],
                    camera_dt_ns=-5)
    assert SensorTruth.from_dict(t.to_dict()) == t
    assert hash(SensorTruth()) == hash(SensorTruth(np.eye(3)))


def test_kitti_like_imu_rate_and_gravity(cache_env):
    seq = simulate("kitti-like", SEED, 4.0, imu_noise=False)
    assert seq.imu.rate_hz() == pytest.approx(100.0)
    # a car's IMU (z up) reads about +g on z; the sensor never leaves the road plane
    assert np.mean(seq.imu.accel[:, 2]) == pytest.approx(9.81, abs=0.3)
    idx, p, _ = _rk4_strapdown(seq)
    assert np.linalg.norm(p - seq.groundtruth.trajectory.p[idx], axis=1).max() < 0.02


def test_noiseless_imu_integrates_to_groundtruth_through_stops(cache_env):
    seq = simulate("kitti-like", SEED, 30.0, imu_noise=False, traffic=True)
    assert "traffic=1" in seq.id
    speed = np.linalg.norm(seq.groundtruth.v_W, axis=1)
    assert speed.min() < 0.5 * get_preset("kitti-like").dynamics.min_speed  # it slows down
    idx, p, q = _rk4_strapdown(seq)
    gt = seq.groundtruth.trajectory
    pos_err = np.linalg.norm(p - gt.p[idx], axis=1)
    rot_err = so3.angle_between(so3.quat_to_matrix(q), so3.quat_to_matrix(gt.q_xyzw[idx]))
    assert gt.path_length() > 100.0
    assert pos_err.max() < 0.05
    assert np.degrees(rot_err.max()) < 0.01
