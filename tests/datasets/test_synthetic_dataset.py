"""The synthetic dataset: determinism, the on-disk cache, splits, names, plugin behaviour."""

from __future__ import annotations

import os
import pickle
from pathlib import Path

import numpy as np
import pytest

from vio_bench.core.errors import ConfigError
from vio_bench.datasets.synthetic import SensorTruth, open_dataset, simulate
from vio_bench.datasets.synthetic import cache as cache_mod
from vio_bench.datasets.synthetic.presets import PRESETS, SPLIT_SEED_BASE, get_preset

SEED = 3_000_000
ARRAY_FIELDS = ("t_ns", "gyro", "accel")


def _same(a, b) -> bool:
    ga, gb = a.groundtruth, b.groundtruth
    return (
        a.id == b.id
        and all(np.array_equal(getattr(a.imu, f), getattr(b.imu, f)) for f in ARRAY_FIELDS)
        and np.array_equal(a.camera.t_ns, b.camera.t_ns)
        and np.array_equal(ga.trajectory.p, gb.trajectory.p)
        and np.array_equal(ga.trajectory.q_xyzw, gb.trajectory.q_xyzw)
        and np.array_equal(ga.v_W, gb.v_W)
        and np.array_equal(ga.gyro_bias, gb.gyro_bias)
        and np.array_equal(ga.accel_bias, gb.accel_bias)
        and np.array_equal(a.camera.loader.T_W_C, b.camera.loader.T_W_C)
    )


def _cache_files(root: Path) -> list[Path]:
    d = root / "synthetic"
    return sorted(d.iterdir()) if d.is_dir() else []


def test_bit_identical_with_and_without_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("VIO_BENCH_CACHE_DIR", str(tmp_path / "a"))
    first = simulate("euroc-like", SEED, 4.0, image_noise_std=2.0)  # generated
    again = simulate("euroc-like", SEED, 4.0, image_noise_std=2.0)  # from the cache
    monkeypatch.setenv("VIO_BENCH_CACHE_DIR", str(tmp_path / "b"))
    fresh = simulate("euroc-like", SEED, 4.0, image_noise_std=2.0)  # generated again
    assert _same(first, again) and _same(first, fresh)
    for k in (0, 11, 79):
        assert np.array_equal(first.camera.frame(k), fresh.camera.frame(k))
    assert not np.array_equal(first.camera.frame(0), first.camera.frame(1))
    other = simulate("euroc-like", SEED + 1, 4.0)
    assert not np.allclose(other.imu.accel[:100], first.imu.accel[:100])


def test_cache_is_written_atomically_and_survives_corruption(tmp_path, monkeypatch, caplog):
    monkeypatch.setenv("VIO_BENCH_CACHE_DIR", str(tmp_path))
    seq = simulate("kitti-like", SEED, 3.0)
    files = _cache_files(tmp_path)
    assert [f.suffix for f in files] == [".npz"]  # no temporary file left behind
    assert files[0].stem == seq.meta["cache_key"]
    files[0].write_bytes(b"not an npz file")
    again = simulate("kitti-like", SEED, 3.0)
    assert "ignoring unreadable cache file" in caplog.text
    assert _same(seq, again)
    assert cache_mod.load(seq.meta["cache_key"], {"anything": 1}) is None  # foreign params
    assert len(_cache_files(tmp_path)) == 1


def test_cache_key_covers_every_option():
    base = {"preset": "euroc-like", "seed": 1, "duration_ns": 10, "truth": SensorTruth().to_dict(),
            "imu_noise": True, "resolution": [320, 240], "image_noise_std": 0.0,
            "distortion": False}
    key = cache_mod.cache_key(base)
    assert cache_mod.cache_key(dict(base)) == key
    changes = {"seed": 2, "duration_ns": 11, "imu_noise": False, "resolution": [160, 120],
               "image_noise_std": 1.0, "distortion": True,
               "truth": SensorTruth(camera_dt_ns=1).to_dict(), "preset": "kitti-like",
               "traffic": True}
    keys = {cache_mod.cache_key({**base, k: v}) for k, v in changes.items()}
    assert key not in keys and len(keys) == len(changes)


def test_cache_dir_defaults_to_the_user_cache(monkeypatch):
    monkeypatch.delenv("VIO_BENCH_CACHE_DIR", raising=False)
    import platformdirs

    assert cache_mod.cache_root() == Path(platformdirs.user_cache_dir("vio-bench"))
    monkeypatch.setenv("VIO_BENCH_CACHE_DIR", "/some/where")
    assert cache_mod.cache_root() == Path("/some/where")


