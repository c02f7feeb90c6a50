"""Reading an ASL (EuRoC) sequence folder into a :class:`~vio_bench.core.types.Sequence`.

Layout read::

    SEQ/mav0/imu0/data.csv        #timestamp [ns], w_RS_S_xyz [rad/s], a_RS_S_xyz [m/s^2]
    SEQ/mav0/imu0/sensor.yaml     T_BS, rate_hz, noise densities and random walks
    SEQ/mav0/cam0/data.csv        #timestamp [ns], filename
    SEQ/mav0/cam0/data/*.png      8-bit grey images
    SEQ/mav0/cam0/sensor.yaml     T_BS, rate_hz, resolution, intrinsics, distortion
    SEQ/mav0/state_groundtruth_estimate0/data.csv   time, p xyz, q wxyz, v xyz, b_w xyz, b_a xyz

Convention: the library's IMU frame is ``imu0``, so ``T_I_C = inv(T_B_I) @ T_B_C``. Camera
clock and IMU clock are the same unless ``cam0/sensor.yaml`` has Kalibr's
``timeshift_cam_imu`` (seconds, ``t_imu = t_cam + shift``, so ``t_offset_ns = -shift``).
Sensor files: :mod:`~vio_bench.datasets.asl_sensors`; images:
:mod:`~vio_bench.datasets.asl_images`; ground truth: :mod:`~vio_bench.datasets.asl_groundtruth`.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

from vio_bench.core import se3
from vio_bench.core.types import VEHICLE_FORWARD_KEY, Calibration, ImuSeries, Sequence
from vio_bench.datasets.asl_groundtruth import load_groundtruth
from vio_bench.datasets.asl_images import read_camera_stream
from vio_bench.datasets.asl_sensors import (
    CameraInfo,
    ImuInfo,
    mav_dir,
    read_camera_yaml,
    read_imu_yaml,
    so3_clean,
)
from vio_bench.datasets.textio import Column, read_table, require_dir, require_file

log = logging.getLogger(__name__)

IMU_COLUMNS = (
    Column("timestamp", "int"),
    Column("w_RS_S_x"), Column("w_RS_S_y"), Column("w_RS_S_z"),
    Column("a_RS_S_x"), Column("a_RS_S_y"), Column("a_RS_S_z"),
)
IMU_HEADER = (
    "#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],"
    "a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]"
)


def read_imu_csv(path: Path) -> ImuSeries:
    """IMU samples from an ASL ``imu0/data.csv``: ns stamps, gyro [rad/s], accel [m/s^2]."""
    t = read_table(path, IMU_COLUMNS, increasing="timestamp")
    return ImuSeries(
        t["timestamp"],
        t.stack(["w_RS_S_x", "w_RS_S_y", "w_RS_S_z"]),
        t.stack(["a_RS_S_x", "a_RS_S_y", "a_RS_S_z"]),
    )


def read_euroc(
    path: str | Path,
    *,
    groundtruth: str | Path | None = None,
    camera: str = "cam0",
    imu: str = "imu0",
    require_groundtruth: bool = False,
) -> Sequence:
    """Read one EuRoC/ASL sequence.

    Args:
        path: the sequence folder (containing ``mav0/``) or its ``mav0`` folder.
        groundtruth: a ground-truth file (EuRoC csv or TUM; relative paths are looked up in
            the sequence folder first), ``None`` for the default (the first that exists of
            ``mav0/{state_groundtruth_estimate0,vicon0,mocap0,leica0}/data.csv``, then of
            ``groundtruth/*.csv|*.tum|*.txt``), or ``"none"`` for no ground truth. A
            ``sensor.yaml`` beside the file gives its frame (``T_BS``); without one the file
            is taken to hold poses of the body frame.
        camera, imu: sensor folder names under ``mav0``.
        require_groundtruth: raise when no ground truth is found (instead of a warning).

    Returns:
        Sequence with images loaded lazily (grey uint8), stamps in ns, ``groundtruth`` as
        ``T_W_I``. ``meta``: dataset, path, groundtruth (file or None), camera, imu,
        missing_frames (listed file names without an image), and, when they apply,
        groundtruth_searched, groundtruth_position_only (Leica: positions of the prism,
        identity rotations), groundtruth_lever_arm_m, rectified_from (distortion model of
        raw images undistorted on load).

    Raises:
        DataFormatError: for missing or malformed files, naming file, line and field.
    """
    mav = mav_dir(path)
    cam_dir = require_dir(mav / camera, f"camera folder '{camera}'")
    imu_dir = require_dir(mav / imu, f"IMU folder '{imu}'")
    imu_info = read_imu_yaml(require_file(imu_dir / "sensor.yaml", "IMU calibration"))
    cam_info = read_camera_yaml(require_file(cam_dir / "sensor.yaml", "camera calibration"))
    return read_asl(mav, cam_info, imu_info, dataset="euroc", groundtruth=groundtruth,
                    camera=camera, imu=imu, require_groundtruth=require_groundtruth)


def read_asl(
    mav: Path,
    cam_info: CameraInfo,
    imu_info: ImuInfo,
    *,
    dataset: str,
    groundtruth: str | Path | None = None,
    camera: str = "cam0",
    imu: str = "imu0",
    require_groundtruth: bool = False,
) -> Sequence:
    """Read the data of an ASL ``mav0`` folder given its calibration (see :func:`read_euroc`).

    Convention: ``cam_info.T_B_C`` and ``imu_info.T_B_I`` share one body frame B.
    """
    seq_dir = mav.parent
    imu_dir = require_dir(mav / imu, f"IMU folder '{imu}'")
    cam_dir = require_dir(mav / camera, f"camera folder '{camera}'")
    imu_series = read_imu_csv(require_file(imu_dir / "data.csv", "IMU samples"))
    stream, missing = read_camera_stream(cam_dir, cam_info.camera.width, cam_info.camera.height,
                                         cam_info.rectify)
    calib = Calibration(
        T_I_C=so3_clean(se3.inverse(imu_info.T_B_I) @ cam_info.T_B_C),
        camera=cam_info.camera,
        t_offset_ns=cam_info.t_offset_ns,
        imu_noise=imu_info.noise,
        imu_rate_hz=imu_info.rate_hz or imu_series.rate_hz(),
        camera_rate_hz=cam_info.rate_hz or stream.rate_hz(),
        gravity_W=imu_info.gravity_W,
    )
    gt, gt_meta, looked = load_groundtruth(seq_dir, groundtruth, imu_info.T_B_I,
                                            require_groundtruth)
    meta: dict[str, Any] = {
        "dataset": dataset,
        "path": str(seq_dir),
        **gt_meta,
        "camera": camera,
        "imu": imu,
        "missing_frames": missing,
    }
    if looked:
        meta["groundtruth_searched"] = looked
    if cam_info.rectify is not None:
        meta["rectified_from"] = cam_info.rectify.model
    meta.update(_exported_platform(seq_dir))
    return Sequence(f"{dataset}/{seq_dir.name}", imu_series, stream, calib, gt, meta)


def _exported_platform(seq_dir: Path) -> dict[str, Any]:
    """The platform declaration of a folder written by ``vio-bench data export`` (its
    sidecar keeps the source's meta; the ASL files have no field for it), else nothing.
    An unreadable sidecar is reported and ignored: the sensor data do not depend on it."""
    from vio_bench.core.errors import DataFormatError
    from vio_bench.datasets.export_meta import META_FILE, read_export_meta

    if not (seq_dir / META_FILE).is_file():
        return {}
    try:
        source_meta = read_export_meta(seq_dir).get("source_meta") or {}
    except DataFormatError as exc:
        log.warning("ignoring the export sidecar: %s", exc)
        return {}
    axis = source_meta.get(VEHICLE_FORWARD_KEY) if isinstance(source_meta, dict) else None
    return {} if axis is None else {VEHICLE_FORWARD_KEY: axis}
