"""One training run, as ``vio-bench train KIND ...`` or one ``[[stage]]`` of a recipe gives it.

A :class:`Stage` holds exactly what one ``vio-bench train`` call takes (its flags, with
``--option`` and ``--model`` as the ``options`` and ``model`` tables) plus, in a recipe, its
``name`` and which of its checkpoints the next stage starts from (``carry``).
:func:`train_stage` runs it; :func:`command_stage` builds one from the command line.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import MISSING, asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

from vio_bench.core.errors import ConfigError
from vio_bench.core.keyvalue import coerce_value

#: What ``vio-bench train`` trains: the two model kinds and the encoder pretraining.
TRAIN_KINDS = ("vinet", "vnet", "flow")
#: The budget in minutes of a command-line run that gives none: ``vinet``/``vnet`` only
#: without ``--steps``; ``flow`` always (whichever of it and ``--epochs`` ends first).
DEFAULT_MINUTES = {"vinet": 40.0, "vnet": 40.0, "flow": 15.0}
#: ``init_encoder``/``init_weights`` value of a recipe stage that starts from the previous
#: stage's carried checkpoint.
PREVIOUS = "previous"
_STEP_CARRY = re.compile(r"step([1-9][0-9]*)")
#: Keys that a flow-pretraining stage takes (the others must keep their defaults).
_FLOW_KEYS = ("name", "kind", "preset", "dataset", "file_name", "epochs", "minutes", "seed",
              "options", "carry")


#: :class:`Stage` fields that a stage record leaves out while they are empty.
LATER_FIELDS = ("mix", "train_names", "val_names")


@dataclass(frozen=True)
class Stage:
    """One training run.

    Attributes:
        name: the stage's name in a recipe (its folder ``DIR/NAME/``); ``""`` on the command
            line.
        kind: ``vinet``, ``vnet`` or ``flow``.
        preset: model preset (``small``, ``paper``, ``tiny``).
        dataset: dataset spec without a split.
        file_name: file stem of the outputs (``--name``; default ``kind``, plus ``-aug``
            when augmenting, or ``flow-PRESET``).
        loss: ``joint``, ``f2f`` or ``se3``.
        augment: calibration augmentation ranges (``rot=0:20deg,dt=0:50ms``) or ``none``.
        epochs, minutes, steps: the budget (whichever ends first; at least one). ``steps``
            reproduces on any machine, ``minutes`` does not.
        seed: training seed.
        train_sequences, val_sequences: synthetic split sizes (``train-0 ...``, ``val-0 ...``).
        train_names, val_names: the sequences by name instead (another dataset needs them:
            ``--train-names``, ``--val-names``).
        train_duration, val_duration: seconds of each synthetic training / validation sequence.
        mix: more dataset specs without a split; the same sequence names of each are trained
            and validated on too (``--mix``).
        init_encoder: encoder weights to start from (a flow checkpoint or a FlowNetS file),
            ``"previous"`` (the previous stage's) or ``None``.
        init_weights: a whole checkpoint to start from, ``"previous"`` or ``None``.
        options: training options (``--option``; flow options for ``flow``).
        model: model options (``--model``).
        carry: the checkpoint the next stage starts from: ``best`` (the best validation,
            ``NAME.pt``), ``last`` (``NAME-last.pt``) or ``stepN`` (``NAME-stepN.pt``, needs
            the option ``keep_checkpoints``). A flow stage carries its best.
    """

    name: str = ""
    kind: str = "vinet"
    preset: str = "small"
    dataset: str = "synthetic:euroc-like"
    file_name: str | None = None
    loss: str = "joint"
    augment: str = "none"
    epochs: int | None = None
    minutes: float | None = None
    steps: int | None = None
    seed: int = 0
    train_sequences: int = 48
    val_sequences: int = 4
    train_names: tuple[str, ...] = ()
    val_names: tuple[str, ...] = ()
    train_duration: float = 30.0
    val_duration: float = 30.0
    mix: tuple[str, ...] = ()
    init_encoder: str | None = None
    init_weights: str | None = None
    options: Mapping[str, Any] = field(default_factory=dict)
    model: Mapping[str, Any] = field(default_factory=dict)
    carry: str = "best"

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable form (a recipe run's stage record). The fields added later
        (:data:`LATER_FIELDS`) are left out while empty, so that the records of stages run
        before them still match."""
        d = asdict(self)
        d["options"], d["model"] = dict(self.options), dict(self.model)
        for key in LATER_FIELDS:
            if d[key]:
                d[key] = list(d[key])
            else:
                del d[key]
        return d

    @property
    def stem(self) -> str:
        """The outputs' file stem."""
        if self.file_name:
            return self.file_name
        if self.kind == "flow":
            return f"flow-{self.preset}"
        from vio_bench.perturb import parse_augment

        return self.kind + ("" if parse_augment(self.augment).is_empty else "-aug")

    def carried_file(self, out: Path) -> Path:
        """The checkpoint in ``out`` (the stage's folder) that the next stage starts from."""
        if self.carry == "last":
            return out / f"{self.stem}-last.pt"
        if self.carry.startswith("step"):
            return out / f"{self.stem}-{self.carry}.pt"
        return out / f"{self.stem}.pt"


def stage_defaults() -> dict[str, Any]:
    """Every :class:`Stage` field and its default."""
    return {f.name: f.default_factory() if f.default_factory is not MISSING else f.default
            for f in fields(Stage)}


def make_stage(values: Mapping[str, Any], where: str, options_where: str | None = None,
               model_where: str | None = None) -> Stage:
    """A checked :class:`Stage` from ``values`` (typed, as a TOML table gives them, or text).

    Every value converts to the type of its field's default by the ``KEY=VALUE`` grammar;
    ``options`` and ``model`` convert against the training (or flow) options and the model
    configuration. The whole run is checked as far as it can be without data: the options,
    the model configuration, the augmentation spec and the budget.

    Args:
        values: field -> value; absent fields keep their defaults.
        where: what the values are, for messages (``"recipe x.toml, stage 'stage1'"``).
        options_where, model_where: the same for the ``options`` and ``model`` values
            (default: ``where`` and the key).

    Raises:
        ConfigError: an unknown key, a value of the wrong type, an invalid setting.
    """
    from vio_bench.learned.option_values import (
        flow_option_values,
        model_option_values,
        train_option_values,
    )

    defaults = stage_defaults()
    unknown = set(values) - set(defaults)
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {', '.join(sorted(unknown))} "
                          f"(known: {', '.join(defaults)})")
    kw: dict[str, Any] = {}
    for key, value in values.items():
        if key in ("options", "model"):
            if not isinstance(value, Mapping):
                raise ConfigError(f"{where}: '{key}' must be a table of KEY = VALUE")
            kw[key] = dict(value)
        elif key in ("mix", "train_names", "val_names"):
            kw[key] = _texts(key, value, where)
        elif defaults[key] is None:
            kw[key] = _optional(value, key, where)
        else:
            try:
                kw[key] = coerce_value(value, defaults[key], key)
            except ConfigError as exc:
                raise ConfigError(f"{where}: {exc}") from None
    options_where = options_where or f"{where}, options"
    model_where = model_where or f"{where}, model"
    kind = kw.get("kind", defaults["kind"])
    if kind not in TRAIN_KINDS:
        raise ConfigError(f"{where}: kind '{kind}': expected one of {', '.join(TRAIN_KINDS)}")
    if kind == "flow":
        not_flow = sorted(k for k in kw if k not in _FLOW_KEYS and kw[k] != defaults[k])
        if not_flow:
            named = ", ".join(f"{k} (--{k.replace('_', '-')})" for k in not_flow)
            raise ConfigError(f"{where}: a flow stage does not take {named}")
        kw["options"] = flow_option_values(kw.get("options", {}), options_where)
    else:
        from vio_bench.learned.train_options import FLAG_FIELDS

        elsewhere = {k: f"{flag} (in a recipe stage: the key '{k}')"
                     for k, flag in FLAG_FIELDS.items()}
        kw["options"] = train_option_values(kw.get("options", {}), options_where, elsewhere)
        kw["model"] = model_option_values(kw.get("model", {}), model_where)
    stage = Stage(**kw)
    check_stage(stage, where)
    return stage


