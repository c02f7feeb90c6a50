"""Where a training run stands, saved at every validation so that it can continue exactly.

``OUT/NAME-resume.pt`` holds everything the next iteration depends on: the raw weights, the
optimisers' states, the weight average, the recurrent state carried between windows, the
torch and numpy generators, the batcher's queue and each lane's place in its pass, the step,
epoch and elapsed time (the schedule follows them), the best validation so far and the number
of curve rows written. A run continued from it (``vio-bench train ... --resume DIR``) takes
the same batches and updates as the run it continues would have taken, so ``N`` steps in one go
and ``N/2`` steps plus a resumed ``N/2`` end with the same weights (to float tolerance).

The file also holds the run's settings (:func:`settings_of`); a run with other settings does
not continue from it. Settings that do not change the arithmetic's order (threads, data-loading
workers) may differ, and a model field or training option added after the file was written
counts as the same when this run has it at its default (the neutral value a new field has).
"""

from __future__ import annotations

import io
import json
from pathlib import Path
from typing import Any

from vio_bench.core.errors import ConfigError
from vio_bench.learned.checkpoint import atomic_write

FORMAT = 1
#: Training options that may differ between a run and its continuation.
FREE_OPTIONS = ("threads", "load_workers")


def resume_path(out: Path | str, name: str) -> Path:
    """The resume file of the run ``name`` in ``out``."""
    return Path(out) / f"{name}-resume.pt"


def settings_of(card_base: dict[str, Any], model_cfg: dict[str, Any]) -> dict[str, Any]:
    """What a continued run must share with the run it continues: the card's name, data and
    training fields (without :data:`FREE_OPTIONS` and the git fields), the seed and the
    model's configuration, as JSON-ready values."""
    training = {k: v for k, v in card_base["training"].items() if k not in FREE_OPTIONS}
    rec = {"name": card_base["name"], "data": card_base["data"], "training": training,
           "seed": card_base["seed"], "model": model_cfg,
           "preset": card_base.get("preset")}
    return json.loads(json.dumps(rec, default=str, sort_keys=True))


def _with_new_defaults(saved: Any, now: dict[str, Any]) -> Any:
    """``saved`` with the model fields and training options it lacks filled in, where this
    run has them at their defaults: a field added by a later version of the code."""
    from dataclasses import MISSING, fields

    from vio_bench.learned.config import ModelConfig
    from vio_bench.learned.train_options import option_defaults

    if not isinstance(saved, dict):
        return saved
    defaults = {
        "model": {f.name: f.default for f in fields(ModelConfig) if f.default is not MISSING},
        "training": option_defaults(),
    }
    out = dict(saved)
    for section, values in json.loads(json.dumps(defaults, default=str)).items():
        mine, theirs = now.get(section), saved.get(section)
        if not (isinstance(mine, dict) and isinstance(theirs, dict)):
            continue
        out[section] = {**{k: v for k, v in values.items()
                           if k not in theirs and mine.get(k) == v}, **theirs}
    return out


def _differences(saved: Any, now: Any, prefix: str = "") -> list[str]:
    if isinstance(saved, dict) and isinstance(now, dict):
        out: list[str] = []
        for k in sorted(set(saved) | set(now)):
            out += _differences(saved.get(k), now.get(k), f"{prefix}{k}.")
        return out
    return [] if saved == now else [f"{prefix.rstrip('.')}: {saved!r} then, {now!r} now"]


def save_resume(path: Path, state: dict[str, Any]) -> None:
    """Write ``state`` (tensors and plain values) to ``path`` atomically."""
    import torch

    buf = io.BytesIO()
    torch.save({"format": FORMAT, **state}, buf)
    atomic_write(path, lambda f: f.write(buf.getvalue()))


def load_resume(path: Path, settings: dict[str, Any]) -> dict[str, Any]:
    """The saved state of the run in ``path``, checked against this run's ``settings``.

    Raises:
        ConfigError: the file is not a resume file, or it was written by a run with other
            settings (the message lists them).
    """
    import torch

    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:
        raise ConfigError(f"{path}: not a readable resume file ({exc})") from None
    if not isinstance(state, dict) or state.get("format") != FORMAT:
        raise ConfigError(f"{path}: not a resume file of format {FORMAT}")
    diff = _differences(_with_new_defaults(state.get("settings"), settings), settings)
    if diff:
        shown = "; ".join(diff[:6]) + ("; ..." if len(diff) > 6 else "")
        raise ConfigError(f"{path} was written by a run with other settings, so this run "
                          f"cannot continue it: {shown}")
    return state
