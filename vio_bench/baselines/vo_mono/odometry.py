"""Monocular visual odometry: essential-matrix start, PnP tracking against a local map.

A *session* starts when two frames far enough apart give an essential matrix (RANSAC) whose
decomposition (``cv2.recoverPose``) triangulates enough well-conditioned points; the first of
the two frames defines the visual frame V and the baseline between them is one VO unit.
Every later frame is located by PnP (``cv2.solvePnPRansac`` + LM refinement) against the map
points of the tracks it still sees. At keyframes (front-end parallax/track-loss/time rules, or
too few map points) new tracks are triangulated against the first keyframe that saw them
(:class:`~vio_bench.baselines.vo_mono.local_map.LocalMap`), with both poses from PnP, so the
unit of length carries over from frame to frame (up to slow drift), and the window of recent
keyframes is bundle-adjusted with all but the newest three held fixed (which also holds the
unit of length). The map is local: a point is dropped as soon as its track is lost. When too
few map points are visible or PnP fails, the session ends and a new one starts from scratch
(new V, new unit).

Convention: poses are ``T_V_C`` (camera in V), translation in VO units; image measurements are
the front-end's undistorted normalised coordinates.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np

from vio_bench.baselines.frontend import (
    FeatureTracker,
    FrontendParams,
    KeyframeSelector,
    TrackedFrame,
)
from vio_bench.baselines.vo_mono.bundle import bundle_adjust
from vio_bench.baselines.vo_mono.geometry import solve_pnp, triangulate
from vio_bench.baselines.vo_mono.local_map import LocalMap
from vio_bench.core import se3
from vio_bench.core.keyvalue import coerce_value
from vio_bench.core.types import PinholeCamera
from vio_bench.estimator.param_docs import param

log = logging.getLogger(__name__)

# keyframes a window adjustment may move; the older ones anchor the pose and the scale
_FREE_KEYFRAMES = 3


@dataclass(frozen=True)
class VoParams:
    """Tuning of :class:`MonoVo`; each field states its meaning and unit (pixel values are in
    pixels of the tracked images)."""

    init_min_parallax_px: float = param(
        12.0, "rotation-compensated median parallax needed to start a session", "px")
    init_min_points: int = param(40, "well-triangulated points needed to start a session")
    init_min_angle_deg: float = param(
        1.0, "median ray angle of the initial points needed to start a session", "deg")
    init_max_frames: int = param(
        30, "frames after which a reference frame that did not start a session is replaced "
        "by the current frame")
    ransac_threshold_px: float = param(1.0, "essential-matrix RANSAC threshold", "px")
    pnp_reproj_px: float = param(2.0, "PnP inlier threshold", "px")
    pnp_iterations: int = param(60, "PnP RANSAC iterations")
    pnp_min_inliers: int = param(15, "fewer PnP inliers end the session (tracking lost)")
    tri_min_angle_deg: float = param(2.0, "smallest ray angle of a new map point", "deg")
    tri_max_reproj_px: float = param(2.0, "largest reprojection error of a new map point", "px")
    keyframe_min_map_points: int = param(
        60, "a frame seeing fewer map points becomes a keyframe (once it has a quarter of the "
        "front-end's keyframe parallax)")
    window_keyframes: int = param(
        8, "recent keyframes adjusted together (the newest three move)")
    bundle_iterations: int = param(
        4, "LM iterations of the windowed bundle adjustment at each keyframe (0: off)")
    bundle_huber_px: float = param(1.5, "Huber threshold of the bundle adjustment", "px")

    def updated(self, values: dict[str, Any], prefix: str = "") -> VoParams:
        """A copy with the fields found in ``values`` under ``prefix + name``."""
        changes = {
            f.name: coerce_value(values[prefix + f.name], getattr(self, f.name), prefix + f.name)
            for f in fields(self)
            if prefix + f.name in values
        }
        return replace(self, **changes)


@dataclass(frozen=True, eq=False)
class VoOutput:
    """What the odometry says about one frame.

    Attributes:
        t_ns, index: the frame.
        session: number of the current session (0, 1, ...), -1 before the first one starts.
        T_V_C: ``(4, 4)`` camera pose in the session's visual frame, or ``None`` (no session).
        ref_index, ref_t_ns: the frame that defines the session's V (its first keyframe).
        event: ``"init"`` (a session started at this frame), ``"lost"`` (the session ended
            here; no pose), or ``""``.
        n_inliers: PnP inliers (or initial points at ``"init"``).
        n_map: map points after this frame.
        keyframe: whether this frame became a keyframe.
        points_C: ``(N, 3)`` the map points this frame's pose was located with (its PnP
            inliers; the start pair's points at ``"init"``), in this camera's frame, VO units;
            empty without a pose.
    """

    t_ns: int
    index: int
    session: int
    T_V_C: np.ndarray | None
    ref_index: int
    ref_t_ns: int
    event: str
    n_inliers: int
    n_map: int
    keyframe: bool
    points_C: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))


@dataclass
class _Keyframe:
    frame: TrackedFrame
    T_C_V: np.ndarray
    view: int  # key of its view in the local map


class MonoVo:
    """Frame-by-frame monocular odometry (see the module docstring).

    Args:
        camera: intrinsics and distortion of the images.
        params: odometry tuning.
        frontend: feature tracker and keyframe tuning.
    """

    _RNG_SEED = 12345

    def __init__(
        self,
        camera: PinholeCamera,
        params: VoParams | None = None,
        frontend: FrontendParams | None = None,
    ) -> None:
        import cv2

        # OpenCV's RANSAC draws from a process-wide generator: reseed it so that a run's
        # result depends on its sequence only, not on what ran before in the process
        cv2.setRNGSeed(int(self._RNG_SEED))
        self.params = params or VoParams()
        self.tracker = FeatureTracker(camera, frontend or FrontendParams())
        self.focal = self.tracker.undistorter.focal_px
        self.selector = KeyframeSelector(self.tracker.params, self.focal)
        self.session = -1
        self._ref: TrackedFrame | None = None  # reference frame while starting a session
        self._ref_age = 0
        self._map = LocalMap()
        self._kfs: list[_Keyframe] = []
        self._T_prev: np.ndarray | None = None  # T_C_V of the previous frame
        self._T_prev2: np.ndarray | None = None
        self._session_ref: tuple[int, int] = (-1, -1)
        self.n_sessions_lost = 0

    @property
    def tracking(self) -> bool:
        """Whether a session is running."""
        return self._T_prev is not None

    def process(
        self, image: np.ndarray, t_ns: int, index: int, R_cur_prev: np.ndarray | None = None
    ) -> VoOutput:
        """Track one frame and estimate its pose.

        Args:
            image: ``(H, W) uint8`` grey image.
            t_ns: frame stamp; index: frame index.
            R_cur_prev: ``(3, 3)`` optional camera rotation previous -> current (e.g. from a
                gyro) to seed the tracker; the odometry itself is vision only.
        """
        frame = self.tracker.track(image, t_ns, index, R_cur_prev=R_cur_prev)
        if self.tracking:
            return self._track(frame)
        return self._try_start(frame)

    # session start ----------------------------------------------------------------------
    def _output(self, frame: TrackedFrame, T_C_V: np.ndarray | None, event: str, n_in: int,
                keyframe: bool, X_V: np.ndarray | None = None) -> VoOutput:
        points_C = np.zeros((0, 3))
        if T_C_V is not None and X_V is not None and len(X_V):
            points_C = X_V @ T_C_V[:3, :3].T + T_C_V[:3, 3]
        return VoOutput(
            frame.t_ns, frame.index, self.session,
            None if T_C_V is None else se3.inverse(T_C_V),
            self._session_ref[0], self._session_ref[1], event, int(n_in), len(self._map),
            keyframe, points_C,
        )

    def _reset_reference(self, frame: TrackedFrame) -> None:
        self._ref = frame
        self._ref_age = 0

    def _try_start(self, frame: TrackedFrame) -> VoOutput:
        import cv2

        p = self.params
        ref = self._ref
        if ref is None:
            self._reset_reference(frame)
            return self._output(frame, None, "", 0, False)
        self._ref_age += 1
        i0, i1 = ref.common(frame)
        if i0.size < p.init_min_points:
            self._reset_reference(frame)
            return self._output(frame, None, "", 0, False)
        n0, n1 = ref.norm[i0], frame.norm[i1]
        raw = float(np.median(np.linalg.norm(n1 - n0, axis=1))) * self.focal
        started = None
        if raw >= 0.5 * p.init_min_parallax_px:
            started = self._two_view(ref, frame, i0, i1, cv2)
        if started is None:
            if self._ref_age >= p.init_max_frames:
                self._reset_reference(frame)
            return self._output(frame, None, "", 0, False)
        T_C1_V, ids, X, angles = started
        self.session += 1
        self._session_ref = (ref.index, ref.t_ns)
        self._map.clear()
        self._map.set_points(ids, X, angles)
        v0 = self._map.anchor(ref.ids, ref.norm, np.eye(4))
        v1 = self._map.anchor(frame.ids, frame.norm, T_C1_V)
        self._kfs = [_Keyframe(ref, np.eye(4), v0), _Keyframe(frame, T_C1_V, v1)]
        self._map.prune(frame.ids, (v0, v1))
        self.selector.accept(frame)
        # the first PnP guess repeats the start pair's motion; it only seeds the solver
        self._T_prev2 = np.eye(4)
        self._T_prev = T_C1_V
        self._ref = None
        log.debug("VO session %d started at frame %d with %d points", self.session,
                  frame.index, len(ids))
        return self._output(frame, T_C1_V, "init", len(ids), True, X)

    def _two_view(self, ref: TrackedFrame, frame: TrackedFrame, i0: np.ndarray,
                  i1: np.ndarray, cv2: Any) -> tuple[np.ndarray, ...] | None:
        p = self.params
        n0 = np.ascontiguousarray(ref.norm[i0])
        n1 = np.ascontiguousarray(frame.norm[i1])
        try:
            E, mask = cv2.findEssentialMat(
                n0, n1, np.eye(3), method=cv2.RANSAC, prob=0.999,
                threshold=p.ransac_threshold_px / self.focal,
            )
        except cv2.error:
            return None
        if E is None or E.shape != (3, 3) or mask is None:
            return None
        _, R, t, mask = cv2.recoverPose(E, n0, n1, np.eye(3), mask=mask)
        inl = mask.reshape(-1).astype(bool)
        if inl.sum() < p.init_min_points:
            return None
        # parallax that translation causes (rotation removed)
        rays = np.column_stack([n0, np.ones(len(n0))]) @ R.T
        rot_only = rays[:, :2] / rays[:, 2:3]
        par = float(np.median(np.linalg.norm(n1[inl] - rot_only[inl], axis=1))) * self.focal
        if par < p.init_min_parallax_px:
            return None
        T_C1_V = se3.make(R, t.reshape(3) / max(np.linalg.norm(t), 1e-12))
        tri = triangulate(np.eye(4), T_C1_V, n0[inl], n1[inl], p.tri_max_reproj_px,
                          0.0, self.focal)
        good = tri.ok
        if good.sum() < p.init_min_points:
            return None
        if float(np.median(tri.angle_deg[good])) < p.init_min_angle_deg:
            return None
        good &= tri.angle_deg >= p.tri_min_angle_deg
        if good.sum() < p.init_min_points:
            return None
        ids = ref.ids[i0][inl][good]
        return T_C1_V, ids, tri.X_V[good], tri.angle_deg[good]

    # tracking ---------------------------------------------------------------------------
    def _lose(self, frame: TrackedFrame, why: str) -> VoOutput:
        log.debug("VO session %d lost at frame %d: %s", self.session, frame.index, why)
        self.n_sessions_lost += 1
        self._T_prev = self._T_prev2 = None
        self._map.clear()
        self._kfs = []
        self.selector.last = None
        self._reset_reference(frame)
        return self._output(frame, None, "lost", 0, False)

    def _track(self, frame: TrackedFrame) -> VoOutput:
        p = self.params
        idx = np.flatnonzero(self._map.has(frame.ids))
        if idx.size < p.pnp_min_inliers:
            return self._lose(frame, f"{idx.size} map points visible")
        X = self._map.get(frame.ids[idx])
        # constant-velocity prediction of the view transform
        guess = self._T_prev
        if self._T_prev2 is not None:
            guess = (self._T_prev @ se3.inverse(self._T_prev2)) @ self._T_prev
        res = solve_pnp(X, frame.norm[idx], guess, p.pnp_reproj_px, self.focal,
                        p.pnp_iterations, p.pnp_min_inliers)
        if res.T_C_V is None:
            return self._lose(frame, "PnP failed")
        T = res.T_C_V
        self._map.remove(frame.ids[idx][~res.inliers])
        n_in = int(res.inliers.sum())
        R_cur_kf = T[:3, :3] @ self._kfs[-1].T_C_V[:3, :3].T
        decision = self.selector.decide(frame, R_cur_kf)
        starving = n_in < p.keyframe_min_map_points and (
            decision.parallax_px >= 0.25 * self.selector.params.keyframe_min_parallax_px
        )
        is_kf = decision.is_keyframe or starving
        if is_kf:
            # new points only at keyframes, between poses that bundle adjustment refines
            view = self._map.anchor(frame.ids, frame.norm, T)
            self._map.triangulate(frame.ids, frame.norm, T, p.tri_min_angle_deg,
                                  p.tri_max_reproj_px, self.focal)
            self._kfs.append(_Keyframe(frame, T, view))
            if len(self._kfs) > p.window_keyframes:
                self._kfs = self._kfs[-p.window_keyframes:]
            self.selector.accept(frame)
            if p.bundle_iterations > 0:
                T = self._adjust_window()
        self._map.prune(frame.ids, tuple(kf.view for kf in self._kfs))
        self._T_prev2, self._T_prev = self._T_prev, T
        used = frame.ids[idx][res.inliers]
        used = used[self._map.has(used)]  # after the adjustment, where the points are now
        return self._output(frame, T, "", n_in, is_kf, self._map.get(used))

    def _adjust_window(self) -> np.ndarray:
        """Bundle-adjust the window, all but the newest three keyframes (and at least two)
        held fixed; returns the newest keyframe's adjusted pose."""
        p = self.params
        kfs = self._kfs
        if len(kfs) < 3:
            return kfs[-1].T_C_V
        kf_idx, ids, z = [], [], []
        for k, kf in enumerate(kfs):
            has = self._map.has(kf.frame.ids)
            kf_idx.append(np.full(int(has.sum()), k))
            ids.append(kf.frame.ids[has])
            z.append(kf.frame.norm[has])
        kf_a = np.concatenate(kf_idx)
        id_a = np.concatenate(ids)
        z_a = np.concatenate(z)
        uniq, pt_a, counts = np.unique(id_a, return_inverse=True, return_counts=True)
        keep = counts[pt_a] >= 2
        if not keep.any():
            return kfs[-1].T_C_V
        uniq_kept, pt_k = np.unique(pt_a[keep], return_inverse=True)
        point_ids = uniq[uniq_kept]
        res = bundle_adjust(
            np.stack([kf.T_C_V for kf in kfs]), self._map.get(point_ids), kf_a[keep], pt_k,
            z_a[keep], max(2, len(kfs) - _FREE_KEYFRAMES), self.focal, p.bundle_huber_px,
            p.bundle_iterations,
        )
        for kf, T in zip(kfs, res.T_C_V, strict=True):
            kf.T_C_V = T
            self._map.move_view(kf.view, T)
        bad = np.zeros(point_ids.size, dtype=bool)
        np.logical_or.at(bad, pt_k, res.obs_error_px > 2.0 * p.tri_max_reproj_px)
        self._map.move_points(point_ids[~bad], res.X_V[~bad])
        self._map.remove(point_ids[bad])
        return kfs[-1].T_C_V
