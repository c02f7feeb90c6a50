"""Naming one sequence on the command line: an EuRoC folder or ``DATASET[:ARG]/SEQUENCE``."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from vio_bench.core.errors import ConfigError, VioBenchError


def load_sequence(target: str, datasets: Any = None) -> Any:
    """Load the sequence that ``target`` names.

    Args:
        target: an existing folder (read as an EuRoC/ASL sequence), or a dataset spec and a
            sequence name joined by the last ``/`` (``synthetic:euroc-like/test-0``); a bare
            dataset spec is accepted when the dataset offers exactly one sequence.
        datasets: a ``DatasetRegistry`` (default: the installed plugins).

    Returns:
        The :class:`~vio_bench.core.types.Sequence`.

    Raises:
        ConfigError: unknown dataset or sequence (the message lists what there is).
        DataFormatError: a folder that is not a readable EuRoC sequence.
    """
    path = Path(target)
    if path.is_dir():
        from vio_bench.datasets.euroc import read_euroc

        return read_euroc(path)
    from vio_bench import registry

    reg = datasets or registry.default_datasets()
    name = target.partition(":")[0].partition("/")[0]
    if name not in reg.names():
        raise ConfigError(
            f"'{target}' is neither a folder nor a dataset spec; datasets: "
            f"{', '.join(reg.names()) or 'none'}"
        )
    spec, slash, seq = target.rpartition("/")
    first: Exception | None = None
    if slash and spec and ":" not in seq:
        try:
            return reg.open(spec).load(seq)
        except (VioBenchError, KeyError, OSError) as exc:
            first = exc  # maybe the whole target is a one-sequence dataset spec
    try:
        ds = reg.open(target)
        names = list(ds.sequence_names())
    except (VioBenchError, OSError) as exc:
        if first is not None and str(first) != str(exc):  # both readings failed: say both
            raise ConfigError(
                f"'{target}': as dataset '{spec}' and sequence '{seq}': {first}; as a "
                f"one-sequence dataset: {exc}") from None
        raise _config_error(first or exc, target) from None
    if len(names) == 1:
        return ds.load(names[0])
    if first is not None:
        raise _config_error(first, target) from None
    raise ConfigError(
        f"'{target}' names a dataset, not a sequence; add /SEQUENCE, one of: {', '.join(names)}"
    )


def _config_error(exc: Exception, target: str) -> Exception:
    if isinstance(exc, VioBenchError):
        return exc
    return ConfigError(f"'{target}': {exc}")
