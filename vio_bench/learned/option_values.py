"""Training, model and flow-pretraining options, converted by the one ``KEY=VALUE`` grammar.

``vio-bench train --option``/``--model`` and a recipe stage's ``options``/``model`` tables
give values as text or typed; each one converts to the type of its key's default
(:func:`vio_bench.core.keyvalue.coerce_values`), as ``vio-bench run --param`` does. So
``keep_checkpoints=yes``, ``batch_size=1e3`` and ``head_scale=0.2,0.2`` read the same here as
there. A key whose default is ``None`` follows the grammar's rule for it (JSON, else text).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import MISSING, fields
from typing import Any

from vio_bench.core.errors import ConfigError
from vio_bench.core.keyvalue import coerce_values


def train_option_values(values: Mapping[str, Any], where: str = "training options",
                        set_elsewhere: Mapping[str, str] | None = None) -> dict[str, Any]:
    """Converted :class:`~vio_bench.learned.train_options.TrainOptions` fields.

    Args:
        values: field -> text or typed value.
        where: where the values came from, for messages.
        set_elsewhere: fields refused here, each with what sets it instead (the CLI's
            ``--option`` refuses ``loss``: ``--loss`` sets it).
    """
    from vio_bench.learned.train_options import option_defaults

    elsewhere = dict(set_elsewhere or {})
    for key in values:
        if key in elsewhere:
            raise ConfigError(f"{where}: '{key}' is not set here; use {elsewhere[key]}")
    defaults = {k: v for k, v in option_defaults().items() if k not in elsewhere}
    return coerce_values(values, defaults, where, "training option")


def model_defaults() -> dict[str, Any]:
    """Every :class:`~vio_bench.learned.config.ModelConfig` field and its default."""
    from vio_bench.learned.config import ModelConfig

    return {f.name: f.default if f.default is not MISSING else f.default_factory()
            for f in fields(ModelConfig)}


def model_option_values(values: Mapping[str, Any], where: str = "model options"
                        ) -> dict[str, Any]:
    """Converted :class:`~vio_bench.learned.config.ModelConfig` fields (``kind`` is not one:
    it is the trained model's kind)."""
    defaults = model_defaults()
    del defaults["kind"]
    return coerce_values(values, defaults, where, "model option")


def flow_option_values(values: Mapping[str, Any], where: str = "flow options"
                       ) -> dict[str, Any]:
    """Converted keyword options of
    :func:`~vio_bench.learned.flow_pretrain.flow_pretrain_main`."""
    from vio_bench.learned.flow_pretrain import flow_option_defaults

    return coerce_values(values, flow_option_defaults(), where, "flow option")
