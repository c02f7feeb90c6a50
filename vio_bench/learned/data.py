"""From sequences to network inputs: resized frames, every IMU sample per frame pair, targets.

A frame pair ``k`` is ``(frame k-1, frame k)``; its IMU samples are ALL samples with stamps
``t_(k-1) < t <= t_k`` (IMU clock, frame times from the calibration's ``t_offset_ns``), which is
exactly what the time-ordered event stream delivers between the two frames, so training and
the causal estimator group samples identically. A window holds ``T`` consecutive pairs; the
samples of each pair are zero-padded to the longest pair of the batch and their counts go
along, so the model consumes every one of them (``model.VINet.imu_features``).

Images are resized to the model input at any source resolution (``cv2.INTER_AREA`` when
shrinking, bilinear when enlarging; the aspect ratio is not preserved, as the paper fed
KITTI's 1241 x 376 to FlowNetS at its native shape).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from vio_bench.core import se3, so3
from vio_bench.core.errors import ConfigError
from vio_bench.core.timeutil import ns_to_sec
from vio_bench.core.types import Sequence

log = logging.getLogger(__name__)


def resize_frame(img: np.ndarray, hw: tuple[int, int]) -> np.ndarray:
    """A grey frame ``(h, w) uint8`` resized to ``hw = (H, W)``, ``(H, W) uint8``."""
    import cv2

    H, W = hw
    img = np.asarray(img)
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    if img.shape == (H, W):
        return np.ascontiguousarray(img, dtype=np.uint8)
    shrink = img.shape[0] >= H and img.shape[1] >= W
    interp = cv2.INTER_AREA if shrink else cv2.INTER_LINEAR
    return cv2.resize(img, (W, H), interpolation=interp).astype(np.uint8, copy=False)


def pair_bounds(t_imu_ns: np.ndarray, t_frames_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Index ranges of the IMU samples of each frame pair.

    Args:
        t_imu_ns: ``(N,)`` increasing IMU stamps.
        t_frames_ns: ``(M,)`` increasing frame times (IMU clock).

    Returns:
        ``(start, end)``, each ``(M,)`` int64: pair ``k >= 1`` owns samples ``start[k]:end[k]``,
        those with ``t_(k-1) < t <= t_k``; entry 0 (no pair) is the empty range at frame 0.
    """
    ends = np.searchsorted(t_imu_ns, t_frames_ns, side="right").astype(np.int64)
    starts = np.concatenate([ends[:1], ends[:-1]])
    return starts, ends


