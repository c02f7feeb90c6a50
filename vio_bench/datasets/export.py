"""Exporting a (perturbed) sequence for systems outside vio-bench, with its provenance.

``export_sequence("synthetic:euroc-like/test-0", "out/", perturb="rot=5deg", seed=3)`` loads
the sequence, perturbs its sensor data exactly as a sweep job with that spec and seed would,
and writes it with the NOMINAL calibration: an external system (OpenVINS, VINS-Fusion,
ORB-SLAM3, ...) run on the folder sees exactly what vio-bench's estimators saw in that job.

Sources are named as everywhere else (``vio-bench data info``, the runner): an existing folder
is read as an EuRoC/ASL sequence; otherwise ``DATASET[:ARG]/SEQUENCE`` is a dataset spec as
given to :meth:`vio_bench.registry.DatasetRegistry.open` plus a sequence name for
``Dataset.load``, split at the last ``/`` (``synthetic:euroc-like/test-0``,
``euroc:/data/euroc/V1_01_easy``, whose one sequence needs no name).

Formats:

``euroc``
    The ASL layout of :func:`~vio_bench.datasets.asl_write.write_euroc`: ``mav0/imu0``,
    ``mav0/cam0`` (PNG images named by stamp), ``sensor.yaml`` files with the nominal
    calibration, and ground truth ``T_W_I`` in ``mav0/state_groundtruth_estimate0``.
    :func:`~vio_bench.datasets.asl_read.read_euroc` reads it back losslessly (a ground
    vehicle's forward axis, which the ASL files cannot hold, from the sidecar).
``tum``
    Trajectory and inertial data only, no images: ``groundtruth.tum`` (TUM trajectory
    ``t[s] x y z qx qy qz qw`` of ``T_W_I``, IMU clock, nine-decimal stamps), ``imu.csv``
    (the ASL IMU csv: ns stamps, gyro [rad/s], accel [m/s^2], IMU frame) and
    ``camera.csv`` (``#timestamp [ns]``: the frame stamps as recorded, camera clock). For
    trajectory tools (evo) and inertial-only methods; the calibration is in the sidecar.

Both write ``vio_bench_meta.json`` (:data:`META_FILE`) beside the data: source, sequence id,
perturbation (canonical spec, seed and every random draw), the nominal calibration, the
source's meta, and where :mod:`vio_bench.baselines.external` looks for a result of this
job (:func:`external_result_relpath`).
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

from vio_bench.core.errors import ConfigError
from vio_bench.core.types import Sequence
from vio_bench.datasets.export_meta import (
    META_FILE,
    NO_PERTURBATION,
    TUM_CAMERA,
    TUM_GROUNDTRUTH,
    TUM_IMU,
    export_meta,
    external_result_relpath,
    path_safe,
    perturbation_of,
    read_export_meta,
)

log = logging.getLogger(__name__)

FORMATS = ("euroc", "tum")

__all__ = [
    "FORMATS",
    "META_FILE",
    "NO_PERTURBATION",
    "export_sequence",
    "external_result_relpath",
    "path_safe",
    "perturbation_of",
    "read_export_meta",
    "write_export",
]


def export_sequence(
    source: str,
    out_dir: str | Path,
    *,
    fmt: str = "euroc",
    perturb: str | None = None,
    seed: int = 0,
    overwrite: bool = False,
    datasets: Any = None,
) -> Path:
    """Load, optionally perturb, and write one sequence (the ``vio-bench data export`` command).

    Args:
        source: an EuRoC/ASL folder or ``DATASET[:ARG]/SEQUENCE`` (module docstring).
        out_dir: the folder to create (for ``euroc`` it receives ``mav0/``).
        fmt: ``"euroc"`` or ``"tum"`` (module docstring).
        perturb: perturbation spec (``"rot=5deg,dt=5ms"``) applied with
            :func:`vio_bench.perturb.apply`; ``None`` or ``"none"`` exports the data as is.
        seed: the job seed that fixes the perturbation's random draws.
        overwrite: allow writing into an existing non-empty folder.
        datasets: a ``DatasetRegistry`` (default: the installed dataset plugins).

    Returns:
        ``out_dir`` as a Path.

    Raises:
        ConfigError: unknown format, source or dataset; a non-empty ``out_dir``.
        PerturbSpecError: a malformed ``perturb``.
        DataFormatError: a source folder that cannot be read.
    """
    if fmt not in FORMATS:
        raise ConfigError(f"unknown export format '{fmt}'; expected one of: {', '.join(FORMATS)}")
    from vio_bench.datasets.resolve import load_sequence

    if perturb is not None:
        from vio_bench import perturb as pt

        pt.parse(perturb)  # a bad spec fails before a long load
    seq = load_sequence(source, datasets)
    if perturb is not None and perturb.strip().lower() not in ("", NO_PERTURBATION):
        from vio_bench import perturb as pt

        seq = pt.apply(seq, perturb, seed=int(seed))
    return write_export(seq, out_dir, fmt=fmt, source=source, seed=seed, overwrite=overwrite)


def write_export(
    seq: Sequence,
    out_dir: str | Path,
    *,
    fmt: str = "euroc",
    source: str | None = None,
    seed: int = 0,
    overwrite: bool = False,
) -> Path:
    """Write an already loaded (and perhaps perturbed) sequence plus its sidecar.

    Args:
        seq: the sequence; ``seq.calib`` is written as is (nominal after ``perturb.apply``)
            and ``seq.meta["perturbation"]`` goes into the sidecar.
        out_dir, fmt, overwrite: as :func:`export_sequence`.
        source: how the sequence was named (recorded only; default ``seq.id``).
        seed: the job seed (recorded; a perturbation records its own).

    Returns:
        ``out_dir`` as a Path.
    """
    if fmt not in FORMATS:
        raise ConfigError(f"unknown export format '{fmt}'; expected one of: {', '.join(FORMATS)}")
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"export target {out} exists and is not a folder")
    if out.is_dir() and any(out.iterdir()) and not overwrite:
        raise ConfigError(f"{out} already exists and is not empty; pass overwrite=True")
    out.mkdir(parents=True, exist_ok=True)
    if fmt == "euroc":
        from vio_bench.datasets.asl_write import write_euroc

        write_euroc(seq, out, overwrite=True)
        files = {"layout": "ASL (EuRoC) mav0/", "groundtruth": (
            "mav0/state_groundtruth_estimate0/data.csv" if seq.groundtruth is not None
            else None)}
    else:
        files = _write_tum_export(seq, out)
    meta = export_meta(seq, fmt=fmt, source=source, seed=seed, files=files)
    (out / META_FILE).write_text(json.dumps(meta, indent=2, sort_keys=True) + "\n",
                                 encoding="utf-8")
    log.info("exported %s (%s, perturbation %s) to %s", seq.id, fmt, meta["perturbation"], out)
    return out


def _write_tum_export(seq: Sequence, out: Path) -> dict[str, Any]:
    from vio_bench.datasets.asl_read import IMU_HEADER
    from vio_bench.datasets.textio import format_float
    from vio_bench.datasets.tum import write_tum

    r = format_float
    rows = [IMU_HEADER] + [
        f"{int(t)},{r(g[0])},{r(g[1])},{r(g[2])},{r(a[0])},{r(a[1])},{r(a[2])}"
        for t, g, a in zip(seq.imu.t_ns, seq.imu.gyro, seq.imu.accel, strict=True)
    ]
    (out / TUM_IMU).write_text("\n".join(rows) + "\n", encoding="utf-8")
    cam = ["#timestamp [ns]"] + [str(int(t)) for t in seq.camera.t_ns]
    (out / TUM_CAMERA).write_text("\n".join(cam) + "\n", encoding="utf-8")
    files: dict[str, Any] = {"imu": TUM_IMU, "camera_stamps": TUM_CAMERA, "groundtruth": None}
    if seq.groundtruth is not None:
        write_tum(out / TUM_GROUNDTRUTH, seq.groundtruth.trajectory)
        files["groundtruth"] = TUM_GROUNDTRUTH
    return files


