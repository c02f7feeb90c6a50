"""KITTI raw drives (OXTS packets + images) and odometry sequences as Sequences.

Convention: see :mod:`vio_bench.datasets.kitti_files` for the calibration chain; the OXTS
solution gives ``T_W_I`` in an east-north-up world (z up), and odometry poses are moved into
that world through the OXTS pose at the sequence's first frame.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from vio_bench.core import se3, so3
from vio_bench.core.errors import ConfigError, DataFormatError
from vio_bench.core.timeutil import NS_PER_S
from vio_bench.core.trajectory import Trajectory
from vio_bench.core.types import (
    VEHICLE_FORWARD_KEY,
    Calibration,
    CameraStream,
    GroundTruth,
    ImuNoise,
    ImuSeries,
    Sequence,
)
from vio_bench.datasets.asl_images import ImageLoader
from vio_bench.datasets.asl_sensors import RectifySpec
from vio_bench.datasets.kitti_files import (
    calib_entry,
    read_calib_file,
    read_kitti_poses,
    read_raw_calibration,
    read_raw_timestamps,
)
from vio_bench.datasets.textio import check_increasing_column, read_text, require_dir

log = logging.getLogger(__name__)

OXTS_FIELDS = (
    "lat", "lon", "alt", "roll", "pitch", "yaw", "vn", "ve", "vf", "vl", "vu", "ax", "ay", "az",
    "af", "al", "au", "wx", "wy", "wz", "wf", "wl", "wu", "pos_accuracy", "vel_accuracy",
    "navstat", "numsats", "posmode", "velmode", "orimode",
)
EARTH_RADIUS_M = 6378137.0
# GTSAM's KITTI example (KittiEquivBiasedImu_metadata.txt); the raw files give no noise model
KITTI_OXTS_NOISE = ImuNoise(1.75e-4, 2.91e-6, 1.0e-2, 1.67e-4)
# odometry sequence -> (date, raw drive, first raw frame, last raw frame), from the devkit
ODOMETRY_TO_RAW = {
    "00": ("2011_10_03", "2011_10_03_drive_0027", 0, 4540),
    "01": ("2011_10_03", "2011_10_03_drive_0042", 0, 1100),
    "02": ("2011_10_03", "2011_10_03_drive_0034", 0, 4660),
    "03": ("2011_09_26", "2011_09_26_drive_0067", 0, 800),
    "04": ("2011_09_30", "2011_09_30_drive_0016", 0, 270),
    "05": ("2011_09_30", "2011_09_30_drive_0018", 0, 2760),
    "06": ("2011_09_30", "2011_09_30_drive_0020", 0, 1100),
    "07": ("2011_09_30", "2011_09_30_drive_0027", 0, 1100),
    "08": ("2011_09_30", "2011_09_30_drive_0028", 1100, 5170),
    "09": ("2011_09_30", "2011_09_30_drive_0033", 0, 1590),
    "10": ("2011_09_30", "2011_09_30_drive_0034", 0, 1200),
}


def read_oxts_folder(oxts_dir: str | Path) -> tuple[np.ndarray, np.ndarray, list[int]]:
    """Raw OXTS packets: stamps, the 30 values per packet, and dropped packet indices.

    Packets whose stamp does not increase (a known quirk of the raw recordings) and packets
    without a data file are dropped with a warning.

    Returns:
        ``(t_ns (N,), values (N, 30), dropped)``; see :data:`OXTS_FIELDS`.
    """
    d = require_dir(Path(oxts_dir), "KITTI oxts folder")
    t_all = read_raw_timestamps(d / "timestamps.txt")
    data = require_dir(d / "data", "KITTI oxts data folder")
    rows: list[np.ndarray] = []
    keep: list[int] = []
    dropped: list[int] = []
    last = None
    for k, t in enumerate(t_all):
        f = data / f"{k:010d}.txt"
        if (last is not None and t <= last) or not f.is_file():
            dropped.append(k)
            continue
        text = read_text(f).split()
        try:
            v = np.array([float(x) for x in text], dtype=np.float64)
        except ValueError:
            raise DataFormatError(f, "expected 30 numbers", line=1) from None
        if v.size != len(OXTS_FIELDS):
            raise DataFormatError(f, f"{v.size} numbers, expected {len(OXTS_FIELDS)} "
                                  f"({' '.join(OXTS_FIELDS)})", line=1)
        if not np.all(np.isfinite(v[:23])):
            bad = OXTS_FIELDS[int(np.flatnonzero(~np.isfinite(v[:23]))[0])]
            raise DataFormatError(f, "expected a finite number", line=1, field=bad)
        rows.append(v)
        keep.append(k)
        last = t
    if dropped:
        log.warning("%s: dropped %d of %d OXTS packets (stamp not increasing or no file; "
                    "first index %d)", d, len(dropped), len(t_all), dropped[0])
    if len(rows) < 2:
        raise DataFormatError(d, f"{len(rows)} usable OXTS packets, expected at least 2")
    return t_all[np.asarray(keep)], np.stack(rows), dropped


def oxts_groundtruth(t_ns: np.ndarray, v: np.ndarray) -> GroundTruth:
    """``T_W_I`` of the OXTS unit from its packets ``(N, 30)``.

    Convention: position from the devkit's Mercator projection with the scale of the first
    latitude (x east, y north, z = altitude), moved so the first sample is at the origin;
    orientation ``R_W_I = Rz(yaw) Ry(pitch) Rx(roll)``; W is therefore east-north-up (z up,
    gravity -z), not the first pose. Velocity ``(ve, vn, vu)``.
    """
    f = {n: v[:, i] for i, n in enumerate(OXTS_FIELDS)}
    scale = np.cos(np.radians(f["lat"][0]))
    x = scale * EARTH_RADIUS_M * np.radians(f["lon"])
    y = scale * EARTH_RADIUS_M * np.log(np.tan(np.radians(90.0 + f["lat"]) / 2.0))
    p = np.stack([x, y, f["alt"]], axis=1)
    p -= p[0]
    z = np.zeros_like(f["roll"])
    R = (so3.exp(np.stack([z, z, f["yaw"]], 1)) @ so3.exp(np.stack([z, f["pitch"], z], 1))
         @ so3.exp(np.stack([f["roll"], z, z], 1)))
    traj = Trajectory(t_ns, p, so3.matrix_to_quat(R))
    return GroundTruth(traj, np.stack([f["ve"], f["vn"], f["vu"]], axis=1))


def _frames(cam_dir: Path, pattern: str, width: int, height: int,
            rectify: RectifySpec | None, t_ns: np.ndarray,
            stamps_file: Path) -> tuple[CameraStream, list[str]]:
    """Frames ``pattern.format(k)`` of ``cam_dir`` stamped ``t_ns[k]``; missing files skipped."""
    data = require_dir(cam_dir, "KITTI image folder")
    paths, keep, missing = [], [], []
    for k in range(t_ns.size):
        f = data / pattern.format(k)
        if f.is_file():
            paths.append(str(f))
            keep.append(k)
        else:
            missing.append(f.name)
    if missing:
        log.warning("%s: %d of %d frames have no image file (first: %s); skipped", data,
                    len(missing), t_ns.size, missing[0])
    if not keep:
        raise DataFormatError(data, f"none of the {t_ns.size} frames has an image file")
    t = t_ns[np.asarray(keep)]
    check_increasing_column(stamps_file, t, np.asarray(keep) + 1, "timestamp")
    loader = ImageLoader(tuple(paths), width, height, rectify)
    return CameraStream(t, loader, width, height), missing


def read_kitti_raw(
    drive_dir: str | Path, *, camera: str = "image_02", calib_dir: str | Path | None = None
) -> Sequence:
    """A KITTI raw drive (``…_sync`` at 10 Hz or ``…_extract`` with 100 Hz OXTS) as a Sequence.

    Args:
        drive_dir: e.g. ``2011_09_26/2011_09_26_drive_0001_sync`` with ``oxts/`` and
            ``image_0x/`` (``timestamps.txt`` + ``data/NNNNNNNNNN.png``).
        camera: ``image_00`` .. ``image_03`` (default left colour, read as grey).
        calib_dir: folder with the three calibration files (default: the drive's parent).

    Returns:
        Sequence with the OXTS accelerations/angular rates (``ax..az``, ``wx..wz``, IMU
        frame) as IMU, the rectified camera (``extract`` images are undistorted and
        rectified on load), ``T_I_C`` from :func:`read_raw_calibration`, and the OXTS
        solution as ground truth (see :func:`oxts_groundtruth`). Noise: GTSAM's KITTI values.
    """
    drive = Path(drive_dir)
    calib = read_raw_calibration(calib_dir or drive.parent, camera)
    t_imu, v, dropped = read_oxts_folder(drive / "oxts")
    idx = [OXTS_FIELDS.index(n) for n in ("wx", "wy", "wz", "ax", "ay", "az")]
    imu = ImuSeries(t_imu, v[:, idx[:3]], v[:, idx[3:]])
    cam_dir = drive / camera
    t_cam = read_raw_timestamps(cam_dir / "timestamps.txt")
    rect = calib.camera
    rectify = None
    if drive.name.endswith("_extract"):
        rectify = _extract_rectify(Path(calib_dir or drive.parent), camera)
    stream, missing = _frames(cam_dir / "data", "{:010d}.png", rect.width, rect.height,
                              rectify, t_cam, cam_dir / "timestamps.txt")
    cal = Calibration(calib.T_I_C, rect, 0, KITTI_OXTS_NOISE, imu.rate_hz(), stream.rate_hz())
    meta = {
        "dataset": "kitti", "path": str(drive), "camera": camera,
        "groundtruth": str(drive / "oxts"), "groundtruth_source": "oxts",
        "missing_frames": missing, "imu_dropped": len(dropped),
        VEHICLE_FORWARD_KEY: [1.0, 0.0, 0.0],  # the OXTS unit's x axis points forward
        **({"rectified_from": "radtan"} if rectify else {}),
    }
    return Sequence(f"kitti/{drive.name}", imu, stream, cal, oxts_groundtruth(t_imu, v), meta)


def _extract_rectify(calib_dir: Path, camera: str) -> RectifySpec:
    path = calib_dir / "calib_cam_to_cam.txt"
    cc = read_calib_file(path)
    x = camera[-2:]
    K = calib_entry(cc, f"K_{x}", 9, path)
    D = calib_entry(cc, f"D_{x}", 5, path)
    R = calib_entry(cc, f"R_rect_{x}", 9, path)
    P = calib_entry(cc, f"P_rect_{x}", 12, path).reshape(3, 4)[:, :3].reshape(-1)
    w, h = calib_entry(cc, f"S_{x}", 2, path)
    wr, hr = calib_entry(cc, f"S_rect_{x}", 2, path)
    return RectifySpec("radtan", tuple(K), tuple(D), tuple(R), tuple(P), (int(w), int(h)),
                       (int(wr), int(hr)))


def read_kitti_odometry(
    seq_dir: str | Path,
    *,
    raw: str | Path,
    camera: str = "image_2",
    poses: str | Path | None = None,
    start_frame: int | None = None,
) -> Sequence:
    """A KITTI odometry sequence with IMU and stamps from its raw ``…_sync`` drive.

    Args:
        seq_dir: ``dataset/sequences/NN`` (``image_0``/``image_2`` with ``NNNNNN.png``).
        raw: the raw ``…_sync`` drive folder, or the raw root holding ``DATE/DRIVE_sync``
            (looked up in :data:`ODOMETRY_TO_RAW`); its date folder holds the calibration.
        camera: ``image_0`` (left grey) or ``image_2`` (left colour), rectified.
        poses: poses file (default ``dataset/poses/NN.txt``, else ``seq_dir/poses.txt``).
        start_frame: raw frame of odometry frame 0 (default from :data:`ODOMETRY_TO_RAW`).

    Returns:
        Sequence whose frame k is raw frame ``start_frame + k`` (raw stamps), IMU from the
        drive's OXTS (10 Hz in ``_sync`` drives), and ground truth from the odometry poses:
        ``T_W_I(k) = T_W_I0 @ T_I_C0 @ T_C0_Ck @ T_C0_I`` with ``T_W_I0`` the OXTS pose at
        frame 0 (east-north-up, so z is up), stamped with the raw ``image_00`` stamps.
    """
    seq = Path(seq_dir)
    name = seq.name
    if camera not in ("image_0", "image_2"):
        raise ConfigError(f"odometry camera must be image_0 or image_2, got '{camera}'")
    drive, first = _odometry_raw(name, Path(raw), start_frame)
    poses_path = Path(poses) if poses else _odometry_poses(seq)
    traj_c0 = read_kitti_poses(poses_path)
    n = len(traj_c0)
    raw_cam = "image_0" + camera[-1]
    base = read_kitti_raw(drive, camera=raw_cam)
    t_frames = read_raw_timestamps(drive / raw_cam / "timestamps.txt")
    t_cam0 = read_raw_timestamps(drive / "image_00" / "timestamps.txt")
    if first + n > min(t_frames.size, t_cam0.size):
        raise DataFormatError(drive, f"{n} odometry poses from raw frame {first} need "
                              f"{first + n} raw frames, the drive has {t_frames.size}")
    t_frames, t_cam0 = t_frames[first:first + n], t_cam0[first:first + n]
    cam = base.calib.camera
    stream, missing = _frames(seq / camera, "{:06d}.png", cam.width, cam.height, None, t_frames,
                              drive / raw_cam / "timestamps.txt")
    T_I_C0 = read_raw_calibration(drive.parent, "image_00").T_I_C
    oxts = base.groundtruth.trajectory
    if not oxts.covers(t_cam0[:1])[0]:
        raise DataFormatError(drive / "oxts", "OXTS does not cover the first odometry frame")
    T_W_I0 = oxts.interpolate(t_cam0[:1]).as_matrices()[0]
    T = T_W_I0 @ T_I_C0 @ traj_c0.as_matrices() @ se3.inverse(T_I_C0)
    gt = GroundTruth(Trajectory.from_matrices(t_cam0, T))
    t0, t1 = int(t_frames[0]) - NS_PER_S, int(t_frames[-1]) + NS_PER_S
    meta = {**base.meta, "path": str(seq), "camera": camera, "groundtruth": str(poses_path),
            "groundtruth_source": "odometry poses", "raw_drive": str(drive),
            "raw_first_frame": first, "missing_frames": missing}
    return Sequence(f"kitti/odometry_{name}", base.imu.slice_time(t0, t1), stream,
                    base.calib, gt, meta)


def _odometry_raw(name: str, raw: Path, start: int | None) -> tuple[Path, int]:
    entry = ODOMETRY_TO_RAW.get(name)
    if (raw / "oxts").is_dir():
        drive = raw
    elif entry is not None:
        drive = raw / entry[0] / f"{entry[1]}_sync"
    else:
        raise ConfigError(f"odometry sequence '{name}' has no known raw drive; pass raw= the "
                          "…_sync drive folder and start_frame")
    if drive.name.endswith("_extract"):
        raise ConfigError(f"{drive}: odometry frames map to raw frames by index only in the "
                          "…_sync drives; pass the _sync drive")
    require_dir(drive / "oxts", "raw drive oxts folder")
    if start is None:
        if entry is None:
            raise ConfigError(f"odometry sequence '{name}': pass start_frame")
        start = entry[2]
    return drive, int(start)


def _odometry_poses(seq: Path) -> Path:
    candidates = [seq.parent.parent / "poses" / f"{seq.name}.txt", seq / "poses.txt"]
    for c in candidates:
        if c.is_file():
            return c
    raise DataFormatError(seq, "no poses file; looked for " + ", ".join(map(str, candidates)))
