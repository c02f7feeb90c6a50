"""Semi-real KITTI: streets rendered along a real KITTI odometry drive, with a synthesised IMU.

The motion is real: the KITTI odometry ground truth (left camera poses at about 10 Hz, e.g.
sequence 00: 4,541 poses over 3.7 km). The rest is made for it:

1. the body (IMU) poses are the camera poses times the ``kitti-like`` rig's ``T_C_I`` (the
   KITTI raw 2011_09_26 imu→velo→cam0 chain), in a world whose z axis is the normal of the
   plane that fits the drive best (KITTI's first camera frame is not level); the IMU is then
   turned (about 1.8° for sequence 00) so that its x axis is the car's mean direction of
   travel, as an OXTS unit is mounted, and the calibration carries that rig's ``T_I_C``;
2. a quintic B-spline is fitted to those poses (position, and yaw/pitch/roll of the body,
   knots every ``knot_s``); its poses are the ground truth, and its derivatives give the
   IMU at 100 Hz with the ``kitti-like`` OXTS-grade noise and biases (the raw IMU log in
   the project's test data is probably, not certainly, this drive's, so it is not used);
3. frames are rendered at the KITTI frame times through the ``kitti-like`` camera, in a
   street built along the drive (:func:`~vio_bench.datasets.synthetic.street_along.
   build_street_along`) on a flat ground (z = 0) the IMU's usual height below the drive,
   lowered where needed so the camera never comes nearer it than 0.8 m (the drive is not
   quite planar: ±1.4 m about its plane for sequence 00).

The fit's residual to the KITTI poses (a few centimetres) is in ``meta``. Camera and IMU are
tightly synchronised; ``--perturb kitti-sync`` gives them KITTI's timing.

Dataset plugin ``semireal-kitti``: ``--dataset semireal-kitti:PATH[?times=FILE&segment=60&
scale=1&seed=0&imu_noise=1]`` with ``PATH`` a KITTI poses file (``poses_00.txt``,
``poses/00.txt``) or a folder holding one; the times file defaults to ``times*.txt`` beside
it. Without ``segment`` the whole drive is one sequence named after the file (``00``);
``segment=S`` cuts it into disjoint ``S``-second sequences ``00-s0``, ``00-s1``, ...
"""

from __future__ import annotations

import functools
import logging
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vio_bench.core import se3, so3
from vio_bench.core.errors import ConfigError, DataFormatError
from vio_bench.core.timeutil import ns_to_sec, sec_to_ns
from vio_bench.core.types import VEHICLE_FORWARD_KEY, GroundTruth, ImuSeries, Sequence
from vio_bench.datasets.dataset_args import option_number, parse_dataset_arg

log = logging.getLogger(__name__)

# this module's data version (recorded with every result; the source hash of this module and
# the street builder when they first made these sequences). A change that alters them gives it
# a new value and records tests/datasets/data_reference.json again
# (vio_bench/datasets/synthetic/data_version.py).
DATA_VERSION = "8200d112ab05910c"

OPTIONS = ("times", "segment", "scale", "seed", "knot", "imu_noise")
PRESET = "kitti-like"
DEFAULT_KNOT_S = 0.4
MIN_SEGMENT_S = 5.0
CAMERA_CLEARANCE_M = 0.8  # the camera is never nearer the ground than this


@dataclass(frozen=True)
class Drive:
    """A KITTI drive made ready for rendering (the parts every segment shares).

    Attributes:
        name: ``00`` for ``poses_00.txt``.
        spline: the fitted body trajectory (seconds from the first KITTI stamp).
        t0_ns: the first KITTI stamp (the spline's time 0).
        frame_t_ns: KITTI frame times inside the spline's span.
        T_I_C: the camera in the (re-mounted) IMU frame.
        meta: sources, the fit's residuals, the levelling.
    """

    name: str
    spline: Any
    t0_ns: int
    frame_t_ns: np.ndarray
    T_I_C: np.ndarray
    meta: dict = field(default_factory=dict)


