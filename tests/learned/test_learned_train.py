"""Training: the loss goes down, the state is carried between windows, outputs are written."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
import torch

from vio_bench.core.errors import ConfigError
from vio_bench.datasets.synthetic import simulate
from vio_bench.learned.batcher import LaneBatcher
from vio_bench.learned.checkpoint import load_checkpoint
from vio_bench.learned.config import preset_config
from vio_bench.learned.inference import batch_inputs
from vio_bench.learned.losses import (
    JointSchedule,
    LossWeights,
    Updater,
    f2f_loss,
    pose_loss,
    predicted_poses,
    window_targets,
)
from vio_bench.learned.model import VINet
from vio_bench.learned.train import TrainOptions, train_main, train_step
from vio_bench.learned.train_data import FrameCache, PassMaker


@pytest.fixture(scope="module")
def short_seq():
    return simulate("euroc-like", 21, 4.0, resolution=(80, 60))


def _loss_on(model, batch):
    model.eval()
    with torch.no_grad():
        state = model.initial_state(batch.images.shape[0])
        pred, _ = model(**batch_inputs(batch), state=state)
        xi_gt, T_gt = window_targets(batch.T_W_I, batch.T_W_origin, "window")
        w = LossWeights()
        lf = f2f_loss(pred.xi, xi_gt, w)
        lp = pose_loss(predicted_poses(pred.poses, state.pose, "window"), T_gt, w)
    model.train()
    return float(lf), float(lp)


@pytest.mark.parametrize(("loss", "optimizer"),
                         [("joint", "rmsprop"), ("f2f", "rmsprop"), ("joint", "adam")])
def test_training_smoke_loss_decreases(short_seq, loss, optimizer):
    torch.manual_seed(0)
    model = VINet(preset_config("tiny"))
    maker = PassMaker([short_seq], FrameCache(model.cfg.input_hw))
    batcher = LaneBatcher(maker, maker.lengths(), 2, 8, np.random.default_rng(0))
    probe = batcher.next_batch()
    f0, p0 = _loss_on(model, probe)
    up = Updater(model, loss, JointSchedule(lr=2e-3), optimizer=optimizer)
    expected = torch.optim.Adam if optimizer == "adam" else torch.optim.RMSprop
    opts = [o for o in (up.opt_pose, up.opt_f2f) if o is not None]
    assert opts and all(isinstance(o, expected) for o in opts)
    state = model.initial_state(2)
    for i in range(20):
        state, _ = train_step(model, batcher.next_batch(), state, up, LossWeights(), "window",
                              i / 20)
    f1, p1 = _loss_on(model, probe)
    assert f1 < 0.8 * f0
    assert p1 < 0.8 * p0


def test_trainer_carries_the_state_between_windows(short_seq):
    torch.manual_seed(0)
    model = VINet(preset_config("tiny")).eval()
    torch.nn.init.normal_(model.head.weight, std=0.5)
    maker = PassMaker([short_seq], FrameCache(model.cfg.input_hw))
    batcher = LaneBatcher(maker, maker.lengths(), 1, 6, np.random.default_rng(0),
                          random_offset=False)
    b1, b2 = batcher.next_batch(), batcher.next_batch()
    assert bool(b1.reset[0]) and not bool(b2.reset[0])
    seen = []
    forward = model.forward

    def spy(*args, **kw):
        out = forward(*args, **kw)
        seen.append(out[0])
        return out

    model.forward = spy
    up = Updater(model, "joint", JointSchedule(lr=0.0))  # rate 0: weights stay
    state = model.initial_state(1)
    state, _ = train_step(model, b1, state, up, LossWeights(), "window", 0.0)
    state, _ = train_step(model, b2, state, up, LossWeights(), "window", 0.0)
    model.forward = forward
    with torch.no_grad():
        whole, _ = model(
            images=torch.cat([b1.images, b2.images[:, 1:]], 1),
            imu=torch.cat([b1.imu, b2.imu], 1), imu_len=torch.cat([b1.imu_len, b2.imu_len], 1),
            gyro_rotvec=torch.cat([b1.gyro_rotvec, b2.gyro_rotvec], 1))
    torch.testing.assert_close(seen[1].xi.detach(), whole.xi[:, 6:])
    torch.testing.assert_close(seen[1].poses.detach(), whole.poses[:, 6:])


def test_train_main_writes_curves_checkpoint_and_card(tmp_path):
    res = train_main("vinet", preset="tiny", out=tmp_path, loss="joint", epochs=2, minutes=None,
                     seed=3, n_train=2, n_val=1, train_duration_s=2.5, val_duration_s=2.0,
                     batch_size=2, window=6, threads=1)
    assert res.checkpoint == tmp_path / "vinet.pt" and res.checkpoint.is_file()
    assert res.epochs == 2 and res.steps > 0
    rows = list(csv.DictReader(open(res.curves)))
    assert [int(r["epoch"]) for r in rows] == [0, 1, 2]
    assert all(np.isfinite(float(r["val_ate_m"])) for r in rows)
    assert float(rows[1]["lr_f2f"]) > float(rows[1]["lr_pose"])  # early: se(3) rate high
    card = json.loads((tmp_path / "vinet.json").read_text())
    assert card["kind"] == "vinet" and card["preset"] == "tiny" and card["seed"] == 3
    assert card["data"]["train"] == ["train-0", "train-1"] and card["data"]["val"] == ["val-0"]
    assert card["training"]["loss"] == "joint" and card["data"]["augment"] == "none"
    assert "ate_m" in card["validation"] and "git_commit" in card
    model, card2 = load_checkpoint(res.checkpoint)
    assert card2["weights_sha256"] == card["weights_sha256"]
    assert model.cfg == preset_config("tiny")


def test_train_main_validates_every_n_steps_within_an_epoch(tmp_path):
    res = train_main("vinet", preset="tiny", out=tmp_path, epochs=1, minutes=None, n_train=2,
                     n_val=1, train_duration_s=2.5, val_duration_s=2.0, batch_size=2, window=6,
                     threads=1, val_every_steps=2)
    steps = [int(r["step"]) for r in csv.DictReader(open(res.curves))]
    assert res.steps > 4
    assert steps == [0, *range(2, res.steps, 2), res.steps]
    with pytest.raises(ConfigError, match="val_every_steps"):
        TrainOptions(val_every_steps=0)


def test_train_main_stops_after_a_budget_in_iterations(tmp_path):
    res = train_main("vinet", preset="tiny", out=tmp_path, epochs=None, minutes=None, steps=5,
                     n_train=2, n_val=1, train_duration_s=2.5, val_duration_s=2.0,
                     batch_size=2, window=6, threads=1, val_every_steps=2)
    rows = list(csv.DictReader(open(res.curves)))
    assert res.steps == 5 and [int(r["step"]) for r in rows] == [0, 2, 4, 5]
    assert float(rows[-2]["progress"]) == pytest.approx(0.8)
    with pytest.raises(ConfigError, match="steps must be"):
        TrainOptions(steps=0)
    TrainOptions(epochs=None, minutes=None, steps=1)  # a budget on its own


def test_train_main_continues_from_a_whole_checkpoint(tmp_path):
    small = dict(preset="tiny", minutes=None, n_train=1, n_val=1, train_duration_s=2.0,
                 val_duration_s=2.0, batch_size=1, window=8, threads=1)
    first = train_main("vinet", out=tmp_path / "a", epochs=1, **small)
    start, _ = load_checkpoint(first.checkpoint)
    # zero training steps are impossible, so check the weights at the start of the second
    # run through its epoch-0 validation: it must equal the first run's final validation
    second = train_main("vinet", out=tmp_path / "b", epochs=1, lr=1e-12,
                        init_weights=str(first.last_checkpoint), **small)
    rows_a = list(csv.DictReader(open(first.curves)))
    rows_b = list(csv.DictReader(open(second.curves)))
    assert float(rows_b[0]["val_ate_m"]) == pytest.approx(float(rows_a[-1]["val_ate_m"]))
    card = json.loads(second.checkpoint.with_suffix(".json").read_text())
    assert card["training"]["init_encoder_source"] == "checkpoint"
    assert card["training"]["init_weights"] == first.last_checkpoint.name
    assert card["training"]["init_weights_sha256"] is not None
    assert start.cfg == preset_config("tiny")
    with pytest.raises(ConfigError, match="different model"):
        train_main("vnet", out=tmp_path / "c", epochs=1,
                   init_weights=str(first.checkpoint), **small)
    with pytest.raises(ConfigError, match="not both"):
        TrainOptions(init_encoder="a.pt", init_weights="b.pt")
    # a model that only adds the gyro alignment head starts from the plain one's weights
    third = train_main("vinet", out=tmp_path / "d", epochs=1, lr=1e-12,
                       init_weights=str(first.last_checkpoint),
                       model_options={"gyro_align": "gravity"}, **small)
    rows_d = list(csv.DictReader(open(third.curves)))
    assert float(rows_d[0]["val_ate_m"]) == pytest.approx(float(rows_a[-1]["val_ate_m"]))
    aligned, _ = load_checkpoint(third.checkpoint)
    assert aligned.cfg.gyro_align == "gravity"
    with pytest.raises(ConfigError, match="gyro_align"):  # ... but not the other way round
        train_main("vinet", out=tmp_path / "e", epochs=1,
                   init_weights=str(third.checkpoint), **small)


def test_train_main_with_imu_translation_from_a_plain_checkpoint(tmp_path):
    small = dict(preset="tiny", minutes=None, n_train=1, n_val=1, train_duration_s=2.0,
                 val_duration_s=2.0, batch_size=2, window=8, threads=1)
    first = train_main("vinet", out=tmp_path / "a", epochs=1, **small)
    res = train_main("vinet", out=tmp_path / "b", epochs=2, lr=1e-3,
                     init_weights=str(first.last_checkpoint),
                     model_options={"imu_translation": True}, **small)
    rows = list(csv.DictReader(open(res.curves)))
    assert all(np.isfinite(float(r["val_ate_m"])) for r in rows)
    model, _ = load_checkpoint(res.last_checkpoint)
    assert model.cfg.imu_translation
    assert torch.count_nonzero(model.imu_gain_head.weight) > 0  # the gains were trained


def test_train_main_with_the_far_frame_from_a_plain_checkpoint(tmp_path):
    small = dict(preset="tiny", minutes=None, n_train=1, n_val=1, train_duration_s=2.0,
                 val_duration_s=2.0, batch_size=2, window=8, threads=1)
    first = train_main("vinet", out=tmp_path / "a", epochs=1, **small)
    res = train_main("vinet", out=tmp_path / "b", epochs=2, lr=1e-3,
                     init_weights=str(first.last_checkpoint),
                     model_options={"far_gap": 3}, **small)
    rows = list(csv.DictReader(open(res.curves)))
    # it starts as the checkpoint it loads (the correction head's last layer is zero)
    first_rows = list(csv.DictReader(open(first.curves)))
    assert float(rows[0]["val_ate_m"]) == pytest.approx(float(first_rows[-1]["val_ate_m"]))
    assert all(np.isfinite(float(r["val_ate_m"])) for r in rows)
    model, _ = load_checkpoint(res.last_checkpoint)
    assert model.cfg.far_gap == 3
    assert torch.count_nonzero(model.far_head[2].weight) > 0  # the correction was trained


def test_the_card_records_the_revision_training_started_from(tmp_path, monkeypatch):
    from vio_bench.learned import checkpoint

    calls = iter([("commit-at-start", False)])
    monkeypatch.setattr(checkpoint, "git_revision",
                        lambda start=None: next(calls, ("commit-later", True)))
    res = train_main("vinet", preset="tiny", out=tmp_path, epochs=1, minutes=None, n_train=1,
                     n_val=1, train_duration_s=2.0, val_duration_s=2.0, batch_size=1,
                     window=8, threads=1)
    card = json.loads(res.checkpoint.with_suffix(".json").read_text())
    assert (card["git_commit"], card["git_dirty"]) == ("commit-at-start", False)


def test_train_main_augmented_name_and_options(tmp_path):
    res = train_main("vinet", preset="tiny", out=tmp_path, augment="rot=0:20deg,dt=0:20ms",
                     epochs=1, minutes=None, n_train=1, n_val=1, train_duration_s=2.0,
                     val_duration_s=2.0, batch_size=1, window=8, threads=1, imu_bias="imu")
    assert res.checkpoint.name == "vinet-aug.pt"
    card = json.loads(res.checkpoint.with_suffix(".json").read_text())
    assert card["training"]["imu_bias"] == "imu"
    assert "rot=0" in card["data"]["augment"] and "dt=0" in card["data"]["augment"]
    # validation: the sequence as it is and once with a fixed augmentation draw
    ids = list(card["validation"]["per_sequence"])
    assert len(ids) == 2 and ids[1].startswith(ids[0] + "|") and "rot=" in ids[1]
    with pytest.raises(ConfigError):
        TrainOptions(loss="bogus")
    with pytest.raises(ConfigError, match="imu_bias"):
        TrainOptions(imu_bias="accel")
    with pytest.raises(ConfigError, match="optimizer 'sgd'"):
        TrainOptions(optimizer="sgd")
    with pytest.raises(ConfigError):
        TrainOptions(epochs=None, minutes=None)
    with pytest.raises(ConfigError):
        train_main("vinet", preset="tiny", out=tmp_path, epochs=1, bogus_option=1)


def test_the_weight_average_follows_its_formula_and_restores_the_model():
    from vio_bench.learned.weight_average import WeightAverage

    torch.manual_seed(0)
    model = torch.nn.Linear(3, 2)
    w0 = model.weight.detach().clone()
    average = WeightAverage(model, decay=0.75)
    expected = w0.clone()
    for _ in range(3):
        with torch.no_grad():
            model.weight.add_(1.0)
        average.update(model)
        expected = 0.75 * expected + 0.25 * model.weight.detach()
    own = model.weight.detach().clone()
    with average.applied(model):
        torch.testing.assert_close(model.weight.detach(), expected)
    torch.testing.assert_close(model.weight.detach(), own)
    assert average.updates == 3 and not torch.allclose(expected, own)
    with pytest.raises(ValueError, match="not the ones"):
        with average.applied(torch.nn.Linear(3, 3, bias=False)):
            pass
    for bad in (0.0, 1.0, 1.5, -0.1):
        with pytest.raises(ConfigError, match="ema_decay"):
            TrainOptions(ema_decay=bad)


def test_train_main_validates_and_writes_the_averaged_weights(tmp_path):
    small = dict(preset="tiny", epochs=1, minutes=None, n_train=1, n_val=1,
                 train_duration_s=2.0, val_duration_s=2.0, batch_size=1, window=8, threads=1,
                 lr=1e-2, seed=5)
    start = train_main("vinet", out=tmp_path / "a", **{**small, "lr": 1e-12})
    init = str(start.last_checkpoint)
    w0 = torch.load(init, weights_only=True)

    def moved(res) -> float:
        w = torch.load(res.last_checkpoint, weights_only=True)
        return max(float((w[k] - w0[k]).abs().max()) for k in w0)

    raw = train_main("vinet", out=tmp_path / "raw", init_weights=init, **small)
    slow = train_main("vinet", out=tmp_path / "ema", init_weights=init, ema_decay=0.999,
                      **small)
    assert raw.steps == slow.steps > 2
    # the same steps from the same start: the average has moved about 1/1000 as far
    assert moved(raw) > 1e-3
    assert moved(slow) < 0.01 * moved(raw)
    card = json.loads(slow.checkpoint.with_suffix(".json").read_text())
    assert card["training"]["ema_decay"] == 0.999


def test_keep_checkpoints_writes_every_validated_checkpoint(tmp_path):
    small = dict(preset="tiny", epochs=None, minutes=None, steps=6, n_train=1, n_val=1,
                 train_duration_s=2.0, val_duration_s=2.0, batch_size=1, window=8, threads=1,
                 lr=1e-2, seed=5, val_every_steps=2)
    train_main("vinet", out=tmp_path / "plain", **small)
    assert not list((tmp_path / "plain").glob("vinet-step*.pt"))
    kept = train_main("vinet", out=tmp_path / "kept", keep_checkpoints=True, **small)
    with open(kept.curves) as f:
        validated = [int(r["step"]) for r in csv.DictReader(f) if int(r["step"]) > 0]

    def step_of(p) -> int:
        return int(p.stem.removeprefix("vinet-step"))

    files = sorted((tmp_path / "kept").glob("vinet-step*.pt"), key=step_of)
    assert len(validated) >= 2
    assert [step_of(p) for p in files] == sorted(validated)
    for p in files:
        card = json.loads(p.with_suffix(".json").read_text())
        assert card["progress"]["step"] == step_of(p)
    final = torch.load(kept.last_checkpoint, weights_only=True)
    at_end = torch.load(files[-1], weights_only=True)
    first = torch.load(files[0], weights_only=True)
    assert all(torch.equal(final[k], at_end[k]) for k in final)
    assert any(not torch.equal(first[k], final[k]) for k in final)


@pytest.mark.parametrize("bad", ["yes", 1])
def test_keep_checkpoints_must_be_a_bool(bad):
    with pytest.raises(ConfigError, match="keep_checkpoints"):
        TrainOptions(keep_checkpoints=bad)
