"""``vo-mono``: the vision-only classical row — monocular odometry with its scale fixed once.

Monocular odometry knows lengths only up to a scale. This estimator fixes it, and places the
visual frame in W, once from ground truth at the start: the first session's visual frame V
is put at the ground-truth camera pose of its reference keyframe, and one VO unit is set to the
ground-truth distance between the camera at that keyframe and at the frame where the session
started (its second keyframe). Nothing later uses ground truth. If tracking is lost and a new
session starts, its frame is placed at this estimator's own pose of the new reference
keyframe and its unit comes from the speed over the last frames of the previous session
(constant-speed assumption).

Poses are reported for the IMU frame, ``T_W_I = T_W_C @ inv(T_I_C)`` with the nominal
calibration; before the first session starts and while tracking is lost the last pose is
held (the initial state's pose at first).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Mapping
from typing import Any

import numpy as np

from vio_bench.baselines.vo_mono.params import (
    build_vo,
    check_vo_params,
    vo_default_params,
    vo_param_docs,
)
from vio_bench.core import se3
from vio_bench.core.errors import EstimatorFailure
from vio_bench.core.events import FrameEvent, event_stream
from vio_bench.core.types import Estimate, Sequence
from vio_bench.estimator.initial import DEFAULT_INIT, check_init_mode, initialise
from vio_bench.estimator.output import PoseCollector
from vio_bench.estimator.param_docs import INIT_DOC
from vio_bench.estimator.params import merge_params

log = logging.getLogger(__name__)

_SPEED_WINDOW = 5  # frames over which the speed of a lost session is measured


def scaled_pose(T_V_C: np.ndarray, metres_per_unit: float) -> np.ndarray:
    """``T_V_C`` with its translation converted from VO units to metres."""
    T = np.array(T_V_C, dtype=float, copy=True)
    T[:3, 3] *= metres_per_unit
    return T


class VoMono:
    """Monocular visual odometry (essential matrix start, PnP on a local map), no IMU."""

    name = "vo-mono"
    version = "1.2.0"

    def default_params(self) -> dict[str, Any]:
        """Parameters and their defaults: ``init``, then the odometry's ``vo_*``
        (:class:`~vio_bench.baselines.vo_mono.odometry.VoParams`) and the tracker's
        ``frontend_*`` (:class:`~vio_bench.baselines.frontend.FrontendParams`).
        :meth:`describe_params` says what each means, with its unit."""
        return {"init": DEFAULT_INIT, **vo_default_params()}

    def describe_params(self) -> dict[str, str]:
        """``key -> meaning [unit]`` for every key of :meth:`default_params`."""
        return {"init": INIT_DOC + "; gives the pose held before the first session",
                **vo_param_docs()}

    def check_params(self, params: Mapping[str, Any]) -> dict[str, Any]:
        """The defaults merged with ``params``, checked.

        Raises:
            ConfigError: an unknown key or an invalid value.
        """
        p = merge_params(self.default_params(), params, self.name)
        check_init_mode(p["init"])
        check_vo_params(p)
        return p

    def run(self, seq: Sequence, params: Mapping[str, Any]) -> Estimate:
        """Run the odometry over ``seq``.

        Args:
            seq: the sequence; ground truth gives the initial pose and the first session's
                frame and scale (see the module docstring).
            params: overrides of :meth:`default_params`.

        Returns:
            ``T_W_I`` at every frame from the start frame on (IMU clock); extras
            ``initial_state``, ``scale_source``, ``metres_per_unit`` (first session),
            ``n_sessions``, ``n_lost``, ``n_frames_without_pose``; timing (s) ``image_load``,
            ``vo``.

        Raises:
            EstimatorFailure: no ground truth, ground truth not covering the first session, or
                an odometry that never initialised.
        """
        p = self.check_params(params)
        init = initialise(seq, p["init"])
        vo = build_vo(seq, p)
        gt = seq.groundtruth.trajectory  # initialise() checked it exists
        T_I_C = seq.calib.T_I_C
        T_C_I = se3.inverse(T_I_C)
        T_W_C = np.asarray(init.state.T_W_I) @ T_I_C
        history: dict[int, np.ndarray] = {}
        recent: list[tuple[int, np.ndarray]] = []  # (t_ns, p_W_C) of the current session
        T_W_V = np.eye(4)
        unit = 1.0
        first_unit: float | None = None
        n_sessions = 0
        n_no_pose = 0
        t_vo = t_load = 0.0
        out = PoseCollector()
        for ev in event_stream(seq, t_end_ns=int(seq.camera_t_imu_ns()[-1])):
            if not isinstance(ev, FrameEvent) or ev.index < init.frame_index:
                continue
            tic = time.perf_counter()
            image = ev.image()
            toc = time.perf_counter()
            res = vo.process(image, ev.t_ns, ev.index)
            t_load += toc - tic
            t_vo += time.perf_counter() - toc
            if res.event == "init":
                if n_sessions == 0:
                    T_W_V, unit = _oracle_frame(gt, res.ref_t_ns, ev.t_ns, T_I_C, res.T_V_C)
                    first_unit = unit
                else:
                    T_W_V = history.get(res.ref_index, T_W_C)
                    unit = _speed_unit(recent, res.ref_t_ns, ev.t_ns, res.T_V_C, unit)
                n_sessions += 1
                recent = []
            if res.T_V_C is not None:
                T_W_C = T_W_V @ scaled_pose(res.T_V_C, unit)
                recent = (recent + [(ev.t_ns, T_W_C[:3, 3].copy())])[-_SPEED_WINDOW:]
            else:
                n_no_pose += 1
            history[ev.index] = T_W_C
            history.pop(ev.index - 4 * vo.params.init_max_frames, None)
            T_W_I = T_W_C @ T_C_I
            out.add(ev.t_ns, T_W_I[:3, :3], T_W_I[:3, 3])
        if n_sessions == 0:
            raise EstimatorFailure(
                f"the odometry never initialised: no pose in {len(out)} frames (too little "
                "parallax between the first frames?)")
        extras = {
            "initial_state": init.as_extras(),
            "scale_source": "groundtruth-first-baseline",
            "metres_per_unit": first_unit,
            "n_sessions": n_sessions,
            "n_lost": vo.n_sessions_lost,
            "n_frames_without_pose": n_no_pose,
        }
        log.debug("%s: %d sessions, %d frames without pose", seq.id, n_sessions, n_no_pose)
        return out.estimate(extras, {"image_load": t_load, "vo": t_vo})


def _oracle_frame(
    gt: Any, t_ref_ns: int, t_ns: int, T_I_C: np.ndarray, T_V_C: np.ndarray
) -> tuple[np.ndarray, float]:
    """Visual frame pose and metres per VO unit from ground truth at the first two keyframes."""
    t = np.array([t_ref_ns, t_ns], dtype=np.int64)
    if not np.all(gt.covers(t)):
        raise EstimatorFailure(
            f"ground truth does not cover the first VO session's keyframes at {t.tolist()} ns"
        )
    T_W_C = gt.interpolate(t).as_matrices() @ T_I_C
    baseline_m = float(np.linalg.norm(T_W_C[1, :3, 3] - T_W_C[0, :3, 3]))
    units = float(np.linalg.norm(T_V_C[:3, 3]))
    if units <= 0:
        raise EstimatorFailure("VO session started with a zero baseline")
    return T_W_C[0], baseline_m / units


def _speed_unit(
    recent: list[tuple[int, np.ndarray]], t_ref_ns: int, t_ns: int, T_V_C: np.ndarray,
    fallback: float,
) -> float:
    """Metres per VO unit of a new session, assuming the speed of the lost one carried on."""
    units = float(np.linalg.norm(T_V_C[:3, 3]))
    if len(recent) < 2 or units <= 0:
        return fallback
    dt = (recent[-1][0] - recent[0][0]) * 1e-9
    if dt <= 0:
        return fallback
    speed = float(np.linalg.norm(recent[-1][1] - recent[0][1])) / dt
    baseline_m = speed * (t_ns - t_ref_ns) * 1e-9
    return baseline_m / units if baseline_m > 0 else fallback