def euler_zyx_of(R: np.ndarray) -> np.ndarray:
    """``(N, 3)`` (yaw, pitch, roll) with ``R = Rz(yaw) Ry(pitch) Rx(roll)``, yaw unwrapped."""
    yaw = np.unwrap(np.arctan2(R[:, 1, 0], R[:, 0, 0]))
    pitch = -np.arcsin(np.clip(R[:, 2, 0], -1.0, 1.0))
    roll = np.arctan2(R[:, 2, 1], R[:, 2, 2])
    return np.column_stack([yaw, pitch, roll])


def fit_body_spline(t_s: np.ndarray, T_W_I: np.ndarray, knot_s: float = DEFAULT_KNOT_S) -> Any:
    """A quintic B-spline trajectory through body poses, by least squares.

    Args:
        t_s: ``(N,)`` increasing seconds, ``t_s[0] == 0``.
        T_W_I: ``(N, 4, 4)`` body poses.
        knot_s: knot spacing (rounded so that the spline ends at ``t_s[-1]``).

    Returns:
        a :class:`~vio_bench.datasets.synthetic.trajectory.SplineTrajectory` valid on
        ``[0, t_s[-1]]`` with the body as its flight frame (``R_F_I = I``).
    """
    from scipy.interpolate import BSpline, make_lsq_spline

    from vio_bench.datasets.synthetic.trajectory import DEGREE, SplineTrajectory

    span = float(t_s[-1])
    m = max(1, int(round(span / knot_s)))
    dt = span / m
    knots = (np.arange(m + 2 * DEGREE + 1) - DEGREE) * dt
    knots[DEGREE + m] = span  # exact end of the valid domain

    def lsq(y: np.ndarray) -> BSpline:
        s = make_lsq_spline(t_s, y, knots, k=DEGREE)
        return BSpline(s.t, s.c, DEGREE, extrapolate=False)

    return SplineTrajectory(lsq(T_W_I[:, :3, 3]), lsq(euler_zyx_of(T_W_I[:, :3, :3])),
                            np.eye(3))


def level_rotation(p: np.ndarray) -> tuple[np.ndarray, float]:
    """The rotation that turns the normal of the plane fitting ``p`` into +z, and the tilt
    it removes (degrees)."""
    c = p - p.mean(axis=0)
    normal = np.linalg.svd(c, full_matrices=False)[2][2]
    normal = normal if normal[2] > 0 else -normal
    R = so3.rotation_between(normal, [0.0, 0.0, 1.0])
    return R, math.degrees(float(np.linalg.norm(so3.log(R))))


def forward_mount(spline: Any, min_speed: float = 3.0) -> tuple[np.ndarray, float]:
    """``R_I_I'``: the IMU turned so that its x axis is the mean direction of travel (in the
    body frame, over the samples faster than ``min_speed``), and the angle turned (deg)."""
    t = np.arange(0.0, spline.t_end_s, 0.05)
    k = spline.kinematics(t)
    v = np.einsum("nji,nj->ni", k.R_W_I, k.v_W)
    speed = np.linalg.norm(v, axis=1)
    if not np.any(speed > min_speed):
        return np.eye(3), 0.0
    u = (v[speed > min_speed] / speed[speed > min_speed, None]).mean(axis=0)
    R = so3.rotation_between([1.0, 0.0, 0.0], u)
    return R, math.degrees(float(np.linalg.norm(so3.log(R))))


def _times_beside(poses: Path) -> Path:
    stem = re.sub(r"^poses_?", "", poses.stem)
    for c in (poses.with_name(f"times_{stem}.txt"), poses.with_name("times.txt"),
              poses.parent.parent / "sequences" / stem / "times.txt"):
        if c.is_file():
            return c
    raise DataFormatError(poses, f"no times file beside it (times_{stem}.txt, times.txt or "
                          f"../sequences/{stem}/times.txt); pass ?times=FILE")


