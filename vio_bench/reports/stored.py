"""Stored runs as the report reads them: rows, trajectories, ground truth, KITTI helpers.

Shared by the figures (:mod:`vio_bench.reports.figures`) and the tables that need the stored
trajectories (:mod:`vio_bench.reports.tables.kitti`).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from vio_bench.core.errors import VioBenchError
from vio_bench.core.trajectory import Trajectory
from vio_bench.reports.missing import MissingData

log = logging.getLogger(__name__)

GroundTruthFn = Callable[[str, str], Trajectory]
Rows = Sequence[Mapping[str, Any]]


class GroundTruthLoader:
    """Ground-truth trajectories ``T_W_I`` of the store's sequences, loaded once each.

    Args:
        datasets: a ``DatasetRegistry`` (default: the installed plugins).
    """

    def __init__(self, datasets: Any = None) -> None:
        self.datasets = datasets
        self._cache: dict[tuple[str, str], Trajectory] = {}

    def __call__(self, dataset: str, sequence: str) -> Trajectory:
        key = (dataset, sequence)
        if key not in self._cache:
            from vio_bench.datasets.resolve import load_sequence

            seq = load_sequence(f"{dataset}/{sequence}", self.datasets)
            self._cache[key] = seq.groundtruth.trajectory
        return self._cache[key]


def store_rows(store: Any, rows: Rows | None) -> tuple[Path, list[Mapping[str, Any]]]:
    """The results folder and the rows to use (``rows`` or all of the store's)."""
    from vio_bench.runner.store import ResultsStore

    st = store if isinstance(store, ResultsStore) else ResultsStore(store, create=False)
    return st.folder, list(st.rows() if rows is None else rows)


def read_estimate(folder: Path, row: Mapping[str, Any]) -> Trajectory | None:
    """The row's stored TUM trajectory, or ``None`` when it has none or it cannot be read."""
    from vio_bench.datasets.tum import read_tum

    rel = row.get("trajectory_path")
    if not rel:
        return None
    try:
        return read_tum(folder / rel)
    except (VioBenchError, OSError) as exc:
        log.warning("cannot read trajectory of job %s: %s", row.get("job_id"), exc)
        return None




def is_kitti_like(row: Mapping[str, Any]) -> bool:
    """A run on a KITTI dataset or the simulator's ``kitti-like`` preset."""
    return "kitti" in str(row.get("dataset", "")).lower() or "kitti" in str(
        row.get("sequence", "")).lower()


def segment_lengths(path_length_m: float) -> tuple[float, ...]:
    """KITTI segment lengths for a path of this length, metres.

    The devkit's 100, 200, …, 800 m when the path is at least 1000 m long; otherwise eight
    multiples ``u, 2u, …, 8u`` of the largest step ``u`` from 1, 2, 2.5, 5 × 10^k with
    ``8u <= 0.8 · path_length_m``, so the longest segment fits in the path with room for
    several starts.

    Raises:
        MissingData: a path too short (< 1 cm) for any segment.
    """
    if path_length_m >= 1000.0:
        return tuple(100.0 * k for k in range(1, 9))
    limit = 0.8 * path_length_m / 8.0
    if not limit >= 1e-3:
        raise MissingData(f"path of {path_length_m:.3g} m is too short for segment errors")
    exp = math.floor(math.log10(limit))
    unit = max(m * 10.0**exp for m in (1.0, 2.0, 2.5, 5.0) if m * 10.0**exp <= limit * 1.000001)
    return tuple(round(unit * k, 9) for k in range(1, 9))
