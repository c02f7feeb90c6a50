"""Pretraining the encoder on the simulator's exact optical flow (``vio-bench train flow``).

The paper starts its CNN from FlowNetS trained for optical flow, because an ImageNet start
converged slowly. Without FlowNetS weights at our sizes we pretrain the same encoder with a
light FlowNetS-style decoder on frame pairs whose flow the simulator knows exactly
(:func:`vio_bench.datasets.synthetic.sequence_flow`, occlusions masked), then start VINet
from the encoder (``train_main(..., init_encoder=PATH)``).

Decoder: from the deepest map up to stride ``finest_stride`` (8), each level predicts flow
(3x3 conv), and an up-convolution of its features plus the up-sampled flow are concatenated
with the encoder's skip map of the next finer level. Flow is predicted in input pixels at
every level; the loss is the endpoint error over valid pixels against the area-averaged true
flow, weighted 1, 1/2, 1/4, ... from the finest level down. Optimiser: Adam (pretraining is
ours, not the paper's). Frame pairs are 1 or 2 frames apart (``max_gap``) for a wider range of
flow magnitudes.
"""

from __future__ import annotations

import csv
import inspect
import logging
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from vio_bench.core.errors import ConfigError
from vio_bench.learned.config import ModelConfig, preset_config
from vio_bench.learned.data import resize_frame
from vio_bench.learned.model import FlowEncoder

log = logging.getLogger(__name__)


def _strides(cfg: ModelConfig) -> list[tuple[str, int, int]]:
    """``(layer name, channels, cumulative stride)`` of the last layer at each stride."""
    out: dict[int, tuple[str, int]] = {}
    s = 1
    for spec in cfg.encoder:
        s *= spec.stride
        out[s] = (spec.name, spec.out_channels)
    return [(n, c, st) for st, (n, c) in sorted(out.items())]


