"""The weights a training run starts from: random, a pretrained encoder or a whole checkpoint.

``init_encoder`` loads the encoder of a flow-pretraining checkpoint
(:mod:`vio_bench.learned.flow_pretrain`) or of a FlowNetS file
(:mod:`vio_bench.learned.flownet_import`). ``init_weights`` loads a whole VINet/VNet
checkpoint of the same architecture; a model that only adds zero-initialised heads
(:data:`ADDED_HEADS`) may start from one without them.
"""

from __future__ import annotations

import logging
from pathlib import Path

from vio_bench.core.errors import ConfigError

log = logging.getLogger(__name__)

#: Model fields that only add a zero-initialised head, and the head's weight prefix:
#: ``--init-weights`` may start from a model without it (the head then starts at its
#: initial value and the rest is loaded). ``align_gain`` scales the alignment head.
ADDED_HEADS = {"gyro_align": "align_head.", "align_gain": "align_head.",
               "imu_translation": "imu_gain_head.", "imu_gain_scale": "imu_gain_head.",
               "far_gap": "far_head.", "far_hidden": "far_head."}
#: Normalisation constants a model may change when it starts from a checkpoint: the weights
#: they act through are rescaled so that the model computes the same function at the start
#: (``head_scale``: the se(3) head's rows and the far head's displacement input and output;
#: ``pose_scale_m``: the core LSTM's input weights of the fed-back translation). A model for
#: streets takes metres, not centimetres, per frame.
RESCALED_FIELDS = ("head_scale", "pose_scale_m")


def start_record(init_encoder: str | None, init_weights: str | None) -> dict[str, str | None]:
    """How a model card names the weights a run started from: each file's name and SHA-256,
    not its path (a card travels with the weights; a path means something on one machine)."""
    from vio_bench.learned.checkpoint import file_sha256

    rec: dict[str, str | None] = {}
    for key, path in (("init_encoder", init_encoder), ("init_weights", init_weights)):
        rec[key] = Path(path).name if path else None
        rec[f"{key}_sha256"] = file_sha256(Path(path)) if path else None
    return rec


def initialise_weights(model, init_encoder: str | None, init_weights: str | None) -> str:
    """Load the start weights into ``model`` (a :class:`~vio_bench.learned.model.VINet`).

    Args:
        model: the fresh model, changed in place.
        init_encoder: an encoder file, or ``None``.
        init_weights: a whole checkpoint, or ``None`` (not both).

    Returns:
        where the weights came from, as the card's ``init_encoder_source`` records it:
        ``random``, ``flow-pretrain``, ``flownets`` or ``checkpoint``.
    """
    if init_encoder:
        return load_encoder(model, init_encoder)
    if init_weights:
        return load_whole(model, init_weights)
    return "random"


def load_whole(model, path: str) -> str:
    """Load every weight of checkpoint ``path`` into ``model``.

    Raises:
        ConfigError: a checkpoint of another architecture.
    """
    from vio_bench.learned.checkpoint import load_checkpoint

    source, _ = load_checkpoint(path)
    diff = sorted(k for k, v in model.cfg.to_dict().items() if source.cfg.to_dict().get(k) != v)
    if set(diff) - set(ADDED_HEADS) - set(RESCALED_FIELDS):
        raise ConfigError(f"init_weights {path}: a different model (fields differ: "
                          f"{', '.join(diff)}); start it with the same preset, kind and "
                          f"--model options")
    state = rescaled_state(source.state_dict(), source.cfg, model)
    diff = [k for k in diff if k not in RESCALED_FIELDS]
    if diff:  # a model without some head: every weight but the new heads'
        new_heads = tuple(sorted({ADDED_HEADS[k] for k in diff}))
        if "gyro_align" in diff and source.cfg.gyro_align != "none":
            raise ConfigError(f"init_weights {path}: its gyro_align '{source.cfg.gyro_align}' "
                              f"differs from this model's '{model.cfg.gyro_align}'")
        if "imu_translation" in diff and source.cfg.imu_translation:
            raise ConfigError(f"init_weights {path}: it has imu_translation, this model not")
        if {"far_gap", "far_hidden"} & set(diff) and source.cfg.far_gap:
            raise ConfigError(f"init_weights {path}: its far_gap {source.cfg.far_gap} (far_hidden "
                              f"{source.cfg.far_hidden}) differs from this model's")
        missing, unexpected = model.load_state_dict(state, strict=False)
        if unexpected or any(not k.startswith(new_heads) for k in missing):
            raise ConfigError(f"init_weights {path}: weights do not match "
                              f"(missing {missing}, unexpected {unexpected})")
        log.info("init_weights %s: every weight but the new head(s) %s", path,
                 ", ".join(h.rstrip(".") for h in new_heads))
        return "checkpoint"
    model.load_state_dict(state)
    return "checkpoint"


def rescaled_state(state: dict, source_cfg, model) -> dict:
    """``state`` (of a model with ``source_cfg``) for ``model``'s ``head_scale`` and
    ``pose_scale_m``: the same outputs for the same inputs (:data:`RESCALED_FIELDS`)."""
    import torch

    cfg = model.cfg
    state = dict(state)
    old = torch.tensor([source_cfg.head_scale[0]] * 3 + [source_cfg.head_scale[1]] * 3)
    new = torch.tensor([cfg.head_scale[0]] * 3 + [cfg.head_scale[1]] * 3)
    if not torch.equal(old, new):
        f = (old / new).to(state["head.weight"].dtype)
        state["head.weight"] = state["head.weight"] * f[:, None]
        state["head.bias"] = state["head.bias"] * f
    if cfg.far_gap and "far_head.0.weight" in state and \
            source_cfg.head_scale[1] != cfg.head_scale[1]:
        # the far head reads its own displacement input and writes its output in units of
        # far_gap * head_scale[1]: its last input columns and its output layer follow it
        f = cfg.head_scale[1] / source_cfg.head_scale[1]
        w = state["far_head.0.weight"].clone()
        w[:, -3:] *= f
        state["far_head.0.weight"] = w
        state["far_head.2.weight"] = state["far_head.2.weight"] / f
        state["far_head.2.bias"] = state["far_head.2.bias"] / f
    if model.feedback_dim and source_cfg.pose_scale_m != cfg.pose_scale_m:
        # the fed-back pose is the last input of the first core layer: translation, q_xyzw
        w = state["core_lstm.weight_ih_l0"].clone()
        d = w.shape[1] - model.feedback_dim
        w[:, d:d + 3] *= cfg.pose_scale_m / source_cfg.pose_scale_m
        state["core_lstm.weight_ih_l0"] = w
    return state


def load_encoder(model, path: str) -> str:
    """Load the encoder of a flow-pretraining checkpoint or of a FlowNetS file.

    Raises:
        ConfigError: a missing file or an encoder of another shape.
    """
    from vio_bench.learned.checkpoint import card_path, read_card

    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"init_encoder: file not found: {p}")
    if card_path(p).is_file() and read_card(p).get("kind") == "flow":
        from vio_bench.learned.flow_pretrain import load_pretrained_encoder

        load_pretrained_encoder(model.encoder, p)
        return "flow-pretrain"
    from vio_bench.learned.flownet_import import import_flownet

    import_flownet(model.encoder, p, model.cfg)
    return "flownets"
