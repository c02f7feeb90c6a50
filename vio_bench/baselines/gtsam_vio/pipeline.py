"""The per-event VIO loop: IMU samples and frames in, one causal pose per frame out.

:class:`VioPipeline` glues the shared front-end to the sliding-window smoother and holds the
failure checks that need the history of frames (lost tracking, degenerate geometry,
divergence). Frames come either as images (:meth:`VioPipeline.on_image`) or as already
tracked features (:meth:`VioPipeline.on_features`, used with synthetic tracks).
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from vio_bench.baselines.frontend import (
    FeatureTracker,
    FrontendParams,
    KeyframeSelector,
    TrackedFrame,
)
from vio_bench.baselines.gtsam_vio.backend import NavEstimate, SlidingWindowSmoother
from vio_bench.baselines.gtsam_vio.imu import ImuClock
from vio_bench.baselines.gtsam_vio.params import BackendParams
from vio_bench.core.errors import EstimatorFailure
from vio_bench.core.types import Calibration, InitialState
from vio_bench.estimator.output import check_divergence


class VioPipeline:
    """Causal visual-inertial odometry over an event stream.

    Args:
        calib: calibration (its camera must match the images).
        init: start state; the first frame given becomes the first keyframe.
        frontend: front-end parameters.
        backend: back-end parameters.
        estimate_extrinsic: estimate ``T_I_C`` online.
    """

    def __init__(
        self,
        calib: Calibration,
        init: InitialState,
        frontend: FrontendParams,
        backend: BackendParams,
        *,
        estimate_extrinsic: bool = False,
    ) -> None:
        self.params = backend
        self.tracker = FeatureTracker(calib.camera, frontend)
        self.selector = KeyframeSelector(frontend, self.tracker.undistorter.focal_px)
        self.smoother = SlidingWindowSmoother(
            calib, init, backend, estimate_extrinsic=estimate_extrinsic
        )
        self.clock = ImuClock()
        self.origin = np.asarray(init.T_W_I)[:3, 3].copy()
        self.time_frontend = 0.0
        self.time_backend = 0.0
        self.feature_counts: list[int] = []
        self.n_zupt = 0
        self._lost = 0
        self._last_geometry_t: int | None = None
        self._dR_prev = np.eye(3)
        self._t_start: int | None = None
        self._t_last_kf: int | None = None
        self._outlier_ratios: list[float] = []

    def on_imu(self, t_ns: int, gyro: np.ndarray, accel: np.ndarray) -> None:
        """Feed one IMU sample (IMU clock, readings in I)."""
        self.clock.sample(self.smoother.pim, t_ns, gyro, accel)

    def _rotations(self) -> tuple[np.ndarray | None, np.ndarray | None, np.ndarray]:
        """Gyro-predicted camera rotations ``(R_cur_prev, R_cur_kf)`` and ``R_Ikf_Icur``."""
        if self.smoother.pim is None:
            return None, None, np.eye(3)
        R_I_C = self.smoother.T_I_C()[:3, :3]
        dR = self.smoother.rotation_since_keyframe()
        R_cur_prev = R_I_C.T @ (dR.T @ self._dR_prev) @ R_I_C
        R_cur_kf = R_I_C.T @ dR.T @ R_I_C
        return R_cur_prev, R_cur_kf, dR

    def on_image(self, t_ns: int, index: int, image: np.ndarray) -> NavEstimate:
        """Track ``image`` and process the frame; returns the pose at ``t_ns``."""
        self.clock.advance(self.smoother.pim, t_ns)
        t0 = time.perf_counter()
        R_cur_prev, _, _ = self._rotations()
        use = self.params.use_gyro_prediction
        frame = self.tracker.track(image, t_ns, index, R_cur_prev if use else None)
        self.time_frontend += time.perf_counter() - t0
        return self.on_features(frame)

    def on_features(self, frame: TrackedFrame) -> NavEstimate:
        """Process a tracked frame (stamp ``frame.t_ns``, IMU clock); returns its pose.

        Raises:
            EstimatorFailure: lost tracking, degenerate geometry, numerical failure or
                divergence.
        """
        p = self.params
        t_ns = int(frame.t_ns)
        self.clock.advance(self.smoother.pim, t_ns)
        t0 = time.perf_counter()
        _, R_cur_kf, dR = self._rotations()
        decision = self.selector.decide(frame, R_cur_kf)
        if not decision.is_keyframe and self._startup(t_ns):
            decision = replace(decision, is_keyframe=True, reason="startup")
        self.time_frontend += time.perf_counter() - t0
        t1 = time.perf_counter()
        self.feature_counts.append(len(frame))
        self._lost = self._lost + 1 if len(frame) < p.min_tracked_features else 0
        if self._lost > p.max_lost_frames:
            raise EstimatorFailure(
                f"lost tracking: fewer than {p.min_tracked_features} features for "
                f"{self._lost} frames (frame {frame.index}, t={t_ns} ns)"
            )
        if decision.is_keyframe:
            stationary = (
                decision.reason != "first"
                # no translation: no parallax once rotation is removed, or no flow at all
                # (the latter does not depend on the gyro prediction being right)
                and min(decision.parallax_px, decision.raw_flow_px) < p.zupt_max_parallax_px
                and decision.track_ratio >= 0.5
            )
            self.n_zupt += int(stationary and p.zupt)
            state = self.smoother.add_keyframe(t_ns, frame, stationary)
            if self._t_start is None:
                self._t_start = t_ns
            self._t_last_kf = t_ns
            self.selector.accept(frame)
            self._dR_prev = np.eye(3)
            self._check_geometry(t_ns, stationary and p.zupt)
            self._check_consistency(t_ns)
        else:
            state = self.smoother.predict(t_ns)
            self._dR_prev = dR
        check_divergence(
            t_ns, state.T_W_I[:3, 3], {"T_W_I": state.T_W_I, "v_W": state.v_W},
            self.origin, p.max_position_m,
        )
        self.time_backend += time.perf_counter() - t1
        return state

    def _startup(self, t_ns: int) -> bool:
        """Dense keyframes at the start, while the IMU-predicted poses are still untested."""
        p = self.params
        if self._t_start is None or self._t_last_kf is None:
            return False
        if (t_ns - self._t_start) / 1e9 >= p.startup_s:
            return False
        return (t_ns - self._t_last_kf) / 1e9 >= p.startup_keyframe_interval_s - 1e-6

    def _check_consistency(self, t_ns: int) -> None:
        """Fail when the images keep contradicting the estimate (a diverged state)."""
        p = self.params
        self._outlier_ratios.append(self.smoother.last_outlier_ratio)
        n = p.consistency_window_kf
        if n <= 0 or len(self._outlier_ratios) < n:
            return
        ratio = float(np.mean(self._outlier_ratios[-n:]))
        if ratio > p.max_outlier_ratio:
            raise EstimatorFailure(
                f"diverged at t={t_ns} ns: {100 * ratio:.0f}% of the feature observations in "
                f"the last {n} keyframes disagree with the estimate (max_outlier_ratio "
                f"{p.max_outlier_ratio:g})"
            )

    def _check_geometry(self, t_ns: int, stationary: bool) -> None:
        if self.smoother.n_landmarks > 0 or stationary or self._last_geometry_t is None:
            self._last_geometry_t = t_ns
            return
        gap_s = (t_ns - self._last_geometry_t) / 1e9
        if gap_s > self.params.max_no_landmark_s:
            raise EstimatorFailure(
                f"degenerate geometry: no landmark could be triangulated for {gap_s:.1f} s "
                f"(t={t_ns} ns)"
            )
