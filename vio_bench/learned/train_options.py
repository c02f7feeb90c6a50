"""The training options of ``vio-bench train vinet|vnet``: one frozen dataclass, checked.

Every field is a ``--option KEY=VALUE`` of the command line and an ``options`` entry of a
recipe stage, except those that have a flag of their own (:data:`FLAG_FIELDS`).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, fields
from typing import Any

from vio_bench.core.errors import ConfigError
from vio_bench.learned.data import check_imu_bias_mode
from vio_bench.learned.losses import JOINT_MODES, LOSS_MODES, OPTIMIZERS, ORIGINS
from vio_bench.learned.train_data import AUGMENT_EVERY
from vio_bench.learned.weight_average import check_decay


@dataclass(frozen=True)
class TrainOptions:
    """Optimisation settings (defaults: the ``small`` preset on two CPU cores).

    Attributes:
        loss: ``f2f``, ``se3`` (full SE(3) pose) or ``joint``.
        joint_mode: ``two-step`` or ``weighted-sum`` (see :mod:`vio_bench.learned.losses`).
        origin: SE(3) loss origin, ``window`` or ``sequence``.
        augment: augmentation range spec (``"none"``: none).
        augment_every: draw a perturbation per ``sequence`` pass or per ``window``.
        epochs, minutes, steps: budget (``None``: unbounded; at least one must be set;
            training stops at whichever ends first). A budget in iterations (``steps``)
            reproduces on any machine; one in minutes does not.
        batch_size, window: lanes and pairs per window.
        lr, ratio_start, ratio_end: ``λ1 + λ2`` and the ``λ2/λ1`` schedule. The paper gives
            no rate; 1e-3 does not even over-fit one 30 s sequence with the ``small`` preset
            (the f2f loss swings 0.02-0.06 from pass to pass for 45 passes), 1e-4 brings it
            from 0.05 to 0.005 in 75 passes.
        alpha, beta: loss weights of rotation and translation.
        rms_alpha, rms_eps, clip_grad_norm: RMSProp smoothing/epsilon, gradient clipping.
        optimizer: ``rmsprop`` (the paper's) or ``adam`` (a departure, see
            :func:`~vio_bench.learned.losses.make_optimizer`).
        seed: seeds torch and every random draw of training.
        threads: torch CPU threads.
        init_encoder: encoder weights to start from (a flow-pretraining checkpoint or a
            FlowNetS checkpoint), or ``None``.
        init_weights: a whole VINet/VNet checkpoint of the same architecture to start from
            (continue a training run or fine-tune a shipped model on other data), or
            ``None``. The optimiser state and the λ2/λ1 schedule start afresh (for a plain
            continuation set ``ratio_start`` to the run's ``ratio_end``).
        val_chunk: pairs per forward call in validation.
        val_every_steps: also validate (and checkpoint) every this many steps within an epoch
            (``None``: at the end of each epoch only).
        imu_bias: what comes off the IMU samples of training and validation: ``none`` (the
            raw samples), ``gyro`` or ``imu`` (the ground-truth initial biases, as the
            learned estimators' ``imu_bias`` parameter takes them off). The shipped
            ``vinet`` is trained with ``imu`` (its recipe), ``vinet-aug`` and ``vnet`` with
            ``none``.
        ema_decay: validate and checkpoint an exponential moving average of the weights
            with this decay per step (:mod:`vio_bench.learned.weight_average`), or ``None``
            for the raw weights. The shipped ``vinet``'s recipe uses ``0.998``,
            ``vinet-aug``'s and ``vnet``'s none.
        keep_checkpoints: also write every validated checkpoint as ``OUT/NAME-stepN.pt`` (+
            its card), so that a checkpoint chosen later by another measure than the
            training validation stays on disk.
        load_workers: processes that render the training frames before training starts
            (1: this process); the frames, and so the run, do not depend on it.
    """

    loss: str = "joint"
    joint_mode: str = "two-step"
    origin: str = "window"
    augment: str = "none"
    augment_every: str = "sequence"
    epochs: int | None = None
    minutes: float | None = 40.0
    steps: int | None = None
    batch_size: int = 8
    window: int = 16
    lr: float = 1e-4
    ratio_start: float = 100.0
    ratio_end: float = 0.1
    alpha: float = 1.0
    beta: float = 1.0
    rms_alpha: float = 0.99
    rms_eps: float = 1e-6
    clip_grad_norm: float = 5.0
    optimizer: str = "rmsprop"
    seed: int = 0
    threads: int = 2
    init_encoder: str | None = None
    init_weights: str | None = None
    val_chunk: int = 64
    val_every_steps: int | None = None
    imu_bias: str = "none"
    ema_decay: float | None = None
    keep_checkpoints: bool = False
    load_workers: int = 1

    def __post_init__(self) -> None:
        self._check_optional_types()
        checks = ((self.loss, LOSS_MODES, "loss"), (self.joint_mode, JOINT_MODES, "joint_mode"),
                  (self.origin, ORIGINS, "origin"), (self.optimizer, OPTIMIZERS, "optimizer"),
                  (self.augment_every, AUGMENT_EVERY, "augment_every"))
        for value, allowed, what in checks:
            if value not in allowed:
                raise ConfigError(f"{what} '{value}': expected one of {', '.join(allowed)}")
        if self.epochs is None and self.minutes is None and self.steps is None:
            raise ConfigError("give epochs, minutes or steps as the training budget")
        if self.steps is not None and self.steps < 1:
            raise ConfigError(f"steps must be >= 1, got {self.steps}")
        if self.epochs is not None and self.epochs < 1:
            raise ConfigError(f"epochs must be >= 1, got {self.epochs}")
        check_imu_bias_mode(self.imu_bias, "training option")
        check_decay(self.ema_decay)
        if not isinstance(self.keep_checkpoints, bool):
            raise ConfigError(f"keep_checkpoints: expected true or false, got "
                              f"{self.keep_checkpoints!r}")
        if (not isinstance(self.load_workers, int) or isinstance(self.load_workers, bool)
                or self.load_workers < 1):
            raise ConfigError(f"load_workers must be an integer >= 1, got {self.load_workers!r}")
        if self.val_every_steps is not None and self.val_every_steps < 1:
            raise ConfigError(f"val_every_steps must be >= 1, got {self.val_every_steps}")
        if self.minutes is not None and not self.minutes > 0:
            raise ConfigError(f"minutes must be > 0, got {self.minutes}")
        if self.init_encoder and self.init_weights:
            raise ConfigError("give init_encoder or init_weights, not both (the whole "
                              "checkpoint already holds an encoder)")

    def _check_optional_types(self) -> None:
        for key in OPTIONAL_TYPES:
            object.__setattr__(self, key, optional_value(key, getattr(self, key)))


#: The fields whose default is ``None``, and what each takes when set. Text for them follows
#: the ``KEY=VALUE`` grammar's rule for a ``None`` default (any JSON value), so their types
#: are checked by :func:`optional_value`.
OPTIONAL_TYPES: dict[str, str] = {
    "epochs": "integer", "steps": "integer", "val_every_steps": "integer",
    "minutes": "number", "ema_decay": "number",
    "init_encoder": "file path", "init_weights": "file path",
}


def optional_value(key: str, value: Any, kind: str | None = None) -> Any:
    """``value`` of a ``None``-default field, checked: an integral float counts as an integer
    (``1e3``), a path-like object as its text.

    Args:
        key: the field.
        value: its value (``None``: not set).
        kind: ``"integer"``, ``"number"``, ``"file path"`` or ``"text"`` (default: the
            field's entry in :data:`OPTIONAL_TYPES`).

    Raises:
        ConfigError: ``"KEY: expected an integer|a number|..., got VALUE"``.
    """
    kind = kind or OPTIONAL_TYPES[key]
    if value is None:
        return None
    if kind == "integer":
        if isinstance(value, float) and value.is_integer():
            return int(value)
        ok = isinstance(value, int) and not isinstance(value, bool)
    elif kind == "number":
        ok = (isinstance(value, int | float) and not isinstance(value, bool)
              and math.isfinite(value))
    else:
        if kind == "file path" and isinstance(value, os.PathLike):
            return os.fspath(value)
        ok = isinstance(value, str)
    if not ok:
        article = "an" if kind == "integer" else "a"
        raise ConfigError(f"{key}: expected {article} {kind}, got {value!r}")
    return value


#: Fields that ``vio-bench train`` sets with a flag of its own (and a recipe stage with a
#: key of its own), not with ``--option``.
FLAG_FIELDS: dict[str, str] = {
    "loss": "--loss", "augment": "--augment", "epochs": "--epochs", "minutes": "--minutes",
    "steps": "--steps", "seed": "--seed", "init_encoder": "--init-encoder",
    "init_weights": "--init-weights",
}


def option_defaults() -> dict[str, Any]:
    """Every :class:`TrainOptions` field and its default."""
    return {f.name: f.default for f in fields(TrainOptions)}
