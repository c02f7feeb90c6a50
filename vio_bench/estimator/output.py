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
        self._start = time.perf_counter()

    def __len__(self) -> int:
        return len(self._t)

    def add(self, t_ns: int, R_W_I: np.ndarray, p_W: np.ndarray) -> None:
        """Record the pose ``T_W_I`` at ``t_ns`` (IMU clock); stamps must increase."""
        t = int(t_ns)
        if self._t and t <= self._t[-1]:
            raise ValueError(f"pose stamp {t} ns does not follow {self._t[-1]} ns")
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
        """An ``"ok"`` estimate of the poses so far.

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
        )
