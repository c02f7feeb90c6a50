"""Feature tracks' contributions to an MSCKF update: triangulation, Jacobians, null space.

A track is observed in ``m`` of the window's clones as undistorted normalised coordinates
``(x/z, y/z)``. The feature's world position is triangulated from the clones' current camera
poses and never enters the state: the stacked residual ``r = H_x dx + H_f dp_f + n`` is
multiplied by a basis ``A`` of the left null space of ``H_f`` (``A^T H_f = 0``), leaving
``A^T r = A^T H_x dx + A^T n`` (Mourikis & Roumeliotis, ICRA 2007). With an orthonormal ``A``
the noise stays ``sigma^2 I``.

Every function works on a batch of ``n`` tracks with the same number of observations ``m``
(leading axes ``(n, m)``), so an update costs a few array operations per track length rather
than per track. Jacobians use the clones' first estimates when FEJ is on. Attitude errors are
world-frame (``R_true = Exp(dtheta) R``); the extrinsic's rotation error is in the IMU frame
(``R_I_C_true = Exp(dphi) R_I_C``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vio_bench.core import so3


@dataclass(frozen=True)
class Triangulation:
    """Triangulated features of a batch.

    Attributes:
        p_W: ``(n, 3)`` positions, world frame, m.
        parallax_rad: ``(n,)`` largest angle between a track's first ray and its others.
        ok: ``(n,)`` whether the solution exists (rays not parallel, in front of the cameras
            while refining; the caller checks the final depths).
    """

    p_W: np.ndarray
    parallax_rad: np.ndarray
    ok: np.ndarray


def _projection_jacobian(pc: np.ndarray) -> np.ndarray:
    """``(..., 2, 3)`` Jacobians of ``(x/z, y/z)`` with respect to camera-frame points."""
    iz = 1.0 / pc[..., 2]
    J = np.zeros(pc.shape[:-1] + (2, 3))
    J[..., 0, 0] = iz
    J[..., 1, 1] = iz
    J[..., 0, 2] = -pc[..., 0] * iz * iz
    J[..., 1, 2] = -pc[..., 1] * iz * iz
    return J


def _solve3(A: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Batched 3x3 solves ``A x = b``; singular systems give ``ok = False`` (and ``x = 0``)."""
    try:
        return np.linalg.solve(A, b[..., None])[..., 0], np.ones(len(A), bool)
    except np.linalg.LinAlgError:
        pass
    ok = np.abs(np.linalg.det(A)) > 1e-12 * np.abs(np.einsum("nii->n", A)) ** 3
    A_safe = np.where(ok[:, None, None], A, np.eye(3)[None])
    x = np.linalg.solve(A_safe, b[..., None])[..., 0]
    return np.where(ok[:, None], x, 0.0), ok


def triangulate(
    R_W_C: np.ndarray, p_W_C: np.ndarray, xy: np.ndarray, iterations: int = 2
) -> Triangulation:
    """Least-squares feature positions from ``m >= 2`` camera poses per track.

    The linear solution (closest point to all rays) is refined by Gauss-Newton on the
    normalised-coordinate reprojection error.

    Args:
        R_W_C: ``(n, m, 3, 3)`` camera orientations; p_W_C: ``(n, m, 3)`` camera centres.
        xy: ``(n, m, 2)`` normalised coordinates of the observations.
    """
    n, m = xy.shape[:2]
    b = np.concatenate([xy, np.ones((n, m, 1))], axis=2)
    b /= np.linalg.norm(b, axis=2, keepdims=True)
    b = np.einsum("nmij,nmj->nmi", R_W_C, b)
    cos = np.clip(np.einsum("nmi,ni->nm", b[:, 1:], b[:, 0]), -1.0, 1.0)
    parallax = np.arccos(cos.min(axis=1))
    proj = np.eye(3) - b[..., :, None] * b[..., None, :]
    X, ok = _solve3(proj.sum(axis=1), np.einsum("nmij,nmj->ni", proj, p_W_C))
    R_C_W = np.swapaxes(R_W_C, -1, -2)
    for _ in range(iterations):
        pc = np.einsum("nmij,nmj->nmi", R_C_W, X[:, None] - p_W_C)
        front = np.all(pc[..., 2] > 1e-6, axis=1)
        ok &= front
        pc[..., 2] = np.where(pc[..., 2] > 1e-6, pc[..., 2], 1.0)
        r = (xy - pc[..., :2] / pc[..., 2:3]).reshape(n, 2 * m)
        J = (_projection_jacobian(pc) @ R_C_W).reshape(n, 2 * m, 3)
        Jt = np.swapaxes(J, 1, 2)
        dX, solved = _solve3(Jt @ J, np.einsum("nij,nj->ni", Jt, r))
        ok &= solved
        X = X + dX
    return Triangulation(X, parallax, ok)


