"""SO(3): exponential/logarithm maps and quaternion conversions, vectorised over a batch axis.

Convention: quaternions are ``q_xyzw`` (scalar last, scipy order) everywhere in the library.
``R`` maps vectors from the child frame into the parent frame (``v_a = R_a_b @ v_b``).
Functions accept a single element (``(3,)``, ``(3, 3)``, ``(4,)``) or a batch (``(N, ...)``)
and return the same rank.
"""

from __future__ import annotations

import numpy as np

_EPS = 1e-10


def hat(w: np.ndarray) -> np.ndarray:
    """Skew-symmetric matrix of a vector.

    Args:
        w: ``(..., 3)``.

    Returns:
        ``(..., 3, 3)`` with ``hat(w) @ v == cross(w, v)``.
    """
    w = np.asarray(w, dtype=float)
    W = np.zeros(w.shape[:-1] + (3, 3))
    W[..., 0, 1] = -w[..., 2]
    W[..., 0, 2] = w[..., 1]
    W[..., 1, 0] = w[..., 2]
    W[..., 1, 2] = -w[..., 0]
    W[..., 2, 0] = -w[..., 1]
    W[..., 2, 1] = w[..., 0]
    return W


def vee(W: np.ndarray) -> np.ndarray:
    """Inverse of :func:`hat`: ``(..., 3, 3) -> (..., 3)``."""
    W = np.asarray(W, dtype=float)
    return np.stack([W[..., 2, 1], W[..., 0, 2], W[..., 1, 0]], axis=-1)


def exp(w: np.ndarray) -> np.ndarray:
    """Rotation matrix of a rotation vector (Rodrigues).

    Args:
        w: ``(..., 3)`` rotation vectors in radians.

    Returns:
        ``(..., 3, 3)`` rotation matrices.
    """
    w = np.asarray(w, dtype=float)
    theta2 = np.sum(w * w, axis=-1)
    theta = np.sqrt(theta2)
    small = theta < 1e-5
    safe = np.where(small, 1.0, theta)
    a = np.where(small, 1.0 - theta2 / 6.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - theta2 / 24.0, (1.0 - np.cos(safe)) / (safe * safe))
    W = hat(w)
    I = np.broadcast_to(np.eye(3), W.shape)
    return I + a[..., None, None] * W + b[..., None, None] * (W @ W)


def log(R: np.ndarray) -> np.ndarray:
    """Rotation vector of a rotation matrix, robust near 0 and near pi.

    Args:
        R: ``(..., 3, 3)`` rotation matrices.

    Returns:
        ``(..., 3)`` rotation vectors with norm in ``[0, pi]``.
    """
    # Going through the quaternion is stable over the whole range, including angles near pi.
    return quat_to_rotvec(matrix_to_quat(R))


def quat_to_rotvec(q_xyzw: np.ndarray) -> np.ndarray:
    """Rotation vector of a unit quaternion ``(..., 4) -> (..., 3)``, angle in ``[0, pi]``."""
    q = quat_normalize(q_xyzw)
    q = np.where(q[..., 3:4] < 0, -q, q)
    v = q[..., :3]
    s = np.linalg.norm(v, axis=-1)
    angle = 2.0 * np.arctan2(s, q[..., 3])
    small = s < 1e-8
    scale = np.where(small, 2.0 / np.maximum(q[..., 3], _EPS), angle / np.where(small, 1.0, s))
    return v * scale[..., None]


def rotvec_to_quat(w: np.ndarray) -> np.ndarray:
    """Unit quaternion ``q_xyzw`` of a rotation vector ``(..., 3) -> (..., 4)``."""
    w = np.asarray(w, dtype=float)
    theta = np.linalg.norm(w, axis=-1)
    small = theta < 1e-8
    half = 0.5 * theta
    k = np.where(small, 0.5 - theta**2 / 48.0, np.sin(half) / np.where(small, 1.0, theta))
    return np.concatenate([w * k[..., None], np.cos(half)[..., None]], axis=-1)


def quat_normalize(q_xyzw: np.ndarray) -> np.ndarray:
    """Unit quaternion ``(..., 4)``; raises ``ValueError`` on a zero quaternion."""
    q = np.asarray(q_xyzw, dtype=float)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(n < _EPS):
        raise ValueError("quaternion with zero norm")
    return q / n


def quat_to_matrix(q_xyzw: np.ndarray) -> np.ndarray:
    """Rotation matrix of a quaternion ``(..., 4) -> (..., 3, 3)`` (normalised first)."""
    q = quat_normalize(q_xyzw)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    R = np.empty(q.shape[:-1] + (3, 3))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - z * w)
    R[..., 0, 2] = 2 * (x * z + y * w)
    R[..., 1, 0] = 2 * (x * y + z * w)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - x * w)
    R[..., 2, 0] = 2 * (x * z - y * w)
    R[..., 2, 1] = 2 * (y * z + x * w)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """Unit quaternion ``q_xyzw`` of a rotation matrix ``(..., 3, 3) -> (..., 4)``, ``w >= 0``.

    Uses the largest-diagonal branch (Shepperd) for numerical stability.
    """
    R = np.asarray(R, dtype=float)
    batch = R.shape[:-2]
    Rf = R.reshape(-1, 3, 3)
    tr = np.trace(Rf, axis1=1, axis2=2)
    diag = np.stack([Rf[:, 0, 0], Rf[:, 1, 1], Rf[:, 2, 2], tr], axis=1)
    choice = np.argmax(diag, axis=1)
    q = np.empty((Rf.shape[0], 4))
    for c in range(4):
        m = choice == c
        if not np.any(m):
            continue
        r = Rf[m]
        if c == 3:
            s = np.sqrt(np.maximum(1.0 + diag[m, 3], _EPS)) * 2.0
            q[m, 3] = 0.25 * s
            q[m, 0] = (r[:, 2, 1] - r[:, 1, 2]) / s
            q[m, 1] = (r[:, 0, 2] - r[:, 2, 0]) / s
            q[m, 2] = (r[:, 1, 0] - r[:, 0, 1]) / s
        else:
            i, j, k = c, (c + 1) % 3, (c + 2) % 3
            s = np.sqrt(np.maximum(1.0 + r[:, i, i] - r[:, j, j] - r[:, k, k], _EPS)) * 2.0
            q[m, i] = 0.25 * s
            q[m, j] = (r[:, j, i] + r[:, i, j]) / s
            q[m, k] = (r[:, k, i] + r[:, i, k]) / s
            q[m, 3] = (r[:, k, j] - r[:, j, k]) / s
    q = np.where(q[:, 3:4] < 0, -q, q)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return q.reshape(batch + (4,))


