"""Estimator and dataset plugins: the registry objects that load them, and the Dataset Protocol.

The :class:`~vio_bench.estimator.protocol.Estimator` Protocol lives in the estimator SDK
(:mod:`vio_bench.estimator`).

Plugins register through entry points:

- group ``vio_bench.estimators``: ``name = "package.module:factory"`` where ``factory()``
  returns an object following :class:`Estimator`;
- group ``vio_bench.datasets``: ``name = "package.module:factory"`` where
  ``factory(arg: str | None)`` returns a :class:`Dataset` (``--dataset name:arg``).

Registries are objects (no module-level state is mutated); :func:`default_estimators` and
:func:`default_datasets` build one from the installed entry points.
"""

from __future__ import annotations

import inspect
import logging
from collections.abc import Callable
from dataclasses import dataclass
from importlib.metadata import entry_points
from typing import Any, Protocol, runtime_checkable

from vio_bench.core.errors import PluginError
from vio_bench.core.types import Sequence
from vio_bench.estimator.protocol import Estimator

log = logging.getLogger(__name__)

ESTIMATOR_GROUP = "vio_bench.estimators"
DATASET_GROUP = "vio_bench.datasets"

__all__ = [
    "DATASET_GROUP",
    "ESTIMATOR_GROUP",
    "Dataset",
    "DatasetRegistry",
    "Estimator",
    "EstimatorRegistry",
    "default_datasets",
    "default_estimators",
]


@runtime_checkable
class Dataset(Protocol):
    """A source of sequences, e.g. the synthetic test split or an EuRoC folder.

    Optional: ``prepare(name) -> bool``, called by the runner once per sequence before a sweep
    runs several jobs on it (the simulator renders its frames into a cache there); datasets
    without it are read by each job as usual. Optional: ``check_name(name)``, raising
    ``ConfigError`` for a name ``load`` would refuse (a sweep checks every name it is given
    before any job starts). Optional: ``fingerprint(name) -> str``, the
    version of what generates the sequence's data (the simulator's code): the results store
    reruns jobs whose rows were made on data of another fingerprint.
    """

    name: str

    def sequence_names(self) -> list[str]:
        """Names of the sequences this dataset offers by default."""
        ...

    def load(self, name: str) -> Sequence:
        """Load one sequence by name."""
        ...


_ESTIMATOR_MEMBERS = ("name", "version", "default_params", "run")
_DATASET_MEMBERS = ("name", "sequence_names", "load")


def _check_members(obj: object, members: tuple[str, ...], what: str, key: str) -> None:
    missing = [m for m in members if not hasattr(obj, m)]
    if missing:
        raise PluginError(f"{what} plugin '{key}' lacks {', '.join(missing)}")
    for m in members:
        if m in ("run", "load", "default_params", "sequence_names") and not callable(
            getattr(obj, m)
        ):
            raise PluginError(f"{what} plugin '{key}': '{m}' must be callable")


@dataclass
class _Entry:
    factory: Callable[..., Any]
    source: str


