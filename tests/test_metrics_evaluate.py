"""The metric row: keys, association counts, NaN handling, and known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vio_bench.core import Estimate, GroundTruth, Trajectory, sec_to_ns, so3
from vio_bench.metrics import (
    METRIC_KEYS,
    MetricError,
    apply_similarity,
    associate,
    ate,
    evaluate,
    kitti_segment_errors,
)
from vio_bench.metrics.alignment import rot_z


def curve(rate_hz: float, t0_s: float, t1_s: float) -> Trajectory:
    """A fixed smooth 3-D curve (about 2 m/s) sampled at ``rate_hz`` over ``[t0_s, t1_s]``."""
    t = np.arange(t0_s, t1_s + 1e-9, 1.0 / rate_hz)
    p = np.c_[30 * np.sin(0.05 * t), 20 * np.sin(0.07 * t + 1), 2 * np.sin(0.2 * t) + 0.1 * t]
    w = np.c_[0.1 * np.sin(0.3 * t), 0.1 * np.cos(0.2 * t), 0.04 * t]
    return Trajectory(sec_to_ns(t), p, so3.rotvec_to_quat(w))


GT = curve(200.0, 0.0, 60.0)  # ground truth at 200 Hz


def estimate_like(seed: int = 0, t0_s: float = -2.0, t1_s: float = 63.0) -> Trajectory:
    """20 Hz poses from before the ground truth starts to after it ends, with drift."""
    truth = curve(20.0, t0_s, t1_s)
    rng = np.random.default_rng(seed)
    n = len(truth)
    p = truth.p + np.cumsum(rng.normal(0, 0.02, (n, 3)), axis=0)
    q = so3.quat_multiply(truth.q_xyzw, so3.rotvec_to_quat(rng.normal(0, 0.01, (n, 3))))
    return apply_similarity(Trajectory(truth.t_ns, p, q), rot_z(0.3), np.array([1.0, 2.0, 0.0]))


def test_row_has_exactly_the_documented_keys_and_types():
    row = evaluate(estimate_like(), GT)
    assert tuple(row) == METRIC_KEYS
    for key, value in row.items():
        if key in ("n_matched", "n_dropped", "kitti_n_segments"):
            assert type(value) is int, key
        else:
            assert type(value) is float, key
    # the path is shorter than the shortest KITTI segment (100 m): those two are NaN, and
    # the NEES, since the estimate has no covariance
    assert 50.0 < row["path_length"] < 100.0 and row["kitti_n_segments"] == 0
    finite = {k for k, v in row.items() if math.isfinite(v)}
    assert finite == set(METRIC_KEYS) - {"kitti_t_pct", "kitti_r_deg_per_100m", "nees_pos",
                                         "nees_rot"}


def test_association_drops_and_counts_poses_outside_the_ground_truth():
    est = estimate_like()
    row = evaluate(est, GT)
    inside = (est.t_ns >= GT.t_ns[0]) & (est.t_ns <= GT.t_ns[-1])
    assert row["n_dropped"] == int((~inside).sum()) == 40 + 60  # 2 s before, 3 s after, 20 Hz
    assert row["n_matched"] + row["n_dropped"] == len(est)
    assert row["duration_s"] == pytest.approx(60.0)
    pair = associate(est, GT)
    np.testing.assert_array_equal(pair.estimate.t_ns, est.t_ns[inside])
    np.testing.assert_allclose(pair.reference.p, GT.interpolate(est.t_ns[inside]).p)
    assert row["path_length"] == pytest.approx(pair.reference.path_length())
    near = evaluate(est, GT, association="nearest", max_diff_ns=1_000_000)
    assert near["n_matched"] == row["n_matched"]  # 20 Hz stamps land on 200 Hz stamps
    assert near["ate_se3"] == pytest.approx(row["ate_se3"], rel=1e-6)


def test_reference_gaps_can_drop_estimate_poses():
    holed = GT.select((GT.t_ns < sec_to_ns(20.0)) | (GT.t_ns > sec_to_ns(25.0)))
    est = estimate_like()
    full = associate(est, holed)
    gapped = associate(est, holed, max_gap_ns=50_000_000)
    # the reference jumps from 19.995 s to 25.005 s: estimate stamps 20.00 ... 25.00 s drop
    assert gapped.n_dropped - full.n_dropped == 101
    with pytest.raises(MetricError, match="association"):
        associate(est, holed, method="bogus")


def test_ate_keys_agree_with_the_ate_function():
    est = estimate_like(1)
    row = evaluate(est, GT, alignment="se3")
    pair = associate(est, GT)
    for name in ("posyaw", "se3", "sim3", "none"):
        assert row[f"ate_{name}"] == ate(pair.estimate, pair.reference, alignment=name).trans.rmse
    se3 = ate(pair.estimate, pair.reference, alignment="se3")
    assert row["ate_rmse"] == row["ate_se3"]
    assert row["ate_median"] == se3.trans.median and row["ate_max"] == se3.trans.max
    assert row["are_rmse_deg"] == se3.rot.rmse
    posyaw = ate(pair.estimate, pair.reference, alignment="posyaw")
    assert row["are_posyaw_deg"] == posyaw.rot.rmse
    assert row["ate_posyaw"] >= row["ate_se3"] >= row["ate_sim3"]


def test_final_position_error_of_a_constant_velocity_drift():
    truth = curve(20.0, 0.0, 60.0)
    v = np.array([0.01, -0.02, 0.005])  # m/s
    t_s = (truth.t_ns - truth.t_ns[0]) / 1e9
    est = Trajectory(truth.t_ns, truth.p + t_s[:, None] * v, truth.q_xyzw)
    # the world frame of the estimate is irrelevant: the first pose is aligned exactly
    est = apply_similarity(est, so3.exp(np.array([0.1, 0.2, 0.3])), np.array([5.0, 0, 0]))
    row = evaluate(Estimate(est), GroundTruth(GT))
    assert row["final_position_error"] == pytest.approx(np.linalg.norm(v) * 60.0, rel=1e-9)
    expected_pct = 100 * row["final_position_error"] / row["path_length"]
    assert row["final_position_error_pct"] == pytest.approx(expected_pct)


def test_non_finite_estimate_raises_a_clear_value_error():
    est = estimate_like()
    p = np.array(est.p)
    p[123, 1] = np.nan
    bad = Trajectory(est.t_ns, p, est.q_xyzw)
    with pytest.raises(ValueError, match="index 123"):
        evaluate(bad, GT)
    q = np.array(est.q_xyzw)
    q[5] = np.inf
    with np.errstate(invalid="ignore"):
        inf_q = Trajectory(est.t_ns, est.p, q)
    with pytest.raises(MetricError, match="non-finite"):
        evaluate(inf_q, GT)


def test_no_overlap_raises():
    with pytest.raises(MetricError, match="no estimate pose"):
        evaluate(estimate_like(t0_s=70.0, t1_s=80.0), GT)


def test_kitti_keys_on_a_long_path_and_nan_on_a_short_one():
    n = 3001  # 1500 m straight line with a 2 % scale error
    p = np.c_[np.arange(n) * 0.5, np.zeros(n), np.zeros(n)]
    q = np.tile([0, 0, 0, 1.0], (n, 1))
    ref = Trajectory(np.arange(n, dtype=np.int64) * 10**8, p, q)
    est = Trajectory(ref.t_ns, 1.02 * p, q)
    row = evaluate(est, ref)
    kitti = kitti_segment_errors(est, ref)
    assert row["kitti_t_pct"] == pytest.approx(kitti.t_pct) and 2.0 < row["kitti_t_pct"] < 2.02
    assert row["kitti_r_deg_per_100m"] == 0.0
    assert row["kitti_n_segments"] == kitti.n_segments > 0
    # an exact line makes se3/sim3 undetermined: NaN in the row, the chosen posyaw is fine
    assert math.isnan(row["ate_se3"]) and math.isnan(row["ate_sim3"])
    assert row["ate_posyaw"] > 0
    with pytest.raises(MetricError, match="collinear"):
        evaluate(est, ref, alignment="se3")
    short = evaluate(est.select(slice(0, 150)), ref)
    assert math.isnan(short["kitti_t_pct"]) and short["kitti_n_segments"] == 0
    shorter = evaluate(est.select(slice(0, 150)), ref, kitti_lengths_m=(10.0, 20.0))
    assert 2.0 < shorter["kitti_t_pct"] < 2.2


def test_rpe_keys_follow_the_requested_lengths():
    est = estimate_like(2)
    default = evaluate(est, GT)
    explicit = evaluate(est, GT, rpe_lengths_m=[5.0])
    assert default["rpe_trans"] != explicit["rpe_trans"]
    assert explicit["rpe_trans_pct"] == pytest.approx(100 * explicit["rpe_trans"] / 5.0)