def integrate_pairs(
    t_imu_ns: np.ndarray, gyro: np.ndarray, t_frames_ns: np.ndarray,
    accel: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray | None]:
    """Motion of the body over each frame pair from the IMU alone (causal).

    The rate at a sample time is that sample; at a frame time it is the last sample at or
    before it (zero before the first sample); the same holds for the specific force. Each
    piece between consecutive knots (samples and frame times) turns at the mean of its two end
    rates, and the pieces of a pair are composed in order; its specific force is the mean of
    its end values, taken at the piece's mid rotation. Only samples up to ``t_k`` enter pair
    ``k``. The increments are relative to the body frame ``I(k-1)`` at the pair's start and
    without gravity (a preintegrated delta): with velocity ``v`` and gravity ``g`` in that
    frame, the body moves ``v dt + g dt^2 / 2 + dp`` over the pair and ends with velocity
    ``v + g dt + dv``.

    Args:
        t_imu_ns: ``(N,)`` IMU stamps.
        gyro: ``(N, 3)`` rates, rad/s, in the IMU's own frame.
        t_frames_ns: ``(M,)`` frame times (IMU clock).
        accel: ``(N, 3)`` specific force, m/s^2, or ``None`` for the rotation alone.

    Returns:
        ``(rotvec, delta)``: ``(M, 3)`` rotation vectors of ``R_I(k-1)_I(k)`` (rad) and, with
        ``accel``, ``(M, 7)`` ``dv`` (m/s), ``dp`` (m) and ``dt`` (s) of each pair (else
        ``None``); row 0 is zero.
    """
    t_imu = np.asarray(t_imu_ns, dtype=np.int64)
    g = np.asarray(gyro, dtype=np.float64).reshape(-1, 3)
    tf = np.asarray(t_frames_ns, dtype=np.int64)
    M = tf.shape[0]
    rotvec = np.zeros((M, 3))
    delta = None if accel is None else np.zeros((M, 7))
    if M < 2:
        return rotvec, delta
    if delta is not None:
        delta[1:, 6] = ns_to_sec(np.diff(tf))
    if t_imu.size == 0:
        return rotvec, delta
    inside = (t_imu > tf[0]) & (t_imu <= tf[-1])
    knots = np.union1d(tf, t_imu[inside])
    last = np.searchsorted(t_imu, knots, side="right") - 1
    have = (last >= 0)[:, None]
    held = np.clip(last, 0, None)
    rate = np.where(have, g[held], 0.0)
    h = ns_to_sec(np.diff(knots))[:, None]
    w_mid = 0.5 * (rate[:-1] + rate[1:])
    seg_R = so3.exp(w_mid * h)
    if delta is not None:
        force = np.where(have, np.asarray(accel, dtype=np.float64).reshape(-1, 3)[held], 0.0)
        f_mid = 0.5 * (force[:-1] + force[1:])
        half_R = so3.exp(0.5 * w_mid * h)
        dv = np.zeros((M - 1, 3))
        dp = np.zeros((M - 1, 3))
    # pair k covers the pieces between knots index(t_(k-1)) and index(t_k)
    kpos = np.searchsorted(knots, tf)
    first, count = kpos[:-1], np.diff(kpos)
    R = np.broadcast_to(np.eye(3), (M - 1, 3, 3)).copy()
    for j in range(int(count.max()) if count.size else 0):
        m = count > j
        s = first[m] + j
        if delta is not None:
            f = np.einsum("kij,kj->ki", R[m] @ half_R[s], f_mid[s])
            dp[m] += dv[m] * h[s] + 0.5 * f * h[s] ** 2
            dv[m] += f * h[s]
        R[m] = R[m] @ seg_R[s]
    rotvec[1:] = so3.log(R)
    if delta is not None:
        delta[1:, :3], delta[1:, 3:6] = dv, dp
    return rotvec, delta


def integrate_gyro(
    t_imu_ns: np.ndarray, gyro: np.ndarray, t_frames_ns: np.ndarray
) -> np.ndarray:
    """The rotation of each frame pair alone (:func:`integrate_pairs`): ``(M, 3)`` rotation
    vectors of ``R_I(k-1)_I(k)`` (rad); row 0 is zero."""
    return integrate_pairs(t_imu_ns, gyro, t_frames_ns)[0]


def integrate_accel(
    t_imu_ns: np.ndarray, gyro: np.ndarray, accel: np.ndarray, t_frames_ns: np.ndarray
) -> np.ndarray:
    """The velocity and position increments of each frame pair alone
    (:func:`integrate_pairs`): ``(M, 7)`` ``dv`` (m/s), ``dp`` (m) and ``dt`` (s); row 0 is
    zero."""
    return integrate_pairs(t_imu_ns, gyro, t_frames_ns, accel)[1]


def gt_velocity_gravity(seq: Sequence, t_ns: np.ndarray, T_W_I: np.ndarray
                        ) -> tuple[np.ndarray, np.ndarray]:
    """Ground-truth velocity and gravity in the body frame at each frame, ``(M, 3)`` each: what
    a model that integrates the accelerometer starts from (the initial state's, as the
    classical estimators start from it)."""
    R = T_W_I[:, :3, :3]
    v_W = np.stack([seq.initial_state(int(t)).v_W for t in t_ns])
    v_I = np.einsum("kji,kj->ki", R, v_W)
    g_I = np.einsum("kji,j->ki", R, np.asarray(seq.calib.gravity_W, np.float64))
    return v_I, g_I


