"""Frame pairs, IMU grouping, gyro prior, windows and the stateful batcher."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from vio_bench import perturb
from vio_bench.core import se3, so3
from vio_bench.core.errors import ConfigError
from vio_bench.datasets.synthetic import simulate
from vio_bench.learned.batcher import LaneBatcher
from vio_bench.learned.data import (
    bias_vector,
    gt_increments,
    integrate_accel,
    integrate_gyro,
    make_window,
    pair_bounds,
    prepare_sequence,
    resize_frame,
)
from vio_bench.learned.train_data import (
    FrameCache,
    PassMaker,
    load_split,
    preload_frames,
    synthetic_spec,
)


@pytest.fixture(scope="module")
def seq():
    return simulate("euroc-like", 11, 3.0, resolution=(80, 60))


def test_pair_bounds_cover_every_sample_once():
    t_imu = np.arange(0, 1_000_000_000, 5_000_000, dtype=np.int64)  # 200 Hz
    t_f = np.arange(0, 1_000_000_000, 50_000_000, dtype=np.int64) + 2_000_000  # 20 Hz, offset
    s, e = pair_bounds(t_imu, t_f)
    assert np.all(s[1:] == e[:-1])
    assert np.all(e[1:] - s[1:] == 10)
    for k in range(1, len(t_f)):
        got = t_imu[s[k] : e[k]]
        assert np.all(got > t_f[k - 1]) and np.all(got <= t_f[k])
        want = t_imu[(t_imu > t_f[k - 1]) & (t_imu <= t_f[k])]
        assert np.array_equal(got, want)


def test_windows_hold_all_samples_between_frames(seq):
    arr = prepare_sequence(seq, (32, 40))
    w = make_window(arr, 5, 8)
    assert w.images.shape == (9, 32, 40)
    assert np.all(w.imu_len == 10)  # 200 Hz IMU, 20 Hz camera
    assert w.imu.shape == (8, 10, 6)
    t = seq.camera_t_imu_ns()[arr.frame_index]
    for j in range(8):
        k = 5 + j + 1
        m = (seq.imu.t_ns > t[k - 1]) & (seq.imu.t_ns <= t[k])
        np.testing.assert_array_equal(w.imu[j, : w.imu_len[j], :3], seq.imu.gyro[m].astype("f4"))
        np.testing.assert_array_equal(w.imu[j, : w.imu_len[j], 3:], seq.imu.accel[m].astype("f4"))
    total = int(arr.pair_end[-1] - arr.pair_start[1])
    assert total == int(np.count_nonzero((seq.imu.t_ns > t[0]) & (seq.imu.t_ns <= t[-1])))


def test_targets_are_ground_truth_relative_poses(seq):
    arr = prepare_sequence(seq, None)
    xi = gt_increments(arr.T_W_I)
    T_rel = se3.relative(arr.T_W_I[:-1], arr.T_W_I[1:])
    np.testing.assert_allclose(se3.exp(xi), T_rel, atol=1e-12)
    # composing the increments on the right gives back the trajectory
    T = arr.T_W_I[0]
    for k in range(len(xi)):
        T = T @ se3.exp(xi[k])
    np.testing.assert_allclose(T, arr.T_W_I[-1], atol=1e-9)


def test_prepare_sequence_takes_the_initial_biases_off(seq):
    t0 = int(seq.camera_t_imu_ns()[0])
    st = seq.initial_state(t0)
    raw = prepare_sequence(seq, None)
    for mode in ("gyro", "imu"):
        b = bias_vector(st.gyro_bias, st.accel_bias, mode)
        assert np.abs(b[:3]).max() > 1e-3 and (np.abs(b[3:]).max() > 1e-3) == (mode == "imu")
        fixed = seq.with_(imu=type(seq.imu)(seq.imu.t_ns, seq.imu.gyro - b[:3],
                                            seq.imu.accel - b[3:]))
        want, got = prepare_sequence(fixed, None), prepare_sequence(seq, None, imu_bias=mode)
        np.testing.assert_allclose(got.imu, want.imu, atol=1e-6)
        np.testing.assert_allclose(got.gyro_rotvec, want.gyro_rotvec, atol=1e-12)
        assert np.abs(got.gyro_rotvec - raw.gyro_rotvec).max() > 1e-5
    np.testing.assert_array_equal(prepare_sequence(seq, None, imu_bias="none").imu, raw.imu)
    with pytest.raises(ConfigError, match="imu_bias"):
        prepare_sequence(seq, None, imu_bias="accel")


def test_integrate_gyro_constant_rate_and_causality():
    t_imu = np.arange(0, 200_000_000, 5_000_000, dtype=np.int64)
    w = np.array([0.3, -0.2, 0.5])
    g = np.tile(w, (t_imu.size, 1))
    t_f = np.array([0, 50_000_000, 100_000_000, 150_000_000], dtype=np.int64)
    rv = integrate_gyro(t_imu, g, t_f)
    np.testing.assert_allclose(rv[0], 0.0)
    np.testing.assert_allclose(rv[1:], np.tile(w * 0.05, (3, 1)), atol=1e-12)
    empty = integrate_gyro(t_imu[:0], g[:0], t_f)
    np.testing.assert_array_equal(empty, 0.0)
    g2 = g.copy()
    g2[t_imu > 100_000_000] += 5.0  # only later samples change
    np.testing.assert_allclose(integrate_gyro(t_imu, g2, t_f)[:3], rv[:3], atol=1e-15)


def test_integrate_gyro_matches_the_true_rotation(seq):
    arr = prepare_sequence(seq, None)
    noiseless = simulate("euroc-like", 11, 3.0, resolution=(80, 60), imu_noise=False)
    rv = integrate_gyro(noiseless.imu.t_ns, noiseless.imu.gyro, arr.t_ns)
    R_true = se3.relative(arr.T_W_I[:-1], arr.T_W_I[1:])[:, :3, :3]
    err = so3.angle_between(so3.exp(rv[1:]), R_true)
    assert np.degrees(err).max() < 0.05


def test_integrate_gyro_on_a_subset_equals_the_full_run(seq):
    t_f = seq.camera_t_imu_ns()[:6]
    full = integrate_gyro(seq.imu.t_ns, seq.imu.gyro, t_f)
    s, e = pair_bounds(seq.imu.t_ns, t_f)
    for k in range(1, 6):
        lo = max(s[k] - 1, 0)  # the last sample at or before the previous frame, as streamed
        sub = integrate_gyro(seq.imu.t_ns[lo : e[k]], seq.imu.gyro[lo : e[k]], t_f[k - 1 : k + 1])
        np.testing.assert_allclose(sub[1], full[k], atol=1e-14)


def test_integrate_accel_constant_force_and_causality():
    t_imu = np.arange(0, 200_000_000, 5_000_000, dtype=np.int64)
    a = np.array([1.0, -2.0, 9.81])
    acc = np.tile(a, (t_imu.size, 1))
    gyro = np.zeros_like(acc)
    t_f = np.array([0, 50_000_000, 100_000_000, 150_000_000], dtype=np.int64)
    d = integrate_accel(t_imu, gyro, acc, t_f)
    np.testing.assert_allclose(d[0], 0.0)
    np.testing.assert_allclose(d[1:, :3], np.tile(a * 0.05, (3, 1)), atol=1e-12)
    np.testing.assert_allclose(d[1:, 3:6], np.tile(a * 0.05**2 / 2, (3, 1)), atol=1e-12)
    np.testing.assert_allclose(d[1:, 6], 0.05)
    acc2 = acc.copy()
    acc2[t_imu > 100_000_000] += 5.0  # only later samples change
    np.testing.assert_allclose(integrate_accel(t_imu, gyro, acc2, t_f)[:3], d[:3], atol=1e-15)


def test_integrate_accel_predicts_the_true_motion(seq):
    """With the true velocity and gravity of each frame, the noiseless accelerometer's
    integrals give the true translation and velocity of every pair."""
    noiseless = simulate("euroc-like", 11, 3.0, resolution=(80, 60), imu_noise=False)
    arr = prepare_sequence(noiseless, None)
    d = integrate_accel(noiseless.imu.t_ns, noiseless.imu.gyro, noiseless.imu.accel, arr.t_ns)
    dv, dp, dt = d[1:, :3], d[1:, 3:6], d[1:, 6:7]
    v, g = arr.v_I[:-1], arr.g_I[:-1]
    p_true = se3.relative(arr.T_W_I[:-1], arr.T_W_I[1:])[:, :3, 3]
    p_imu = v * dt + 0.5 * g * dt**2 + dp
    assert np.linalg.norm(p_true, axis=1).mean() > 0.02  # pairs that move (about 4 cm)
    np.testing.assert_allclose(p_imu, p_true, atol=1e-5)
    R = se3.relative(arr.T_W_I[:-1], arr.T_W_I[1:])[:, :3, :3]
    v_next = np.einsum("kji,kj->ki", R, v + g * dt + dv)
    np.testing.assert_allclose(v_next, arr.v_I[1:], atol=1e-4)


@pytest.mark.parametrize("src_hw", [(60, 80), (240, 320), (376, 1241), (20, 30)])
def test_resize_any_resolution(src_hw):
    img = (np.arange(src_hw[0] * src_hw[1]) % 251).astype(np.uint8).reshape(src_hw)
    out = resize_frame(img, (32, 40))
    assert out.shape == (32, 40) and out.dtype == np.uint8
    rgb = np.repeat(img[..., None], 3, axis=2)
    assert resize_frame(rgb, (32, 40)).shape == (32, 40)


def _maker(seqs, augment=None):
    return PassMaker(seqs, FrameCache((32, 40)), augment)


def test_frame_cache_keeps_one_copy_and_lets_the_renderer_go():
    seq = simulate("euroc-like", 13, 2.0, resolution=(80, 60))
    loader = seq.camera.loader
    maker = _maker([seq])
    maker.lengths()
    frames = maker.cache.frames(seq)
    arrays = maker(0, np.random.default_rng(0))
    assert np.shares_memory(arrays.images, frames)  # the pass's frames are the cached ones
    assert not frames.flags.writeable
    assert loader._renderer is None and not loader._memo  # no world or textures stay held
    loader(0)
    assert loader._renderer is not None  # (what rendering through the loader itself keeps)
    np.testing.assert_array_equal(arrays.images, prepare_sequence(seq, (32, 40)).images)
    picked = maker.cache.source_for(seq, seq)(np.array([4, 2, 7]))
    np.testing.assert_array_equal(picked, frames[[4, 2, 7]])


def test_frames_loaded_by_worker_processes_are_the_frames_loaded_here():
    spec = synthetic_spec("synthetic:euroc-like", 5, 1, 0.6, 0.6)
    seqs = load_split(spec, "train")
    here, there = FrameCache((32, 40)), FrameCache((32, 40))
    preload_frames(here, spec, "train", seqs, workers=1)
    preload_frames(there, spec, "train", seqs, workers=2, chunk=2)
    for s in seqs:
        assert there.frames(s).shape == (len(s.camera), 32, 40)
        np.testing.assert_array_equal(there.frames(s), here.frames(s))
    assert not np.array_equal(there.frames(seqs[0]), there.frames(seqs[1]))
    with pytest.raises(ValueError, match="expected uint8"):
        there.put(seqs[0], np.zeros((2, 32, 40), np.uint8))


def test_batcher_lanes_walk_consecutive_windows(seq):
    maker = _maker([seq, simulate("euroc-like", 12, 3.0, resolution=(80, 60))])
    lengths = maker.lengths()
    b = LaneBatcher(maker, lengths, batch_size=2, window=5, rng=np.random.default_rng(0))
    batches = [b.next_batch() for _ in range(14)]
    assert bool(batches[0].reset.all())
    for lane in range(2):
        for prev, cur in zip(batches, batches[1:], strict=False):
            if not bool(cur.reset[lane]):
                # the next window starts at the frame where the previous one ended
                assert np.array_equal(prev.images[lane, -1].numpy(), cur.images[lane, 0].numpy())
                np.testing.assert_array_equal(prev.T_W_I[lane, -1], cur.T_W_I[lane, 0])
                np.testing.assert_array_equal(prev.T_W_origin[lane], cur.T_W_origin[lane])
    assert b.passes > 2  # 60 frames, windows of 5: lanes moved on to new passes
    assert len(b) == sum((n - 1) // 5 for n in lengths) // 2


def test_augmented_passes_perturb_the_imu_and_reuse_frames(seq):
    aug = perturb.parse_augment("rot=10:20deg")
    maker = _maker([seq], aug)
    rng = np.random.default_rng(1)
    a, b = maker(0, rng), maker(0, rng)
    plain = prepare_sequence(seq, (32, 40))
    assert not np.allclose(a.imu, plain.imu) and not np.allclose(a.imu, b.imu)
    np.testing.assert_array_equal(a.images, plain.images)
    np.testing.assert_array_equal(a.T_W_I, plain.T_W_I)  # ground truth untouched
    spec, seed = maker.draws[0][1], maker.draws[0][2]
    again = perturb.apply(seq, spec, seed)
    np.testing.assert_allclose(a.imu[:, :3], again.imu.gyro.astype("f4"))
    angle = float(spec.split("=")[1].split("deg")[0])
    assert 10.0 <= angle <= 20.0


def test_redraw_each_window_keeps_frames_and_changes_the_imu(seq):
    maker = _maker([seq], perturb.parse_augment("rot=5:20deg"))
    b = LaneBatcher(maker, maker.lengths(), 1, 5, np.random.default_rng(2),
                    redraw_each_window=True, random_offset=False)
    w1, w2 = b.next_batch(), b.next_batch()
    assert not bool(w2.reset[0])
    np.testing.assert_array_equal(w1.images[0, -1].numpy(), w2.images[0, 0].numpy())
    assert maker.draws[0][1] != maker.draws[1][1] or maker.draws[0][2] != maker.draws[1][2]
    dropping = _maker([seq], perturb.parse_augment("frame-drop=0.1:0.3"))
    b2 = LaneBatcher(dropping, dropping.lengths(), 1, 5, np.random.default_rng(2),
                     redraw_each_window=True)
    b2.next_batch()
    with pytest.raises(ConfigError, match="frame-drop"):
        for _ in range(5):
            b2.next_batch()


def test_a_mix_trains_on_the_same_names_of_each_dataset():
    base = synthetic_spec("synthetic:kitti-like", 2, 1, 1.0, 1.0)
    spec = replace(base, mix=("synthetic:kitti-like,traffic=1",))
    seqs = load_split(spec, "train")
    plain = load_split(base, "train")
    assert [s.id for s in seqs[:2]] == [s.id for s in plain]
    assert [s.id for s in seqs[2:]] == [s.id + ",traffic=1" for s in plain]
    np.testing.assert_array_equal(seqs[0].groundtruth.trajectory.p,
                                  plain[0].groundtruth.trajectory.p)
    assert [s.meta.get("traffic", False) for s in seqs] == [False, False, True, True]
    val = [s.id for s in load_split(spec, "val")]
    assert len(val) == 2 and "val-0" in val[0] and val[1] == val[0] + ",traffic=1"
    assert spec.to_dict()["mix"] == ["synthetic:kitti-like,traffic=1"]
    assert "mix" not in base.to_dict()  # the records of runs without a mix stay as they were
    here, there = FrameCache((24, 32)), FrameCache((24, 32))
    preload_frames(here, spec, "train", seqs, workers=1)
    preload_frames(there, spec, "train", seqs, workers=2, chunk=1)
    for s in seqs:
        np.testing.assert_array_equal(there.frames(s), here.frames(s))
    with pytest.raises(ConfigError, match="more than once"):
        replace(base, mix=("synthetic:kitti-like",))
    same = replace(base, mix=("synthetic:kitti-like,traffic=0",))  # another spec, same data
    with pytest.raises(ConfigError, match="give the same sequence"):
        load_split(same, "val")
