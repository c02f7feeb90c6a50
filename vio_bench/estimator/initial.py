"""The initial-state policy every estimator shares: where it starts and what it is told.

Modes (the ``init`` parameter of an estimator):

- ``"groundtruth"`` (default): the ground-truth pose, velocity and IMU biases at the first
  camera frame (:meth:`Sequence.initial_state`).
- ``"groundtruth-pose-only"``: the ground-truth pose at the first camera frame; velocity and
  biases start at zero (the estimator must find them itself).

The start frame is the first camera frame whose time (IMU clock, per the calibration) lies
inside the ground truth's span; estimators give no pose for frames before it (normally there
are none). The chosen state is recorded in the estimate's extras under ``"initial_state"``
(:meth:`Initialisation.as_extras`), so every result row says how its run started.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vio_bench.core import so3
from vio_bench.core.errors import ConfigError, EstimatorFailure
from vio_bench.core.types import InitialState, Sequence

INIT_MODES = ("groundtruth", "groundtruth-pose-only")
DEFAULT_INIT = "groundtruth"


@dataclass(frozen=True, eq=False)
class Initialisation:
    """The state an estimator starts from and where it came from.

    Attributes:
        state: pose, velocity and biases at ``state.t_ns`` (IMU clock).
        frame_index: index of the camera frame the state belongs to.
        mode: the policy that produced it (one of :data:`INIT_MODES`).
    """

    state: InitialState
    frame_index: int
    mode: str

    @property
    def t_ns(self) -> int:
        return int(self.state.t_ns)

    def as_extras(self) -> dict[str, object]:
        """JSON-serialisable record for ``Estimate.extras["initial_state"]``.

        Returns:
            ``{"source", "mode", "t_ns", "frame_index", "p_W", "q_xyzw", "v_W", "gyro_bias",
            "accel_bias"}``; vectors as lists of floats.
        """
        T = np.asarray(self.state.T_W_I)
        return {
            "source": self.state.source,
            "mode": self.mode,
            "t_ns": self.t_ns,
            "frame_index": int(self.frame_index),
            "p_W": [float(x) for x in T[:3, 3]],
            "q_xyzw": [float(x) for x in so3.matrix_to_quat(T[:3, :3])],
            "v_W": [float(x) for x in self.state.v_W],
            "gyro_bias": [float(x) for x in self.state.gyro_bias],
            "accel_bias": [float(x) for x in self.state.accel_bias],
        }


def check_init_mode(mode: str) -> None:
    """Raise :class:`ConfigError` unless ``mode`` is one of :data:`INIT_MODES`."""
    if mode not in INIT_MODES:
        raise ConfigError(f"parameter 'init': unknown mode {mode!r}; expected one of {INIT_MODES}")


def initialise(seq: Sequence, mode: str = DEFAULT_INIT) -> Initialisation:
    """Choose the start frame and state of ``seq`` under the policy ``mode``.

    Args:
        seq: the sequence; it must have ground truth.
        mode: one of :data:`INIT_MODES`.

    Returns:
        The initialisation at the first camera frame inside the ground truth's span.

    Raises:
        ConfigError: unknown ``mode``.
        EstimatorFailure: no ground truth, no frame inside its span, or a non-finite state.
    """
    check_init_mode(mode)
    if seq.groundtruth is None or len(seq.groundtruth.trajectory) == 0:
        raise EstimatorFailure(
            f"sequence {seq.id} has no ground truth to take the initial state from "
            f"(init={mode!r} needs it)"
        )
    if len(seq.camera) == 0:
        raise EstimatorFailure(f"sequence {seq.id} has no camera frames to start at")
    gt_t = seq.groundtruth.trajectory.t_ns
    t_frames = seq.camera_t_imu_ns()
    inside = np.flatnonzero((t_frames >= gt_t[0]) & (t_frames <= gt_t[-1]))
    if inside.size == 0:
        raise EstimatorFailure(
            f"sequence {seq.id}: no camera frame (IMU clock) inside the ground-truth span "
            f"[{gt_t[0]}, {gt_t[-1]}] ns"
        )
    k = int(inside[0])
    gt_state = seq.initial_state(int(t_frames[k]))
    if mode == "groundtruth":
        state = gt_state
    else:
        state = InitialState(
            gt_state.t_ns, gt_state.T_W_I, np.zeros(3), np.zeros(3), np.zeros(3), mode
        )
    values = (state.T_W_I, state.v_W, state.gyro_bias, state.accel_bias)
    if not all(np.all(np.isfinite(v)) for v in values):
        raise EstimatorFailure(f"sequence {seq.id}: initial state at frame {k} is not finite")
    return Initialisation(state, k, mode)
