"""``zero-motion``: the pose never leaves the initial state, the floor row of every table.

Inside a room its ATE is bounded by the room's size: an estimator that does worse than
standing still has learnt nothing about the motion.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from vio_bench.core.events import FrameEvent, event_stream
from vio_bench.core.types import Estimate, Sequence
from vio_bench.estimator.initial import DEFAULT_INIT, check_init_mode, initialise
from vio_bench.estimator.output import PoseCollector
from vio_bench.estimator.param_docs import INIT_DOC
from vio_bench.estimator.params import merge_params


class ZeroMotion:
    """The initial pose at every camera frame, whatever the sensors say."""

    name = "zero-motion"
    version = "1.0.0"
    reads_images = False  # the runner need not prepare frames for it
    #: A floor row: its error is the size of the motion, so the harness's divergence rule
    #: (ATE above a share of the path length) does not turn it into a failure.
    divergence_check = False

    def default_params(self) -> dict[str, Any]:
        """Parameters and their defaults (:meth:`describe_params` says what each means)."""
        return {"init": DEFAULT_INIT}

    def describe_params(self) -> dict[str, str]:
        """``key -> meaning`` for every key of :meth:`default_params`."""
        return {"init": INIT_DOC + "; only the pose is used, so both modes give the same "
                "poses and differ only in the recorded initial state"}

    def check_params(self, params: Mapping[str, Any]) -> dict[str, Any]:
        """The defaults merged with ``params``, checked.

        Raises:
            ConfigError: an unknown key or an invalid value.
        """
        p = merge_params(self.default_params(), params, self.name)
        check_init_mode(p["init"])
        return p

    def run(self, seq: Sequence, params: Mapping[str, Any]) -> Estimate:
        """Repeat the initial pose.

        Args:
            seq: the sequence (ground truth is used only for the initial pose).
            params: overrides of :meth:`default_params` (may be partial).

        Returns:
            The initial ``T_W_I`` at every camera frame from the start frame on (stamps: frame
            times in the IMU clock); extras ``initial_state``.

        Raises:
            EstimatorFailure: no ground truth to start from.
            ConfigError: invalid parameters.
        """
        p = self.check_params(params)
        init = initialise(seq, p["init"])
        T = np.asarray(init.state.T_W_I)
        out = PoseCollector()
        # the event stream keeps the same frame selection and stamps as every other estimator
        for ev in event_stream(seq):
            if isinstance(ev, FrameEvent) and ev.index >= init.frame_index:
                out.add(ev.t_ns, T[:3, :3], T[:3, 3])
        return out.estimate({"initial_state": init.as_extras()})