def _texts(key: str, value: Any, where: str) -> tuple[str, ...]:
    """A list of non-empty texts; one text is one dataset spec (``mix``: a spec holds commas
    itself) or comma-separated sequence names."""
    if isinstance(value, str):
        value = [value] if key == "mix" else [v.strip() for v in value.split(",") if v.strip()]
    what = "dataset specs" if key == "mix" else "sequence names"
    if not isinstance(value, list | tuple) or not all(
            isinstance(v, str) and v.strip() for v in value):
        raise ConfigError(f"{where}: '{key}' must be a list of {what}, got {value!r}")
    return tuple(v.strip() for v in value)


def _optional(value: Any, key: str, where: str) -> Any:
    """A field whose default is ``None``: text by the grammar's rule, then its own type
    (:func:`~vio_bench.learned.train_options.optional_value`)."""
    from vio_bench.learned.train_options import optional_value

    if isinstance(value, str) and key in ("epochs", "minutes", "steps"):
        value = coerce_value(value, None, key)
    try:
        value = optional_value(key, value, "text" if key == "file_name" else None)
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None
    return float(value) if key == "minutes" else value


def check_stage(stage: Stage, where: str) -> None:
    """Check what can be checked of ``stage`` without data.

    Raises:
        ConfigError: naming ``where`` and the problem.
    """
    from vio_bench.learned.config import preset_config
    from vio_bench.learned.train_data import check_data
    from vio_bench.perturb import parse_augment

    if "/" in stage.name or "\\" in stage.name or stage.name in (".", ".."):
        raise ConfigError(f"{where}: name '{stage.name}' must be a plain folder name")
    if stage.file_name is not None and (
            "/" in stage.file_name or "\\" in stage.file_name
            or stage.file_name in ("", ".", "..")):
        raise ConfigError(f"{where}: file_name '{stage.file_name}' must be a plain file stem")
    if stage.init_encoder and stage.init_weights:
        raise ConfigError(f"{where}: give init_encoder or init_weights, not both")
    match = _STEP_CARRY.fullmatch(stage.carry)
    if stage.carry not in ("best", "last") and not match:
        raise ConfigError(f"{where}: carry '{stage.carry}': expected best, last or stepN")
    try:
        parse_augment(stage.augment)
        if stage.kind == "flow":
            if stage.epochs is None and stage.minutes is None:
                raise ConfigError("give epochs or minutes as the budget")
            if stage.carry != "best":
                raise ConfigError("a flow stage carries its best checkpoint (carry = best)")
            preset_config(stage.preset, "vinet")
            return
        preset_config(stage.preset, stage.kind, **stage.model)
        opts = training_options(stage)
        check_data(stage.dataset, stage.mix, bool(stage.train_names and stage.val_names))
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None
    if match and not opts.keep_checkpoints:
        raise ConfigError(f"{where}: carry '{stage.carry}' needs the option "
                          f"keep_checkpoints = true")
    if match and stage.steps is not None and int(match.group(1)) > stage.steps:
        raise ConfigError(f"{where}: carry '{stage.carry}' lies past the stage's "
                          f"{stage.steps} steps")


