"""The per-pose covariance file stored next to a job's trajectory file.

``trajectories/<job_id>.tum`` holds the poses; ``trajectories/<job_id>.cov.npz`` (compressed
numpy) holds their covariances when the estimate has them: ``t_ns`` ``(N,)`` int64, the
trajectory's stamps, and ``pose_covariance`` ``(N, 6, 6)`` float64 in the convention of
:mod:`vio_bench.core.covariance`. Re-evaluation reads it to compute the NEES again.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from vio_bench.core.errors import DataFormatError

SUFFIX = ".cov.npz"


def covariance_path(trajectory_path: str | Path) -> Path:
    """The covariance file belonging to a trajectory file (``X.tum`` -> ``X.cov.npz``)."""
    p = Path(trajectory_path)
    return p.with_name(p.stem + SUFFIX)


def write_pose_covariance(path: str | Path, t_ns: np.ndarray, cov: np.ndarray) -> None:
    """Write ``(N,)`` stamps and ``(N, 6, 6)`` covariances (atomically: a temp file, then a
    rename)."""
    p = Path(path)
    tmp = p.with_name(p.name + ".tmp.npz")
    np.savez_compressed(tmp, t_ns=np.asarray(t_ns, dtype=np.int64),
                        pose_covariance=np.asarray(cov, dtype=np.float64))
    tmp.replace(p)


def read_pose_covariance(path: str | Path, t_ns: np.ndarray | None = None) -> np.ndarray:
    """The ``(N, 6, 6)`` covariances of a file written by :func:`write_pose_covariance`.

    Args:
        path: the file.
        t_ns: the trajectory's stamps, to check the file belongs to it; ``None``: no check.

    Raises:
        DataFormatError: a file that is not such a file, or whose stamps differ.
    """
    p = Path(path)
    try:
        with np.load(p, allow_pickle=False) as data:
            stamps = np.asarray(data["t_ns"], dtype=np.int64)
            cov = np.asarray(data["pose_covariance"], dtype=np.float64)
    except (OSError, KeyError, ValueError) as exc:
        raise DataFormatError(p, f"not a pose covariance file ({exc})") from None
    if cov.shape != (stamps.shape[0], 6, 6):
        raise DataFormatError(p, f"pose_covariance is {cov.shape}, expected "
                                 f"({stamps.shape[0]}, 6, 6)")
    if t_ns is not None and not np.array_equal(stamps, np.asarray(t_ns, dtype=np.int64)):
        raise DataFormatError(p, f"its {stamps.shape[0]} stamps are not the trajectory's "
                                 f"{len(t_ns)}")
    return cov