@functools.lru_cache(maxsize=2)
def load_drive(poses: str, times: str, knot_s: float = DEFAULT_KNOT_S) -> Drive:
    """Read, level and fit one drive (cached: every segment of a drive shares it)."""
    from vio_bench.datasets.kitti import kitti_poses_z_up, read_kitti_poses
    from vio_bench.datasets.synthetic.presets import get_preset

    rig = get_preset(PRESET)
    cam = kitti_poses_z_up(read_kitti_poses(poses, times))
    if len(cam) < 20:
        raise DataFormatError(poses, f"{len(cam)} poses: too few for a drive")
    T_Z_I = cam.as_matrices() @ se3.inverse(rig.T_I_C)
    R_lev, tilt_deg = level_rotation(T_Z_I[:, :3, 3])
    L = se3.make(R_lev, np.zeros(3))
    T_W_I = L @ T_Z_I
    t0 = int(cam.t_ns[0])
    t_s = ns_to_sec(cam.t_ns - t0)
    R_fix, mount_deg = forward_mount(fit_body_spline(t_s, T_W_I, knot_s))
    T_W_I = T_W_I @ se3.make(R_fix, np.zeros(3))
    T_I_C = se3.make(R_fix.T, np.zeros(3)) @ rig.T_I_C
    cam_z = (T_W_I @ T_I_C)[:, 2, 3]
    T_W_I[:, 2, 3] -= min(np.median(T_W_I[:, 2, 3]) - rig.grid.imu_height_m,
                          cam_z.min() - CAMERA_CLEARANCE_M)  # the ground is z = 0
    spline = fit_body_spline(t_s, T_W_I, knot_s)
    k = spline.kinematics(t_s)
    pos_res = np.linalg.norm(k.p_W - T_W_I[:, :3, 3], axis=1)
    h = (se3.make(k.R_W_I, k.p_W) @ T_I_C)[:, 2, 3]  # camera above the ground
    rot_res = np.degrees(so3.angle_between(k.R_W_I, T_W_I[:, :3, :3]))
    name = re.sub(r"^poses_?", "", Path(poses).stem) or Path(poses).stem
    meta = {
        "poses": str(poses), "times": str(times), "kitti_poses": len(cam),
        "levelled_tilt_deg": tilt_deg, "imu_turned_to_travel_deg": mount_deg,
        "knot_s": float(spline.position.t[1] - spline.position.t[0]),
        "fit_position_rms_m": float(np.sqrt(np.mean(pos_res ** 2))),
        "fit_position_max_m": float(pos_res.max()),
        "fit_rotation_rms_deg": float(np.sqrt(np.mean(rot_res ** 2))),
        "camera_height_min_median_m": [float(h.min()), float(np.median(h))],
        "path_length_m": float(np.linalg.norm(np.diff(T_W_I[:, :3, 3], axis=0), axis=1).sum()),
    }
    return Drive(name, spline, t0, cam.t_ns.astype(np.int64), T_I_C, meta)


@functools.lru_cache(maxsize=2)
def drive_world(poses: str, times: str, knot_s: float, seed: int) -> Any:
    """The street along a drive (cached per process)."""
    from vio_bench.datasets.synthetic.street_along import build_street_along

    d = load_drive(poses, times, knot_s)
    t = np.linspace(0.0, d.spline.t_end_s, max(2, int(d.spline.t_end_s * 10)))
    return build_street_along(d.spline.kinematics(t).p_W[:, :2], seed)


