"""The ``kitti`` dataset plugin, and the KITTI API in one place.

KITTI files (poses, times, calibration, IMU log) are read in
:mod:`~vio_bench.datasets.kitti_files` (which states the calibration conventions), raw drives
and odometry sequences in :mod:`~vio_bench.datasets.kitti_raw`; both are re-exported here.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

from vio_bench.core.errors import ConfigError
from vio_bench.core.types import Sequence
from vio_bench.datasets.dataset_args import parse_dataset_arg
from vio_bench.datasets.kitti_files import (
    IMU_COLUMNS,
    IMU_META_KEYS,
    ODOMETRY_RATE_HZ,
    POSE_COLUMNS,
    TIME_COLUMNS,
    KittiImuMetadata,
    KittiRawCalibration,
    calib_entry,
    kitti_poses_z_up,
    read_calib_file,
    read_kitti_imu,
    read_kitti_imu_metadata,
    read_kitti_poses,
    read_kitti_times,
    read_raw_calibration,
    read_raw_timestamps,
    write_kitti_poses,
)
from vio_bench.datasets.kitti_raw import (
    EARTH_RADIUS_M,
    KITTI_OXTS_NOISE,
    ODOMETRY_TO_RAW,
    OXTS_FIELDS,
    oxts_groundtruth,
    read_kitti_odometry,
    read_kitti_raw,
    read_oxts_folder,
)

__all__ = [
    "EARTH_RADIUS_M", "IMU_COLUMNS", "IMU_META_KEYS", "KITTI_OPTIONS", "KITTI_OXTS_NOISE",
    "ODOMETRY_RATE_HZ", "ODOMETRY_TO_RAW", "OXTS_FIELDS", "POSE_COLUMNS", "TIME_COLUMNS",
    "KittiDataset", "KittiImuMetadata", "KittiRawCalibration", "calib_entry",
    "open_kitti_dataset", "oxts_groundtruth", "parse_dataset_arg", "read_calib_file",
    "kitti_poses_z_up", "read_kitti_imu", "read_kitti_imu_metadata", "read_kitti_odometry",
    "read_kitti_poses",
    "read_kitti_raw", "read_kitti_times", "read_oxts_folder", "read_raw_calibration",
    "read_raw_timestamps", "write_kitti_poses",
]

# ---------------------------------------------------------------------------------------------
# dataset plugin

KITTI_OPTIONS = ("camera", "raw", "poses", "start")


@dataclass(frozen=True)
class KittiDataset:
    """KITTI raw drives or odometry sequences (the ``kitti`` dataset plugin).

    Attributes:
        sequences: name -> folder (raw drive or odometry sequence).
        kind: ``"raw"`` or ``"odometry"``.
        options: ``camera``, ``raw``, ``poses``, ``start`` as given.
        name: the plugin name.
    """

    sequences: Mapping[str, Path]
    kind: str
    options: Mapping[str, str] = field(default_factory=dict)
    name: str = "kitti"

    def sequence_names(self) -> list[str]:
        return list(self.sequences)

    def check_name(self, name: str) -> None:
        """Raise ``ConfigError`` unless ``name`` is one of this dataset's sequences."""
        if name not in self.sequences:
            raise ConfigError(f"unknown kitti sequence '{name}'; available: "
                              f"{', '.join(self.sequences)}")

    def load(self, name: str) -> Sequence:
        self.check_name(name)
        o = self.options
        if self.kind == "raw":
            return read_kitti_raw(self.sequences[name], camera=o.get("camera", "image_02"))
        if "raw" not in o:
            raise ConfigError("KITTI odometry sequences need their raw drives for IMU data: "
                              "add ?raw=RAW_ROOT_OR_DRIVE")
        start = int(o["start"]) if "start" in o else None
        return read_kitti_odometry(self.sequences[name], raw=o["raw"],
                                   camera=o.get("camera", "image_2"), poses=o.get("poses"),
                                   start_frame=start)


def open_kitti_dataset(arg: str | None) -> KittiDataset:
    """The ``kitti`` plugin: ``--dataset kitti:PATH[?camera=..&raw=..&poses=..&start=..]``.

    ``PATH`` is a raw drive (has ``oxts/``), a raw date folder (its ``*_sync``/``*_extract``
    drives), an odometry sequence (has ``times.txt``) or a ``sequences`` folder of them.
    Odometry needs ``raw=`` (the raw root or the ``_sync`` drive).
    """
    root, opts = parse_dataset_arg(
        arg, "kitti", KITTI_OPTIONS,
        "/data/kitti/2011_09_26/2011_09_26_drive_0001_sync (a raw drive or date folder, or an "
        "odometry sequence with ?raw=RAW_ROOT)")
    if "start" in opts and not opts["start"].isdigit():
        raise ConfigError(f"start must be a frame number, got '{opts['start']}'")
    if not root.is_dir():
        raise ConfigError(f"dataset path {root} is not a folder")
    if (root / "oxts").is_dir():
        return KittiDataset({root.name: root}, "raw", opts)
    if (root / "times.txt").is_file():
        return KittiDataset({root.name: root}, "odometry", opts)
    drives = {p.name: p for p in sorted(root.iterdir()) if (p / "oxts").is_dir()}
    if drives:
        return KittiDataset(drives, "raw", opts)
    seqs = {p.name: p for p in sorted(root.iterdir()) if (p / "times.txt").is_file()}
    if seqs:
        return KittiDataset(seqs, "odometry", opts)
    raise ConfigError(f"no KITTI data in {root}: looked for {root}/oxts/, {root}/times.txt, "
                      f"{root}/*/oxts/ and {root}/*/times.txt")