@dataclass(frozen=True, eq=False)
class SequenceArrays:
    """A sequence as network-ready arrays (frames ``0..M-1`` of the chosen range).

    Attributes:
        id: the sequence id.
        t_ns: ``(M,)`` frame times, IMU clock.
        frame_index: ``(M,)`` index of each frame in the camera stream.
        images: ``(M, H, W) uint8`` frames at the model input size, or ``None``.
        imu: ``(N, 6) float32`` all IMU samples ``(gyro, accel)`` of the sequence.
        pair_start, pair_end: ``(M,)`` sample ranges of the pairs (:func:`pair_bounds`).
        gyro_rotvec: ``(M, 3)`` gyro-integrated rotation of each pair (row 0 zero).
        T_W_I: ``(M, 4, 4)`` ground-truth poses at the frame times, or ``None``.
        imu_delta: ``(M, 7)`` accelerometer integrals of each pair (:func:`integrate_accel`).
        v_I, g_I: ``(M, 3)`` ground-truth velocity and gravity in the body frame at each
            frame (:func:`gt_velocity_gravity`), or ``None`` without ground truth.
        camera: ``(2, 3, 3)`` the nominal ``K`` at the model input size and ``R_I_C``
            (:func:`~vio_bench.learned.far_frame.camera_matrices`), or ``None`` without images.
    """

    id: str
    t_ns: np.ndarray
    frame_index: np.ndarray
    images: np.ndarray | None
    imu: np.ndarray
    pair_start: np.ndarray
    pair_end: np.ndarray
    gyro_rotvec: np.ndarray
    T_W_I: np.ndarray | None
    imu_delta: np.ndarray | None = None
    v_I: np.ndarray | None = None
    g_I: np.ndarray | None = None
    camera: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.t_ns.shape[0])


ImageSource = Callable[[np.ndarray], np.ndarray]


def load_images(seq: Sequence, frame_index: np.ndarray, hw: tuple[int, int]) -> np.ndarray:
    """Frames ``frame_index`` of ``seq`` resized to ``hw``: ``(M, H, W) uint8``."""
    out = np.empty((len(frame_index), hw[0], hw[1]), dtype=np.uint8)
    for i, k in enumerate(frame_index):
        out[i] = resize_frame(seq.camera.frame(int(k)), hw)
    return out


def gt_frame_range(seq: Sequence) -> np.ndarray:
    """Indices of the frames whose time (IMU clock) lies inside the ground truth's span."""
    if seq.groundtruth is None:
        raise ConfigError(f"sequence {seq.id} has no ground truth to train on")
    gt_t = seq.groundtruth.trajectory.t_ns
    t = seq.camera_t_imu_ns()
    return np.flatnonzero((t >= gt_t[0]) & (t <= gt_t[-1]))


IMU_BIAS_MODES = ("none", "gyro", "imu")


def check_imu_bias_mode(mode: str, who: str) -> None:
    """Raise :class:`ConfigError` unless ``mode`` is one of :data:`IMU_BIAS_MODES`."""
    if mode not in IMU_BIAS_MODES:
        raise ConfigError(f"{who}: 'imu_bias' must be one of {', '.join(IMU_BIAS_MODES)}, "
                          f"got {mode!r}")


def bias_vector(gyro_bias: np.ndarray, accel_bias: np.ndarray, mode: str) -> np.ndarray:
    """``(6,)`` what ``imu_bias`` mode ``mode`` takes off every ``(gyro, accel)`` sample:
    nothing (``"none"``), the gyro bias (``"gyro"``) or both biases (``"imu"``)."""
    check_imu_bias_mode(mode, "bias_vector")
    out = np.zeros(6)
    if mode in ("gyro", "imu"):
        out[:3] = gyro_bias
    if mode == "imu":
        out[3:] = accel_bias
    return out


