"""Continuing a training run: N steps in one go equal N/2 steps, a stop, and N/2 resumed."""

from __future__ import annotations

import csv

import numpy as np
import pytest
import torch

from vio_bench.core.errors import ConfigError
from vio_bench.datasets.synthetic import simulate
from vio_bench.learned import train_loop
from vio_bench.learned.batcher import LaneBatcher
from vio_bench.learned.train import train_main
from vio_bench.learned.train_data import FrameCache, PassMaker

# augmentation drawn per pass, a weight average and validations inside an epoch: every kind
# of state a continued run must restore (8 steps per epoch, so 12 steps cross an epoch)
SMALL = dict(preset="tiny", epochs=None, minutes=None, steps=12, n_train=2, n_val=1,
             train_duration_s=2.5, val_duration_s=2.0, batch_size=2, window=6, threads=1,
             val_every_steps=3, augment="rot=0:10deg,dt=0:20ms", ema_decay=0.9, seed=5)


class _Stop(Exception):
    """Stands in for the end of a session."""


def _stop_after(monkeypatch, n: int) -> None:
    real = train_loop.train_step
    calls = {"n": 0}

    def step(*args, **kwargs):
        if calls["n"] == n:
            raise _Stop
        calls["n"] += 1
        return real(*args, **kwargs)

    monkeypatch.setattr(train_loop, "train_step", step)


def _weights(path):
    return torch.load(path, map_location="cpu", weights_only=True)


def _curves(path):
    return [{k: v for k, v in r.items() if k != "elapsed_s"} for r in csv.DictReader(open(path))]


@pytest.mark.parametrize("model", [{}, {"far_gap": 3}], ids=["plain", "far-frame"])
def test_a_stopped_run_continues_exactly(tmp_path, monkeypatch, model):
    small = {**SMALL, "model_options": model}
    whole = train_main("vinet", out=tmp_path / "whole", **small)
    with monkeypatch.context() as m:
        _stop_after(m, 7)  # after the validation at step 6, inside the first epoch
        with pytest.raises(_Stop):
            train_main("vinet", out=tmp_path / "parts", **small)
    parts = train_main("vinet", out=tmp_path / "parts", resume="yes", **small)
    assert (parts.steps, parts.epochs) == (whole.steps, whole.epochs) == (12, 2)
    raw_whole = _weights(tmp_path / "whole" / "vinet-aug-resume.pt")
    raw_parts = _weights(tmp_path / "parts" / "vinet-aug-resume.pt")
    for k, v in raw_whole["model"].items():
        torch.testing.assert_close(raw_parts["model"][k], v, rtol=0, atol=1e-6)
    for a, b in ((whole.last_checkpoint, parts.last_checkpoint),
                 (whole.checkpoint, parts.checkpoint)):
        wa, wb = _weights(a), _weights(b)
        assert set(wa) == set(wb)
        for k in wa:
            torch.testing.assert_close(wb[k], wa[k], rtol=0, atol=1e-6)
    assert _curves(parts.curves) == _curves(whole.curves)
    # the rows kept from before the stop keep the csv writer's line endings
    assert open(parts.curves, "rb").read().count(b"\r\n") == len(_curves(whole.curves)) + 1
    assert parts.best_val_ate_m == pytest.approx(whole.best_val_ate_m, abs=1e-9)
    assert raw_parts["resumed_at_steps"] == [6]


def test_a_run_with_other_settings_does_not_continue(tmp_path, monkeypatch):
    with monkeypatch.context() as m:
        _stop_after(m, 4)
        with pytest.raises(_Stop):
            train_main("vinet", out=tmp_path, **SMALL)
    with pytest.raises(ConfigError, match="lr"):
        train_main("vinet", out=tmp_path, resume="yes", **{**SMALL, "lr": 1e-3})
    with pytest.raises(ConfigError, match="nothing to resume"):
        train_main("vinet", out=tmp_path / "empty", resume="yes", **SMALL)
    # threads may differ; "auto" with other settings starts afresh in place
    res = train_main("vinet", out=tmp_path, resume="auto", **{**SMALL, "steps": 2})
    assert res.steps == 2
    assert [int(r["step"]) for r in csv.DictReader(open(res.curves))] == [0, 2]


def test_a_field_added_since_the_save_at_its_default_does_not_block_the_resume(tmp_path):
    from vio_bench.learned.resume import load_resume, save_resume

    now = {"name": "vinet", "model": {"kind": "vinet", "imu_translation": False},
           "training": {"lr": 1e-4, "window": 16}}
    older = {"name": "vinet", "model": {"kind": "vinet"}, "training": {"lr": 1e-4}}
    path = tmp_path / "r.pt"
    save_resume(path, {"settings": older, "step": 3})
    assert load_resume(path, now)["step"] == 3  # both new fields at their defaults
    with pytest.raises(ConfigError, match="imu_translation"):
        load_resume(path, {**now, "model": {"kind": "vinet", "imu_translation": True}})
    with pytest.raises(ConfigError, match="window"):
        load_resume(path, {**now, "training": {"lr": 1e-4, "window": 8}})


def test_the_batcher_continues_from_its_state():
    seqs = [simulate("euroc-like", s, 3.0, resolution=(80, 60)) for s in (1, 2)]
    cache = FrameCache((48, 64))

    def batcher(seed: int) -> LaneBatcher:
        maker = PassMaker(seqs, cache, __import__("vio_bench").perturb.parse_augment(
            "rot=0:10deg"))
        return LaneBatcher(maker, [len(s.camera) for s in seqs], 2, 5,
                           np.random.default_rng(seed), redraw_each_window=True)

    a = batcher(3)
    for _ in range(9):
        a.next_batch()
    b = batcher(99)  # another generator: the state replaces it
    b.load_state_dict(a.state_dict())
    for _ in range(12):
        x, y = a.next_batch(), b.next_batch()
        assert np.array_equal(x.reset, y.reset)
        np.testing.assert_array_equal(x.imu, y.imu)
        np.testing.assert_array_equal(x.T_W_I, y.T_W_I)
