"""Importing FlowNetS weights (common PyTorch layout) into our encoder."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from vio_bench.core.errors import ConfigError
from vio_bench.learned.config import flownet_layers, preset_config
from vio_bench.learned.flownet_import import encoder_state_from_flownet, import_flownet
from vio_bench.learned.model import VINet

NAMES = ["conv1", "conv2", "conv3", "conv3_1", "conv4", "conv4_1", "conv5", "conv5_1", "conv6",
         "conv6_1"]


def _flownets(scale: float, batch_norm: bool) -> nn.Module:
    """A FlowNetS-layout encoder (6 RGB channels), with the decoder keys a real file has."""
    torch.manual_seed(0)
    net = nn.Module()
    cin = 6
    for spec in flownet_layers(scale, "conv6_1"):
        conv = nn.Conv2d(cin, spec.out_channels, spec.kernel, spec.stride,
                         (spec.kernel - 1) // 2, bias=not batch_norm)
        layers = [conv] + ([nn.BatchNorm2d(spec.out_channels)] if batch_norm else [])
        setattr(net, spec.name, nn.Sequential(*layers, nn.LeakyReLU(0.1)))
        cin = spec.out_channels
        if batch_norm:
            bn = layers[1]
            bn.running_mean.uniform_(-0.5, 0.5)
            bn.running_var.uniform_(0.5, 2.0)
            bn.weight.data.uniform_(0.5, 1.5)
            bn.bias.data.uniform_(-0.2, 0.2)
    net.predict_flow6 = nn.Conv2d(cin, 2, 3, 1, 1)
    return net.eval()


def _run(net: nn.Module, x: torch.Tensor, last: str) -> torch.Tensor:
    for name in NAMES[: NAMES.index(last) + 1]:
        x = getattr(net, name)(x)
    return x


def _cfg(scale: float, last: str = "conv6"):
    return preset_config("paper").with_(encoder=flownet_layers(scale, last), input_hw=(64, 96))


@pytest.mark.parametrize("batch_norm", [False, True])
@pytest.mark.parametrize("wrap", ["plain", "state_dict", "module"])
def test_import_reproduces_flownets_on_grey_images(tmp_path, batch_norm, wrap):
    ref = _flownets(1 / 16, batch_norm)
    sd = ref.state_dict()
    if wrap == "module":
        obj = {f"module.{k}": v for k, v in sd.items()}
    elif wrap == "state_dict":
        obj = {"arch": "flownets", "state_dict": sd, "div_flow": 20, "epoch": 3}
    else:
        obj = sd
    path = tmp_path / "flownets_EPE.pth.tar"
    torch.save(obj, path)
    cfg = _cfg(1 / 16)
    model = VINet(cfg).eval()
    loaded = import_flownet(model.encoder, path, cfg)
    assert loaded == NAMES[:9]
    grey = torch.rand(2, 2, 64, 96)  # frame 1, frame 2
    rgb = torch.cat([grey[:, :1].expand(-1, 3, -1, -1), grey[:, 1:].expand(-1, 3, -1, -1)], 1)
    with torch.no_grad():
        want = _run(ref, rgb, "conv6")
        got = model.encoder(grey)
    torch.testing.assert_close(got, want, rtol=1e-4, atol=1e-5)


def test_conv6_1_is_taken_when_the_encoder_has_it(tmp_path):
    ref = _flownets(1 / 16, False)
    path = tmp_path / "f.pt"
    torch.save(ref.state_dict(), path)
    cfg = _cfg(1 / 16, "conv6_1")
    model = VINet(cfg).eval()
    assert import_flownet(model.encoder, path, cfg)[-1] == "conv6_1"
    torch.testing.assert_close(model.encoder.conv6_1[0].weight, ref.conv6_1[0].weight)


def test_wrong_widths_or_layout_are_reported(tmp_path):
    sd = _flownets(1 / 16, False).state_dict()
    with pytest.raises(ConfigError, match=r"conv1\.0\.weight.*shape"):
        encoder_state_from_flownet(sd, _cfg(1 / 8))
    sd.pop("conv4.0.weight")
    with pytest.raises(ConfigError, match=r"no 'conv4\.0\.weight'"):
        encoder_state_from_flownet(sd, _cfg(1 / 16))
    path = tmp_path / "x.pt"
    torch.save([1, 2, 3], path)
    with pytest.raises(ConfigError, match="state dict"):
        import_flownet(VINet(_cfg(1 / 16)).encoder, path, _cfg(1 / 16))
    with pytest.raises(ConfigError, match="not found"):
        import_flownet(VINet(_cfg(1 / 16)).encoder, tmp_path / "nope.pt", _cfg(1 / 16))
