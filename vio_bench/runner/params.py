"""``--param est.key=value`` strings, resolved against the selected estimators' defaults.

Values are converted by the one ``KEY=VALUE`` grammar, :mod:`vio_bench.core.keyvalue`; this
module adds the ``est.`` prefix and the per-estimator targeting.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

from vio_bench.core.errors import ConfigError
from vio_bench.core.keyvalue import coerce_value, split_key_value

__all__ = ["SEED_PARAM", "effective_params", "resolve_params", "split_param"]

#: A parameter the runner sets itself from the job's seed.
SEED_PARAM = "seed"


def split_param(item: str) -> tuple[str | None, str, str]:
    """``"est.key=value"`` -> ``("est", "key", "value")``; ``"key=value"`` -> ``(None, ...)``.

    The estimator prefix ends at the first dot; keys themselves may contain no ``=``.
    """
    name, value = split_key_value(item, "--param")
    est, dot, key = name.partition(".")
    if dot:
        if not est or not key:
            raise ConfigError(f"--param '{item}': expected est.key=value")
        return est, key, value
    return None, est, value


def resolve_params(
    items: Iterable[str], defaults: Mapping[str, Mapping[str, Any]]
) -> dict[str, dict[str, Any]]:
    """Per-estimator overrides from ``--param`` strings.

    ``est.key=value`` sets ``key`` of estimator ``est``; ``key=value`` sets it for every
    selected estimator that declares ``key``. Values equal to the default are dropped, so a
    job's spec (and id) holds only real overrides.

    Args:
        items: the ``--param`` strings.
        defaults: ``{estimator: default_params()}`` of the selected estimators.

    Returns:
        ``{estimator: {key: value}}`` with only estimators that have overrides.

    Raises:
        ConfigError: for an unknown estimator or key, a bad value, or an attempt to set
            ``seed`` (the runner sets it from ``--seeds``).
    """
    out: dict[str, dict[str, Any]] = {}
    for item in items:
        est, key, text = split_param(item)
        if key == SEED_PARAM:
            raise ConfigError(
                f"--param '{item}': 'seed' is set per job from --seeds/--seed-list"
            )
        if est is not None:
            if est not in defaults:
                raise ConfigError(
                    f"--param '{item}': estimator '{est}' is not in this sweep "
                    f"(selected: {', '.join(sorted(defaults)) or 'none'})"
                )
            targets = [est]
            if key not in defaults[est]:
                known = ", ".join(sorted(defaults[est])) or "none"
                raise ConfigError(
                    f"--param '{item}': estimator '{est}' has no parameter '{key}' "
                    f"(known: {known})"
                )
        else:
            targets = [name for name, d in defaults.items() if key in d]
            if not targets:
                raise ConfigError(
                    f"--param '{item}': no selected estimator has a parameter '{key}'"
                )
        for name in targets:
            default = defaults[name][key]
            value = coerce_value(text, default, f"{name}.{key}")
            if _same(value, default):
                out.get(name, {}).pop(key, None)
                continue
            out.setdefault(name, {})[key] = value
    return {k: v for k, v in out.items() if v}


def _same(a: Any, b: Any) -> bool:
    if isinstance(b, tuple):
        b = list(b)
    return type(a) is type(b) and a == b


def effective_params(
    defaults: Mapping[str, Any], overrides: Mapping[str, Any], seed: int
) -> dict[str, Any]:
    """What an estimator's ``run`` receives: defaults, then overrides, then the job's seed if
    the estimator declares a ``seed`` parameter."""
    params = dict(defaults)
    params.update(overrides)
    if SEED_PARAM in defaults:
        params[SEED_PARAM] = int(seed)
    return params
