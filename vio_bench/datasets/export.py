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
import re
from pathlib import Path
from typing import Any

import numpy as np

from vio_bench.core.errors import ConfigError
from vio_bench.core.types import Calibration, Sequence

log = logging.getLogger(__name__)

FORMATS = ("euroc", "tum")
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
    from vio_bench.core.errors import DataFormatError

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
