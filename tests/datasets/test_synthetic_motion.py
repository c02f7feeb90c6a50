"""Simulated trajectories: smooth, analytically differentiated, within each preset's dynamics."""

from __future__ import annotations

import numpy as np
import pytest

from vio_bench.core import so3
from vio_bench.datasets.synthetic import preset_trajectory, preset_world
from vio_bench.datasets.synthetic.presets import get_preset, split_seed
from vio_bench.datasets.synthetic.trajectory import euler_rates, euler_zyx

EUROC_SEEDS = [split_seed("test", 0), split_seed("test", 1), split_seed("train", 0)]
KITTI_SEEDS = [split_seed("test", 0), split_seed("test", 1)]


def _assert_derivatives_match_finite_differences(traj, t):
    h = 1e-4
    k, kp, km = traj.kinematics(t), traj.kinematics(t + h), traj.kinematics(t - h)
    np.testing.assert_allclose(k.v_W, (kp.p_W - km.p_W) / (2 * h), atol=1e-6)
    np.testing.assert_allclose(k.a_W, (kp.v_W - km.v_W) / (2 * h), atol=1e-5)
    # body rate: R(t-h)^T R(t+h) = exp(2h * omega) to second order
    w_fd = so3.log(np.swapaxes(km.R_W_I, 1, 2) @ kp.R_W_I) / (2 * h)
    np.testing.assert_allclose(k.omega_I, w_fd, atol=1e-6)
    np.testing.assert_allclose(k.omega_dot_I, (kp.omega_I - km.omega_I) / (2 * h), atol=1e-5)
    assert so3.is_rotation(k.R_W_I, tol=1e-9)


@pytest.mark.parametrize("preset", ["euroc-like", "kitti-like"])
def test_analytic_derivatives_match_finite_differences(preset):
    traj = preset_trajectory(preset, 11, 60.0)
    _assert_derivatives_match_finite_differences(traj, np.linspace(1.0, 59.0, 37))


def test_euler_rate_formulas():
    rng = np.random.default_rng(0)
    ang = rng.uniform(-1, 1, (20, 3))
    d1 = rng.normal(size=(20, 3))
    d2 = rng.normal(size=(20, 3))
    h = 1e-6
    w, wd = euler_rates(ang, d1, d2)
    Rp, Rm = euler_zyx(ang + h * d1), euler_zyx(ang - h * d1)
    np.testing.assert_allclose(w, so3.log(np.swapaxes(Rm, 1, 2) @ Rp) / (2 * h), atol=1e-6)
    wp, _ = euler_rates(ang + h * d1 + 0.5 * h * h * d2, d1 + h * d2, d2)
    wm, _ = euler_rates(ang - h * d1 + 0.5 * h * h * d2, d1 - h * d2, d2)
    np.testing.assert_allclose(wd, (wp - wm) / (2 * h), atol=1e-5)


@pytest.mark.parametrize("preset", ["euroc-like", "kitti-like"])
def test_trajectory_is_smooth_across_knots(preset):
    """Quintic B-splines: acceleration and angular acceleration continuous (C^2 and better)."""
    traj = preset_trajectory(preset, 5, 60.0)
    knots = traj.position.t[6:40]
    eps = 1e-7
    a, b = traj.kinematics(knots - eps), traj.kinematics(knots + eps)
    assert np.abs(a.a_W - b.a_W).max() < 1e-4
    assert np.abs(a.omega_dot_I - b.omega_dot_I).max() < 1e-4
    jerk = traj.position(knots - eps, 3) - traj.position(knots + eps, 3)
    assert np.abs(jerk).max() < 1e-4