def quat_multiply(q1_xyzw: np.ndarray, q2_xyzw: np.ndarray) -> np.ndarray:
    """Hamilton product ``q1 * q2`` (rotation ``q2`` first, then ``q1``), ``(..., 4)``."""
    a = np.asarray(q1_xyzw, dtype=float)
    b = np.asarray(q2_xyzw, dtype=float)
    x1, y1, z1, w1 = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    x2, y2, z2, w2 = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return np.stack(
        [
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        ],
        axis=-1,
    )


def quat_conjugate(q_xyzw: np.ndarray) -> np.ndarray:
    """Conjugate (inverse of a unit quaternion), ``(..., 4)``."""
    q = np.array(q_xyzw, dtype=float, copy=True)
    q[..., :3] *= -1.0
    return q


def quat_wxyz_to_xyzw(q_wxyz: np.ndarray) -> np.ndarray:
    """Reorder scalar-first quaternions (EuRoC, GTSAM) to the library's ``q_xyzw``."""
    q = np.asarray(q_wxyz, dtype=float)
    return np.concatenate([q[..., 1:4], q[..., 0:1]], axis=-1)


def quat_xyzw_to_wxyz(q_xyzw: np.ndarray) -> np.ndarray:
    """Reorder the library's ``q_xyzw`` to scalar-first ``q_wxyz`` (EuRoC, GTSAM)."""
    q = np.asarray(q_xyzw, dtype=float)
    return np.concatenate([q[..., 3:4], q[..., 0:3]], axis=-1)


def slerp(q0_xyzw: np.ndarray, q1_xyzw: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Spherical linear interpolation, element-wise over a batch.

    Args:
        q0_xyzw: ``(N, 4)`` start quaternions.
        q1_xyzw: ``(N, 4)`` end quaternions.
        s: ``(N,)`` fractions in ``[0, 1]``.

    Returns:
        ``(N, 4)`` unit quaternions along the shorter arc.
    """
    q0 = quat_normalize(q0_xyzw)
    q1 = quat_normalize(q1_xyzw)
    s = np.asarray(s, dtype=float)
    dot = np.sum(q0 * q1, axis=-1)
    q1 = np.where(dot[..., None] < 0, -q1, q1)
    dot = np.abs(dot)
    close = dot > 0.9995
    omega = np.arccos(np.clip(dot, -1.0, 1.0))
    sin_omega = np.where(close, 1.0, np.sin(omega))
    w0 = np.where(close, 1.0 - s, np.sin((1.0 - s) * omega) / sin_omega)
    w1 = np.where(close, s, np.sin(s * omega) / sin_omega)
    return quat_normalize(w0[..., None] * q0 + w1[..., None] * q1)


def angle_between(R_a: np.ndarray, R_b: np.ndarray) -> np.ndarray:
    """Geodesic angle (radians) between rotations, ``(..., 3, 3) -> (...)``."""
    R_ab = np.swapaxes(R_a, -1, -2) @ R_b
    c = (np.trace(R_ab, axis1=-2, axis2=-1) - 1.0) / 2.0
    return np.arccos(np.clip(c, -1.0, 1.0))


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation ``R`` with ``R a`` along ``b`` (``(3,)`` vectors, any length);
    for opposite vectors, a half turn about an axis perpendicular to ``a``."""
    a = np.asarray(a, dtype=float) / np.linalg.norm(a)
    b = np.asarray(b, dtype=float) / np.linalg.norm(b)
    axis = np.cross(a, b)
    s = float(np.linalg.norm(axis))
    if s < 1e-12:
        if float(a @ b) > 0:
            return np.eye(3)
        axis = np.cross(a, np.eye(3)[int(np.argmin(np.abs(a)))])
        return exp(axis / np.linalg.norm(axis) * np.pi)
    return exp(axis / s * np.arctan2(s, float(a @ b)))


def project_to_so3(M: np.ndarray) -> np.ndarray:
    """Nearest rotation matrix (SVD) to ``(..., 3, 3)`` matrices."""
    U, _, Vt = np.linalg.svd(M)
    d = np.sign(np.linalg.det(U @ Vt))
    D = np.zeros(U.shape)
    D[..., 0, 0] = 1.0
    D[..., 1, 1] = 1.0
    D[..., 2, 2] = d
    return U @ D @ Vt


def is_rotation(R: np.ndarray, tol: float = 1e-6) -> bool:
    """True when ``R`` (``(3, 3)`` or batch) is orthonormal with determinant +1 within ``tol``."""
    R = np.asarray(R, dtype=float)
    eye = np.eye(3)
    orth = np.abs(np.swapaxes(R, -1, -2) @ R - eye).max() <= tol
    return bool(orth and np.all(np.abs(np.linalg.det(R) - 1.0) <= tol))
