"""``imu-only``: strapdown dead reckoning from the initial state, the IMU floor of every table.

It integrates the IMU with the nominal calibration (gravity from ``seq.calib``, biases from the
initial state, held constant) and ignores the images. It knows nothing of any perturbation,
so its error shows what the IMU alone gives over a sequence; a camera-time perturbation moves
the stamps at which it reports, and nothing else.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from typing import Any

import numpy as np

from vio_bench.baselines.common.integrator import StrapdownIntegrator
from vio_bench.baselines.common.strapdown import ImuBias, NavState
from vio_bench.core.errors import ConfigError
from vio_bench.core.events import FrameEvent, ImuEvent, event_stream
from vio_bench.core.types import Estimate, Sequence
from vio_bench.estimator.initial import DEFAULT_INIT, check_init_mode, initialise
from vio_bench.estimator.output import PoseCollector, check_divergence
from vio_bench.estimator.param_docs import INIT_DOC, MAX_POSITION_DOC
from vio_bench.estimator.params import merge_params

log = logging.getLogger(__name__)


class ImuOnly:
    """Dead reckoning: the IMU pose at every camera frame, integrated causally.

    The estimator consumes :func:`~vio_bench.core.events.event_stream`; at each frame it
    reports the state integrated through the samples up to the frame time (the latest reading
    held over the last partial interval), so a pose never uses data after its stamp.
    """

    name = "imu-only"
    version = "1.0.0"
    reads_images = False  # the runner need not prepare frames for it
    #: A floor row: dead reckoning drifts by design, so the harness reports its error instead of
    #: turning it into a divergence failure (it still fails on NaN or ``max_position_m``).
    divergence_check = False

    def default_params(self) -> dict[str, Any]:
        """Parameters and their defaults (:meth:`describe_params` says what each means)."""
        return {"init": DEFAULT_INIT, "max_position_m": 1.0e6}

    def describe_params(self) -> dict[str, str]:
        """``key -> meaning [unit]`` for every key of :meth:`default_params`."""
        return {
            "init": INIT_DOC,
            "max_position_m": MAX_POSITION_DOC,
        }

    def check_params(self, params: Mapping[str, Any]) -> dict[str, Any]:
        """The defaults merged with ``params``, checked.

        Raises:
            ConfigError: an unknown key or an invalid value.
        """
        p = merge_params(self.default_params(), params, self.name)
        bound = p["max_position_m"]
        if not bound > 0:
            raise ConfigError(f"{self.name}: parameter 'max_position_m' must be > 0, got {bound}")
        check_init_mode(p["init"])
        return p

    def run(self, seq: Sequence, params: Mapping[str, Any]) -> Estimate:
        """Dead-reckon ``seq``.

        Args:
            seq: the sequence (ground truth is used only for the initial state).
            params: overrides of :meth:`default_params` (may be partial).

        Returns:
            ``T_W_I`` at every camera frame from the start frame on (stamps: frame times in the
            IMU clock); extras ``initial_state``, ``n_imu_samples``, ``gravity_W``.

        Raises:
            EstimatorFailure: no ground truth to start from, or divergence (non-finite state,
                position beyond ``max_position_m``).
            ConfigError: invalid parameters.
        """
        p = self.check_params(params)
        bound = p["max_position_m"]
        init = initialise(seq, p["init"])
        start = NavState.from_initial(init.state)
        bias = ImuBias(init.state.gyro_bias, init.state.accel_bias)
        integrator = StrapdownIntegrator(start, seq.calib.gravity_W, bias)
        out = PoseCollector()
        for ev in event_stream(seq):
            if isinstance(ev, ImuEvent):
                integrator.add_imu(ev.t_ns, ev.gyro, ev.accel)
            elif isinstance(ev, FrameEvent) and ev.index >= init.frame_index:
                st = integrator.state_at(ev.t_ns)
                check_divergence(
                    ev.t_ns, st.p_W, {"R_W_I": st.R_W_I, "v_W": st.v_W}, start.p_W, bound
                )
                out.add(ev.t_ns, st.R_W_I, st.p_W)
        log.debug("%s: %d poses from %d IMU samples", seq.id, len(out), integrator.n_samples)
        extras = {
            "initial_state": init.as_extras(),
            "n_imu_samples": int(integrator.n_samples),
            "gravity_W": [float(x) for x in np.asarray(seq.calib.gravity_W)],
        }
        return out.estimate(extras)
