"""The one ``KEY=VALUE`` grammar: estimator parameters (``run --param``), training and model
options (``train --option``, ``--model``) and recipe files all convert values with it.

A value takes the type of the key's default:

| default | accepted text |
|---|---|
| ``bool`` | ``true/false``, ``yes/no``, ``on/off``, ``1/0`` (any case) |
| ``int`` | an integer (``1e3`` only if it is integral) |
| ``float`` | any finite number |
| ``str`` | the text as it is |
| ``list``/``tuple`` | a JSON list or comma-separated items, each of the first item's type |
| ``dict`` | a JSON object |
| ``None`` | JSON (``null``, numbers, lists, ...), otherwise the text |

Values that are not text (from Python or a recipe file) must already have the default's type;
an ``int`` is accepted for a ``float`` default, a ``bool`` never for a number, a tuple for a
list; a typed float may be infinite (a bound that is off), never NaN.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from typing import Any

from vio_bench.core.errors import ConfigError

TRUE_WORDS = frozenset({"true", "yes", "on", "1"})
FALSE_WORDS = frozenset({"false", "no", "off", "0"})


def split_key_value(item: str, flag: str = "--param") -> tuple[str, str]:
    """``"key=value"`` -> ``("key", "value")``; the key ends at the first ``=``.

    Raises:
        ConfigError: no ``=`` or an empty key, naming ``flag`` and the item.
    """
    key, sep, value = item.partition("=")
    if not sep or not key.strip():
        raise ConfigError(f"{flag} '{item}': expected KEY=VALUE")
    return key.strip(), value


def coerce_value(value: Any, default: Any, key: str = "value") -> Any:
    """``value`` converted to the type of ``default``.

    Args:
        value: text (parsed by the grammar above) or an already typed value.
        default: the key's default, whose type decides.
        key: the key's name, for messages.

    Raises:
        ConfigError: naming ``key``, the value and the expected type.
    """
    if isinstance(value, str):
        return _from_text(value, default, key)
    return _check_typed(value, default, key)


def coerce_values(values: Mapping[str, Any], defaults: Mapping[str, Any], where: str,
                  what: str = "parameter") -> dict[str, Any]:
    """Each of ``values`` converted to the type of its key's default (:func:`coerce_value`).

    Args:
        values: key -> text or typed value.
        defaults: every known key and its default.
        where: who owns the keys or where the values came from, for messages (an estimator's
            name, ``"--option"``).
        what: the kind of key, for messages (``"training option"``).

    Returns:
        The converted values, only the keys given.

    Raises:
        ConfigError: an unknown key (the message lists the known ones) or a value that does
            not convert, each prefixed with ``where``.
    """
    out: dict[str, Any] = {}
    for key, value in values.items():
        if key not in defaults:
            raise ConfigError(f"{where}: unknown {what} '{key}' "
                              f"(known: {', '.join(sorted(defaults))})")
        try:
            out[key] = coerce_value(value, defaults[key], key)
        except ConfigError as exc:
            raise ConfigError(f"{where}: {exc}") from None
    return out


def _from_text(text: str, default: Any, key: str) -> Any:
    def bad(expected: str) -> ConfigError:
        return ConfigError(f"parameter '{key}': cannot read '{text}' as {expected}")

    s = text.strip()
    if isinstance(default, bool):
        low = s.lower()
        if low in TRUE_WORDS:
            return True
        if low in FALSE_WORDS:
            return False
        raise bad("a boolean (true/false)")
    if isinstance(default, int):
        try:
            return int(s)
        except ValueError:
            try:
                f = float(s)
            except ValueError:
                raise bad("an integer") from None
            if not f.is_integer():
                raise bad("an integer") from None
            return int(f)
    if isinstance(default, float):
        try:
            f = float(s)
        except ValueError:
            raise bad("a number") from None
        if not math.isfinite(f):
            raise bad("a finite number")
        return f
    if isinstance(default, str):
        return text
    if isinstance(default, list | tuple):
        if s.startswith("["):
            try:
                items = json.loads(s)
            except json.JSONDecodeError as exc:
                raise bad(f"a JSON list ({exc.msg})") from None
            if default:  # JSON items of the wrong type go through the text path
                items = [v if type(v) is type(default[0])
                         else _from_text(json.dumps(v), default[0], key) for v in items]
            return list(items)
        parts = [p.strip() for p in s.split(",") if p.strip()]
        if default:
            return [_from_text(p, default[0], key) for p in parts]
        return parts
    if isinstance(default, dict):
        try:
            value = json.loads(s)
        except json.JSONDecodeError as exc:
            raise bad(f"a JSON object ({exc.msg})") from None
        if not isinstance(value, dict):
            raise bad("a JSON object")
        return value
    if default is None:
        try:
            return json.loads(s)
        except json.JSONDecodeError:
            return text
    raise ConfigError(
        f"parameter '{key}': default of type {type(default).__name__} cannot be set from text"
    )


def _check_typed(value: Any, default: Any, key: str) -> Any:
    if default is None:
        return value
    ok: Any = None
    if isinstance(default, bool):
        ok = value if isinstance(value, bool) else None
    elif isinstance(value, bool):
        ok = None  # a bool is not a number here
    elif isinstance(default, int):
        if isinstance(value, int):
            ok = value
        elif isinstance(value, float) and value.is_integer():
            ok = int(value)
    elif isinstance(default, float):
        if isinstance(value, int | float) and not math.isnan(value):
            ok = float(value)
    elif isinstance(default, list | tuple):
        ok = list(value) if isinstance(value, list | tuple) else None
    elif isinstance(value, type(default)):
        ok = value
    if ok is None:
        raise ConfigError(
            f"parameter '{key}': {value!r} is not a valid {type(default).__name__}"
        )
    return ok
