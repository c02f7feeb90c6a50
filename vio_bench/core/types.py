"""The data types every stage exchanges: IMU, camera, calibration, sequence, estimate.

Convention: frames are W (world, z up, gravity along -z), I (IMU = body) and C (camera);
``T_a_b`` maps points from b into a; quaternions are ``q_xyzw``; stamps are int64 ns.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from types import MappingProxyType
from typing import Any

import numpy as np

from vio_bench.core import se3, so3
from vio_bench.core.covariance import pose_covariance_array
from vio_bench.core.timeutil import check_increasing
from vio_bench.core.trajectory import Trajectory

GRAVITY_W = np.array([0.0, 0.0, -9.81])

#: ``Sequence.meta`` key of a wheeled ground vehicle's forward axis in the (nominal) IMU
#: frame, a unit 3-vector; datasets set it only for such platforms (a car cannot move
#: sideways or vertically in its own frame: the non-holonomic constraint).
VEHICLE_FORWARD_KEY = "vehicle_forward_axis_imu"


def _frozen_array(a: Any, dtype: Any, shape_tail: tuple[int, ...], name: str) -> np.ndarray:
    arr = np.array(a, dtype=dtype, copy=True)
    if shape_tail:
        arr = arr.reshape((-1,) + shape_tail)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class ImuSeries:
    """IMU samples in the IMU frame I.

    Attributes:
        t_ns: ``(N,)`` int64 strictly increasing stamps (IMU clock).
        gyro: ``(N, 3)`` angular rate, rad/s.
        accel: ``(N, 3)`` specific force, m/s^2.
    """

    t_ns: np.ndarray
    gyro: np.ndarray
    accel: np.ndarray

    def __post_init__(self) -> None:
        t = _frozen_array(self.t_ns, np.int64, (), "t_ns").reshape(-1)
        t.setflags(write=False)
        g = _frozen_array(self.gyro, np.float64, (3,), "gyro")
        a = _frozen_array(self.accel, np.float64, (3,), "accel")
        if not (t.shape[0] == g.shape[0] == a.shape[0]):
            raise ValueError(f"ImuSeries length mismatch: {t.shape[0]}, {g.shape[0]}, {a.shape[0]}")
        check_increasing(t, "ImuSeries.t_ns")
        object.__setattr__(self, "t_ns", t)
        object.__setattr__(self, "gyro", g)
        object.__setattr__(self, "accel", a)

    def __len__(self) -> int:
        return int(self.t_ns.shape[0])

    def select(self, index: np.ndarray | slice) -> ImuSeries:
        return ImuSeries(self.t_ns[index], self.gyro[index], self.accel[index])

    def slice_time(self, t_start_ns: int | None = None, t_end_ns: int | None = None) -> ImuSeries:
        """Samples with ``t_start_ns <= t <= t_end_ns``."""
        m = np.ones(len(self), dtype=bool)
        if t_start_ns is not None:
            m &= self.t_ns >= t_start_ns
        if t_end_ns is not None:
            m &= self.t_ns <= t_end_ns
        return self.select(m)

    def rate_hz(self) -> float:
        """Median sample rate."""
        if len(self) < 2:
            return 0.0
        return float(1e9 / np.median(np.diff(self.t_ns)))


@dataclass(frozen=True)
class PinholeCamera:
    """Pinhole intrinsics with optional radial-tangential distortion (OpenCV/EuRoC order).

    Attributes:
        width, height: image size in pixels.
        fx, fy, cx, cy: intrinsics in pixels.
        distortion: ``(k1, k2, p1, p2)``; zeros for an ideal pinhole.
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)

    @property
    def K(self) -> np.ndarray:
        """``(3, 3)`` camera matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def has_distortion(self) -> bool:
        return any(abs(d) > 0 for d in self.distortion)

    def scaled(self, width: int, height: int) -> PinholeCamera:
        """The same camera at another resolution (intrinsics scaled, distortion kept)."""
        sx, sy = width / self.width, height / self.height
        return PinholeCamera(
            width,
            height,
            self.fx * sx,
            self.fy * sy,
            (self.cx + 0.5) * sx - 0.5,
            (self.cy + 0.5) * sy - 0.5,
            self.distortion,
        )


@dataclass(frozen=True)
class ImuNoise:
    """Continuous-time IMU noise parameters (Kalibr/EuRoC convention).

    Attributes:
        gyro_noise_density: rad/s/sqrt(Hz).
        gyro_random_walk: rad/s^2/sqrt(Hz).
        accel_noise_density: m/s^2/sqrt(Hz).
        accel_random_walk: m/s^3/sqrt(Hz).
    """

    gyro_noise_density: float = 1.6968e-4
    gyro_random_walk: float = 1.9393e-5
    accel_noise_density: float = 2.0e-3
    accel_random_walk: float = 3.0e-3

    def scaled(self, factor: float) -> ImuNoise:
        return ImuNoise(*(factor * v for v in self.__dict__.values()))


@dataclass(frozen=True, eq=False)
class Calibration:
    """What an estimator is told about the rig.

    Attributes:
        T_I_C: ``(4, 4)`` camera pose in the IMU frame (``p_I = T_I_C @ p_C``).
        camera: intrinsics, distortion and resolution.
        t_offset_ns: camera clock minus IMU clock (``t_imu = t_cam - t_offset_ns``).
        imu_noise: noise densities and random walks.
        imu_rate_hz, camera_rate_hz: nominal rates.
        gravity_W: ``(3,)`` gravity vector in W, m/s^2.
    """

    T_I_C: np.ndarray
    camera: PinholeCamera
    t_offset_ns: int = 0
    imu_noise: ImuNoise = field(default_factory=ImuNoise)
    imu_rate_hz: float = 200.0
    camera_rate_hz: float = 20.0
    gravity_W: np.ndarray = field(default_factory=lambda: GRAVITY_W.copy())

    def __post_init__(self) -> None:
        T = _frozen_array(self.T_I_C, np.float64, (), "T_I_C")
        if T.shape != (4, 4):
            raise ValueError(f"Calibration.T_I_C must be 4x4, got {T.shape}")
        if not so3.is_rotation(T[:3, :3], tol=1e-5):
            raise ValueError("Calibration.T_I_C rotation block is not orthonormal")
        object.__setattr__(self, "T_I_C", T)
        object.__setattr__(self, "gravity_W", _frozen_array(self.gravity_W, np.float64, (), "g"))
        object.__setattr__(self, "t_offset_ns", int(self.t_offset_ns))

    @property
    def T_C_I(self) -> np.ndarray:
        return se3.inverse(self.T_I_C)

    def with_(self, **changes: Any) -> Calibration:
        """A copy with some fields replaced."""
        return replace(self, **changes)


FrameLoader = Callable[[int], np.ndarray]


@dataclass(frozen=True, eq=False)
class CameraStream:
    """Camera frames, loaded lazily by index.

    Attributes:
        t_ns: ``(M,)`` int64 strictly increasing stamps (camera clock).
        loader: ``loader(k) -> (H, W) uint8`` grey image of frame k.
        width, height: image size in pixels.
    """

    t_ns: np.ndarray
    loader: FrameLoader
    width: int
    height: int

    def __post_init__(self) -> None:
        t = _frozen_array(self.t_ns, np.int64, (), "t_ns").reshape(-1)
        t.setflags(write=False)
        check_increasing(t, "CameraStream.t_ns")
        object.__setattr__(self, "t_ns", t)

    def __len__(self) -> int:
        return int(self.t_ns.shape[0])

    def frame(self, k: int) -> np.ndarray:
        """Image of frame ``k`` as ``(H, W) uint8``."""
        if not 0 <= k < len(self):
            raise IndexError(f"frame {k} out of range 0..{len(self) - 1}")
        return self.loader(k)

    def with_stamps(self, t_ns: np.ndarray) -> CameraStream:
        """Same frames with other stamps (one per frame)."""
        return CameraStream(t_ns, self.loader, self.width, self.height)

    def select(self, index: np.ndarray) -> CameraStream:
        """Subset of frames by index array or mask; the loader is re-indexed."""
        idx = np.arange(len(self))[index]
        base = self.loader
        return CameraStream(self.t_ns[idx], lambda k: base(int(idx[k])), self.width, self.height)

    def rate_hz(self) -> float:
        if len(self) < 2:
            return 0.0
        return float(1e9 / np.median(np.diff(self.t_ns)))


@dataclass(frozen=True, eq=False)
class GroundTruth:
    """Reference motion of the IMU frame.

    Attributes:
        trajectory: ``T_W_I`` stamped in the IMU clock.
        v_W: ``(N, 3)`` velocity in W, m/s, or ``None``.
        gyro_bias, accel_bias: ``(N, 3)`` biases in I, or ``None``.
    """

    trajectory: Trajectory
    v_W: np.ndarray | None = None
    gyro_bias: np.ndarray | None = None
    accel_bias: np.ndarray | None = None

    def __post_init__(self) -> None:
        n = len(self.trajectory)
        for name in ("v_W", "gyro_bias", "accel_bias"):
            a = getattr(self, name)
            if a is not None:
                arr = _frozen_array(a, np.float64, (3,), name)
                if arr.shape[0] != n:
                    raise ValueError(f"GroundTruth.{name} has {arr.shape[0]} rows, expected {n}")
                object.__setattr__(self, name, arr)

    def select(self, index: np.ndarray | slice) -> GroundTruth:
        pick = lambda a: None if a is None else a[index]  # noqa: E731
        return GroundTruth(
            self.trajectory.select(index),
            pick(self.v_W),
            pick(self.gyro_bias),
            pick(self.accel_bias),
        )


@dataclass(frozen=True, eq=False)
class InitialState:
    """State an estimator starts from.

    Attributes:
        t_ns: stamp (IMU clock).
        T_W_I: ``(4, 4)`` pose.
        v_W: ``(3,)`` velocity.
        gyro_bias, accel_bias: ``(3,)`` biases.
        source: how it was obtained (e.g. ``"groundtruth"``).
    """

    t_ns: int
    T_W_I: np.ndarray
    v_W: np.ndarray
    gyro_bias: np.ndarray
    accel_bias: np.ndarray
    source: str = "groundtruth"


@dataclass(frozen=True, eq=False)
class Sequence:
    """The one thing an estimator sees.

    Attributes:
        id: unique name, e.g. ``"synthetic/euroc-like/test-0"``.
        imu: IMU samples (IMU clock).
        camera: camera frames (camera clock).
        calib: the calibration handed to estimators (nominal; may differ from the truth).
        groundtruth: reference motion or ``None``.
        meta: provenance (dataset, source files or simulator seed, perturbations applied),
            and platform facts a dataset knows (:data:`VEHICLE_FORWARD_KEY`).
    """

    id: str
    imu: ImuSeries
    camera: CameraStream
    calib: Calibration
    groundtruth: GroundTruth | None = None
    meta: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "meta", MappingProxyType(dict(self.meta)))

    def with_(self, **changes: Any) -> Sequence:
        """A copy with some fields replaced (``meta`` replaced whole)."""
        return replace(self, **changes)

    @property
    def duration_s(self) -> float:
        t0 = min(self.imu.t_ns[0], self.camera.t_ns[0])
        t1 = max(self.imu.t_ns[-1], self.camera.t_ns[-1])
        return float(t1 - t0) / 1e9

    def vehicle_forward_axis(self) -> np.ndarray | None:
        """The platform's forward axis in the nominal IMU frame, for a wheeled ground vehicle.

        Returns:
            The unit ``(3,)`` axis from ``meta[VEHICLE_FORWARD_KEY]``, or ``None`` when the
            dataset does not declare the platform a ground vehicle.

        Raises:
            ValueError: a declared axis that is not a non-zero 3-vector.
        """
        axis = self.meta.get(VEHICLE_FORWARD_KEY)
        if axis is None:
            return None
        try:
            a = np.asarray(axis, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            a = np.zeros(0)
        n = float(np.linalg.norm(a)) if a.shape == (3,) else 0.0
        if not np.isfinite(n) or n == 0.0:
            raise ValueError(f"sequence {self.id}: meta['{VEHICLE_FORWARD_KEY}'] must be a "
                             f"non-zero 3-vector, got {axis!r}")
        return a / n

    def camera_t_imu_ns(self) -> np.ndarray:
        """Camera stamps in the IMU clock according to the calibration (``t - t_offset_ns``)."""
        return self.camera.t_ns - np.int64(self.calib.t_offset_ns)

    def initial_state(self, t_ns: int | None = None) -> InitialState:
        """Ground-truth state at ``t_ns`` (IMU clock; default: the first camera frame).

        Position and rotation are interpolated; velocity and biases are interpolated when the
        ground truth has them, otherwise velocity comes from finite differences and biases are
        zero.

        Raises:
            ValueError: without ground truth, or when ``t_ns`` is outside its span.
        """
        if self.groundtruth is None:
            raise ValueError(f"sequence {self.id} has no ground truth to start from")
        gt = self.groundtruth
        traj = gt.trajectory
        if t_ns is None:
            t_ns = int(self.camera_t_imu_ns()[0])
        t_ns = int(np.clip(t_ns, traj.t_ns[0], traj.t_ns[-1]))
        pose = traj.interpolate(np.array([t_ns]))
        T = pose.as_matrices()[0]

        def interp(a: np.ndarray | None) -> np.ndarray | None:
            if a is None:
                return None
            return np.array([np.interp(t_ns, traj.t_ns, a[:, k]) for k in range(3)])

        v = interp(gt.v_W)
        if v is None:
            v = _finite_difference_velocity(traj, t_ns)
        bg = interp(gt.gyro_bias)
        ba = interp(gt.accel_bias)
        return InitialState(
            t_ns,
            T,
            v,
            np.zeros(3) if bg is None else bg,
            np.zeros(3) if ba is None else ba,
            "groundtruth",
        )


def _finite_difference_velocity(traj: Trajectory, t_ns: int, half_window_ns: int = 50_000_000):
    if len(traj) < 2:
        return np.zeros(3)
    t0 = max(traj.t_ns[0], t_ns - half_window_ns)
    t1 = min(traj.t_ns[-1], t_ns + half_window_ns)
    if t1 <= t0:
        return np.zeros(3)
    pts = traj.interpolate(np.array([t0, t1]))
    return (pts.p[1] - pts.p[0]) / ((t1 - t0) / 1e9)


@dataclass(frozen=True, eq=False)
class Estimate:
    """What an estimator returns.

    Attributes:
        trajectory: estimated ``T_W_I`` at the stamps it chose (IMU clock), normally one per frame.
        status: ``"ok"`` or ``"failed"``.
        reason: failure reason when ``status == "failed"``.
        timing: named wall-time totals in seconds (e.g. ``{"frontend": .., "backend": ..}``).
        extras: estimator-specific outputs that go into the result row (e.g. estimated
            extrinsics); JSON-serialisable values.
        pose_covariance: ``(N, 6, 6)`` covariance of each trajectory pose in the convention
            of :mod:`vio_bench.core.covariance` (world-frame ``[dtheta_W, dp_W]``), or
            ``None`` when the estimator has none. Stored symmetrised and read-only.
    """

    trajectory: Trajectory
    status: str = "ok"
    reason: str = ""
    timing: Mapping[str, float] = field(default_factory=dict)
    extras: Mapping[str, Any] = field(default_factory=dict)
    pose_covariance: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.pose_covariance is not None:
            cov = pose_covariance_array(self.pose_covariance, len(self.trajectory))
            object.__setattr__(self, "pose_covariance", cov)