@pytest.mark.parametrize("seed", EUROC_SEEDS)
def test_euroc_like_dynamics(seed):
    p = get_preset("euroc-like")
    world = preset_world("euroc-like", seed)
    traj = preset_trajectory("euroc-like", seed, 60.0)
    assert traj.t_end_s >= 60.0
    k = traj.kinematics(np.arange(0.0, 60.0, 0.005))
    speed = np.linalg.norm(k.v_W, axis=1)
    assert speed.max() <= p.dynamics.max_speed
    assert speed.mean() > 0.4  # it flies, not hovers
    assert np.linalg.norm(k.omega_I, axis=1).max() <= p.dynamics.max_angular_rate
    assert np.linalg.norm(k.a_W, axis=1).max() <= p.dynamics.max_accel
    cam = k.p_W + k.R_W_I @ p.T_I_C[:3, 3]
    assert world.clearance(k.p_W).min() > 0.5
    assert world.clearance(cam).min() > 0.5
    # the camera looks mostly at the walls, rarely steeply down or up
    axis_W = k.R_W_I @ p.T_I_C[:3, 2]
    elevation = np.degrees(np.arcsin(np.clip(axis_W[:, 2], -1, 1)))
    assert np.abs(elevation).max() < 35.0
    assert np.mean(np.abs(elevation) < 15.0) > 0.8


@pytest.mark.parametrize("seed", KITTI_SEEDS)
def test_kitti_like_dynamics(seed):
    p = get_preset("kitti-like")
    world = preset_world("kitti-like", seed)
    traj = preset_trajectory("kitti-like", seed, 60.0)
    k = traj.kinematics(np.arange(0.0, 60.0, 0.01))
    speed = np.linalg.norm(k.v_W, axis=1)
    assert speed.min() >= p.dynamics.min_speed and speed.max() <= p.dynamics.max_speed
    assert np.abs(k.p_W[:, 2] - p.grid.imu_height_m).max() < 0.02  # planar
    assert np.linalg.norm(k.omega_I, axis=1).max() <= p.dynamics.max_angular_rate
    assert np.abs(k.omega_I[:, 2]).max() > 0.3  # it turns
    # roll and pitch stay small; the camera looks along the direction of travel
    up = k.R_W_I[:, :, 2]
    assert np.degrees(np.arccos(up[:, 2])).max() < 2.0
    axis = k.R_W_I @ p.T_I_C[:3, 2]
    cosang = np.einsum("ni,ni->n", axis[:, :2], k.v_W[:, :2]) / (
        np.linalg.norm(axis[:, :2], axis=1) * speed)
    assert np.degrees(np.arccos(np.clip(cosang, -1, 1))).max() < 3.0
    assert world.clearance(k.p_W + k.R_W_I @ p.T_I_C[:3, 3]).min() > 0.7  # clear of buildings
    assert float(np.sum(speed) * 0.01) > 300.0  # at least 300 m in a minute


@pytest.mark.parametrize("seed", KITTI_SEEDS)
def test_traffic_drives_the_same_route_with_stops(seed):
    p = get_preset("kitti-like")
    base = preset_trajectory("kitti-like", seed, 60.0)
    traj = preset_trajectory("kitti-like", seed, 60.0, traffic=True)
    assert traj.t_end_s >= 60.0
    t = np.arange(0.0, 60.0, 0.01)
    k = traj.kinematics(t)
    speed = np.linalg.norm(k.v_W, axis=1)
    assert speed.min() < 1e-9 or np.mean(speed < 0.5 * p.dynamics.min_speed) > 0.05
    assert speed.max() <= p.dynamics.max_speed
    assert np.linalg.norm(k.a_W, axis=1).max() <= p.dynamics.max_accel + 3.5  # braking
    assert np.linalg.norm(k.omega_I, axis=1).max() <= p.dynamics.max_angular_rate
    # on the base trajectory's path, in its orientation, at its own time tau(t) <= t
    tau = traj.tau(t)
    assert np.all(np.diff(tau) > -1e-12) and np.all(tau <= t + 1e-9)  # rounding only
    on = base.kinematics(tau)
    np.testing.assert_allclose(k.p_W, on.p_W, atol=1e-12)
    np.testing.assert_allclose(k.R_W_I, on.R_W_I, atol=1e-12)


def test_traffic_derivatives_match_finite_differences():
    traj = preset_trajectory("kitti-like", 11, 60.0, traffic=True)
    _assert_derivatives_match_finite_differences(traj, np.linspace(1.0, 59.0, 59))


def test_traffic_is_a_car_option():
    from vio_bench.core.errors import ConfigError

    with pytest.raises(ConfigError, match="traffic is an option of a car"):
        preset_trajectory("euroc-like", 11, 60.0, traffic=True)