class EstimatorRegistry:
    """Named estimator factories; verifies each plugin against :class:`Estimator` on creation."""

    def __init__(self) -> None:
        self._entries: dict[str, _Entry] = {}

    def register(self, name: str, factory: Callable[[], Estimator], source: str = "") -> None:
        """Add ``factory`` under ``name``; a second registration of a name is an error."""
        if name in self._entries:
            raise PluginError(
                f"estimator '{name}' registered twice ({self._entries[name].source} and {source})"
            )
        if not callable(factory):
            raise PluginError(f"estimator '{name}': factory {factory!r} is not callable")
        self._entries[name] = _Entry(factory, source or getattr(factory, "__module__", ""))

    def names(self) -> list[str]:
        return sorted(self._entries)

    def default_names(self) -> list[str]:
        """Estimators a run uses when none are named: all but those whose factory declares
        ``run_by_default = False`` (e.g. ``external``, which needs a folder of results)."""
        entries = self._entries
        return [n for n in self.names() if getattr(entries[n].factory, "run_by_default", True)]

    def __contains__(self, name: str) -> bool:
        return name in self._entries

    def create(self, name: str) -> Estimator:
        """Instantiate estimator ``name``; raises :class:`PluginError` if unknown or malformed."""
        if name not in self._entries:
            raise PluginError(
                f"unknown estimator '{name}'; registered: {', '.join(self.names()) or 'none'}"
            )
        entry = self._entries[name]
        try:
            est = entry.factory()
        except PluginError:
            raise
        except Exception as exc:
            raise PluginError(
                f"estimator '{name}': factory {entry.source} raised {type(exc).__name__}: {exc}"
            ) from exc
        _check_members(est, _ESTIMATOR_MEMBERS, "estimator", name)
        for attr in ("name", "version"):
            if not isinstance(getattr(est, attr), str):
                raise PluginError(
                    f"estimator '{name}': '{attr}' must be a str, got {getattr(est, attr)!r}"
                )
        if est.name != name:
            raise PluginError(f"estimator registered as '{name}' calls itself '{est.name}'")
        try:
            sig = inspect.signature(est.run)
        except (TypeError, ValueError):  # not introspectable (e.g. a builtin): cannot check
            sig = None
        if sig is not None:
            try:
                sig.bind(None, None)
            except TypeError as exc:
                raise PluginError(
                    f"estimator '{name}': run{sig} cannot be called as run(seq, params): {exc}"
                ) from None
        return est

    def source(self, name: str) -> str:
        return self._entries[name].source


class DatasetRegistry:
    """Named dataset factories, addressed as ``name`` or ``name:arg`` (e.g. ``euroc:/data/V1``)."""

    def __init__(self) -> None:
        self._entries: dict[str, _Entry] = {}

    def register(
        self, name: str, factory: Callable[[str | None], Dataset], source: str = ""
    ) -> None:
        """Add ``factory`` under ``name``; a second registration of a name is an error."""
        if name in self._entries:
            raise PluginError(
                f"dataset '{name}' registered twice ({self._entries[name].source} and {source})"
            )
        if not callable(factory):
            raise PluginError(f"dataset '{name}': factory {factory!r} is not callable")
        self._entries[name] = _Entry(factory, source or getattr(factory, "__module__", ""))

    def names(self) -> list[str]:
        return sorted(self._entries)

    def open(self, spec: str) -> Dataset:
        """Open a dataset from a spec ``name[:arg]``."""
        name, _, arg = spec.partition(":")
        if name not in self._entries:
            hint = ""
            if "/" in spec or "\\" in spec:  # a folder given where a spec belongs
                hint = (f" (a dataset folder is given as NAME:PATH, e.g. euroc:{spec} or "
                        f"kitti:{spec})")
            raise PluginError(
                f"unknown dataset '{name}' in '{spec}'; registered: "
                f"{', '.join(self.names())}{hint}"
            )
        ds = self._entries[name].factory(arg or None)
        _check_members(ds, _DATASET_MEMBERS, "dataset", name)
        return ds


def _load_group(group: str, register: Callable[[str, Any, str], None]) -> None:
    for ep in entry_points(group=group):
        try:
            factory = ep.load()
        except Exception as exc:  # a broken third-party plugin must not break the others
            log.warning("skipping plugin %s from %s: %s", ep.name, ep.value, exc)
            continue
        register(ep.name, factory, ep.value)


def default_estimators() -> EstimatorRegistry:
    """A registry filled from the installed ``vio_bench.estimators`` entry points."""
    reg = EstimatorRegistry()
    _load_group(ESTIMATOR_GROUP, reg.register)
    return reg


def default_datasets() -> DatasetRegistry:
    """A registry filled from the installed ``vio_bench.datasets`` entry points."""
    reg = DatasetRegistry()
    _load_group(DATASET_GROUP, reg.register)
    return reg