def prepare_sequence(
    seq: Sequence,
    hw: tuple[int, int] | None,
    frame_index: np.ndarray | None = None,
    images: ImageSource | None = None,
    imu_bias: str = "none",
) -> SequenceArrays:
    """Arrays of ``seq`` for training or validation.

    Args:
        seq: the (possibly perturbed) sequence.
        hw: model input ``(H, W)``; ``None`` skips the images.
        frame_index: frames to use (increasing camera indices); default all frames inside
            the ground truth's span.
        images: ``images(frame_index) -> (M, H, W) uint8`` to reuse frames already loaded
            (e.g. a cache of the unperturbed stream); default :func:`load_images`.
        imu_bias: what comes off every IMU sample (and so off the gyro prior): the biases
            of the ground-truth state at the first frame used (:func:`bias_vector`), as the
            learned estimators take off the initial state's.

    Returns:
        the arrays, with ``T_W_I`` when ``seq`` has ground truth covering the frames.
    """
    check_imu_bias_mode(imu_bias, f"sequence {seq.id}")
    idx = gt_frame_range(seq) if frame_index is None else np.asarray(frame_index, np.int64)
    if idx.size < 2:
        raise ConfigError(f"sequence {seq.id}: fewer than two usable frames")
    t = seq.camera_t_imu_ns()[idx]
    start, end = pair_bounds(seq.imu.t_ns, t)
    imu = np.concatenate([seq.imu.gyro, seq.imu.accel], axis=1)
    if imu_bias != "none":
        st = seq.initial_state(int(t[0]))
        imu = imu - bias_vector(st.gyro_bias, st.accel_bias, imu_bias)
    rotvec, delta = integrate_pairs(seq.imu.t_ns, imu[:, :3], t, imu[:, 3:])
    imu = imu.astype(np.float32)
    T = v_I = g_I = None
    gt = seq.groundtruth
    if gt is not None and np.all(gt.trajectory.covers(t)):
        T = gt.trajectory.interpolate(t).as_matrices()
        v_I, g_I = gt_velocity_gravity(seq, t, T)
    imgs = cam = None
    if hw is not None:
        imgs = images(idx) if images is not None else load_images(seq, idx, hw)
        cam = model_camera(seq, hw)
    return SequenceArrays(seq.id, t, idx, imgs, imu, start, end, rotvec, T, delta, v_I, g_I,
                          cam)


def model_camera(seq: Sequence, hw: tuple[int, int]) -> np.ndarray:
    """``(2, 3, 3)`` the nominal camera of ``seq`` at the model input ``hw``: ``K`` scaled as
    :func:`resize_frame` scales the image, and ``R_I_C``."""
    from vio_bench.learned.far_frame import camera_matrices

    cam = seq.calib.camera.scaled(hw[1], hw[0])
    return camera_matrices(cam.K, seq.calib.T_I_C[:3, :3])


@dataclass(frozen=True, eq=False)
class Window:
    """``T`` consecutive pairs of one sequence (numpy; see :class:`WindowBatch` for shapes)."""

    images: np.ndarray
    imu: np.ndarray
    imu_len: np.ndarray
    gyro_rotvec: np.ndarray
    T_W_I: np.ndarray | None
    imu_delta: np.ndarray | None = None
    camera: np.ndarray | None = None


def make_window(arr: SequenceArrays, k0: int, length: int) -> Window:
    """The window of pairs ``k0+1 .. k0+length`` (frames ``k0 .. k0+length``).

    Raises:
        ValueError: when the window runs past the sequence's end.
    """
    k1 = k0 + length
    if k0 < 0 or k1 >= len(arr):
        raise ValueError(f"window {k0}..{k1} outside frames 0..{len(arr) - 1} of {arr.id}")
    s, e = arr.pair_start[k0 + 1 : k1 + 1], arr.pair_end[k0 + 1 : k1 + 1]
    lens = (e - s).astype(np.int64)
    L = max(int(lens.max()), 1)
    j = np.arange(L)[None, :]
    valid = j < lens[:, None]
    src = np.where(valid, s[:, None] + j, 0)
    imu = np.where(valid[..., None], arr.imu[src], 0.0).astype(np.float32)
    images = arr.images[k0 : k1 + 1] if arr.images is not None else None
    T = arr.T_W_I[k0 : k1 + 1] if arr.T_W_I is not None else None
    delta = arr.imu_delta[k0 + 1 : k1 + 1] if arr.imu_delta is not None else None
    return Window(images, imu, lens, arr.gyro_rotvec[k0 + 1 : k1 + 1].astype(np.float32), T,
                  delta, arr.camera)


