"""The sidecar of an exported sequence (``vio_bench_meta.json``) and the names it implies.

An export (:mod:`vio_bench.datasets.export`) writes this file beside the data: source,
sequence id, perturbation (canonical spec, seed and every random draw), the nominal
calibration, counts, and where an external system's result for it goes
(:func:`external_result_relpath`, which the ``external`` estimator reads). This module is the
file format only: it reads and builds the sidecar and knows nothing of loading or writing
sequences.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import numpy as np

from vio_bench.core.errors import ConfigError, DataFormatError
from vio_bench.core.types import Calibration, Sequence

META_FILE = "vio_bench_meta.json"
META_VERSION = 1
TUM_GROUNDTRUTH = "groundtruth.tum"
TUM_IMU = "imu.csv"
TUM_CAMERA = "camera.csv"
NO_PERTURBATION = "none"

_UNSAFE = re.compile(r"[^A-Za-z0-9._=,%+-]+")


def path_safe(text: str) -> str:
    """``text`` usable as one path component: runs of characters other than letters,
    digits and ``._=,%+-`` become ``_`` (``"synthetic/euroc-like/test-0"`` ->
    ``"synthetic_euroc-like_test-0"``; ``"rot=10deg:kappa=5"`` -> ``"rot=10deg_kappa=5"``)."""
    safe = _UNSAFE.sub("_", str(text)).strip("_")
    if safe in ("", ".", ".."):
        raise ConfigError(f"'{text}' gives no usable file name")
    return safe


def perturbation_of(seq: Sequence) -> str:
    """The canonical perturbation spec recorded in ``seq.meta`` (``"none"`` when unperturbed)."""
    rec = seq.meta.get("perturbation")
    if not rec:
        return NO_PERTURBATION
    return str(rec.get("spec", NO_PERTURBATION)) or NO_PERTURBATION


def external_result_relpath(seq_id: str, perturbation: str, seed: int, ext: str = "tum") -> str:
    """Where the ``external`` estimator looks first for a job's result, relative to its dir.

    Returns:
        ``<sequence id>/<canonical perturbation>/seed-<seed>.<ext>``, each part made
        path-safe by :func:`path_safe`.
    """
    return f"{path_safe(seq_id)}/{path_safe(perturbation)}/seed-{int(seed)}.{ext}"


def calibration_dict(c: Calibration) -> dict[str, Any]:
    """The calibration as JSON-ready values (``T_I_C`` row-major 4x4, SI units, ns)."""
    cam = c.camera
    return {
        "T_I_C": np.asarray(c.T_I_C).tolist(),
        "camera": {"width": cam.width, "height": cam.height, "fx": cam.fx, "fy": cam.fy,
                   "cx": cam.cx, "cy": cam.cy, "distortion_k1_k2_p1_p2": list(cam.distortion)},
        "t_offset_ns": int(c.t_offset_ns),
        "imu_noise": {k: float(v) for k, v in vars(c.imu_noise).items()},
        "imu_rate_hz": float(c.imu_rate_hz),
        "camera_rate_hz": float(c.camera_rate_hz),
        "gravity_W": np.asarray(c.gravity_W).tolist(),
    }


def export_meta(
    seq: Sequence, *, fmt: str, source: str | None, seed: int, files: dict[str, Any]
) -> dict[str, Any]:
    """The sidecar's content (see the module docstring)."""
    import vio_bench
    from vio_bench.core.jsonutil import jsonable

    record = seq.meta.get("perturbation")
    pert = perturbation_of(seq)
    job_seed = int(record.get("seed", seed)) if record else int(seed)
    source_meta = {k: v for k, v in seq.meta.items() if k != "perturbation"}
    n_gt = 0 if seq.groundtruth is None else len(seq.groundtruth.trajectory)
    return {
        "vio_bench_export": META_VERSION,
        "vio_bench_version": vio_bench.__version__,
        "format": fmt,
        "source": source if source is not None else seq.id,
        "sequence_id": seq.id,
        "dataset": seq.meta.get("dataset"),
        "perturbation": pert,
        "seed": job_seed,
        "perturbation_record": jsonable(record) if record else None,
        "calibration": calibration_dict(seq.calib),
        "calibration_is": "nominal: what estimators are told; the sensor data carry the "
                          "perturbation",
        "groundtruth_frame": "T_W_I, IMU clock",
        "counts": {"imu": len(seq.imu), "frames": len(seq.camera), "groundtruth": n_gt},
        "files": files,
        "external_result": external_result_relpath(seq.id, pert, job_seed),
        "source_meta": jsonable(source_meta),
    }


def read_export_meta(path: str | Path) -> dict[str, Any]:
    """The sidecar of an exported folder (``path`` is the folder or the JSON file)."""
    p = Path(path)
    if p.is_dir():
        p = p / META_FILE
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise DataFormatError(p, "no export sidecar (written by vio-bench data export)") from None
    except json.JSONDecodeError as exc:
        raise DataFormatError(p, f"not JSON: {exc.msg}", line=exc.lineno) from None
    if not isinstance(doc, dict) or "vio_bench_export" not in doc:
        raise DataFormatError(p, "not a vio-bench export sidecar", field="vio_bench_export")
    return doc
