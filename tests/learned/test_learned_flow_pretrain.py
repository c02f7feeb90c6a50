"""Encoder pretraining on the simulator's exact flow."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
import torch

from vio_bench.core.errors import ConfigError
from vio_bench.learned.checkpoint import file_sha256
from vio_bench.learned.config import preset_config
from vio_bench.learned.flow_pretrain import (
    FlowNet,
    flow_pretrain_main,
    load_pretrained_encoder,
    multiscale_epe,
    resize_flow,
)
from vio_bench.learned.model import VINet
from vio_bench.learned.train import train_main


def test_resize_flow_scales_vectors_and_averages_valid_pixels():
    flow = np.zeros((60, 80, 2), np.float32)
    flow[..., 0], flow[..., 1] = 4.0, -2.0
    valid = np.ones((60, 80), bool)
    valid[:, :40] = False
    flow[:, :40] = 1e6  # invalid pixels must not leak into the average
    f, v = resize_flow(flow, valid, (30, 20))
    assert f.shape == (30, 20, 2)
    assert not v[:, :9].any() and v[:, 11:].all()
    np.testing.assert_allclose(f[v][:, 0], 1.0, rtol=1e-6)  # 4 px * 20 / 80
    np.testing.assert_allclose(f[v][:, 1], -1.0, rtol=1e-6)  # -2 px * 30 / 60


def test_decoder_levels_and_loss_shapes():
    net = FlowNet(preset_config("small"), finest_stride=8)
    preds = net(torch.zeros(2, 2, 96, 128, dtype=torch.uint8))
    assert [s for s, _ in preds] == [32, 16, 8]
    assert preds[-1][1].shape == (2, 2, 12, 16)
    valid = torch.ones(2, 96, 128, dtype=torch.bool)
    loss, finest = multiscale_epe(preds, torch.zeros(2, 2, 96, 128), valid)
    assert loss.ndim == 0 and np.isfinite(finest)


def test_pretrain_then_start_vinet_from_the_encoder(tmp_path):
    res = flow_pretrain_main("tiny", out=tmp_path, epochs=2, minutes=None, n_pairs=16,
                             n_val_pairs=8, n_sequences=2, duration_s=2.0, batch_size=8,
                             threads=1, finest_stride=4)
    assert res.checkpoint.is_file() and np.isfinite(res.best_val_epe_px)
    card = json.loads(res.checkpoint.with_suffix(".json").read_text())
    assert card["kind"] == "flow" and "epe_px" in card["validation"]
    assert len(list(csv.reader(open(res.curves)))) == 4  # header, epoch 0, 1, 2
    model = VINet(preset_config("tiny"))
    load_pretrained_encoder(model.encoder, res.checkpoint)
    state = torch.load(res.checkpoint, weights_only=True)
    torch.testing.assert_close(model.encoder.conv1[0].weight, state["encoder.conv1.0.weight"])
    out = train_main("vinet", preset="tiny", out=tmp_path / "v", epochs=1, minutes=None,
                     n_train=1, n_val=1, train_duration_s=2.0, val_duration_s=2.0, batch_size=1,
                     window=8, threads=1, init_encoder=str(res.checkpoint))
    vcard = json.loads(out.checkpoint.with_suffix(".json").read_text())
    assert vcard["training"]["init_encoder_source"] == "flow-pretrain"
    # the card names the encoder file and its hash, not a path of this machine
    assert vcard["training"]["init_encoder"] == res.checkpoint.name
    assert vcard["training"]["init_encoder_sha256"] == file_sha256(res.checkpoint)
    with pytest.raises(ConfigError):
        load_pretrained_encoder(VINet(preset_config("small")).encoder, res.checkpoint)
    with pytest.raises(ConfigError, match="synthetic"):
        flow_pretrain_main("tiny", dataset="euroc:/nowhere", out=tmp_path, epochs=1)
