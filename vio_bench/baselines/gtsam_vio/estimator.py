"""``gtsam-vio`` and ``gtsam-vio-calib``: tightly coupled keyframe VIO on GTSAM (OKVIS stand-in).

The estimator consumes the sequence's time-ordered event stream. IMU samples are
preintegrated since the latest keyframe; each frame is tracked by the shared front-end
(seeded with the gyro-predicted rotation); keyframes go to the sliding-window smoother
(:mod:`~vio_bench.baselines.gtsam_vio.backend`); the pose reported for a keyframe is the
smoother's optimum right after it, the pose of any other frame is the IMU prediction from the
latest keyframe. Every pose therefore uses only data up to its own stamp.

Beyond the sliding window itself: keyframes are dense for the first ``startup_s`` seconds
(so the first landmarks are triangulated before IMU errors grow); keyframes whose images
show no translation get zero-velocity constraints (``zupt``); and the run fails with a reason
on lost tracking, a long stretch without any landmark (degenerate geometry), GTSAM numerical
errors, or divergence (non-finite or implausible states, or images that keep contradicting
the estimate).
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from typing import Any

import numpy as np

from vio_bench.baselines.gtsam_vio.imu import effective_noise
from vio_bench.baselines.gtsam_vio.params import (
    default_params,
    param_docs,
    params_doc,
    split_params,
)
from vio_bench.baselines.gtsam_vio.pipeline import VioPipeline
from vio_bench.core.events import FrameEvent, ImuEvent, event_stream
from vio_bench.core.types import Calibration, Estimate, PinholeCamera, Sequence
from vio_bench.estimator.initial import Initialisation, check_init_mode, initialise
from vio_bench.estimator.output import PoseCollector
from vio_bench.estimator.params import merge_params

log = logging.getLogger(__name__)


def _camera_for_images(seq: Sequence) -> PinholeCamera:
    cam = seq.calib.camera
    w, h = seq.camera.width, seq.camera.height
    if (cam.width, cam.height) != (w, h):
        log.warning(
            "%s: calibration is for %dx%d images, frames are %dx%d; scaling the intrinsics",
            seq.id, cam.width, cam.height, w, h,
        )
        cam = cam.scaled(w, h)
    return cam


class GtsamVio:
    """Tightly coupled VIO with the nominal camera-IMU extrinsic (``gtsam-vio``)."""

    name = "gtsam-vio"
    version = "1.0.0"
    estimate_extrinsic = False

    def default_params(self) -> dict[str, Any]:
        """Flat parameter dict (strings from the command line are converted on ``run``).

        Keys, as ``key (type, default): meaning``:

        {table}
        """
        return default_params()

    def describe_params(self) -> dict[str, str]:
        """``key -> meaning [unit]`` for every key of :meth:`default_params`."""
        return param_docs()

    def check_params(self, params: Mapping[str, Any]) -> dict[str, Any]:
        """The defaults merged with ``params``, checked.

        Raises:
            ConfigError: an unknown key or an invalid value.
        """
        merged = merge_params(self.default_params(), params, self.name)
        check_init_mode(merged["init"])
        split_params(merged)
        return merged

    def run(self, seq: Sequence, params: Mapping[str, Any]) -> Estimate:
        """Estimate ``T_W_I`` at every camera frame of ``seq`` from its start frame on.

        Args:
            seq: the sequence; ground truth is used only for the initial state.
            params: overrides of :meth:`default_params` (strings are converted).

        Returns:
            The estimate; ``timing`` has ``frontend``, ``backend`` and ``total`` seconds;
            ``extras`` the initial state, keyframe/landmark counts, the IMU noise used and
            the extrinsic (``T_I_C_est`` row-major 16 floats, ``calib_rot_change_deg``,
            ``calib_trans_change_m``).

        Raises:
            EstimatorFailure: lost tracking, degenerate geometry, numerical failure or
                divergence, with the reason.
            ConfigError: invalid parameters.
        """
        merged = self.check_params(params)
        fe_params, be_params = split_params(merged)
        init = initialise(seq, merged["init"])
        camera = _camera_for_images(seq)
        calib = seq.calib if camera is seq.calib.camera else seq.calib.with_(camera=camera)
        pipe = VioPipeline(
            calib, init.state, fe_params, be_params, estimate_extrinsic=self.estimate_extrinsic
        )
        out = PoseCollector()
        last = len(seq.camera) - 1
        for ev in event_stream(seq):
            if isinstance(ev, ImuEvent):
                pipe.on_imu(ev.t_ns, ev.gyro, ev.accel)
            elif isinstance(ev, FrameEvent) and ev.index >= init.frame_index:
                state = pipe.on_image(ev.t_ns, ev.index, ev.image())
                out.add(ev.t_ns, state.T_W_I[:3, :3], state.T_W_I[:3, 3])
                if ev.index >= last:
                    break  # later IMU samples cannot change any reported pose
        timing = {"frontend": pipe.time_frontend, "backend": pipe.time_backend}
        return out.estimate(self._extras(init, pipe, calib), timing)

    def _extras(self, init: Initialisation, pipe: VioPipeline, calib: Calibration) -> dict:
        smoother = pipe.smoother
        counts = pipe.feature_counts
        T = smoother.T_I_C()
        rot, trans = smoother.cam.change(smoother.values)
        noise = effective_noise(calib, smoother.params)
        return {
            "initial_state": init.as_extras(),
            "n_keyframes": int(smoother.window[-1][0] + 1) if smoother.window else 0,
            "n_landmarks_created": int(smoother.n_landmarks_created),
            "n_outlier_observations": int(smoother.n_outliers_removed),
            "n_zupt_keyframes": int(pipe.n_zupt),
            "n_marginal_fallbacks": int(smoother.n_marginal_fallbacks),
            "mean_features": float(np.mean(counts)) if counts else 0.0,
            "estimate_extrinsic": bool(self.estimate_extrinsic),
            "T_I_C_est": [float(x) for x in T.reshape(-1)],
            "calib_rot_change_deg": rot,
            "calib_trans_change_m": trans,
            "imu_noise": dict(vars(noise)),
        }


GtsamVio.default_params.__doc__ = GtsamVio.default_params.__doc__.replace(
    "{table}", params_doc().replace("\n", "\n        ")
)


class GtsamVioCalib(GtsamVio):
    """The same estimator with ``T_I_C`` estimated online from the nominal value
    (``gtsam-vio-calib``)."""

    name = "gtsam-vio-calib"
    version = "1.0.0"
    estimate_extrinsic = True