@dataclass(frozen=True, eq=False)
class WindowBatch:
    """A batch of windows, one per lane, as torch tensors.

    Attributes:
        images: ``(B, T + 1, H, W) uint8``.
        imu: ``(B, T, L, 6) float32`` samples, zero-padded per pair.
        imu_len: ``(B, T) int64`` valid samples per pair.
        gyro_rotvec: ``(B, T, 3) float32``.
        T_W_I: ``(B, T + 1, 4, 4) float64`` ground truth at the window's frames, or ``None``.
        T_W_origin: ``(B, 4, 4) float64`` ground truth at each lane's origin (the frame where
            its composed pose is the identity), or ``None``.
        reset: ``(B,) bool``: the lane starts a new sequence pass here (reset its state).
        imu_delta: ``(B, T, 7) float64`` accelerometer integrals, or ``None``.
        v_origin, g_origin: ``(B, 3) float64`` ground-truth velocity and gravity in the body
            frame at each lane's origin (what a reset starts from), or ``None``.
        camera: ``(B, 2, 3, 3) float64`` each lane's nominal camera (:class:`SequenceArrays`),
            or ``None``.
    """

    images: object
    imu: object
    imu_len: object
    gyro_rotvec: object
    T_W_I: object
    T_W_origin: object
    reset: object
    imu_delta: object = None
    v_origin: object = None
    g_origin: object = None
    camera: object = None


def collate(windows: list[Window], origins: list[np.ndarray] | None = None,
            reset: list[bool] | None = None,
            starts: list[tuple[np.ndarray, np.ndarray] | None] | None = None) -> WindowBatch:
    """Stack windows of equal length into a :class:`WindowBatch` (pads IMU to the batch max).

    ``starts`` holds each lane's ``(v_I, g_I)`` at its origin (:attr:`WindowBatch.v_origin`).
    """
    import torch

    L = max(w.imu.shape[1] for w in windows)
    imu = np.zeros((len(windows), windows[0].imu.shape[0], L, 6), np.float32)
    for i, w in enumerate(windows):
        imu[i, :, : w.imu.shape[1]] = w.imu
    has_gt = all(w.T_W_I is not None for w in windows)
    T = torch.from_numpy(np.stack([w.T_W_I for w in windows])) if has_gt else None
    org = torch.from_numpy(np.stack(origins)) if (origins is not None and has_gt) else None
    return WindowBatch(
        images=torch.from_numpy(np.stack([w.images for w in windows])),
        imu=torch.from_numpy(imu),
        imu_len=torch.from_numpy(np.stack([w.imu_len for w in windows])),
        gyro_rotvec=torch.from_numpy(np.stack([w.gyro_rotvec for w in windows])),
        T_W_I=T,
        T_W_origin=org,
        reset=torch.tensor(reset if reset is not None else [False] * len(windows)),
        imu_delta=(torch.from_numpy(np.stack([w.imu_delta for w in windows]))
                   if all(w.imu_delta is not None for w in windows) else None),
        v_origin=_stacked(starts, 0),
        g_origin=_stacked(starts, 1),
        camera=(torch.from_numpy(np.stack([w.camera for w in windows]))
                if all(w.camera is not None for w in windows) else None),
    )


def _stacked(starts: list | None, i: int):
    import torch

    if not starts or any(s is None for s in starts):
        return None
    return torch.from_numpy(np.stack([np.asarray(s[i], np.float64) for s in starts]))


def gt_increments(T_W_I: np.ndarray) -> np.ndarray:
    """se(3) logs ``(omega, v)`` of consecutive relative poses, ``(M, 4, 4) -> (M - 1, 6)``."""
    return se3.log(se3.relative(T_W_I[:-1], T_W_I[1:]))
