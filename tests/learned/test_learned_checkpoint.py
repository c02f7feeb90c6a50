"""Checkpoints: state dict + JSON model card, read back with weights_only=True."""

from __future__ import annotations

import json

import pytest
import torch

from vio_bench.core.errors import ConfigError
from vio_bench.learned.checkpoint import card_path, load_checkpoint, read_card, save_checkpoint
from vio_bench.learned.config import preset_config
from vio_bench.learned.model import VINet


def _model(kind="vinet"):
    torch.manual_seed(1)
    return VINet(preset_config("tiny", kind, feature_dropout=0.1))


@pytest.mark.parametrize("kind", ["vinet", "vnet"])
def test_round_trip_weights_only_with_card(tmp_path, kind):
    m = _model(kind)
    path = save_checkpoint(m, tmp_path / "m.pt", {"name": "m", "data": {"dataset": "x"},
                                                  "validation": {"ate_m": 1.5}})
    raw = torch.load(path, weights_only=True)
    assert set(raw) == set(m.state_dict())
    card = json.loads(card_path(path).read_text())
    assert card["kind"] == kind and card["name"] == "m" and card["validation"]["ate_m"] == 1.5
    assert card["model"] == json.loads(json.dumps(m.cfg.to_dict()))
    assert card["n_parameters"] == sum(p.numel() for p in m.parameters())
    for key in ("git_commit", "git_dirty", "torch_version", "weights_sha256"):
        assert key in card
    m2, card2 = load_checkpoint(path)
    assert card2 == card and m2.cfg == m.cfg and not m2.training
    for k, v in m.state_dict().items():
        assert torch.equal(v, m2.state_dict()[k])
    H, W = m.cfg.input_hw
    images = torch.randint(0, 256, (1, 3, H, W), dtype=torch.uint8)
    imu, n, g = torch.randn(1, 2, 10, 6), torch.full((1, 2), 10), torch.zeros(1, 2, 3)
    m.eval()
    with torch.no_grad():
        assert torch.equal(m(images, imu, n, g)[0].xi, m2(images, imu, n, g)[0].xi)


def test_mismatched_or_missing_files_fail_with_the_file_named(tmp_path):
    path = save_checkpoint(_model(), tmp_path / "m.pt", {"name": "m"})
    other = save_checkpoint(_model("vnet"), tmp_path / "o.pt", {"name": "o"})
    (tmp_path / "m.pt").write_bytes(other.read_bytes())  # weights of another model
    with pytest.raises(ConfigError, match="sha256"):
        load_checkpoint(path)
    with pytest.raises(ConfigError, match="not found"):
        load_checkpoint(tmp_path / "absent.pt")
    card_path(other).unlink()
    with pytest.raises(ConfigError, match="model card not found"):
        load_checkpoint(other)
    bad = tmp_path / "bad.json"
    bad.write_text("{}")
    with pytest.raises(ConfigError, match="format"):
        read_card(bad)


def test_card_weights_mismatch_with_the_architecture(tmp_path):
    path = save_checkpoint(_model(), tmp_path / "m.pt", {"name": "m"})
    card = json.loads(card_path(path).read_text())
    card["model"]["core_hidden"] = 32
    card.pop("weights_sha256")
    card_path(path).write_text(json.dumps(card))
    with pytest.raises(ConfigError, match="do not fit"):
        load_checkpoint(path)


@pytest.mark.parametrize("name", ["vinet", "vinet-aug", "vnet"])
def test_every_shipped_checkpoint_loads_strictly_with_weights_only(name):
    from vio_bench.learned.estimator import CHECKPOINT_DIR

    path = CHECKPOINT_DIR / f"{name}.pt"
    model, card = load_checkpoint(path)  # weights_only=True, strict state-dict loading
    raw = torch.load(path, weights_only=True)
    assert set(raw) == set(model.state_dict())
    assert card["name"] == name and model.cfg.kind == card["kind"]
