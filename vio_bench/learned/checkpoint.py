"""Checkpoints: a torch state dict (``NAME.pt``) beside a JSON model card (``NAME.json``).

The ``.pt`` file holds only tensors and is read with ``torch.load(weights_only=True)``, so
loading a checkpoint never executes pickled code. The card says what the weights are::

    {"format": 1, "name": "vinet", "kind": "vinet", "model": {...ModelConfig...},
     "data": {...what it was trained on...}, "training": {...options, seeds, epochs...},
     "validation": {"ate_m": ..., "per_sequence": {...}}, "git_commit": "...",
     "git_dirty": false, "torch_version": "...", "n_parameters": ..., "weights_sha256": "..."}

The card's ``weights_sha256`` must match the ``.pt`` file; a mismatch means the two were not
written together and loading fails.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import subprocess
import tempfile
from pathlib import Path
from typing import Any

from vio_bench.core.errors import ConfigError

log = logging.getLogger(__name__)

CARD_FORMAT = 1


def card_path(weights: Path | str) -> Path:
    """The model card beside a weights file (``x.pt -> x.json``)."""
    return Path(weights).with_suffix(".json")


def git_revision(start: Path | None = None) -> tuple[str | None, bool | None]:
    """``(commit, dirty)`` of the repository holding this package, ``(None, None)`` outside one."""
    where = str(start or Path(__file__).resolve().parent)
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=where, capture_output=True,
                                text=True, timeout=10, check=True).stdout.strip()
        status = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                                cwd=where, capture_output=True, text=True, timeout=10,
                                check=True).stdout
    except (OSError, subprocess.SubprocessError):
        return None, None
    return commit or None, bool(status.strip())


def file_sha256(path: Path) -> str:
    """SHA-256 hex digest of a file."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def atomic_write(path: Path, write) -> None:
    """Write ``path`` through ``write(f)`` (a binary file) under a temporary name beside it,
    then rename it into place: readers see the old file or the whole new one."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def save_checkpoint(model, path: Path | str, card: dict[str, Any]) -> Path:
    """Write ``model``'s state dict to ``path`` and the completed card beside it.

    Args:
        model: a :class:`~vio_bench.learned.model.VINet`.
        path: the ``.pt`` file.
        card: card fields (``name``, ``data``, ``training``, ``validation``...); ``format``,
            ``kind``, ``model``, ``n_parameters``, ``torch_version`` and ``weights_sha256``
            are filled in, and the git fields unless the card has them (training records
            the revision it started from).

    Returns:
        the ``.pt`` path.
    """
    import torch

    path = Path(path)
    state = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    atomic_write(path, lambda f: torch.save(state, f))
    commit, dirty = git_revision()
    full = {
        "format": CARD_FORMAT,
        "kind": model.cfg.kind,
        "model": model.cfg.to_dict(),
        "n_parameters": int(sum(p.numel() for p in model.parameters())),
        "torch_version": torch.__version__,
        "git_commit": commit,
        "git_dirty": dirty,
        **card,
        "weights_sha256": file_sha256(path),
    }
    text = json.dumps(full, indent=2, sort_keys=True, default=_json_default)
    atomic_write(card_path(path), lambda f: f.write(text.encode()))
    return path


def _json_default(o: Any) -> Any:
    import numpy as np

    if isinstance(o, np.integer | np.floating):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON-serialisable: {type(o).__name__}")


def read_card(path: Path | str) -> dict[str, Any]:
    """The model card of weights ``path`` (or the card itself)."""
    p = Path(path)
    cp = p if p.suffix == ".json" else card_path(p)
    try:
        card = json.loads(cp.read_text())
    except FileNotFoundError:
        raise ConfigError(f"model card not found: {cp}") from None
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{cp}: not a JSON model card ({exc})") from None
    if card.get("format") != CARD_FORMAT or "model" not in card:
        raise ConfigError(f"{cp}: expected a model card of format {CARD_FORMAT} with 'model'")
    return card


def load_checkpoint(path: Path | str, map_location: str = "cpu"):
    """Rebuild the model of a checkpoint.

    Args:
        path: the ``.pt`` file (its card ``.json`` must lie beside it).

    Returns:
        ``(model, card)``: the model in eval mode and the card.

    Raises:
        ConfigError: missing or mismatched files, or weights that do not fit the card's model.
    """
    import torch

    from vio_bench.learned.config import ModelConfig
    from vio_bench.learned.model import VINet

    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"checkpoint weights not found: {path}")
    card = read_card(path)
    if card.get("kind") not in ("vinet", "vnet"):
        raise ConfigError(f"{path}: a '{card.get('kind')}' checkpoint, not a VINet/VNet model")
    want = card.get("weights_sha256")
    if want is not None and want != file_sha256(path):
        raise ConfigError(f"{path}: weights do not match the sha256 in {card_path(path)}")
    model = VINet(ModelConfig.from_dict(card["model"]))
    state = torch.load(path, map_location=map_location, weights_only=True)
    try:
        model.load_state_dict(state)
    except RuntimeError as exc:
        raise ConfigError(f"{path}: weights do not fit the card's model: {exc}") from None
    model.eval()
    return model, card
