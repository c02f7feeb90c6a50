"""Dataset plugin arguments: ``PATH[?key=value&...]`` after ``name:`` in ``--dataset``."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from vio_bench.core.errors import ConfigError

DATASET_OPTIONS = ("gt", "camera", "imu")


def parse_dataset_arg(
    arg: str | None,
    plugin: str = "euroc",
    options: tuple[str, ...] = DATASET_OPTIONS,
    example: str = "/data/V1_01_easy (a sequence folder with mav0/, or a folder of them), "
    "optionally ?gt=FILE&camera=cam0&imu=imu0",
) -> tuple[Path, dict[str, str]]:
    """Split ``PATH[?key=value&...]`` into the path and its options.

    Args:
        arg: the text after ``name:`` in ``--dataset name:arg``.
        plugin: plugin name for messages.
        options: accepted keys (EuRoC: ``gt`` ground-truth file relative to each sequence
            folder, absolute, or ``none``; ``camera`` and ``imu`` sensor folder names).
        example: shown when ``arg`` is missing.

    Raises:
        ConfigError: no path, a malformed or unknown option.
    """
    if not arg:
        raise ConfigError(f"the {plugin} dataset needs a path: --dataset {plugin}:{example}")
    path_text, sep, query = arg.rpartition("?")
    if not sep or "=" not in query:
        return Path(arg).expanduser(), {}
    opts: dict[str, str] = {}
    for item in query.split("&"):
        key, eq, value = item.partition("=")
        if not eq or not value:
            raise ConfigError(f"dataset option '{item}' in '{arg}' is not key=value")
        if key not in options:
            raise ConfigError(f"unknown dataset option '{key}' in '{arg}'; known: "
                              f"{', '.join(options)}")
        opts[key] = value
    return Path(path_text).expanduser(), opts


def option_number(opts: Mapping[str, str], key: str, default: Any, kind: type = float,
                  plugin: str = "dataset") -> Any:
    """Option ``key`` of ``opts`` as a ``kind`` (``float`` or ``int``), or ``default``.

    Raises:
        ConfigError: the value is not a number (a whole number for ``int``).
    """
    if key not in opts:
        return default
    try:
        return kind(opts[key])
    except ValueError:
        raise ConfigError(f"{plugin} option {key}={opts[key]!r} is not a "
                          f"{'number' if kind is float else 'whole number'}") from None
