"""The pose-covariance convention every estimator reports in, and conversions into it.

Convention: a pose covariance is a ``(6, 6)`` matrix over the error
``[dtheta_W (rad, 3), dp_W (m, 3)]`` of the pose ``T_W_I``, both in the WORLD frame, where
the true pose relates to the estimate by

    R_true = Exp(dtheta_W) @ R_est,        p_true = p_est + dp_W.

Rotation comes first. An :class:`~vio_bench.core.types.Estimate` carries one per trajectory
pose, ``(N, 6, 6)``, at the trajectory's stamps (IMU clock).

Filters and smoothers often keep the rotation error on the right, in the body frame
(``R_true = R_est @ Exp(dtheta_B)``). Since ``R Exp(d) = Exp(R d) R``,
``dtheta_W = R_est @ dtheta_B``; the helpers below apply that to a covariance, so no estimator
rederives it.
"""

from __future__ import annotations

import numpy as np

#: Size of a pose covariance, and its rotation and position blocks.
POSE_COV_DIM = 6
ROT = slice(0, 3)
POS = slice(3, 6)


def _blockdiag(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``(..., 6, 6)`` block-diagonal matrices of two ``(..., 3, 3)`` stacks."""
    shape = np.broadcast_shapes(A.shape[:-2], B.shape[:-2])
    out = np.zeros(shape + (6, 6))
    out[..., ROT, ROT] = A
    out[..., POS, POS] = B
    return out


def _transform(cov: np.ndarray, J: np.ndarray) -> np.ndarray:
    return J @ cov @ np.swapaxes(J, -1, -2)


def world_from_body_rotation(cov_B: np.ndarray, R_W_I: np.ndarray) -> np.ndarray:
    """World-frame pose covariance of one whose rotation error is in the body frame.

    Convention: the input is over ``[dtheta_B, dp_W]`` with ``R_true = R_est @ Exp(dtheta_B)``
    and ``p_true = p_est + dp_W`` (position error already in W, as in most error-state
    filters); the output is in this module's convention:
    ``blockdiag(R, I) @ cov_B @ blockdiag(R, I).T``.

    Args:
        cov_B: ``(6, 6)`` or ``(N, 6, 6)``.
        R_W_I: ``(3, 3)`` or ``(N, 3, 3)`` estimated attitudes.

    Returns:
        ``(6, 6)`` or ``(N, 6, 6)``, the same rank as ``cov_B``.
    """
    cov_B = np.asarray(cov_B, dtype=float)
    R = np.asarray(R_W_I, dtype=float)
    return _transform(cov_B, _blockdiag(R, np.broadcast_to(np.eye(3), R.shape)))


def world_from_body_pose(cov_B: np.ndarray, R_W_I: np.ndarray) -> np.ndarray:
    """World-frame pose covariance of one whose rotation and position errors are both in
    the body frame.

    Convention: the input is over ``[dtheta_B, dp_B]`` with ``R_true = R_est @ Exp(dtheta_B)``
    and ``p_true = p_est + R_est @ dp_B`` (to first order GTSAM's ``Pose3`` tangent
    ``[omega, v]`` at the estimate); the output is ``blockdiag(R, R) @ cov_B @
    blockdiag(R, R).T``.

    Args:
        cov_B: ``(6, 6)`` or ``(N, 6, 6)``.
        R_W_I: ``(3, 3)`` or ``(N, 3, 3)`` estimated attitudes.

    Returns:
        ``(6, 6)`` or ``(N, 6, 6)``, the same rank as ``cov_B``.
    """
    cov_B = np.asarray(cov_B, dtype=float)
    R = np.asarray(R_W_I, dtype=float)
    return _transform(cov_B, _blockdiag(R, R))


def pose_covariance_array(cov: np.ndarray, n: int | None = None) -> np.ndarray:
    """``cov`` as a read-only float64 ``(N, 6, 6)`` array, symmetrised.

    Only the shape is checked here; whether each matrix is finite and positive definite is
    decided where it is used (:mod:`vio_bench.metrics.nees`), so a bad covariance never
    costs a run its trajectory.

    Args:
        cov: ``(N, 6, 6)`` (or ``(6, 6)`` for one pose).
        n: the number of poses it must cover, or ``None``.

    Raises:
        ValueError: a shape other than ``(n, 6, 6)``.
    """
    a = np.array(cov, dtype=np.float64, copy=True)
    if a.shape == (POSE_COV_DIM, POSE_COV_DIM):
        a = a[None]
    if a.ndim != 3 or a.shape[1:] != (POSE_COV_DIM, POSE_COV_DIM):
        raise ValueError(f"pose covariance must be (N, 6, 6), got {a.shape}")
    if n is not None and a.shape[0] != n:
        raise ValueError(f"pose covariance has {a.shape[0]} matrices for {n} poses")
    a = 0.5 * (a + np.swapaxes(a, -1, -2))
    a.setflags(write=False)
    return a
