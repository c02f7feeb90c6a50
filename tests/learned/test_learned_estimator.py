"""The vinet / vinet-aug / vnet plugins: checkpoint selection, initial state, causality."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from vio_bench import perturb
from vio_bench.core.errors import ConfigError, EstimatorFailure
from vio_bench.datasets.synthetic import simulate
from vio_bench.learned import estimator as est_mod
from vio_bench.learned.checkpoint import read_card, save_checkpoint
from vio_bench.learned.config import preset_config
from vio_bench.learned.data import prepare_sequence
from vio_bench.learned.estimator import VINetAugEstimator, VINetEstimator, VNetEstimator
from vio_bench.learned.inference import predict_arrays, world_poses
from vio_bench.learned.model import VINet
from vio_bench.registry import EstimatorRegistry

T_OFFSET_NS = 2_000_000


@pytest.fixture(scope="module")
def seq():
    s = simulate("euroc-like", 31, 2.0, resolution=(80, 60))
    cam = s.camera.with_stamps(s.camera.t_ns + np.int64(T_OFFSET_NS))
    return s.with_(camera=cam, calib=s.calib.with_(t_offset_ns=T_OFFSET_NS))


def _checkpoint(tmp_path, kind="vinet", name="m"):
    torch.manual_seed(5)
    m = VINet(preset_config("tiny", kind))
    torch.nn.init.normal_(m.head.weight, std=0.3)
    return save_checkpoint(m, tmp_path / f"{name}.pt", {"name": name,
                                                        "data": {"camera_rate_hz": 20.0}})


def test_missing_checkpoint_names_the_file_and_the_training_command(tmp_path, monkeypatch, seq):
    monkeypatch.setattr(est_mod, "CHECKPOINT_DIR", tmp_path / "checkpoints")
    with pytest.raises(EstimatorFailure) as err:
        VINetAugEstimator().run(seq, {})
    msg = str(err.value)
    assert str(tmp_path / "checkpoints" / "vinet-aug.pt") in msg
    assert str(tmp_path / "checkpoints" / "vinet-aug.json") in msg
    assert "vio-bench train vinet" in msg and "--augment rot=0:20deg" in msg
    assert "checkpoints/README.md" in msg and "vio-bench train --recipe vinet-aug" in msg
    with pytest.raises(ConfigError, match="nope.pt"):
        VINetEstimator().run(seq, {"checkpoint": str(tmp_path / "nope.pt")})


def test_a_shipped_checkpoint_is_recorded_relative_to_the_package(tmp_path, monkeypatch, seq):
    shipped = tmp_path / "checkpoints"
    shipped.mkdir()
    _checkpoint(shipped, name="vinet")
    monkeypatch.setattr(est_mod, "CHECKPOINT_DIR", shipped)
    assert VINetEstimator().run(seq, {}).extras["checkpoint"] == (
        "vio_bench/learned/checkpoints/vinet.pt")
    other = _checkpoint(tmp_path, name="mine")
    assert VINetEstimator().run(seq, {"checkpoint": str(other)}).extras["checkpoint"] == str(other)


def test_one_pose_per_frame_from_the_initial_state(tmp_path, seq):
    path = _checkpoint(tmp_path)
    e = VINetEstimator().run(seq, {"checkpoint": str(path), "imu_bias": "none"})
    traj = e.trajectory
    np.testing.assert_array_equal(traj.t_ns, seq.camera_t_imu_ns())
    T0 = seq.initial_state(int(seq.camera_t_imu_ns()[0])).T_W_I
    np.testing.assert_allclose(traj.as_matrices()[0], T0, atol=1e-9)
    assert traj.is_finite() and e.status == "ok"
    t = seq.camera_t_imu_ns()
    n_between = np.count_nonzero((seq.imu.t_ns > t[0]) & (seq.imu.t_ns <= t[-1]))
    assert e.extras["n_imu_samples"] == n_between
    assert e.extras["initial_state"]["frame_index"] == 0
    json.dumps(dict(e.extras))
    # the streaming run equals the chunked whole-sequence prediction
    model = VINet(preset_config("tiny"))
    model.load_state_dict(torch.load(path, weights_only=True))
    arr = prepare_sequence(seq, model.cfg.input_hw)
    want = world_poses(arr.T_W_I[0], predict_arrays(model, arr, chunk=7))
    np.testing.assert_allclose(traj.as_matrices(), want, atol=1e-6)
    assert np.linalg.norm(want[-1, :3, 3] - want[0, :3, 3]) > 1e-3  # it does move


def test_gyro_alignment_streams_like_the_whole_sequence_and_is_reported(tmp_path, seq):
    torch.manual_seed(5)
    m = VINet(preset_config("tiny", gyro_align="gravity"))
    torch.nn.init.normal_(m.head.weight, std=0.3)
    with torch.no_grad():
        torch.nn.init.normal_(m.align_head.weight, std=0.2 / m.cfg.align_gain)
        m.align_head.bias.fill_(0.01)
    path = save_checkpoint(m, tmp_path / "a.pt", {"name": "a", "data": {"camera_rate_hz": 20.0}})
    e = VINetAugEstimator().run(seq, {"checkpoint": str(path), "imu_bias": "none"})
    arr = prepare_sequence(seq, m.cfg.input_hw)
    want = world_poses(arr.T_W_I[0], predict_arrays(m.eval(), arr, chunk=7))
    np.testing.assert_allclose(e.trajectory.as_matrices(), want, atol=1e-6)
    # the last alignment: the head at the direction of every accelerometer sample it was fed
    t = seq.camera_t_imu_ns()
    fed = (seq.imu.t_ns > t[0]) & (seq.imu.t_ns <= t[-1])
    u = seq.imu.accel[fed].sum(0)
    u = torch.tensor(u / np.linalg.norm(u), dtype=torch.float32)
    with torch.no_grad():
        r = (m.align_head(u) * m.cfg.align_gain).numpy()
    np.testing.assert_allclose(e.extras["gyro_align_rotvec_rad"], r, atol=1e-5)
    assert e.extras["gyro_align_deg"] == pytest.approx(np.degrees(np.linalg.norm(r)), abs=1e-4)
    assert "gyro_align_deg" not in VINetEstimator().run(
        seq, {"checkpoint": str(_checkpoint(tmp_path))}).extras


def test_imu_translation_streams_like_the_whole_sequence(tmp_path, seq):
    """The streaming estimator starts the velocity from the initial state and integrates the
    accelerometer per pair exactly as the whole-sequence prediction does."""
    torch.manual_seed(5)
    m = VINet(preset_config("tiny", imu_translation=True))
    torch.nn.init.normal_(m.head.weight, std=0.3)
    with torch.no_grad():
        torch.nn.init.normal_(m.imu_gain_head.weight, std=0.3)
    path = save_checkpoint(m, tmp_path / "t.pt", {"name": "t", "data": {"camera_rate_hz": 20.0}})
    e = VINetEstimator().run(seq, {"checkpoint": str(path), "imu_bias": "none"})
    arr = prepare_sequence(seq, m.cfg.input_hw)
    want = world_poses(arr.T_W_I[0], predict_arrays(m.eval(), arr, chunk=7))
    np.testing.assert_allclose(e.trajectory.as_matrices(), want, atol=1e-6)
    assert np.linalg.norm(want[-1, :3, 3] - want[0, :3, 3]) > 0.1  # the IMU moved it


def test_the_far_frame_streams_like_the_whole_sequence(tmp_path, seq):
    """The streaming estimator derotates the far frame with the sequence's nominal camera and
    carries its history exactly as the whole-sequence prediction does."""
    torch.manual_seed(5)
    m = VINet(preset_config("tiny", far_gap=3))
    torch.nn.init.normal_(m.head.weight, std=0.3)
    with torch.no_grad():
        torch.nn.init.normal_(m.far_head[2].weight, std=0.3)
    path = save_checkpoint(m, tmp_path / "f.pt", {"name": "f", "data": {"camera_rate_hz": 20.0}})
    e = VINetEstimator().run(seq, {"checkpoint": str(path), "imu_bias": "none"})
    arr = prepare_sequence(seq, m.cfg.input_hw)
    assert arr.camera.shape == (2, 3, 3)
    want = world_poses(arr.T_W_I[0], predict_arrays(m.eval(), arr, chunk=7))
    np.testing.assert_allclose(e.trajectory.as_matrices(), want, atol=1e-6)


def _minus_bias(seq, bias):
    imu = seq.imu
    fixed = type(imu)(imu.t_ns, imu.gyro - bias[:3], imu.accel - bias[3:])
    return seq.with_(imu=fixed)


def test_the_initial_biases_come_off_the_samples(tmp_path, seq):
    path = str(_checkpoint(tmp_path))
    st = seq.initial_state(int(seq.camera_t_imu_ns()[0]))
    assert np.abs(st.gyro_bias).max() > 1e-3 and np.abs(st.accel_bias).max() > 1e-3
    runs = {mode: VINetEstimator().run(seq, {"checkpoint": path, "imu_bias": mode})
            for mode in ("imu", "gyro", "none")}
    assert VINetEstimator().default_params()["imu_bias"] == "imu"
    for mode, bias in (("imu", np.concatenate([st.gyro_bias, st.accel_bias])),
                       ("gyro", np.concatenate([st.gyro_bias, np.zeros(3)]))):
        np.testing.assert_allclose(runs[mode].extras["imu_bias_removed"], bias)
        want = VINetEstimator().run(_minus_bias(seq, bias), {"checkpoint": path,
                                                             "imu_bias": "none"})
        np.testing.assert_allclose(runs[mode].trajectory.as_matrices(),
                                   want.trajectory.as_matrices(), atol=1e-9)
    assert runs["none"].extras["imu_bias_removed"] == [0.0] * 6
    moved = runs["imu"].trajectory.as_matrices() - runs["none"].trajectory.as_matrices()
    assert np.abs(moved).max() > 1e-5
    # without biases in the initial state there is nothing to remove
    pose_only = VINetEstimator().run(seq, {"checkpoint": path, "init": "groundtruth-pose-only"})
    assert pose_only.extras["imu_bias_removed"] == [0.0] * 6
    np.testing.assert_allclose(pose_only.trajectory.as_matrices(),
                               runs["none"].trajectory.as_matrices(), atol=1e-12)
    with pytest.raises(ConfigError, match="imu_bias"):
        VINetEstimator().check_params({"imu_bias": "accel"})


def _truncate(seq, t_end_ns):
    keep = seq.camera_t_imu_ns() <= t_end_ns
    gt = seq.groundtruth
    return seq.with_(imu=seq.imu.select(seq.imu.t_ns <= t_end_ns), camera=seq.camera.select(keep),
                     groundtruth=gt.select(gt.trajectory.t_ns <= t_end_ns))


@pytest.mark.parametrize("cls", [VINetEstimator, VNetEstimator])
def test_causal(tmp_path, seq, cls):
    path = _checkpoint(tmp_path, cls.arch)
    full = cls().run(seq, {"checkpoint": str(path)}).trajectory
    t_cut = int(seq.camera_t_imu_ns()[20])
    part = cls().run(_truncate(seq, t_cut), {"checkpoint": str(path)}).trajectory
    assert len(part) == 21
    np.testing.assert_allclose(part.as_matrices(), full.as_matrices()[:21], atol=1e-9)


def test_vnet_ignores_the_imu_and_vinet_reads_it(tmp_path, seq):
    rotated = perturb.apply(seq, "rot=10deg", seed=1)
    p_vnet, p_vinet = _checkpoint(tmp_path, "vnet", "v"), _checkpoint(tmp_path, "vinet", "i")
    a = VNetEstimator().run(seq, {"checkpoint": str(p_vnet)}).trajectory.as_matrices()
    b = VNetEstimator().run(rotated, {"checkpoint": str(p_vnet)}).trajectory.as_matrices()
    np.testing.assert_allclose(a, b, atol=1e-12)
    assert "imu_bias_removed" not in VNetEstimator().run(seq, {"checkpoint": str(p_vnet)}).extras
    c = VINetEstimator().run(seq, {"checkpoint": str(p_vinet)}).trajectory.as_matrices()
    d = VINetEstimator().run(rotated, {"checkpoint": str(p_vinet)}).trajectory.as_matrices()
    assert np.abs(c - d).max() > 1e-4


def test_wrong_kind_and_bad_params_are_config_errors(tmp_path, seq):
    p_vnet = _checkpoint(tmp_path, "vnet", "v")
    with pytest.raises(ConfigError, match="'vnet' model"):
        VINetEstimator().run(seq, {"checkpoint": str(p_vnet)})
    with pytest.raises(ConfigError, match="unknown parameter"):
        VNetEstimator().run(seq, {"bogus": 1})
    with pytest.raises(ConfigError, match="threads"):
        VNetEstimator().run(seq, {"checkpoint": str(p_vnet), "threads": 0})


def test_plugins_pass_the_registry_checks():
    reg = EstimatorRegistry()
    for cls in (VINetEstimator, VINetAugEstimator, VNetEstimator):
        reg.register(cls.name, cls)
        est = reg.create(cls.name)
        assert set(est.default_params()) == {"checkpoint", "init", "imu_bias", "threads",
                                             "max_position_m"}
    assert reg.names() == ["vinet", "vinet-aug", "vnet"]


def test_the_street_models_ship_and_run_only_when_named():
    from vio_bench.registry import default_estimators

    reg = default_estimators()
    for name in ("vinet-kitti", "vnet-kitti"):
        assert name in reg.names() and name not in reg.default_names()
        est = reg.create(name)
        assert "--dataset synthetic:kitti-like" in est.train_command(Path("d"))
        card = read_card(est.checkpoint_path({}))  # the shipped weights and card are there
        assert card["name"] == name and card["data"]["dataset"] == "synthetic:kitti-like"
        assert card["model"]["head_scale"] == [0.1, 1.0] and card["model"]["pose_scale_m"] == 100


def test_the_fingerprint_follows_the_weights_file(tmp_path, monkeypatch):
    from vio_bench.learned.checkpoint import file_sha256

    path = _checkpoint(tmp_path)
    est = VINetEstimator()
    fp = est.fingerprint({"checkpoint": str(path)})
    assert fp == f"{est.version}+weights.{file_sha256(path)[:16]}"
    torch.manual_seed(6)
    save_checkpoint(VINet(preset_config("tiny", "vinet")), path, {"name": "m"})  # retrained
    assert est.fingerprint({"checkpoint": str(path)}) != fp
    monkeypatch.setattr(est_mod, "CHECKPOINT_DIR", tmp_path / "none-here")
    with pytest.raises(EstimatorFailure, match="checkpoint file missing"):
        est.fingerprint({})


@pytest.mark.parametrize("cls", [VINetEstimator, VINetAugEstimator, VNetEstimator])
def test_describe_params_gives_every_default_key_a_meaning(cls):
    est = cls()
    docs = est.describe_params()
    assert list(docs) == list(est.default_params())
    assert all(isinstance(v, str) and len(v) > 10 for v in docs.values())
    assert docs["max_position_m"].endswith("[m]")
    assert f"checkpoints/{est.name}.pt" in docs["checkpoint"]
