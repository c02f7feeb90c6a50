"""Importing FlowNetS encoder weights from a local checkpoint in the common PyTorch layout.

Layout read: a state dict with keys ``conv1.0.weight``, ``conv1.0.bias``, ``conv2.0.weight``,
..., ``conv3_1.0.weight``, ..., ``conv6_1.0.weight`` (each layer a ``Sequential(Conv2d,
LeakyReLU)``), optionally wrapped as ``{"state_dict": ...}`` (with ``arch``, ``div_flow`` and
similar entries beside it) and optionally with ``module.`` prefixes (``DataParallel``). The
batch-norm variant (``conv1.0.weight`` without bias, ``conv1.1.weight/bias/running_mean/
running_var``) is folded into a conv with bias: ``w' = w g / sqrt(var + eps)``, ``b' = beta
- mean g / sqrt(var + eps)`` (eps = 1e-5, PyTorch's default), which is what the network
computes in eval mode. The file is read with ``torch.load(weights_only=True)``.

Only the encoder layers our configuration has are taken (the decoder, ``predict_flow*`` and
``deconv*``, is ignored); their shapes must match, i.e. the ``paper`` preset's widths.

First layer: FlowNetS takes 6 channels, the RGB of frame 1 then of frame 2. Our frames are
grey; a grey image fed to FlowNetS as RGB would have ``r = g = b = y``, and then
``sum_c w_c * y = (sum_c w_c) y``, so summing conv1's weights over the three colour channels
of each frame gives a 2-channel layer that computes exactly what FlowNetS computes on the grey
image replicated to RGB. FlowNetS's per-channel input means (0.45, 0.432, 0.411 on ``[0, 1]``)
become our single ``pixel_mean`` of 0.45; the <= 0.04 difference on two channels shifts the
first layer's response by a constant small against its bias.
"""

from __future__ import annotations

import logging
from pathlib import Path

from vio_bench.core.errors import ConfigError

log = logging.getLogger(__name__)

BN_EPS = 1e-5


def read_flownet_state(path: Path | str) -> dict:
    """The flat state dict of a FlowNetS checkpoint (unwrapped, ``module.`` stripped)."""
    import torch

    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"FlowNetS checkpoint not found: {p}")
    try:
        obj = torch.load(p, map_location="cpu", weights_only=True)
    except Exception as exc:
        raise ConfigError(
            f"{p}: cannot read as a weights-only torch checkpoint ({type(exc).__name__}: {exc})"
        ) from None
    if isinstance(obj, dict) and isinstance(obj.get("state_dict"), dict):
        obj = obj["state_dict"]
    if not isinstance(obj, dict):
        raise ConfigError(f"{p}: expected a state dict, got {type(obj).__name__}")
    out = {}
    for k, v in obj.items():
        key = k[len("module."):] if k.startswith("module.") else k
        if isinstance(v, torch.Tensor):
            out[key] = v
    return out


def _layer_weights(sd: dict, name: str, path: Path) -> tuple:
    import torch

    wkey = f"{name}.0.weight"
    if wkey not in sd:
        raise ConfigError(f"{path}: no '{wkey}' (expected the FlowNetS layout conv1.0.weight ...)")
    w = sd[wkey].float()
    b = sd.get(f"{name}.0.bias")
    b = b.float() if b is not None else torch.zeros(w.shape[0])
    if f"{name}.1.running_mean" in sd:
        g = sd.get(f"{name}.1.weight", torch.ones(w.shape[0])).float()
        beta = sd.get(f"{name}.1.bias", torch.zeros(w.shape[0])).float()
        mean = sd[f"{name}.1.running_mean"].float()
        var = sd[f"{name}.1.running_var"].float()
        s = g / torch.sqrt(var + BN_EPS)
        w = w * s[:, None, None, None]
        b = (b - mean) * s + beta
    return w, b


def encoder_state_from_flownet(sd: dict, cfg, path: Path | str = "<state dict>") -> dict:
    """Our encoder's state dict (``conv1.0.weight`` ...) from a FlowNetS state dict.

    Args:
        sd: flat FlowNetS state dict.
        cfg: the :class:`~vio_bench.learned.config.ModelConfig` whose encoder is filled.

    Raises:
        ConfigError: a layer is missing or its shape does not match (naming key and shapes).
    """
    import torch

    path = Path(path)
    out = {}
    cin = cfg.in_channels
    for i, spec in enumerate(cfg.encoder):
        w, b = _layer_weights(sd, spec.name, path)
        if i == 0 and w.shape[1] == 6 and cin == 2:
            w = torch.cat([w[:, 0:3].sum(1, keepdim=True), w[:, 3:6].sum(1, keepdim=True)], 1)
        want = (spec.out_channels, cin, spec.kernel, spec.kernel)
        if tuple(w.shape) != want:
            raise ConfigError(
                f"{path}: '{spec.name}.0.weight' has shape {tuple(w.shape)}, our encoder "
                f"needs {want} (FlowNetS widths: use the 'paper' preset)"
            )
        out[f"{spec.name}.0.weight"] = w.contiguous()
        out[f"{spec.name}.0.bias"] = b.contiguous()
        cin = spec.out_channels
    return out


def import_flownet(encoder, path: Path | str, cfg) -> list[str]:
    """Load FlowNetS weights into ``encoder`` (a :class:`~vio_bench.learned.model.FlowEncoder`).

    Returns:
        the names of the layers loaded.
    """
    sd = read_flownet_state(path)
    encoder.load_state_dict(encoder_state_from_flownet(sd, cfg, path))
    log.info("loaded FlowNetS layers %s from %s", ", ".join(encoder.names), path)
    return list(encoder.names)
