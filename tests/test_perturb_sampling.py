"""Seeded draws: exact ΔR angle, vMF concentration, determinism, independence across kinds."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from vio_bench.core import so3
from vio_bench.perturb import draw, parse
from vio_bench.perturb.sampling import kind_hash, rng_for, vmf_axis


@pytest.mark.parametrize("angle", [0.0, 0.5, 5.0, 10.0, 15.0, 90.0, 179.0, 180.0])
def test_rotation_has_exactly_the_given_angle(angle):
    for seed in range(20):
        d = draw(f"rot={angle}deg", seed)
        assert so3.is_rotation(d.R_I_S, tol=1e-12)
        # the quaternion route is well conditioned at every angle (arccos of the trace is not
        # near 180 deg)
        got = math.degrees(float(np.linalg.norm(so3.log(d.R_I_S))))
        assert got == pytest.approx(angle, abs=1e-9)
        assert np.linalg.norm(d.rot_axis) == pytest.approx(1.0, abs=1e-12)
        if 0 < angle < 180:
            # the rotation is about the drawn axis
            assert np.allclose(d.R_I_S @ d.rot_axis, d.rot_axis, atol=1e-12)
            rotvec = so3.log(d.R_I_S)
            assert np.allclose(rotvec, math.radians(angle) * d.rot_axis, atol=1e-9)


def _mean_alignment(spec: str, mu: np.ndarray, n: int = 400) -> float:
    return float(np.mean([draw(spec, s).rot_axis @ mu for s in range(n)]))


def test_vmf_with_large_kappa_concentrates_the_axis_around_mu():
    mu = np.array([1.0, 2.0, -2.0]) / 3.0
    concentrated = _mean_alignment("rot=10deg:kappa=200:mu=1,2,-2", mu)
    uniform = _mean_alignment("rot=10deg", mu)
    # E[mu . axis] = coth(kappa) - 1/kappa: 0.995 for kappa=200, 0 for the uniform axis
    assert concentrated > 0.98
    assert abs(uniform) < 0.1
    moderate = _mean_alignment("rot=10deg:kappa=5:mu=1,2,-2", mu)
    assert moderate == pytest.approx(1 / math.tanh(5) - 1 / 5, abs=0.03)


def test_uniform_axis_covers_the_sphere():
    axes = np.array([draw("rot=10deg", s).rot_axis for s in range(2000)])
    # mean of a uniform direction is 0 and its second moment is I/3
    assert np.allclose(axes.mean(axis=0), 0.0, atol=0.05)
    assert np.allclose(axes.T @ axes / len(axes), np.eye(3) / 3, atol=0.03)


def test_vmf_axis_kappa_zero_and_positive_are_unit_vectors():
    rng = np.random.default_rng(0)
    for kappa in (0.0, 1e-3, 1.0, 1e4):
        v = vmf_axis(rng, kappa, np.array([0.0, 0.0, 1.0]))
        assert v.shape == (3,) and np.linalg.norm(v) == pytest.approx(1.0)


def test_draws_are_deterministic_per_seed():
    spec = "rot=10deg,trans=5cm,unsync,pp=2px"
    a, b = draw(spec, 11), draw(spec, 11)
    assert np.array_equal(a.R_I_S, b.R_I_S) and np.array_equal(a.p_I_S, b.p_I_S)
    assert a.unsync_offset_ns == b.unsync_offset_ns and a.as_dict() == b.as_dict()
    c = draw(spec, 12)
    assert not np.allclose(a.R_I_S, c.R_I_S)
    assert not np.allclose(a.p_I_S, c.p_I_S)
    assert a.unsync_offset_ns != c.unsync_offset_ns


def test_draws_of_one_kind_do_not_depend_on_the_other_kinds():
    for seed in range(10):
        alone = draw("rot=10deg", seed)
        many = draw("rot=10deg,dt=5ms,trans=1cm,unsync,imu-noise=2,pp=1px", seed)
        assert np.array_equal(alone.R_I_S, many.R_I_S)
        t_alone = draw("trans=1cm", seed)
        assert np.array_equal(t_alone.p_I_S, many.p_I_S)
        assert draw("unsync", seed).unsync_offset_ns == many.unsync_offset_ns


def test_a_sweep_shares_one_axis_per_seed():
    axes = [draw(f"rot={a}deg", 5).rot_axis for a in (1, 5, 10, 15)]
    for ax in axes[1:]:
        assert np.array_equal(ax, axes[0])
    dirs = [draw(f"trans={c}cm", 5).p_I_S / (c / 100) for c in (1, 2, 5)]
    assert np.allclose(dirs[1], dirs[0]) and np.allclose(dirs[2], dirs[0])


def test_translation_has_exactly_the_given_length():
    for seed in range(20):
        assert np.linalg.norm(draw("trans=5cm", seed).p_I_S) == pytest.approx(0.05, rel=1e-12)


def test_unsync_draws_stay_in_their_ranges_and_take_both_signs():
    d = [draw("unsync", s) for s in range(200)]
    offsets = np.array([x.unsync_offset_ns for x in d])
    drifts = np.array([x.unsync_drift_ppm for x in d])
    assert np.all((np.abs(offsets) >= 500_000_000) & (np.abs(offsets) <= 2_000_000_000))
    assert np.all((np.abs(drifts) >= 100) & (np.abs(drifts) <= 1000))
    assert (offsets > 0).any() and (offsets < 0).any() and (drifts > 0).any() and (drifts < 0).any()
    custom = [draw("unsync:offset=10:20ms:drift=5ppm", s) for s in range(50)]
    assert all(10_000_000 <= abs(x.unsync_offset_ns) <= 20_000_000 for x in custom)
    assert all(abs(x.unsync_drift_ppm) == 5.0 for x in custom)


def test_seed_streams_are_stable_and_separate():
    # the stream seeds are part of reproducibility across versions: fixed values
    assert kind_hash("rot") == 5081672139954783447
    assert kind_hash("trans") == 1636344672017909924
    a = rng_for(3, "rot").random()
    assert a == rng_for(3, "rot").random()
    assert a != rng_for(3, "trans").random()
    assert a != rng_for(3, "rot", 1).random()
    assert rng_for(-1, "rot").random() == rng_for(2**64 - 1, "rot").random()


def test_draw_record_is_json_serialisable_and_describes_the_draws():
    d = draw("rot=10deg,trans=2cm,dt=-3ms,unsync,pp=2px,imu-noise=2", 4)
    rec = json.loads(json.dumps(d.as_dict()))
    assert set(rec) == {"rot", "trans", "dt", "unsync", "pp", "imu-noise"}
    assert np.allclose(so3.exp(np.array(rec["rot"]["rotvec_rad"])), d.R_I_S, atol=1e-12)
    assert np.allclose(rec["trans"]["p_I_S_m"], d.p_I_S)
    assert rec["dt"]["dt_ns"] == -3_000_000
    truth = d.sensor_truth_kwargs()
    assert set(truth) == {"R_I_S", "p_I_S", "camera_dt_ns"} and truth["camera_dt_ns"] == -3_000_000


def test_empty_spec_draws_identity():
    d = draw(parse("none"), 0)
    assert np.array_equal(d.R_I_S, np.eye(3)) and not d.p_I_S.any() and d.camera_dt_ns == 0
    assert d.as_dict() == {}


def test_the_kitti_sync_preset_draws_a_signed_offset_in_its_range_and_no_drift():
    d = [draw("kitti-sync", seed) for seed in range(40)]
    offsets = np.array([x.unsync_offset_ns for x in d])
    assert np.all((np.abs(offsets) >= 5_000_000) & (np.abs(offsets) <= 20_000_000))
    assert (offsets > 0).any() and (offsets < 0).any()
    assert all(x.unsync_drift_ppm == 0.0 for x in d)
    assert d[0].as_dict()["unsync"]["jitter_std_ns"] == 1_000_000
