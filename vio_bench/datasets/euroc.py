"""The ``euroc`` and ``tumvi`` dataset plugins, and the ASL (``mav0/...``) API in one place.

The ASL layout is read and written by topic-sized modules, re-exported here so that
``vio_bench.datasets.euroc`` offers all of it:

- :mod:`~vio_bench.datasets.asl_read`: :func:`read_euroc`, :func:`read_asl`, the IMU csv;
- :mod:`~vio_bench.datasets.asl_sensors`: ``sensor.yaml`` files (extrinsics, camera, IMU);
- :mod:`~vio_bench.datasets.asl_images`: frame lists and lazily loaded images;
- :mod:`~vio_bench.datasets.asl_groundtruth`: ground-truth files and their move to the IMU;
- :mod:`~vio_bench.datasets.asl_write`: :func:`write_euroc`;
- :mod:`~vio_bench.datasets.tumvi`: TUM-VI's ASL export with Kalibr calibration files.

Convention: every ``T_BS`` maps sensor S into the body frame B; the library's IMU frame is
``imu0``, so ``T_I_C = inv(T_B_I) @ T_B_C`` and ground truth becomes ``T_W_I``. EuRoC
quaternions are w-first.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from vio_bench.core.errors import ConfigError
from vio_bench.core.types import Sequence
from vio_bench.datasets.asl_groundtruth import (
    GT_COLUMNS,
    GT_FALLBACK_GLOBS,
    GT_HEADER,
    GT_SENSORS,
    NO_GROUNDTRUTH,
    angular_rate,
    find_groundtruth,
    groundtruth_to_imu,
    load_groundtruth,
    read_groundtruth_file,
    read_groundtruth_table,
)
from vio_bench.datasets.asl_images import (
    CAMERA_COLUMNS,
    CAMERA_HEADER,
    ImageLoader,
    read_camera_csv,
    read_camera_stream,
)
from vio_bench.datasets.asl_read import IMU_COLUMNS, IMU_HEADER, read_asl, read_euroc, read_imu_csv
from vio_bench.datasets.asl_sensors import (
    EQUIDISTANT_NAMES,
    RADTAN_NAMES,
    CameraInfo,
    ImuInfo,
    RectifySpec,
    camera_from_doc,
    check_rigid,
    mav_dir,
    read_camera_yaml,
    read_imu_yaml,
    read_sensor_T_BS,
    so3_clean,
)
from vio_bench.datasets.asl_write import write_euroc
from vio_bench.datasets.dataset_args import DATASET_OPTIONS, parse_dataset_arg
from vio_bench.datasets.tumvi import read_kalibr_camchain, read_kalibr_imu, read_tumvi

__all__ = [
    "CAMERA_COLUMNS", "CAMERA_HEADER", "DATASET_OPTIONS", "EQUIDISTANT_NAMES", "GT_COLUMNS",
    "GT_FALLBACK_GLOBS", "GT_HEADER", "GT_SENSORS", "IMU_COLUMNS", "IMU_HEADER",
    "NO_GROUNDTRUTH", "RADTAN_NAMES", "CameraInfo", "EurocDataset", "ImageLoader", "ImuInfo",
    "RectifySpec", "angular_rate", "camera_from_doc", "check_rigid", "find_groundtruth",
    "find_sequences", "groundtruth_to_imu", "load_groundtruth", "mav_dir", "open_dataset",
    "open_tumvi_dataset", "parse_dataset_arg", "read_asl", "read_camera_csv",
    "read_camera_stream", "read_camera_yaml", "read_euroc", "read_groundtruth_file",
    "read_groundtruth_table", "read_imu_csv", "read_imu_yaml", "read_kalibr_camchain",
    "read_kalibr_imu", "read_sensor_T_BS", "read_tumvi", "so3_clean", "write_euroc",
]


def find_sequences(root: Path) -> dict[str, Path]:
    """Sequence folders (containing ``mav0/``) at ``root`` or one level below, by name."""
    if not root.is_dir():
        raise ConfigError(f"dataset path {root} is not a folder")
    if (root / "mav0").is_dir():
        return {root.name: root}
    if root.name == "mav0":
        return {root.parent.name: root.parent}
    found = {p.name: p for p in sorted(root.iterdir()) if (p / "mav0").is_dir()}
    if not found:
        raise ConfigError(f"no ASL sequence in {root}: looked for {root}/mav0/ and "
                          f"{root}/*/mav0/")
    return found


@dataclass(frozen=True)
class EurocDataset:
    """ASL-layout sequences below one folder (the ``euroc`` and ``tumvi`` dataset plugins).

    Attributes:
        sequences: sequence name -> folder.
        groundtruth: ground-truth choice passed to the reader (``None`` = its default).
        camera, imu: sensor folder names.
        name: the plugin name (``"euroc"`` or ``"tumvi"``), which also picks the reader.
    """

    sequences: Mapping[str, Path]
    groundtruth: str | None = None
    camera: str = "cam0"
    imu: str = "imu0"
    name: str = "euroc"

    def sequence_names(self) -> list[str]:
        return list(self.sequences)

    def check_name(self, name: str) -> None:
        """Raise ``ConfigError`` unless ``name`` is one of this dataset's sequences."""
        if name not in self.sequences:
            raise ConfigError(f"unknown {self.name} sequence '{name}'; available: "
                              f"{', '.join(self.sequences)}")

    def load(self, name: str) -> Sequence:
        """Read sequence ``name``; ground truth is required unless ``gt=none``."""
        self.check_name(name)
        reader = read_tumvi if self.name == "tumvi" else read_euroc
        seq = reader(self.sequences[name], groundtruth=self.groundtruth, camera=self.camera,
                     imu=self.imu, require_groundtruth=True)
        return seq.with_(id=f"{self.name}/{name}", meta={**seq.meta, "dataset": self.name})


def open_dataset(arg: str | None) -> EurocDataset:
    """The ``euroc`` plugin: ``--dataset euroc:PATH[?gt=FILE&camera=cam0&imu=imu0]``.

    ``PATH`` is one sequence folder (containing ``mav0/``) or a folder of such sequences.
    ``gt`` picks the ground-truth file (relative to each sequence folder, e.g.
    ``?gt=groundtruth/vicon2gt_20hz.csv``; ``none`` for none); the default is the first of
    ``mav0/{state_groundtruth_estimate0,vicon0,mocap0,leica0}/data.csv`` and
    ``groundtruth/*.csv|*.tum|*.txt`` that exists.
    """
    root, opts = parse_dataset_arg(arg, "euroc")
    return EurocDataset(find_sequences(root), opts.get("gt"), opts.get("camera", "cam0"),
                        opts.get("imu", "imu0"))


def open_tumvi_dataset(arg: str | None) -> EurocDataset:
    """The ``tumvi`` plugin: ``--dataset tumvi:PATH[?gt=FILE&camera=cam0&imu=imu0]``.

    ``PATH`` is one TUM-VI ASL export folder or a folder of them; see :func:`read_tumvi`.
    """
    root, opts = parse_dataset_arg(arg, "tumvi")
    return EurocDataset(find_sequences(root), opts.get("gt"), opts.get("camera", "cam0"),
                        opts.get("imu", "imu0"), name="tumvi")