def test_shorter_sequences_are_prefixes(tmp_path, monkeypatch):
    monkeypatch.setenv("VIO_BENCH_CACHE_DIR", str(tmp_path))
    short = simulate("euroc-like", SEED, 5.0)
    long = simulate("euroc-like", SEED, 12.0)
    n, m = len(short.imu), len(short.camera)
    assert np.array_equal(long.imu.accel[:n], short.imu.accel)
    assert np.array_equal(long.groundtruth.trajectory.p[:n], short.groundtruth.trajectory.p)
    assert np.array_equal(long.camera.t_ns[:m], short.camera.t_ns)
    assert np.array_equal(long.camera.frame(m - 1), short.camera.frame(m - 1))


def test_streams_rates_and_alignment(tmp_path, monkeypatch):
    monkeypatch.setenv("VIO_BENCH_CACHE_DIR", str(tmp_path))
    for preset, imu_hz, cam_hz, size in (("euroc-like", 200, 20, (320, 240)),
                                        ("kitti-like", 100, 10, (620, 188))):
        seq = simulate(preset, SEED, 6.0)
        assert seq.imu.rate_hz() == pytest.approx(imu_hz)
        assert seq.camera.rate_hz() == pytest.approx(cam_hz)
        assert (seq.camera.width, seq.camera.height) == size
        assert seq.camera.frame(0).shape == size[::-1] and seq.camera.frame(0).dtype == np.uint8
        assert len(seq.groundtruth.trajectory) == len(seq.imu)
        assert np.isin(seq.camera.t_ns, seq.imu.t_ns).all()  # exposures on IMU samples
        assert seq.duration_s == pytest.approx(6.0)
        state = seq.initial_state()
        assert state.t_ns == 0 and np.linalg.norm(state.v_W) > 0.05


def test_options_change_what_they_should(tmp_path, monkeypatch):
    monkeypatch.setenv("VIO_BENCH_CACHE_DIR", str(tmp_path))
    seq = simulate("euroc-like", SEED, 2.0, resolution=(160, 120), distortion=True)
    assert seq.camera.frame(3).shape == (120, 160)
    assert seq.calib.camera.has_distortion and seq.calib.camera.width == 160
    assert seq.id == "synthetic/euroc-like/test-0,duration=2,resolution=160x120,distortion=1"
    plain = simulate("euroc-like", SEED, 2.0)
    assert np.array_equal(plain.imu.accel, seq.imu.accel)
    with pytest.raises(ConfigError):
        simulate("euroc-like", SEED, -1.0)
    with pytest.raises(ConfigError):
        simulate("mars-like", SEED, 1.0)
    with pytest.raises(ConfigError):
        simulate("euroc-like", -3, 1.0)
    with pytest.raises(ConfigError, match="traffic is an option of a car's preset"):
        simulate("euroc-like", SEED, 1.0, traffic=True)
    slow = simulate("kitti-like", SEED, 2.0, traffic=True)
    assert slow.id == "synthetic/kitti-like/test-0,duration=2,traffic=1" and slow.meta["traffic"]
    assert not simulate("kitti-like", SEED, 2.0).meta["traffic"]


def test_meta_records_provenance(tmp_path, monkeypatch):
    monkeypatch.setenv("VIO_BENCH_CACHE_DIR", str(tmp_path))
    truth = SensorTruth(p_I_S=[0.0, 0.01, 0.0], camera_dt_ns=2_000_000)
    seq = simulate("euroc-like", SEED + 1, 3.0, truth=truth)
    m = seq.meta
    assert m["dataset"] == "synthetic" and m["preset"] == "euroc-like"
    assert m["seed"] == SEED + 1 and m["split"] == "test" and m["name"] == "test-1"
    assert m["duration_s"] == 3.0 and SensorTruth.from_dict(m["truth"]) == truth
    assert m["cache_key"] == _cache_files(tmp_path)[0].stem
    assert seq.id.startswith("synthetic/euroc-like/test-1,duration=3,truth=")
    custom = simulate("euroc-like", 123, 60.0, imu_noise=False)
    assert custom.id == "synthetic/euroc-like/seed-123,imu_noise=0"
    assert custom.meta["split"] == "custom"


