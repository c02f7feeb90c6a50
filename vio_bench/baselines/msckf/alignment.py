"""Camera-IMU rotation and time offset from the first seconds of rotation (``msckf-calib``).

The camera's rotation between frames ``span_frames`` apart (epipolar geometry, no scale
needed) and the gyro's integrated rotation over the same interval are one rotation seen in two
frames: ``rv_I = R_I_C rv_C`` for their rotation vectors (the hand-eye relation VINS-Mono uses
to initialise its extrinsic rotation). The time offset shifts the gyro's interval: a frame
stamped ``t`` was taken at ``t - td``. For each offset on a grid the best rotation is the
orthogonal Procrustes (Kabsch) solution; the offset with the smallest residual wins, refined
by a parabola through its neighbours.

The answer's uncertainty comes from the residuals: ``sigma^2`` per component, the rotation's
information ``sum [a]x^T [a]x / sigma^2`` (``a = R rv_C``) and the offset's from the curvature
of the residual over the grid. :meth:`RotationAligner.solve` answers only when both are
small enough, which needs rotation about two axes at least and a changing rotation rate.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from vio_bench.baselines.frontend import TrackedFrame, relative_rotation
from vio_bench.core import so3
from vio_bench.core.timeutil import NS_PER_S

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Alignment:
    """An aligned calibration: ``R_I_C``, the time offset ``td_s`` (beyond the nominal one,
    the filter's convention), their standard deviations (worst axis, rad; s) and the evidence
    (pairs used, residual rms per component, rad)."""

    R_I_C: np.ndarray
    td_s: float
    sigma_rot_rad: float
    sigma_td_s: float
    n_pairs: int
    residual_rad: float


def kabsch(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``R`` minimising ``sum |a_k - R b_k|^2`` for ``(..., n, 3)`` arrays (a proper rotation)."""
    M = np.einsum("...ni,...nj->...ij", a, b)
    U, _, Vt = np.linalg.svd(M)
    d = np.sign(np.linalg.det(U @ Vt))
    D = np.zeros(M.shape)
    D[..., 0, 0] = 1.0
    D[..., 1, 1] = 1.0
    D[..., 2, 2] = d
    return U @ D @ Vt


class RotationAligner:
    """Collects gyro readings and frame pairs; :meth:`solve` aligns when they suffice.

    Args:
        gyro_bias: gyro bias to remove, rad/s.
        focal_px: focal length (the epipolar RANSAC threshold is in pixels).
        span_frames: frames between the two frames of a pair.
        max_td_s: the time offsets searched, ``[-max_td_s, max_td_s]``, s.
        td_step_s: grid step of the search, s.
        min_pairs: fewest pairs for an answer.
        max_sigma_rot_rad, max_sigma_td_s: the largest uncertainty an answer may have.
    """

    def __init__(self, gyro_bias: np.ndarray, focal_px: float, *, span_frames: int = 10,
                 max_td_s: float = 0.15, td_step_s: float = 0.002, min_pairs: int = 20,
                 max_sigma_rot_rad: float = np.radians(2.0),
                 max_sigma_td_s: float = 0.005) -> None:
        self.bg = np.asarray(gyro_bias, float).copy()
        self.focal = float(focal_px)
        self.span = int(span_frames)
        self.grid = np.arange(-max_td_s, max_td_s + 0.5 * td_step_s, td_step_s)
        self.min_pairs = int(min_pairs)
        self.max_sigma_rot = float(max_sigma_rot_rad)
        self.max_sigma_td = float(max_sigma_td_s)
        self._t: list[float] = []  # sample times, s
        self._w: list[np.ndarray] = []  # bias-free rates, rad/s
        self._R: list[np.ndarray] = []  # integrated rotation at each sample
        self._frames: list[tuple[float, TrackedFrame]] = []
        self._pairs: list[tuple[float, float, np.ndarray]] = []  # t_a, t_b, rv_C (C_a from C_b)

    def add_imu(self, t_ns: int, gyro: np.ndarray) -> None:
        """Queue one gyro reading."""
        t, w = int(t_ns) / NS_PER_S, np.asarray(gyro, float) - self.bg
        if self._t:
            step = 0.5 * (w + self._w[-1]) * (t - self._t[-1])
            self._R.append(self._R[-1] @ so3.exp(step))
        else:
            self._R.append(np.eye(3))
        self._t.append(t)
        self._w.append(w)

    def add_frame(self, t_ns: int, frame: TrackedFrame) -> None:
        """Queue a tracked frame stamped ``t_ns`` (the frame clock); pairs it with the frame
        ``span_frames`` before."""
        t = int(t_ns) / NS_PER_S
        self._frames.append((t, frame))
        if len(self._frames) <= self.span:
            return
        t_ref, ref = self._frames.pop(0)
        R_cur_ref = relative_rotation(ref, frame, self.focal)
        if R_cur_ref is not None:
            # rotation of C_b expressed in C_a: R_Ca_Cb = R_cur_ref^T
            self._pairs.append((t_ref, t, so3.log(R_cur_ref.T)))

    @property
    def n_pairs(self) -> int:
        return len(self._pairs)

    def _gyro_rotvecs(self, t_a: np.ndarray, t_b: np.ndarray) -> np.ndarray:
        """Rotation vectors of the gyro's rotation from ``t_a`` to ``t_b`` (any shapes, inside
        the readings' span)."""
        t = np.asarray(self._t)
        w = np.asarray(self._w)
        w_mid = 0.5 * (w[1:] + w[:-1])
        R = np.asarray(self._R)
        def at(tq: np.ndarray) -> np.ndarray:
            i = np.clip(np.searchsorted(t, tq, side="right") - 1, 0, len(t) - 2)
            return R[i] @ so3.exp(w_mid[i] * (tq - t[i])[..., None])

        Ra, Rb = at(t_a), at(t_b)
        return so3.log(np.swapaxes(Ra, -1, -2) @ Rb)

    def solve(self) -> Alignment | None:
        """The aligned calibration, or ``None`` while the evidence is too weak."""
        if len(self._pairs) < self.min_pairs:
            return None
        if len(self._t) < 2:
            return None
        # pairs whose gyro interval is covered at every offset of the grid
        lo, hi = self._t[0] - self.grid[0], self._t[-1] - self.grid[-1]
        pairs = [p for p in self._pairs if p[0] >= lo and p[1] <= hi]
        if len(pairs) < self.min_pairs:
            return None
        t_a = np.array([p[0] for p in pairs])
        t_b = np.array([p[1] for p in pairs])
        rv_c = np.stack([p[2] for p in pairs])
        keep = np.ones(len(t_a), bool)
        for attempt in range(3):  # fit, drop outlier pairs, fit again (at most twice)
            g = self.grid[:, None]
            rv_i = self._gyro_rotvecs(t_a[keep] - g, t_b[keep] - g)
            Rs = kabsch(rv_i, np.broadcast_to(rv_c[keep], rv_i.shape))
            res = rv_i - np.einsum("gij,gnj->gni", Rs, np.broadcast_to(rv_c[keep], rv_i.shape))
            cost = np.sum(res**2, axis=(1, 2))
            j = int(np.argmin(cost))
            if j in (0, len(cost) - 1):
                log.debug("alignment: the best offset is at the edge of the search")
                return None
            r = np.linalg.norm(res[j], axis=1)
            limit = max(3.0 * float(np.median(r)), np.radians(0.05))
            outliers = np.flatnonzero(keep)[r > limit]
            if outliers.size == 0 or attempt == 2:
                break  # the fit above is of the pairs kept
            keep[outliers] = False
            if keep.sum() < self.min_pairs:
                return None
        c0, c1, c2 = cost[j - 1], cost[j], cost[j + 1]
        h = self.grid[1] - self.grid[0]
        curv = (c0 - 2 * c1 + c2) / h**2  # second derivative of the cost
        if curv <= 0:
            return None
        td = float(self.grid[j] + 0.5 * h * (c0 - c2) / (c0 - 2 * c1 + c2))
        rv_i = self._gyro_rotvecs(t_a[keep] - td, t_b[keep] - td)
        R = kabsch(rv_i, rv_c[keep])
        res = rv_i - rv_c[keep] @ R.T
        n = int(keep.sum())
        sigma2 = float(np.sum(res**2)) / max(3 * n - 4, 1)
        A = so3.hat(rv_c[keep] @ R.T)
        info = np.einsum("nki,nkj->ij", A, A) / sigma2
        sigma_rot = float(np.sqrt(np.max(np.linalg.eigvalsh(np.linalg.inv(info)))))
        sigma_td = float(np.sqrt(2.0 * sigma2 / curv))
        if sigma_rot > self.max_sigma_rot or sigma_td > self.max_sigma_td:
            log.debug("alignment from %d pairs not yet certain: rotation sigma %.3f deg, "
                      "offset %.1f ms sigma %.2f ms, residual %.3f deg", n,
                      np.degrees(sigma_rot), td * 1e3, sigma_td * 1e3, np.degrees(np.sqrt(sigma2)))
            return None
        return Alignment(R, td, sigma_rot, sigma_td, n, float(np.sqrt(sigma2)))