class FlowDecoder(nn.Module):
    """Light FlowNetS-style refinement decoder (see the module docstring)."""

    def __init__(self, cfg: ModelConfig, finest_stride: int = 8) -> None:
        super().__init__()
        levels = [lv for lv in _strides(cfg) if lv[2] >= finest_stride]
        if len(levels) < 1:
            raise ConfigError(f"encoder has no map at stride >= {finest_stride}")
        self.levels = levels[::-1]  # deepest first
        self.predict = nn.ModuleList()
        self.up_feat = nn.ModuleList()
        self.up_flow = nn.ModuleList()
        c = self.levels[0][1]
        for i, (_, _, _) in enumerate(self.levels):
            self.predict.append(nn.Conv2d(c, 2, 3, 1, 1))
            if i + 1 < len(self.levels):
                d = max(4, c // 4)
                self.up_feat.append(nn.Sequential(nn.ConvTranspose2d(c, d, 4, 2, 1),
                                                  nn.LeakyReLU(0.1)))
                self.up_flow.append(nn.ConvTranspose2d(2, 2, 4, 2, 1, bias=False))
                c = self.levels[i + 1][1] + d + 2

    def forward(self, maps: dict[str, torch.Tensor]) -> list[tuple[int, torch.Tensor]]:
        """``[(stride, (N, 2, h, w) flow in input pixels), ...]``, deepest first."""
        x = maps[self.levels[0][0]]
        preds = []
        for i, (_, _, stride) in enumerate(self.levels):
            flow = self.predict[i](x)
            preds.append((stride, flow))
            if i + 1 < len(self.levels):
                skip = maps[self.levels[i + 1][0]]
                h, w = skip.shape[-2:]
                up_x = self.up_feat[i](x)[..., :h, :w]
                up_f = self.up_flow[i](flow)[..., :h, :w]
                x = torch.cat([skip, up_x, up_f], dim=1)
        return preds


class FlowNet(nn.Module):
    """Encoder + decoder for flow pretraining; ``cfg`` is the VINet config it serves."""

    def __init__(self, cfg: ModelConfig, finest_stride: int = 8) -> None:
        super().__init__()
        self.cfg = cfg
        self.encoder = FlowEncoder(cfg)
        self.decoder = FlowDecoder(cfg, finest_stride)
        for m in self.modules():
            if isinstance(m, nn.Conv2d | nn.ConvTranspose2d):
                nn.init.kaiming_normal_(m.weight, a=0.1)
                if m.bias is not None:
                    nn.init.zeros_(m.bias)

    def forward(self, pairs_u8: torch.Tensor) -> list[tuple[int, torch.Tensor]]:
        x = (pairs_u8.to(torch.float32) / 255.0 - self.cfg.pixel_mean) / self.cfg.pixel_std
        return self.decoder(self.encoder(x, return_all=True))


def resize_flow(flow: np.ndarray, valid: np.ndarray, hw: tuple[int, int]):
    """Flow ``(h, w, 2)`` + mask resized to ``hw``: area average over valid pixels, scaled.

    Returns:
        ``(flow (H, W, 2) float32 in target pixels, valid (H, W) bool)``.
    """
    import cv2

    H, W = hw
    h, w = valid.shape
    m = valid.astype(np.float32)
    f = np.where(valid[..., None], flow, 0.0).astype(np.float32)
    num = cv2.resize(f, (W, H), interpolation=cv2.INTER_AREA)
    den = cv2.resize(m, (W, H), interpolation=cv2.INTER_AREA)
    ok = den > 0.5
    out = num / np.maximum(den, 1e-6)[..., None]
    out[..., 0] *= W / w
    out[..., 1] *= H / h
    return np.where(ok[..., None], out, 0.0).astype(np.float32), ok


def flow_pairs(seqs: list, n_pairs: int, hw: tuple[int, int], rng: np.random.Generator,
               max_gap: int = 2):
    """Random frame pairs with exact flow: ``(images (N, 2, H, W) u8, flow (N, 2, H, W),
    valid (N, H, W))``."""
    from vio_bench.datasets.synthetic import sequence_flow

    H, W = hw
    imgs = np.zeros((n_pairs, 2, H, W), np.uint8)
    flows = np.zeros((n_pairs, 2, H, W), np.float32)
    valid = np.zeros((n_pairs, H, W), bool)
    for i in range(n_pairs):
        seq = seqs[int(rng.integers(len(seqs)))]
        gap = int(rng.integers(1, max_gap + 1))
        k = int(rng.integers(0, len(seq.camera) - gap))
        f, v = sequence_flow(seq, k, k + gap)
        ff, vv = resize_flow(f, v, hw)
        imgs[i, 0] = resize_frame(seq.camera.frame(k), hw)
        imgs[i, 1] = resize_frame(seq.camera.frame(k + gap), hw)
        flows[i] = ff.transpose(2, 0, 1)
        valid[i] = vv
    return imgs, flows, valid


def multiscale_epe(preds, flow: torch.Tensor, valid: torch.Tensor) -> tuple[torch.Tensor, float]:
    """Weighted EPE over levels and the finest level's EPE (px)."""
    total = flow.new_zeros(())
    finest = math.nan
    m = valid[:, None].to(flow.dtype)
    for j, (stride, pred) in enumerate(reversed(preds)):
        if stride > 1:
            num = nn.functional.avg_pool2d(flow * m, stride, stride, ceil_mode=True)
            den = nn.functional.avg_pool2d(m, stride, stride, ceil_mode=True)
            tgt, ok = num / den.clamp(min=1e-6), den[:, 0] > 0.5
        else:
            tgt, ok = flow, valid
        pred = pred[..., : tgt.shape[-2], : tgt.shape[-1]]
        epe = torch.linalg.vector_norm(pred - tgt, dim=1)
        okf = ok.to(flow.dtype)
        e = (epe * okf).sum() / okf.sum().clamp(min=1.0)
        total = total + (0.5**j) * e
        if j == 0:
            finest = float(e.detach())
    return total, finest


@dataclass(frozen=True)
class FlowResult:
    checkpoint: Path
    curves: Path
    best_val_epe_px: float
    steps: int
    elapsed_s: float


def flow_pretrain_main(
    preset: str = "small",
    dataset: str = "synthetic:euroc-like",
    out: Path | str = "vio-bench-train",
    epochs: int | None = None,
    minutes: float | None = 15.0,
    seed: int = 0,
    *,
    name: str | None = None,
    n_pairs: int = 1000,
    n_val_pairs: int = 100,
    n_sequences: int = 48,
    duration_s: float = 30.0,
    batch_size: int = 16,
    lr: float = 1e-3,
    threads: int = 2,
    max_gap: int = 2,
    finest_stride: int = 8,
    extra_card: dict | None = None,
) -> FlowResult:
    """Pretrain the encoder of ``preset`` on exact flow (the CLI's ``vio-bench train flow``).

    Writes ``OUT/NAME.pt`` (encoder + decoder state dict; default name ``flow-<preset>``) with
    its card (``kind: "flow"``, validation EPE, and ``extra_card``'s fields) and
    ``OUT/NAME-curves.csv``.

    Raises:
        ConfigError: a dataset other than ``synthetic`` (exact flow needs the simulator).
    """
    from vio_bench.learned.checkpoint import git_revision, save_checkpoint
    from vio_bench.learned.train_data import DataSpec, load_split

    if dataset.partition(":")[0] != "synthetic":
        raise ConfigError(f"flow pretraining needs the synthetic dataset, got '{dataset}'")
    if epochs is None and minutes is None:
        raise ConfigError("give epochs or minutes (or both) as the training budget")
    torch.manual_seed(seed)
    torch.set_num_threads(max(1, threads))
    rng = np.random.default_rng(seed)
    cfg = preset_config(preset, "vinet")
    name = name or f"flow-{preset}"
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    spec = DataSpec(dataset, tuple(f"train-{k}" for k in range(n_sequences)),
                    tuple(f"val-{k}" for k in range(4)), duration_s, duration_s)
    hw = cfg.input_hw
    train = flow_pairs(load_split(spec, "train"), n_pairs, hw, rng, max_gap)
    val = flow_pairs(load_split(spec, "val"), n_val_pairs, hw, rng, max_gap)
    model = FlowNet(cfg, finest_stride)
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    tv = [torch.from_numpy(a) for a in val]

    def evaluate() -> float:
        model.eval()
        with torch.no_grad():
            errs = [multiscale_epe(model(tv[0][i:i + 64]), tv[1][i:i + 64], tv[2][i:i + 64])[1]
                    for i in range(0, n_val_pairs, 64)]
        model.train()
        return float(np.mean(errs))

    curves = out / f"{name}-curves.csv"
    path = out / f"{name}.pt"
    best, step, epoch = math.inf, 0, 0
    start = time.perf_counter()
    commit, dirty = git_revision()  # at the start: the tree may change during the run
    card = {"name": name, "kind": "flow", "preset": preset, "seed": seed,
            "git_commit": commit, "git_dirty": dirty,
            "data": {**spec.to_dict(), "n_pairs": n_pairs, "n_val_pairs": n_val_pairs,
                     "max_gap": max_gap, "input_hw": list(hw)},
            "training": {"optimizer": "adam", "lr": lr, "batch_size": batch_size,
                         "epochs": epochs, "minutes": minutes, "finest_stride": finest_stride},
            **(extra_card or {})}
    with open(curves, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["epoch", "step", "elapsed_s", "train_loss", "val_epe_px"])
        w.writerow([0, 0, 0.0, "", evaluate()])
        done = False
        while not done:
            order = rng.permutation(n_pairs)
            losses = []
            for i in range(0, n_pairs - batch_size + 1, batch_size):
                if minutes is not None and time.perf_counter() - start > 60.0 * minutes:
                    done = True
                    break
                idx = order[i:i + batch_size]
                loss, _ = multiscale_epe(model(torch.from_numpy(train[0][idx])),
                                         torch.from_numpy(train[1][idx]),
                                         torch.from_numpy(train[2][idx]))
                opt.zero_grad()
                loss.backward()
                opt.step()
                losses.append(float(loss.detach()))
                step += 1
            if not losses:
                break
            epoch += 1
            v = evaluate()
            elapsed = time.perf_counter() - start
            w.writerow([epoch, step, round(elapsed, 2), float(np.mean(losses)), v])
            f.flush()
            log.info("flow epoch %d: loss %.3f val EPE %.3f px", epoch, np.mean(losses), v)
            if v < best:
                best = v
                save_checkpoint(model, path, {**card, "validation": {"epe_px": v},
                                              "progress": {"epoch": epoch, "step": step}})
            if epochs is not None and epoch >= epochs:
                done = True
    if not path.exists():
        save_checkpoint(model, path, {**card, "validation": {"epe_px": evaluate()}})
    return FlowResult(path, curves, best, step, time.perf_counter() - start)


def flow_option_defaults() -> dict[str, object]:
    """The options of ``vio-bench train flow --option KEY=VALUE`` and their defaults: the
    keyword-only parameters of :func:`flow_pretrain_main` but ``name`` and ``extra_card``."""
    params = inspect.signature(flow_pretrain_main).parameters.values()
    return {p.name: p.default for p in params if p.kind is inspect.Parameter.KEYWORD_ONLY
            and p.name not in ("name", "extra_card")}


def load_pretrained_encoder(encoder: FlowEncoder, path: Path | str) -> None:
    """Load the encoder part of a flow-pretraining checkpoint into ``encoder``.

    Raises:
        ConfigError: not a flow checkpoint, or an encoder of other shape.
    """
    from vio_bench.learned.checkpoint import read_card

    card = read_card(path)
    if card.get("kind") != "flow":
        raise ConfigError(f"{path}: not a flow-pretraining checkpoint (kind {card.get('kind')})")
    state = torch.load(path, map_location="cpu", weights_only=True)
    enc = {k[len("encoder."):]: v for k, v in state.items() if k.startswith("encoder.")}
    try:
        encoder.load_state_dict(enc)
    except RuntimeError as exc:
        raise ConfigError(f"{path}: encoder does not fit this model: {exc}") from None
