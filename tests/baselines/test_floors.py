"""The floor estimators ``imu-only`` and ``zero-motion`` and the initial-state policy.

Most sequences are made in code from closed-form motion with exact (noiseless) IMU readings
and blank frames (:mod:`vio_bench.testing.analytic`); one cross-check uses the
project simulator's noiseless IMU.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from vio_bench.baselines.imu_only import ImuOnly
from vio_bench.baselines.zero_motion import ZeroMotion
from vio_bench.core import ConfigError, EstimatorFailure, ImuSeries, so3
from vio_bench.datasets.synthetic import simulate
from vio_bench.estimator.initial import initialise
from vio_bench.estimator.params import merge_params
from vio_bench.testing.analytic import SinusoidMotion, analytic_sequence

T0_NS = 1_000_000_000
BG = np.array([0.01, -0.02, 0.005])
BA = np.array([0.05, 0.1, -0.08])


@pytest.fixture(scope="module")
def motion() -> SinusoidMotion:
    return SinusoidMotion.default()


@pytest.fixture(scope="module")
def seq(motion):
    """8 s, biased IMU, a camera clock 3 ms ahead of the IMU clock."""
    return analytic_sequence(motion, 8.0, gyro_bias=BG, accel_bias=BA, t_offset_ns=3_000_000)


def _truth(motion: SinusoidMotion, t_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    t = (np.asarray(t_ns) - T0_NS) / 1e9
    return motion.position(t), motion.rotation(t)


# imu-only -----------------------------------------------------------------------------------


def test_imu_only_tracks_noiseless_motion_to_centimetres(seq, motion):
    est = ImuOnly().run(seq, {})
    assert est.status == "ok"
    tr = est.trajectory
    # one pose per frame, at the frame time in the IMU clock
    np.testing.assert_array_equal(tr.t_ns, seq.camera_t_imu_ns())
    p, R = _truth(motion, tr.t_ns)
    err = np.linalg.norm(tr.p - p, axis=1)
    assert err.max() < 0.01, err.max()
    assert so3.angle_between(tr.R, R).max() < 1e-4
    # the start is the ground truth at the first frame, exactly
    np.testing.assert_allclose(tr.p[0], seq.initial_state().T_W_I[:3, 3], atol=1e-12)
    json.dumps(dict(est.extras))
    rec = est.extras["initial_state"]
    assert rec["source"] == "groundtruth"
    assert rec["t_ns"] == int(seq.camera_t_imu_ns()[0])
    np.testing.assert_allclose(rec["accel_bias"], BA)
    assert est.extras["n_imu_samples"] == len(seq.imu)
    assert est.timing["total"] >= 0.0


def test_imu_only_tracks_the_noiseless_simulator():
    # an independent IMU model: the simulator's spline trajectory and its analytic IMU
    seq = simulate("euroc-like", seed=5, duration_s=6.0, imu_noise=False, resolution=(32, 24))
    est = ImuOnly().run(seq, {})
    gt = seq.groundtruth.trajectory.interpolate(est.trajectory.t_ns)
    assert np.linalg.norm(est.trajectory.p - gt.p, axis=1).max() < 0.01
    assert seq.groundtruth.trajectory.path_length() > 1.0


def test_imu_only_pose_only_init_ignores_velocity_and_biases(seq, motion):
    est = ImuOnly().run(seq, {"init": "groundtruth-pose-only"})
    rec = est.extras["initial_state"]
    assert rec["mode"] == rec["source"] == "groundtruth-pose-only"
    assert rec["v_W"] == [0.0, 0.0, 0.0]
    np.testing.assert_allclose(est.trajectory.p[0], seq.initial_state().T_W_I[:3, 3])
    p, _ = _truth(motion, est.trajectory.t_ns)
    # the motion starts at ~2 m/s: without its velocity the dead reckoning is metres off
    assert np.linalg.norm(est.trajectory.p[-1] - p[-1]) > 5.0


def test_imu_only_uses_the_calibrated_gravity(motion):
    g = np.array([0.0, 0.0, -9.7])
    seq = analytic_sequence(motion, 3.0, gravity_W=g)
    est = ImuOnly().run(seq, {})
    p, _ = _truth(motion, est.trajectory.t_ns)
    assert np.linalg.norm(est.trajectory.p - p, axis=1).max() < 5e-3
    # told the standard gravity instead, it falls away (0.11 m/s^2 over ~3 s: ~0.5 m)
    wrong = seq.with_(calib=seq.calib.with_(gravity_W=np.array([0.0, 0.0, -9.81])))
    est = ImuOnly().run(wrong, {})
    assert np.linalg.norm(est.trajectory.p[-1] - p[-1]) > 0.3


def test_imu_only_divergence_is_a_failure(seq):
    with pytest.raises(EstimatorFailure, match="max_position_m"):
        ImuOnly().run(seq, {"max_position_m": 0.05})
    accel = np.array(seq.imu.accel)
    accel[300] = np.nan
    bad = seq.with_(imu=ImuSeries(seq.imu.t_ns, seq.imu.gyro, accel))
    with pytest.raises(EstimatorFailure, match="not finite"):
        ImuOnly().run(bad, {})


def test_imu_only_parameters_are_checked(seq):
    with pytest.raises(ConfigError, match="unknown parameter 'bogus'"):
        ImuOnly().run(seq, {"bogus": 1})
    with pytest.raises(ConfigError, match="init"):
        ImuOnly().run(seq, {"init": "oracle"})
    with pytest.raises(ConfigError, match="max_position_m"):
        ImuOnly().run(seq, {"max_position_m": -1.0})
    # string values from the command line are converted
    with pytest.raises(EstimatorFailure, match="max_position_m"):
        ImuOnly().run(seq, {"max_position_m": "0.05"})


# zero-motion --------------------------------------------------------------------------------


def test_zero_motion_repeats_the_initial_pose_and_its_ate_is_the_spread(seq):
    est = ZeroMotion().run(seq, {})
    tr = est.trajectory
    np.testing.assert_array_equal(tr.t_ns, seq.camera_t_imu_ns())
    T0 = seq.initial_state().T_W_I
    np.testing.assert_allclose(tr.p, np.tile(T0[:3, 3], (len(tr), 1)), atol=1e-12)
    assert so3.angle_between(tr.R, np.broadcast_to(T0[:3, :3], (len(tr), 3, 3))).max() < 1e-9
    # ATE without alignment is the RMS distance of the ground truth from its start
    gt = seq.groundtruth.trajectory.interpolate(tr.t_ns)
    ate = np.sqrt(np.mean(np.sum((tr.p - gt.p) ** 2, axis=1)))
    spread = np.sqrt(np.mean(np.sum((gt.p - gt.p[0]) ** 2, axis=1)))
    assert ate == pytest.approx(spread, rel=1e-9)
    assert spread > 0.5  # the motion does move, so the equality says something
    assert est.extras["initial_state"]["source"] == "groundtruth"


# both, and the initial-state policy ---------------------------------------------------------


@pytest.mark.parametrize("cls", [ImuOnly, ZeroMotion], ids=["imu-only", "zero-motion"])
def test_without_ground_truth_the_run_fails_with_a_reason(seq, cls):
    with pytest.raises(EstimatorFailure, match="no ground truth"):
        cls().run(seq.with_(groundtruth=None), {})


@pytest.mark.parametrize("cls", [ImuOnly, ZeroMotion], ids=["imu-only", "zero-motion"])
def test_estimator_attributes_and_documented_params(cls):
    est = cls()
    assert isinstance(est.name, str) and isinstance(est.version, str)
    assert list(est.describe_params()) == list(est.default_params())


def test_frames_before_the_ground_truth_get_no_pose(motion):
    seq = analytic_sequence(motion, 3.0)
    gt = seq.groundtruth
    late = gt.select(gt.trajectory.t_ns >= seq.camera_t_imu_ns()[4] - 3_000_000)
    cut = seq.with_(groundtruth=late)
    init = initialise(cut)
    assert init.frame_index == 4
    for cls in (ImuOnly, ZeroMotion):
        est = cls().run(cut, {})
        np.testing.assert_array_equal(est.trajectory.t_ns, seq.camera_t_imu_ns()[4:])
        assert est.extras["initial_state"]["frame_index"] == 4


def test_no_frame_inside_the_ground_truth_is_a_failure(motion):
    seq = analytic_sequence(motion, 3.0)
    gt = seq.groundtruth
    after = gt.select(gt.trajectory.t_ns > seq.camera_t_imu_ns()[-1])
    with pytest.raises(EstimatorFailure, match="inside the ground-truth span"):
        initialise(seq.with_(groundtruth=after))


def test_merge_params_converts_and_rejects():
    d = {"a": 1.0, "n": 3, "flag": False, "s": "x"}
    assert merge_params(d, None, "e") == d
    got = merge_params(d, {"a": "2.5", "n": "4", "flag": "true", "s": "y"}, "e")
    assert got == {"a": 2.5, "n": 4, "flag": True, "s": "y"}
    for bad in ({"n": "4.5"}, {"a": "abc"}, {"flag": "maybe"}, {"a": True}, {"s": 3}):
        with pytest.raises(ConfigError, match=f"parameter '{next(iter(bad))}'"):
            merge_params(d, bad, "e")
