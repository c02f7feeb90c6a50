"""Trajectory files of any supported format, recognised by content, and their evaluation.

Formats: TUM (``t x y z qx qy qz qw``, whitespace), EuRoC ground-truth csv (``t_ns, p[, q_wxyz,
...]``, commas) and KITTI odometry poses (12 numbers per line, no stamps: stamped at 10 Hz
from zero unless a times file is given). This backs ``vio-bench eval``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from vio_bench.core.errors import DataFormatError

FORMATS = ("tum", "euroc", "kitti")


def detect_format(path: str | Path) -> str:
    """``"tum"``, ``"euroc"`` or ``"kitti"`` from the first data line of the file.

    Raises:
        DataFormatError: when the file is missing or matches none of them.
    """
    p = Path(path)
    if not p.is_file():
        raise DataFormatError(p, "no such trajectory file")
    with open(p, encoding="utf-8", errors="replace") as f:
        for line_no, raw in enumerate(f, start=1):
            s = raw.strip()
            if not s or s.startswith("#") or s.startswith("%"):
                continue
            if "," in s:
                if not _numeric([x for x in s.split(",") if x.strip()]):
                    continue  # a header line without '#'
                return "euroc"  # the reader checks the column count (4, 8, 11, 14, 17)
            fields = s.split()
            if not _numeric(fields):
                continue
            if len(fields) == 8:
                return "tum"
            if len(fields) == 12:
                return "kitti"
            raise DataFormatError(
                p, f"{len(fields)} fields; expected 8 (TUM), 12 (KITTI poses) or a "
                "comma-separated EuRoC csv", line=line_no)
    raise DataFormatError(p, "no data line; expected a TUM, EuRoC csv or KITTI poses file")


def _numeric(fields: list[str]) -> bool:
    try:
        for x in fields:
            float(x)
    except ValueError:
        return False
    return True


def load_trajectory(path: str | Path, fmt: str | None = None) -> Any:
    """Read a trajectory file.

    Args:
        path: the file.
        fmt: ``"tum"``, ``"euroc"``, ``"kitti"`` or ``None`` to detect it.

    Returns:
        The file's poses as a :class:`~vio_bench.core.trajectory.Trajectory` (the frame the
        file describes; EuRoC files give the pose of their own sensor frame; KITTI poses are
        re-expressed in a z-up world, see ``kitti_poses_z_up``).
    """
    kind = fmt or detect_format(path)
    if kind == "tum":
        from vio_bench.datasets.tum import read_tum

        return read_tum(path)
    if kind == "euroc":
        from vio_bench.datasets.euroc import read_groundtruth_file

        return read_groundtruth_file(path).trajectory
    if kind == "kitti":
        from vio_bench.datasets.kitti import kitti_poses_z_up, read_kitti_poses

        # camera frame, y down: re-expressed z-up so that posyaw turns about the vertical
        return kitti_poses_z_up(read_kitti_poses(path))
    raise DataFormatError(path, f"unknown trajectory format '{kind}'; known: {', '.join(FORMATS)}")


def evaluate_files(reference: str | Path, estimate: str | Path,
                   alignment: str = "posyaw", *, rpe_delta: float | None = None,
                   rpe_delta_unit: str = "frames") -> dict[str, Any]:
    """Metrics of an estimate file against a reference file (formats detected).

    Args:
        reference: ground-truth trajectory file.
        estimate: estimated trajectory file.
        alignment: ``posyaw``, ``se3``, ``sim3`` or ``none``.
        rpe_delta: also the evo-style RPE over consecutive pairs this far apart
            (:func:`~vio_bench.metrics.rpe.rpe_delta`); ``None``: not computed.
        rpe_delta_unit: ``"frames"`` or ``"meters"`` (of the aligned estimate's path, as evo).

    Returns:
        ``{"reference": {...}, "estimate": {...}, "alignment": .., "metrics": {...}}`` with the
        files' formats and pose counts, the estimate's covariance file (``X.cov.npz`` beside
        ``X.tum``, :mod:`~vio_bench.runner.posecov`, read when present, for the NEES) or
        ``None``, and the ``metrics.evaluate`` row; with ``rpe_delta``
        also ``"rpe_delta": {"delta", "unit", "pairs", "trans_m": {..}, "rot_deg": {..}}``,
        the statistics (``rmse``, ``mean``, ``median``, ``std``, ``min``, ``max``) of the
        translation (m) and rotation (deg) errors. The pairs are taken on the estimate
        matched with the reference as ``evaluate`` matches them, after the same alignment.

    Raises:
        MetricError: as ``metrics.evaluate``; or ``rpe_delta`` gives no pair.
    """
    from vio_bench.metrics import evaluate
    from vio_bench.runner.posecov import covariance_path, read_pose_covariance

    ref_fmt, est_fmt = detect_format(reference), detect_format(estimate)
    ref = load_trajectory(reference, ref_fmt)
    est = load_trajectory(estimate, est_fmt)
    cov_file = covariance_path(estimate)
    cov = read_pose_covariance(cov_file, est.t_ns) if cov_file.is_file() else None
    metrics = evaluate(est, ref, alignment=alignment, pose_covariance=cov)
    out: dict[str, Any] = {
        "reference": {"path": str(reference), "format": ref_fmt, "poses": len(ref)},
        "estimate": {"path": str(estimate), "format": est_fmt, "poses": len(est),
                     "pose_covariance": str(cov_file) if cov is not None else None},
        "alignment": alignment,
        "metrics": metrics,
    }
    if rpe_delta is not None:
        out["rpe_delta"] = _rpe_delta_summary(est, ref, alignment, rpe_delta, rpe_delta_unit)
    return out


def _rpe_delta_summary(est: Any, ref: Any, alignment: str, delta: float,
                       unit: str) -> dict[str, Any]:
    """The evo-style RPE of ``est`` against ``ref`` as plain numbers (see ``evaluate_files``)."""
    from dataclasses import asdict

    from vio_bench.metrics import DeltaUnit, associate, rpe_delta

    u = DeltaUnit.parse(unit)
    if u is DeltaUnit.FRAMES and float(delta).is_integer():
        delta = int(delta)
    else:
        delta = float(delta)
    pair = associate(est, ref)  # the association evaluate() uses by default
    res = rpe_delta(pair.estimate, pair.reference, delta, u, alignment=alignment)
    stats = {k: asdict(s) for k, s in (("trans_m", res.trans), ("rot_deg", res.rot))}
    for s in stats.values():
        del s["n"]
    return {
        "delta": delta,
        "unit": u.value,
        "pairs": int(res.pairs.shape[0]),
        **stats,
    }