@dataclass(frozen=True)
class FeatureJacobians:
    """Stacked residuals and Jacobians of a batch (``2m`` rows per track).

    Attributes:
        r: ``(n, 2m)`` residuals ``z - h(x)``.
        H_pose: ``(n, m, 2, 6)`` Jacobian of each observation with respect to its clone's
            ``[dtheta, dp]``.
        H_calib: ``(n, 2m, 6)`` Jacobian with respect to the extrinsic ``[dphi, dp_I_C]``.
        H_f: ``(n, 2m, 3)`` Jacobian with respect to the feature position.
        depths: ``(n, m)`` depth of the feature in each camera, m.
    """

    r: np.ndarray
    H_pose: np.ndarray
    H_calib: np.ndarray
    H_f: np.ndarray
    depths: np.ndarray


def feature_jacobians(
    X: np.ndarray,
    R_W_I: np.ndarray,
    p_W_I: np.ndarray,
    R_W_I_lin: np.ndarray,
    p_W_I_lin: np.ndarray,
    R_I_C: np.ndarray,
    p_I_C: np.ndarray,
    xy: np.ndarray,
) -> FeatureJacobians:
    """Residuals at the current estimate, Jacobians at the linearisation points.

    Args:
        X: ``(n, 3)`` feature positions, world frame.
        R_W_I, p_W_I: ``(n, m, 3, 3)``, ``(n, m, 3)`` current clone poses (residuals).
        R_W_I_lin, p_W_I_lin: the clone poses to linearise at (first estimates with FEJ).
        R_I_C, p_I_C: the camera-IMU extrinsic.
        xy: ``(n, m, 2)`` observations, normalised coordinates.
    """
    n, m = xy.shape[:2]
    R_C_I = R_I_C.T
    p_I = np.einsum("nmji,nmj->nmi", R_W_I, X[:, None] - p_W_I)
    pc = (p_I - p_I_C) @ R_C_I.T
    r = (xy - pc[..., :2] / pc[..., 2:3]).reshape(n, 2 * m)
    d = X[:, None] - p_W_I_lin
    p_I_lin = np.einsum("nmji,nmj->nmi", R_W_I_lin, d)
    Jp = _projection_jacobian((p_I_lin - p_I_C) @ R_C_I.T)        # (n, m, 2, 3)
    JM = Jp @ (R_C_I @ np.swapaxes(R_W_I_lin, -1, -2))             # d h / d p_f
    H_theta = JM @ so3.hat(d)
    H_pose = np.concatenate([H_theta, -JM], axis=3)                # (n, m, 2, 6)
    JC = Jp @ R_C_I
    H_calib = np.concatenate([JC @ so3.hat(p_I_lin - p_I_C), -JC], axis=3)
    return FeatureJacobians(r, H_pose, H_calib.reshape(n, 2 * m, 6),
                            JM.reshape(n, 2 * m, 3), pc[..., 2])


def left_null_space(H_f: np.ndarray) -> np.ndarray:
    """Orthonormal bases ``A`` (``(n, 2m, 2m - 3)``) with ``A^T H_f = 0`` for each track."""
    Q, _ = np.linalg.qr(H_f, mode="complete")
    return Q[..., 3:]


def project_pose_blocks(A: np.ndarray, H_pose: np.ndarray) -> np.ndarray:
    """``A^T H`` for the block-diagonal pose Jacobian: ``(n, 2m - 3, 6m)``.

    Args:
        A: ``(n, 2m, k)`` null-space bases; H_pose: ``(n, m, 2, 6)``.
    """
    n, m = H_pose.shape[:2]
    Ai = A.reshape(n, m, 2, -1)
    Ho = np.einsum("nmak,nmac->nkmc", Ai, H_pose)
    return Ho.reshape(n, Ho.shape[1], 6 * m)