def training_options(stage: Stage):
    """The :class:`~vio_bench.learned.train_options.TrainOptions` of a ``vinet``/``vnet``
    stage (a start file named ``previous`` is checked as text only)."""
    from vio_bench.learned.train_options import TrainOptions

    return TrainOptions(loss=stage.loss, augment=stage.augment, epochs=stage.epochs,
                        minutes=stage.minutes, steps=stage.steps, seed=stage.seed,
                        init_encoder=stage.init_encoder, init_weights=stage.init_weights,
                        **stage.options)


def command_stage(kind: str, minutes: float | None, steps: int | None,
                  options: Mapping[str, str], model: Mapping[str, str], **flags: Any) -> Stage:
    """The :class:`Stage` of a ``vio-bench train KIND`` command line.

    The budget defaults as the command documents it: ``minutes`` is
    :data:`DEFAULT_MINUTES` of ``kind`` when not given (for ``vinet``/``vnet`` only without
    ``steps``).

    Args:
        kind: ``vinet``, ``vnet`` or ``flow``.
        minutes, steps: the budget flags (``None``: not given).
        options, model: ``--option`` and ``--model`` as key -> text.
        flags: the other flags, named as the :class:`Stage` fields.

    Raises:
        ConfigError: as :func:`make_stage`, naming the flag.
    """
    if minutes is None and (kind == "flow" or steps is None):
        minutes = DEFAULT_MINUTES.get(kind)
    given = {k: v for k, v in flags.items() if v is not None}
    values = {"kind": kind, "minutes": minutes, "steps": steps, **given, "options": options,
              "model": model}
    return make_stage({k: v for k, v in values.items() if v is not None}, "train",
                      "--option", "--model")


def train_stage(stage: Stage, out: Path | str, init_encoder: str | None = None,
                init_weights: str | None = None, extra_card: Mapping[str, Any] | None = None,
                resume: str = "no"):
    """Run ``stage`` into the folder ``out``.

    Args:
        stage: a checked stage.
        out: its output folder.
        init_encoder, init_weights: the start files, in place of the stage's own (a recipe
            resolves ``previous`` and relative paths).
        extra_card: more model-card fields.
        resume: ``"no"``, ``"yes"`` or ``"auto"``: whether to continue the run saved in
            ``out`` (:func:`~vio_bench.learned.train_loop.train_model`; ``vinet``/``vnet``).

    Raises:
        ConfigError: ``resume`` other than ``"no"`` for a ``flow`` stage.

    Returns:
        :class:`~vio_bench.learned.train_loop.TrainResult`, or
        :class:`~vio_bench.learned.flow_pretrain.FlowResult` for ``flow``.
    """
    if stage.kind == "flow":
        if resume != "no":
            raise ConfigError("flow pretraining cannot continue a run part-way; its stages "
                              "are short (run it again from the start)")
        from vio_bench.learned.flow_pretrain import flow_pretrain_main

        return flow_pretrain_main(stage.preset, stage.dataset, out, epochs=stage.epochs,
                                  minutes=stage.minutes, seed=stage.seed, name=stage.file_name,
                                  extra_card=extra_card, **stage.options)
    from vio_bench.learned.train import train_main

    start = {"init_encoder": init_encoder or stage.init_encoder,
             "init_weights": init_weights or stage.init_weights, "steps": stage.steps}
    return train_main(stage.kind, stage.preset, stage.dataset, out, stage.loss, stage.augment,
                      stage.epochs, stage.minutes, stage.seed, name=stage.file_name,
                      n_train=stage.train_sequences, n_val=stage.val_sequences,
                      train_sequences=list(stage.train_names) or None,
                      val_sequences=list(stage.val_names) or None,
                      train_duration_s=stage.train_duration, val_duration_s=stage.val_duration,
                      mix=stage.mix, model_options=dict(stage.model) or None, extra_card=extra_card,
                      resume=resume, **{k: v for k, v in start.items() if v is not None},
                      **stage.options)