def test_only_the_car_declares_a_forward_axis_and_drives_along_it(tmp_path, monkeypatch):
    monkeypatch.setenv("VIO_BENCH_CACHE_DIR", str(tmp_path))
    assert simulate("euroc-like", SEED, 3.0).vehicle_forward_axis() is None
    car = simulate("kitti-like", SEED, 10.0)
    forward = car.vehicle_forward_axis()
    np.testing.assert_array_equal(forward, [1.0, 0.0, 0.0])
    gt = car.groundtruth
    v_I = np.einsum("nji,nj->ni", gt.trajectory.R, gt.v_W)  # R_W_I^T v_W
    across = v_I - np.outer(v_I @ forward, forward)
    assert np.median(v_I @ forward) > 4.0  # driving at 5-15 m/s
    assert np.sqrt(np.mean(np.sum(across**2, axis=1))) < 0.1  # measured 0.02 m/s (60 s)


def test_splits_have_disjoint_seeds():
    for preset in PRESETS:
        seeds = {}
        for split in SPLIT_SEED_BASE:
            ds = open_dataset(f"{preset}/{split}")
            seeds[split] = {ds.resolve(n)[1] for n in ds.sequence_names()}
        assert len(seeds["train"]) >= 48 and len(seeds["val"]) >= 2
        assert seeds["train"].isdisjoint(seeds["val"]) and seeds["train"].isdisjoint(seeds["test"])
        assert seeds["val"].isdisjoint(seeds["test"])
        test = open_dataset(preset)
        assert len(test.sequence_names()) >= 2
        assert all(test.resolve(n)[2] == 60.0 for n in test.sequence_names())
    # an index beyond any listed sequence still never reaches another split's seeds
    ds = open_dataset("euroc-like/train")
    assert ds.resolve("train-999")[1] not in {ds.resolve(f"test-{k}")[1] for k in range(1000)}


def test_open_dataset_parses_its_argument():
    ds = open_dataset(None)
    assert (ds.name, ds.preset.name, ds.split) == ("synthetic", "euroc-like", "test")
    assert ds.sequence_names() == ["test-0", "test-1"]
    ds = open_dataset("kitti-like")
    assert ds.preset.name == "kitti-like" and ds.split == "test"
    ds = open_dataset("euroc-like/train,duration=20,resolution=160x120,image_noise=1.5,"
                      "distortion=1,imu_noise=0")
    o = ds.options
    assert ds.split == "train" and len(ds.sequence_names()) == 48
    assert (o.duration_s, o.resolution, o.image_noise_std, o.distortion, o.imu_noise) == (
        20.0, (160, 120), 1.5, True, False)
    assert open_dataset("val").split == "val"
    assert open_dataset("kitti-like/train,traffic=1").options.traffic
    assert not open_dataset("kitti-like/train").options.traffic
    assert ds.resolve("kitti-like/seed-7") == ("kitti-like", 7, 20.0)
    assert ds.resolve("synthetic/euroc-like/test-1")[1] == SPLIT_SEED_BASE["test"] + 1
    for bad in ("mars-like", "euroc-like/holdout", "euroc-like,speed=3", "euroc-like,duration"):
        with pytest.raises(ConfigError):
            open_dataset(bad)
    for bad in ("test_0", "holdout-1", "seed-x"):
        with pytest.raises(ConfigError):
            ds.resolve(bad)


def test_dataset_loads_by_name(tmp_path, monkeypatch):
    monkeypatch.setenv("VIO_BENCH_CACHE_DIR", str(tmp_path))
    ds = open_dataset("kitti-like/test,duration=2")
    seq = ds.load("test-1")
    assert seq.id == "synthetic/kitti-like/test-1,duration=2"
    assert seq.meta["seed"] == SPLIT_SEED_BASE["test"] + 1
    assert len(seq.imu) == 201 and len(seq.camera) == 21


def test_registered_as_dataset_plugin(tmp_path, monkeypatch):
    from vio_bench.registry import default_datasets

    reg = default_datasets()
    if "synthetic" not in reg.names():
        pytest.skip("vio-bench is not installed with its entry points")
    ds = reg.open("synthetic:euroc-like/val")
    assert ds.sequence_names()[0] == "val-0"


def test_frame_loader_pickles_and_returns_read_only_frames(tmp_path, monkeypatch):
    monkeypatch.setenv("VIO_BENCH_CACHE_DIR", str(tmp_path))
    seq = simulate("euroc-like", SEED, 2.0)
    img = seq.camera.frame(5)
    assert not img.flags.writeable
    loader = pickle.loads(pickle.dumps(seq.camera.loader))
    assert np.array_equal(loader(5), img)
    assert os.path.getsize(next(iter(_cache_files(tmp_path)))) < 2_000_000
    assert get_preset("euroc-like").calibration().camera == seq.calib.camera
