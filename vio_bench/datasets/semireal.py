"""Semi-real sequences: a real IMU record with frames rendered along its real ground truth.

The IMU, ground truth and calibration come from a real ASL (EuRoC) sequence, untouched: the
IMU arrays are those :func:`~vio_bench.datasets.asl_read.read_euroc` gives. Only the images
are simulated: a textured room (:func:`vio_bench.datasets.synthetic.room.room_around`) is
built around the ground-truth path of the IMU and the camera, with ``margin_m`` to the walls,
floor and ceiling and no box near the path, so the camera is always inside and always sees
texture; frames are rendered on demand (:func:`vio_bench.datasets.synthetic.frames.
render_along`) at ``rate_hz`` over the ground truth's span, through the real camera model
(intrinsics and radial-tangential distortion, optionally at a lower resolution with the
intrinsics scaled) at ``T_W_C = T_W_I @ T_I_C``.

This isolates an estimator's response to real inertial data (biases, noise, vibration, the real
motion) from the visual front end's response to real images. Caveats: exposures are
instantaneous (no blur), the images carry the ground truth's own errors (a vicon2gt-style
ground truth is smooth and consistent with the IMU; a raw motion-capture one may jitter), and
the room does not look like the real one.

Dataset plugin ``semireal``: ``--dataset semireal:PATH[?gt=FILE&rate=20&scale=0.5&seed=0&
margin=1.5]`` with ``PATH`` an ASL sequence folder or a folder of them (as for ``euroc``).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vio_bench.core.errors import ConfigError, DataFormatError
from vio_bench.core.types import Sequence
from vio_bench.datasets.asl_read import read_euroc
from vio_bench.datasets.dataset_args import option_number, parse_dataset_arg

log = logging.getLogger(__name__)

# this module's data version (recorded with every result; the source hash of the module that
# first made these sequences). A change that alters them gives it a new value and records
# tests/datasets/data_reference.json again (vio_bench/datasets/synthetic/data_version.py).
DATA_VERSION = "196d093dfe74de96"

DEFAULT_RATE_HZ = 20.0
DEFAULT_MARGIN_M = 1.5
OPTIONS = ("gt", "rate", "scale", "seed", "margin")


def semireal_sequence(
    path: str | Path,
    *,
    groundtruth: str | Path | None = None,
    rate_hz: float = DEFAULT_RATE_HZ,
    scale: float = 1.0,
    world_seed: int = 0,
    margin_m: float = DEFAULT_MARGIN_M,
) -> Sequence:
    """A real sequence's IMU, ground truth and calibration with rendered frames.

    Args:
        path: an ASL sequence folder (containing ``mav0/``).
        groundtruth: its ground-truth file (see :func:`read_euroc`; default: the first found).
        rate_hz: frame rate of the rendered camera, Hz; exposures every ``1 / rate_hz`` from
            the first ground-truth stamp to the last.
        scale: image size relative to the real camera (intrinsics scaled, distortion kept).
        world_seed: seed of the room's textures and boxes.
        margin_m: clearance between the path's bounding box and the room's walls, metres.

    Returns:
        Sequence ``semireal/<folder>``: ``imu`` and ``groundtruth`` exactly as read,
        ``calib`` the real one with the scaled camera and ``camera_rate_hz = rate_hz``,
        frames rendered lazily (camera clock = IMU clock + the real ``t_offset_ns``).
        ``meta`` records the source files, the world and the rendering options.

    Raises:
        ConfigError: invalid options.
        DataFormatError: unreadable files, no or position-only ground truth.
    """
    if not (rate_hz > 0 and math.isfinite(rate_hz)):
        raise ConfigError(f"semireal: rate must be a positive number of Hz, got {rate_hz!r}")
    if not (0 < scale <= 4 and math.isfinite(scale)):
        raise ConfigError(f"semireal: scale must be in (0, 4], got {scale!r}")
    if not margin_m > 0:
        raise ConfigError(f"semireal: margin must be positive, got {margin_m!r}")
    from vio_bench.datasets.synthetic.frames import render_along
    from vio_bench.datasets.synthetic.room import room_around

    src = read_euroc(path, groundtruth=groundtruth, require_groundtruth=True)
    if src.meta.get("groundtruth_position_only"):
        raise DataFormatError(src.meta.get("groundtruth"), "position-only ground truth cannot "
                              "place a camera; pick a file with orientations (?gt=FILE)")
    gt = src.groundtruth
    assert gt is not None  # require_groundtruth
    traj = gt.trajectory
    real = src.calib.camera
    width, height = max(8, round(real.width * scale)), max(8, round(real.height * scale))
    camera = real if (width, height) == (real.width, real.height) else real.scaled(width, height)
    calib = src.calib.with_(camera=camera, camera_rate_hz=float(rate_hz))
    period = int(round(1e9 / rate_hz))
    t_exp = np.arange(int(traj.t_ns[0]), int(traj.t_ns[-1]) + 1, period, dtype=np.int64)
    if t_exp.size < 2:
        raise DataFormatError(src.meta.get("groundtruth"), f"ground truth spans "
                              f"{traj.duration_ns / 1e9:.3f} s: too short for {rate_hz:g} Hz")
    cam_path = traj.transform_right(src.calib.T_I_C).p
    world = room_around(np.vstack([traj.p, cam_path]), int(world_seed), float(margin_m))
    clearance = float(np.min(world.clearance(cam_path)))
    if clearance <= 0:  # room_around guarantees the opposite; a cheap guard on that promise
        raise ConfigError(f"semireal: the camera path leaves the free space of the room "
                          f"(clearance {clearance:.3f} m)")
    stream = render_along(world, traj, calib, t_exp)
    name = Path(src.meta["path"]).name
    meta: dict[str, Any] = {
        "dataset": "semireal",
        "path": src.meta["path"],
        "groundtruth": src.meta.get("groundtruth"),
        "imu_source": str(Path(src.meta["path"]) / "mav0" / src.meta["imu"] / "data.csv"),
        "real_frames": len(src.camera),
        "frames": "rendered along the ground truth",
        "rate_hz": float(rate_hz),
        "scale": float(scale),
        "resolution": [width, height],
        "world": {**world.summary(), "builder": "room_around", "margin_m": float(margin_m),
                  "room_lo": np.asarray(world.room_lo).tolist(),
                  "room_hi": np.asarray(world.room_hi).tolist(),
                  "min_clearance_m": clearance},
        "path_extent_m": (traj.p.max(axis=0) - traj.p.min(axis=0)).tolist(),
    }
    log.info("semireal %s: %d real IMU samples, %d frames at %g Hz over %.1f s", name,
             len(src.imu), len(stream), rate_hz, traj.duration_ns / 1e9)
    return Sequence(f"semireal/{name}", src.imu, stream, calib, gt, meta)


def _number(opts: Mapping[str, str], key: str, default: float, kind: type = float) -> Any:
    return option_number(opts, key, default, kind, "semireal")


@dataclass(frozen=True)
class SemirealDataset:
    """Semi-real versions of the ASL sequences below one folder (the ``semireal`` plugin).

    Attributes:
        sequences: sequence name -> folder.
        options: ``gt``, ``rate``, ``scale``, ``seed``, ``margin`` as given.
        name: the plugin name.
    """

    sequences: Mapping[str, Path]
    options: Mapping[str, str] = field(default_factory=dict)
    name: str = "semireal"

    def sequence_names(self) -> list[str]:
        return list(self.sequences)

    def check_name(self, name: str) -> None:
        """Raise ``ConfigError`` unless ``name`` is one of this dataset's sequences."""
        if name not in self.sequences:
            raise ConfigError(f"unknown semireal sequence '{name}'; available: "
                              f"{', '.join(self.sequences)}")

    def load(self, name: str) -> Sequence:
        """Build sequence ``name`` (see :func:`semireal_sequence`)."""
        self.check_name(name)
        o = self.options
        return semireal_sequence(
            self.sequences[name], groundtruth=o.get("gt"),
            rate_hz=_number(o, "rate", DEFAULT_RATE_HZ), scale=_number(o, "scale", 1.0),
            world_seed=_number(o, "seed", 0, int), margin_m=_number(o, "margin",
                                                                   DEFAULT_MARGIN_M))

    def fingerprint(self, name: str) -> str:
        """This module's data version and the simulator's (the real streams are read as they
        are on disk): a result stored under another one was made on other frames."""
        from vio_bench.datasets.synthetic import data_version

        self.check_name(name)
        return f"semireal.{DATA_VERSION}.{data_version.DATA_VERSION}"


def open_semireal_dataset(arg: str | None) -> SemirealDataset:
    """The ``semireal`` plugin: ``--dataset semireal:PATH[?gt=..&rate=..&scale=..&seed=..&
    margin=..]``; ``PATH`` is an ASL sequence folder or a folder of them."""
    from vio_bench.datasets.euroc import find_sequences

    root, opts = parse_dataset_arg(
        arg, "semireal", OPTIONS,
        "/data/euroc/V1_01_easy (an ASL sequence folder, or a folder of them), optionally "
        "?gt=groundtruth/vicon2gt_20hz.csv&rate=20&scale=0.5&seed=0&margin=1.5")
    for key, kind in (("rate", float), ("scale", float), ("seed", int), ("margin", float)):
        _number(opts, key, 0, kind)  # reject malformed numbers when the dataset is opened
    return SemirealDataset(find_sequences(root), opts)