def semireal_kitti_sequence(
    poses: str | Path,
    times: str | Path | None = None,
    *,
    segment: tuple[int, float] | None = None,
    scale: float = 1.0,
    world_seed: int = 0,
    knot_s: float = DEFAULT_KNOT_S,
    imu_noise: bool = True,
) -> Sequence:
    """One drive, or one segment of it, with a synthesised IMU and rendered frames.

    Args:
        poses, times: the KITTI poses file and its times file (default: found beside it).
        segment: ``(index, seconds)``: the ``index``-th disjoint piece of that length.
        scale: image size relative to the ``kitti-like`` camera (620×188).
        world_seed: seed of the street, and of the IMU noise and biases.
        knot_s: knot spacing of the fitted trajectory, seconds.
        imu_noise: ``False``: a perfect IMU (no noise, no biases).

    Raises:
        ConfigError: bad options, a segment past the drive's end.
        DataFormatError: unreadable files.
    """
    from vio_bench.core.trajectory import Trajectory
    from vio_bench.core.types import CameraStream
    from vio_bench.datasets.synthetic.frames import RenderedFrames
    from vio_bench.datasets.synthetic.imu import SensorTruth, ideal_imu, imu_errors, measure
    from vio_bench.datasets.synthetic.presets import get_preset
    from vio_bench.datasets.synthetic.seeding import rng_for

    if not (0 < scale <= 4 and math.isfinite(scale)):
        raise ConfigError(f"semireal-kitti: scale must be in (0, 4], got {scale!r}")
    if not (0.05 <= knot_s <= 5.0):
        raise ConfigError(f"semireal-kitti: knot must be 0.05-5 s, got {knot_s!r}")
    poses = Path(poses)
    times = Path(times) if times is not None else _times_beside(poses)
    d = load_drive(str(poses), str(times), float(knot_s))
    rig = get_preset(PRESET)
    span = d.spline.t_end_s
    name = d.name
    a, b = 0.0, span
    if segment is not None:
        index, length = segment
        n = int(span // length)
        if not 0 <= index < n:
            raise ConfigError(f"semireal-kitti: segment {index} of {length:g} s is past the "
                              f"end of the {span:.1f} s drive ({n} segment(s))")
        a, b = index * length, (index + 1) * length
        name = f"{d.name}-s{index}"
    imu_period = int(sec_to_ns(1.0 / rig.imu_rate_hz))
    t_rel = np.arange(int(sec_to_ns(a)), int(sec_to_ns(b)) + 1, imu_period, dtype=np.int64)
    kin = d.spline.kinematics(ns_to_sec(t_rel))
    truth = SensorTruth()
    gyro_I, accel_I = ideal_imu(kin, truth)
    rngs = {part: rng_for("semireal-kitti", name, world_seed, "imu", part)
            for part in ("gyro_noise", "accel_noise", "gyro_bias", "accel_bias")}
    err = imu_errors(t_rel.size, rig.imu_rate_hz, rig.imu_noise, rig.gyro_bias0_std,
                     rig.accel_bias0_std, rngs) if imu_noise else None
    gyro, accel = measure(gyro_I, accel_I, truth, err)
    t_ns = t_rel + np.int64(d.t0_ns)
    zeros = np.zeros((t_ns.size, 3))
    gt = GroundTruth(Trajectory(t_ns, kin.p_W, so3.matrix_to_quat(kin.R_W_I)), kin.v_W,
                     err.gyro_bias if err else zeros, err.accel_bias if err else zeros)
    t_frames = d.frame_t_ns[(d.frame_t_ns >= t_ns[0]) & (d.frame_t_ns <= t_ns[-1])]
    if t_frames.size < 2:
        raise ConfigError(f"semireal-kitti: {name} has {t_frames.size} frame(s)")
    w0, h0 = rig.resolution
    res = (max(8, round(w0 * scale)), max(8, round(h0 * scale)))
    period = float(ns_to_sec(np.median(np.diff(d.frame_t_ns))))
    calib = rig.calibration(res).with_(T_I_C=d.T_I_C, camera_rate_hz=1.0 / period)
    T_W_C = d.spline.camera_poses(t_frames - np.int64(d.t0_ns), d.T_I_C)
    world = drive_world(str(poses), str(times), float(knot_s), int(world_seed))
    frames = RenderedFrames(world, calib.camera, T_W_C, 0.0, ("semireal-kitti", name))
    stream = CameraStream(t_frames, frames, calib.camera.width, calib.camera.height)
    meta: dict[str, Any] = {
        "dataset": "semireal-kitti", **d.meta, "segment_s": [a, b],
        "imu": f"synthesised from the fitted trajectory, {PRESET} noise (OXTS-grade)",
        "frames": f"rendered along the drive at the KITTI frame times, {PRESET} camera",
        "scale": float(scale), "resolution": list(res), "seed": int(world_seed),
        "imu_noise": bool(imu_noise),
        "world": world.summary(), VEHICLE_FORWARD_KEY: [1.0, 0.0, 0.0],
    }
    log.info("semireal-kitti %s: %d IMU samples, %d frames over %.1f s", name, t_ns.size,
             t_frames.size, ns_to_sec(t_ns[-1] - t_ns[0]))
    return Sequence(f"semireal-kitti/{name}", ImuSeries(t_ns, gyro, accel), stream, calib, gt,
                    meta)


def _number(opts: Mapping[str, str], key: str, default: float, kind: type = float) -> Any:
    return option_number(opts, key, default, kind, "semireal-kitti")


@dataclass(frozen=True)
class SemirealKittiDataset:
    """The ``semireal-kitti`` plugin: one KITTI drive, whole or in segments.

    Attributes:
        poses, times: the drive's files.
        options: ``segment``, ``scale``, ``seed``, ``knot`` as given.
        name: the plugin name.
    """

    poses: Path
    times: Path
    options: Mapping[str, str] = field(default_factory=dict)
    name: str = "semireal-kitti"

    @property
    def segment_s(self) -> float | None:
        return _number(self.options, "segment", 0.0) or None

    def _knot(self) -> float:
        return float(_number(self.options, "knot", DEFAULT_KNOT_S))

    def sequence_names(self) -> list[str]:
        stem = re.sub(r"^poses_?", "", self.poses.stem) or self.poses.stem
        seg = self.segment_s
        if seg is None:
            return [stem]
        from vio_bench.datasets.kitti import read_kitti_times

        t = read_kitti_times(self.times)
        return [f"{stem}-s{k}" for k in range(int(ns_to_sec(t[-1] - t[0]) // seg))]

    def check_name(self, name: str) -> None:
        if name not in self.sequence_names():
            raise ConfigError(f"unknown semireal-kitti sequence '{name}'; available: "
                              f"{', '.join(self.sequence_names())}")

    def load(self, name: str) -> Sequence:
        self.check_name(name)
        seg = self.segment_s
        segment = None if seg is None else (int(name.rsplit("-s", 1)[1]), seg)
        return semireal_kitti_sequence(
            self.poses, self.times, segment=segment, scale=_number(self.options, "scale", 1.0),
            world_seed=_number(self.options, "seed", 0, int), knot_s=self._knot(),
            imu_noise=bool(_number(self.options, "imu_noise", 1, int)))

    def fingerprint(self, name: str) -> str:
        """This module's data version and the simulator's: a result stored under another one
        was made on other data."""
        from vio_bench.datasets.synthetic import data_version

        self.check_name(name)
        return f"semireal-kitti.{DATA_VERSION}.{data_version.DATA_VERSION}"


def open_semireal_kitti_dataset(arg: str | None) -> SemirealKittiDataset:
    """The ``semireal-kitti`` plugin: ``--dataset semireal-kitti:PATH[?times=FILE&segment=S&
    scale=X&seed=N&knot=S]``, ``PATH`` a KITTI poses file or a folder with one."""
    root, opts = parse_dataset_arg(
        arg, "semireal-kitti", OPTIONS,
        "/data/kitti/poses/00.txt (a KITTI odometry poses file, or a folder with one "
        "poses*.txt), optionally ?times=FILE&segment=60&scale=1&seed=0")
    for key, kind in (("segment", float), ("scale", float), ("seed", int), ("knot", float),
                      ("imu_noise", int)):
        _number(opts, key, 0, kind)
    seg = _number(opts, "segment", 0.0)
    if "segment" in opts and not seg >= MIN_SEGMENT_S:
        raise ConfigError(f"semireal-kitti: segment must be at least {MIN_SEGMENT_S:g} s, "
                          f"got {opts['segment']}")
    if root.is_dir():
        found = sorted(root.glob("poses*.txt"))
        if len(found) != 1:
            raise ConfigError(f"semireal-kitti: {root} holds {len(found)} poses*.txt files; "
                              "name the poses file")
        root = found[0]
    if not root.is_file():
        raise ConfigError(f"semireal-kitti: {root} is neither a poses file nor a folder")
    times = Path(opts["times"]) if "times" in opts else _times_beside(root)
    return SemirealKittiDataset(root, times, opts)
