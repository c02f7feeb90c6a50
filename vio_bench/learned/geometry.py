"""Batched, differentiable SO(3)/SE(3) maps on torch tensors (the model's Lie-group layer).

The same conventions as :mod:`vio_bench.core.so3` / :mod:`vio_bench.core.se3`, which are the
numpy reference these functions are tested against.

Convention: ``T_a_b`` maps points from frame b into frame a (``p_a = T_a_b @ p_b``); se(3)
tangent vectors are ordered ``(omega, v)`` (rotation first) and act on the right
(``T @ exp(xi)``); quaternions are ``q_xyzw`` (scalar last). Every function takes any number of
leading batch axes (``(..., 3)``, ``(..., 4, 4)``) and works in the input's dtype; the
small-angle branches use Taylor series so that values and gradients stay finite at 0.
"""

from __future__ import annotations

import torch

# Below this rotation angle (rad) the closed forms switch to Taylor series. The series
# are kept to the theta^4 term, accurate to ~1e-18 there; above it the closed forms lose at
# most ~eps / theta^2 relative accuracy in coefficients that multiply theta^2-sized terms.
SMALL_ANGLE = 1e-3


def hat(w: torch.Tensor) -> torch.Tensor:
    """Skew-symmetric matrices of vectors: ``(..., 3) -> (..., 3, 3)``, ``hat(w) @ v = w x v``."""
    x, y, z = w.unbind(-1)
    o = torch.zeros_like(x)
    return torch.stack(
        [torch.stack([o, -z, y], -1), torch.stack([z, o, -x], -1), torch.stack([-y, x, o], -1)],
        dim=-2,
    )


def vee(W: torch.Tensor) -> torch.Tensor:
    """Inverse of :func:`hat`: ``(..., 3, 3) -> (..., 3)``."""
    return torch.stack([W[..., 2, 1], W[..., 0, 2], W[..., 1, 0]], dim=-1)


