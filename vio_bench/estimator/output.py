"""Collecting an estimator's per-frame poses into an Estimate, with divergence checks."""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import Any

import numpy as np

from vio_bench.core import so3
from vio_bench.core.errors import EstimatorFailure
from vio_bench.core.trajectory import Trajectory
from vio_bench.core.types import Estimate


def check_divergence(
    t_ns: int,
    p_W: np.ndarray,
    values: Mapping[str, np.ndarray],
    origin_W: np.ndarray,
    max_distance_m: float,
) -> None:
    """Raise :class:`EstimatorFailure` on non-finite values or a position far from the origin.

    Args:
        t_ns: stamp of the state, for the message.
        p_W: ``(3,)`` estimated position, m.
        values: other arrays of the state that must be finite, by name (e.g. ``{"v_W": v}``).
        origin_W: ``(3,)`` reference position (normally the initial one), m.
        max_distance_m: largest allowed ``|p_W - origin_W|``.
    """
    for name, v in {"p_W": p_W, **values}.items():
        if not np.all(np.isfinite(v)):
            raise EstimatorFailure(f"diverged at t={t_ns} ns: {name} is not finite")
    d = float(np.linalg.norm(np.asarray(p_W) - np.asarray(origin_W)))
    if d > max_distance_m:
        raise EstimatorFailure(
            f"diverged at t={t_ns} ns: position {d:.3g} m from the start "
            f"(bound max_position_m={max_distance_m:g})"
        )


class PoseCollector:
    """Accumulates one pose per processed frame and builds the :class:`Estimate`.

    Also keeps a wall clock from construction, reported as ``timing["total"]``.
    """

    def __init__(self) -> None:
        self._t: list[int] = []
        self._p: list[np.ndarray] = []
        self._R: list[np.ndarray] = []
        self._cov: list[np.ndarray] = []
        self._start = time.perf_counter()

    def __len__(self) -> int:
        return len(self._t)

    def add(
        self, t_ns: int, R_W_I: np.ndarray, p_W: np.ndarray, cov: np.ndarray | None = None
    ) -> None:
        """Record the pose ``T_W_I`` at ``t_ns`` (IMU clock); stamps must increase.

        Args:
            t_ns: stamp, IMU clock.
            R_W_I: ``(3, 3)`` attitude.
            p_W: ``(3,)`` position, m.
            cov: ``(6, 6)`` covariance of this pose in the convention of
                :mod:`vio_bench.core.covariance` (world-frame ``[dtheta_W, dp_W]``; convert
                a body-frame one with its helpers), or ``None``. Either every pose of a run
                has one or none has. Only its shape is checked here: a covariance that is
                not finite or not positive definite makes the run's NEES null at
                evaluation, never a failed run.

        Raises:
            ValueError: a stamp that does not increase, a covariance that is not ``(6, 6)``,
                or poses with and without a covariance in one run.
        """
        t = int(t_ns)
        if self._t and t <= self._t[-1]:
            raise ValueError(f"pose stamp {t} ns does not follow {self._t[-1]} ns")
        if self._t and (cov is None) != (len(self._cov) == 0):
            raise ValueError(
                f"pose at {t} ns {'has no' if cov is None else 'has a'} covariance, unlike the "
                f"{len(self._t)} before it: give every pose a covariance or none")
        if cov is not None:
            c = np.array(cov, dtype=np.float64)
            if c.shape != (6, 6):
                raise ValueError(f"pose covariance at {t} ns must be (6, 6), got {c.shape}")
            self._cov.append(c)
        self._t.append(t)
        self._R.append(np.array(R_W_I, dtype=np.float64).reshape(3, 3))
        self._p.append(np.array(p_W, dtype=np.float64).reshape(3))

    def trajectory(self) -> Trajectory:
        """The poses so far as a ``T_W_I`` trajectory."""
        if not self._t:
            return Trajectory(np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 4)))
        q = so3.matrix_to_quat(np.stack(self._R))
        return Trajectory(np.array(self._t, dtype=np.int64), np.stack(self._p), q)

    def estimate(
        self, extras: Mapping[str, Any] | None = None, timing: Mapping[str, float] | None = None
    ) -> Estimate:
        """An ``"ok"`` estimate of the poses so far (with their covariances, if given).

        Args:
            extras: JSON-serialisable estimator outputs for the result row.
            timing: extra named wall-time totals, s; ``"total"`` is added.
        """
        total = time.perf_counter() - self._start
        return Estimate(
            self.trajectory(),
            status="ok",
            timing={**(timing or {}), "total": total},
            extras=dict(extras or {}),
            pose_covariance=self.pose_covariance(),
        )

    def pose_covariance(self) -> np.ndarray | None:
        """``(N, 6, 6)`` covariances of the poses so far, or ``None`` when they have none."""
        if not self._cov:
            return None
        return np.stack(self._cov)
