"""Estimator parameters: merge user values over the defaults, converted by the one
``KEY=VALUE`` grammar (:mod:`vio_bench.core.keyvalue`)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from vio_bench.core.keyvalue import coerce_values


def merge_params(
    defaults: Mapping[str, Any], params: Mapping[str, Any] | None, owner: str
) -> dict[str, Any]:
    """The defaults overridden by ``params``, each value converted to its default's type.

    Args:
        defaults: the estimator's ``default_params()``.
        params: user values, typed or text (may be partial, empty or ``None``).
        owner: estimator name, for messages.

    Returns:
        A new dict with every key of ``defaults``.

    Raises:
        ConfigError: an unknown key, or a value that does not convert.
    """
    return {**defaults, **coerce_values(params or {}, defaults, owner)}