def _angle_coeffs(theta2: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``a = sin t / t``, ``b = (1 - cos t) / t^2``, ``c = (t - sin t) / t^3`` of ``t^2``."""
    small = theta2 < SMALL_ANGLE**2
    safe2 = torch.where(small, torch.ones_like(theta2), theta2)
    t = torch.sqrt(safe2)
    s, co = torch.sin(t), torch.cos(t)
    t4 = theta2 * theta2
    a = torch.where(small, 1.0 - theta2 / 6.0 + t4 / 120.0, s / t)
    b = torch.where(small, 0.5 - theta2 / 24.0 + t4 / 720.0, (1.0 - co) / safe2)
    c = torch.where(small, 1.0 / 6.0 - theta2 / 120.0 + t4 / 5040.0, (t - s) / (safe2 * t))
    return a, b, c


def _eye(like: torch.Tensor) -> torch.Tensor:
    return torch.eye(3, dtype=like.dtype, device=like.device).expand(like.shape[:-2] + (3, 3))


def so3_exp(w: torch.Tensor) -> torch.Tensor:
    """Rotation matrices of rotation vectors (Rodrigues): ``(..., 3) -> (..., 3, 3)``.

    Args:
        w: ``(..., 3)`` rotation vectors, radians.
    """
    a, b, _ = _angle_coeffs((w * w).sum(-1))
    W = hat(w)
    return _eye(W) + a[..., None, None] * W + b[..., None, None] * (W @ W)


def matrix_to_quat(R: torch.Tensor) -> torch.Tensor:
    """Unit quaternions ``q_xyzw`` with ``w >= 0`` of rotation matrices ``(..., 3, 3) -> (..., 4)``.

    Shepperd's method: each of the four candidate formulas is computed and the one with the
    largest pivot is selected, so the division is always by a number ``>= 1``.
    """
    r = R
    tr = r[..., 0, 0] + r[..., 1, 1] + r[..., 2, 2]
    diag = torch.stack([r[..., 0, 0], r[..., 1, 1], r[..., 2, 2], tr], dim=-1)
    eps = torch.finfo(R.dtype).eps
    cands = []
    for c in range(3):
        i, j, k = c, (c + 1) % 3, (c + 2) % 3
        s = 2.0 * torch.sqrt(torch.clamp(1.0 + r[..., i, i] - r[..., j, j] - r[..., k, k], min=eps))
        q = [None] * 4
        q[i] = 0.25 * s
        q[j] = (r[..., j, i] + r[..., i, j]) / s
        q[k] = (r[..., k, i] + r[..., i, k]) / s
        q[3] = (r[..., k, j] - r[..., j, k]) / s
        cands.append(torch.stack(q, dim=-1))
    s = 2.0 * torch.sqrt(torch.clamp(1.0 + tr, min=eps))
    cands.append(
        torch.stack(
            [
                (r[..., 2, 1] - r[..., 1, 2]) / s,
                (r[..., 0, 2] - r[..., 2, 0]) / s,
                (r[..., 1, 0] - r[..., 0, 1]) / s,
                0.25 * s,
            ],
            dim=-1,
        )
    )
    stacked = torch.stack(cands, dim=-2)  # (..., 4 candidates, 4)
    choice = diag.argmax(-1)
    idx = choice[..., None, None].expand(choice.shape + (1, 4))
    q = torch.gather(stacked, -2, idx).squeeze(-2)
    q = q * torch.where(q[..., 3:4] < 0, -1.0, 1.0)
    return q / torch.linalg.vector_norm(q, dim=-1, keepdim=True)


def quat_to_matrix(q_xyzw: torch.Tensor) -> torch.Tensor:
    """Rotation matrices of quaternions ``(..., 4) -> (..., 3, 3)`` (normalised first)."""
    q = q_xyzw / torch.linalg.vector_norm(q_xyzw, dim=-1, keepdim=True)
    x, y, z, w = q.unbind(-1)
    return torch.stack(
        [
            torch.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            torch.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            torch.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        dim=-2,
    )


def quat_to_rotvec(q_xyzw: torch.Tensor) -> torch.Tensor:
    """Rotation vectors (angle in ``[0, pi]``) of unit quaternions ``(..., 4) -> (..., 3)``."""
    q = q_xyzw * torch.where(q_xyzw[..., 3:4] < 0, -1.0, 1.0)
    v, w = q[..., :3], q[..., 3]
    s2 = (v * v).sum(-1)
    small = s2 < SMALL_ANGLE**2
    s = torch.sqrt(torch.where(small, torch.ones_like(s2), s2))
    # 2 atan(s / w) / s = (2 / w) (1 - r / 3 + r^2 / 5 - ...), r = (s / w)^2
    w_safe = torch.where(small, w, torch.ones_like(w))
    r = s2 / (w_safe * w_safe)
    series = (2.0 / w_safe) * (1.0 - r / 3.0 + r * r / 5.0)
    scale = torch.where(small, series, 2.0 * torch.atan2(s, w) / s)
    return v * scale[..., None]


def so3_log(R: torch.Tensor) -> torch.Tensor:
    """Rotation vectors of rotation matrices ``(..., 3, 3) -> (..., 3)``, norm in ``[0, pi]``.

    Goes through the quaternion, which is stable over the whole range (near pi included).
    """
    return quat_to_rotvec(matrix_to_quat(R))


def make(R: torch.Tensor, p: torch.Tensor) -> torch.Tensor:
    """Homogeneous transforms from rotations ``(..., 3, 3)`` and translations ``(..., 3)``."""
    top = torch.cat([R, p[..., None]], dim=-1)
    bottom = torch.zeros(top.shape[:-2] + (1, 4), dtype=R.dtype, device=R.device)
    bottom[..., 0, 3] = 1.0
    return torch.cat([top, bottom], dim=-2)


def identity(batch: tuple[int, ...], dtype: torch.dtype = torch.float64,
             device: torch.device | str | None = None) -> torch.Tensor:
    """Identity transforms ``batch + (4, 4)``."""
    return torch.eye(4, dtype=dtype, device=device).expand(tuple(batch) + (4, 4)).clone()


def se3_exp(xi: torch.Tensor) -> torch.Tensor:
    """Exponential map ``(..., 6) -> (..., 4, 4)``.

    Args:
        xi: ``(..., 6)`` tangent vectors ``(omega [rad], v [m])``.

    Returns:
        ``(..., 4, 4)`` transforms ``[[exp(omega), V v], [0, 1]]`` with ``V`` the left Jacobian.
    """
    omega, v = xi[..., :3], xi[..., 3:]
    a, b, c = _angle_coeffs((omega * omega).sum(-1))
    W = hat(omega)
    W2 = W @ W
    I = _eye(W)
    R = I + a[..., None, None] * W + b[..., None, None] * W2
    V = I + b[..., None, None] * W + c[..., None, None] * W2
    return make(R, (V @ v[..., None])[..., 0])


def se3_log(T: torch.Tensor) -> torch.Tensor:
    """Logarithm map ``(..., 4, 4) -> (..., 6)`` ordered ``(omega, v)``."""
    omega = so3_log(T[..., :3, :3])
    v = (left_jacobian_inv(omega) @ T[..., :3, 3:4])[..., 0]
    return torch.cat([omega, v], dim=-1)


def left_jacobian_inv(omega: torch.Tensor) -> torch.Tensor:
    """``V^-1`` of :func:`se3_exp` at rotation vectors ``(..., 3)``: the se(3) translation
    part ``v`` whose exponential moves by ``p`` is ``V^-1 p``; ``(..., 3, 3)``."""
    theta2 = (omega * omega).sum(-1)
    small = theta2 < SMALL_ANGLE**2
    safe2 = torch.where(small, torch.ones_like(theta2), theta2)
    half = 0.5 * torch.sqrt(safe2)
    # V^-1 = I - W / 2 + k W^2 with k = (1 - (t/2) cot(t/2)) / t^2
    k = torch.where(
        small,
        1.0 / 12.0 + theta2 / 720.0 + theta2 * theta2 / 30240.0,
        (1.0 - half * torch.cos(half) / torch.sin(half)) / safe2,
    )
    W = hat(omega)
    return _eye(W) - 0.5 * W + k[..., None, None] * (W @ W)


def compose(T_a_b: torch.Tensor, T_b_c: torch.Tensor) -> torch.Tensor:
    """``T_a_c = T_a_b @ T_b_c`` (broadcast over batch axes)."""
    return T_a_b @ T_b_c


def inverse(T: torch.Tensor) -> torch.Tensor:
    """Inverse rigid transforms ``(..., 4, 4)`` (``T_b_a`` from ``T_a_b``)."""
    Rt = T[..., :3, :3].transpose(-1, -2)
    return make(Rt, -(Rt @ T[..., :3, 3:4])[..., 0])


def relative(T_w_a: torch.Tensor, T_w_b: torch.Tensor) -> torch.Tensor:
    """``T_a_b = inv(T_w_a) @ T_w_b``, batched."""
    return compose(inverse(T_w_a), T_w_b)


def quat_distance(q1_xyzw: torch.Tensor, q2_xyzw: torch.Tensor) -> torch.Tensor:
    """Euclidean distance of quaternions up to sign, ``min(|q1 - q2|, |q1 + q2|)``: ``(...)``.

    ``q`` and ``-q`` are the same rotation, so the loss must not punish the sign.
    """
    d_minus = torch.linalg.vector_norm(q1_xyzw - q2_xyzw, dim=-1)
    d_plus = torch.linalg.vector_norm(q1_xyzw + q2_xyzw, dim=-1)
    return torch.minimum(d_minus, d_plus)


def pose_vector(T: torch.Tensor) -> torch.Tensor:
    """The 7-vector ``(p (3), q_xyzw (4))`` of transforms ``(..., 4, 4) -> (..., 7)``."""
    return torch.cat([T[..., :3, 3], matrix_to_quat(T[..., :3, :3])], dim=-1)
