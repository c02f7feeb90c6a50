"""Training VINet / VNet: the library entry point of ``vio-bench train vinet|vnet``::

    from vio_bench.learned.train import train_main
    result = train_main("vinet", preset="small", dataset="synthetic:euroc-like",
                        out="runs/vinet", loss="joint", augment="rot=0:20deg", minutes=40)

:func:`train_main` builds the model, the data split and the options, then runs
:func:`~vio_bench.learned.train_loop.train_model`. The options are
:class:`~vio_bench.learned.train_options.TrainOptions`; the start weights come from
:mod:`vio_bench.learned.weight_init`.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

from vio_bench.learned.train_data import DataSpec, synthetic_spec
from vio_bench.learned.train_loop import CURVE_FIELDS, TrainResult, train_model, train_step
from vio_bench.learned.train_options import TrainOptions

__all__ = ["CURVE_FIELDS", "TrainOptions", "TrainResult", "train_main", "train_model",
           "train_step"]


def train_main(
    kind: str,
    preset: str = "small",
    dataset: str = "synthetic:euroc-like",
    out: Path | str = "vio-bench-train",
    loss: str = "joint",
    augment: str = "none",
    epochs: int | None = None,
    minutes: float | None = 40.0,
    seed: int = 0,
    *,
    name: str | None = None,
    n_train: int = 48,
    n_val: int = 4,
    train_sequences: list[str] | None = None,
    val_sequences: list[str] | None = None,
    train_duration_s: float | None = 30.0,
    val_duration_s: float | None = 30.0,
    mix: list[str] | tuple[str, ...] = (),
    model_options: dict[str, Any] | None = None,
    extra_card: dict[str, Any] | None = None,
    resume: str = "no",
    **options: Any,
) -> TrainResult:
    """Train ``vinet`` or ``vnet`` (the CLI's ``vio-bench train vinet|vnet``).

    Args:
        kind: ``"vinet"`` or ``"vnet"``.
        preset: model preset (``paper``, ``small``, ``tiny``).
        dataset: dataset spec without a split (``synthetic:euroc-like``); other datasets need
            ``train_sequences`` and ``val_sequences``.
        out: output folder.
        loss: ``f2f``, ``se3`` (full SE(3) pose) or ``joint``.
        augment: augmentation range spec, e.g. ``"rot=0:20deg,dt=0:50ms"``.
        epochs, minutes: training budget (whichever ends first).
        seed: training seed.
        name: checkpoint name; default ``kind`` plus ``-aug`` when augmenting.
        n_train, n_val: synthetic split sizes (sequences ``train-0..``, ``val-0..``).
        train_sequences, val_sequences: explicit sequence names (override ``n_train``/``n_val``).
        train_duration_s, val_duration_s: synthetic sequence lengths (``None``: 60 s).
        mix: more dataset specs without a split, whose sequences of the same names are
            trained and validated on too (:attr:`~vio_bench.learned.train_data.DataSpec.mix`).
        model_options: overrides of the preset's :class:`~vio_bench.learned.config.ModelConfig`
            (text or typed, :func:`~vio_bench.learned.option_values.model_option_values`).
        options: further :class:`TrainOptions` fields (``batch_size``, ``window``, ``lr``...;
            text or typed, :func:`~vio_bench.learned.option_values.train_option_values`).
        extra_card: more model-card fields (a recipe run records its stage).
        resume: ``"no"``, ``"yes"`` (continue the run saved in ``out``) or ``"auto"``
            (continue it when it has these settings); see
            :func:`~vio_bench.learned.train_loop.train_model`.

    Raises:
        ConfigError: an unknown option or a value that does not convert.

    Returns:
        :class:`TrainResult`.
    """
    from vio_bench import perturb
    from vio_bench.learned.config import preset_config
    from vio_bench.learned.model import VINet
    from vio_bench.learned.option_values import model_option_values, train_option_values

    opts = TrainOptions(loss=loss, augment=augment, epochs=epochs, minutes=minutes, seed=seed,
                        **train_option_values(options))
    cfg = preset_config(preset, kind, **model_option_values(model_options or {}))
    if dataset.partition(":")[0] == "synthetic":
        spec = synthetic_spec(dataset, n_train, n_val, train_duration_s, val_duration_s)
        if train_sequences or val_sequences:
            spec = DataSpec(dataset, tuple(train_sequences or spec.train),
                            tuple(val_sequences or spec.val), train_duration_s, val_duration_s)
    else:
        spec = DataSpec(dataset, tuple(train_sequences or ()), tuple(val_sequences or ()),
                        None, None)
    if mix:
        spec = replace(spec, mix=tuple(mix))
    if name is None:
        name = kind + ("" if perturb.parse_augment(augment).is_empty else "-aug")
    import torch

    torch.manual_seed(seed)
    model = VINet(cfg)
    return train_model(model, spec, opts, out, name, {"preset": preset, **(extra_card or {})},
                       resume=resume)
