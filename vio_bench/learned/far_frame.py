"""The far frame (``far_gap``): the frame ``far_gap`` frames back, with the rotation since
then removed, paired with the current frame.

A frame pair 50 ms apart shows about a pixel of translation parallax at 96 x 128; the frame
``N`` pairs back shows about ``N`` times as much. Its rotation relative to the current frame
is taken off by the homography at infinity, ``u_far = K R_Cfar_Ccur K^-1 u_cur``, with the
rotation from the gyro prior of the ``N`` pairs and the nominal calibration (``K`` at the model
input size, ``R_I_C``). What remains is the translation (and the gyro's error). Lens
distortion is not modelled (a pinhole warp).

The state carries the last ``N - 1`` frames, gyro rotations and composed poses, so a run frame
by frame gives the same outputs as one long window. A lane that starts (or restarts) uses its
first frame as the far frame until it has ``N`` frames behind it. Training with a calibration
augmentation drawn per window (``augment_every = "window"``) carries the history across
draws, so a far pair may mix two draws; the default, one draw per sequence pass, does not.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from vio_bench.learned import geometry as lie


def camera_matrices(K: np.ndarray, R_I_C: np.ndarray) -> np.ndarray:
    """``(2, 3, 3)`` float64: ``K`` at the model input size and the camera's rotation in the
    IMU frame, as :class:`~vio_bench.learned.data.SequenceArrays` carries them."""
    return np.stack([np.asarray(K, np.float64), np.asarray(R_I_C, np.float64)])


@dataclass(frozen=True, eq=False)
class FarState:
    """What the far frame needs from before the window.

    Attributes:
        frames: ``(B, N - 1, H, W)`` the frames before the window's first frame, oldest first.
        rotvec: ``(B, N - 1, 3)`` the gyro rotations of the pairs ending at those frames' next
            frames (``R_I(j-1)_I(j)`` for the last ``N - 1`` pairs up to the window start).
        poses: ``(B, N - 1, 4, 4)`` float64 composed poses at those frames.
        valid: ``(B,)`` bool, false for lanes that have just started (their history unset).
    """

    frames: torch.Tensor
    rotvec: torch.Tensor
    poses: torch.Tensor
    valid: torch.Tensor

    def detach(self) -> FarState:
        return FarState(self.frames, self.rotvec.detach(), self.poses.detach(), self.valid)

    def reset(self, mask: torch.Tensor) -> FarState:
        return FarState(self.frames, self.rotvec, self.poses,
                        self.valid & ~mask.bool().to(self.valid.device))


def full_history(gap: int, images: torch.Tensor, rotvec: torch.Tensor, pose: torch.Tensor,
                 far: FarState | None):
    """The window's inputs with the history in front.

    Returns:
        ``(frames (B, N - 1 + T + 1, H, W), rotvec (B, N - 1 + T, 3), poses (B, N, 4, 4))``:
        frames from ``k0 - N + 1``, pair rotations from pair ``k0 - N + 2``, poses at frames
        ``k0 - N + 1 .. k0`` (the last is ``pose``, the state's).
    """
    B, _, H, W = images.shape
    n = gap - 1
    frames = images[:, :1].expand(B, n, H, W)
    rv = rotvec.new_zeros(B, n, 3)
    poses = pose[:, None].expand(B, n, 4, 4)
    if far is not None:
        ok = far.valid.to(images.device)
        frames = torch.where(ok[:, None, None, None], far.frames.to(images.dtype), frames)
        rv = torch.where(ok[:, None, None], far.rotvec.to(rv.dtype), rv)
        poses = torch.where(ok[:, None, None, None], far.poses.to(poses.dtype), poses)
    return (torch.cat([frames, images], 1), torch.cat([rv, rotvec], 1),
            torch.cat([poses, pose[:, None]], 1))


def far_rotations(gap: int, rotvec_full: torch.Tensor, T: int) -> torch.Tensor:
    """``(B, T, 3, 3)`` ``R_I(k-N)_I(k)`` of each pair ``k`` of the window: the product of the
    ``N`` pair rotations ending at ``k``."""
    R = lie.so3_exp(rotvec_full.to(torch.float64))
    out = R[:, 0:T]
    for i in range(1, gap):
        out = out @ R[:, i:i + T]
    return out


def derotate(frames: torch.Tensor, R_far_cur: torch.Tensor, camera: torch.Tensor) -> torch.Tensor:
    """The far frames as seen with the current frame's orientation.

    Args:
        frames: ``(B, T, H, W)`` far frames (any dtype; pixel values kept).
        R_far_cur: ``(B, T, 3, 3)`` ``R_I(far)_I(cur)``.
        camera: ``(B, 2, 3, 3)`` ``K`` at this size and ``R_I_C``
            (:func:`camera_matrices`).

    Returns:
        ``(B, T, H, W)`` float32: ``far(K R_Cfar_Ccur K^-1 u)`` at every pixel ``u``, bilinear,
        the border repeated outside the far frame.
    """
    B, T, H, W = frames.shape
    f64 = torch.float64
    K = camera[:, 0].to(f64)[:, None]
    R_ic = camera[:, 1].to(f64)[:, None]
    R_c = R_ic.transpose(-1, -2) @ R_far_cur.to(f64) @ R_ic
    Hm = K @ R_c @ torch.linalg.inv(K)  # (B, T, 3, 3): current pixel -> far pixel
    ys, xs = torch.meshgrid(torch.arange(H, dtype=f64, device=frames.device),
                            torch.arange(W, dtype=f64, device=frames.device), indexing="ij")
    u = torch.stack([xs, ys, torch.ones_like(xs)], -1).reshape(1, 1, H * W, 3)
    p = u @ Hm.transpose(-1, -2)
    z = p[..., 2:].clamp(min=1e-6)
    xy = p[..., :2] / z
    grid = torch.stack([(2 * xy[..., 0] + 1) / W - 1, (2 * xy[..., 1] + 1) / H - 1], -1)
    grid = grid.reshape(B * T, H, W, 2).to(torch.float32)
    img = frames.reshape(B * T, 1, H, W).to(torch.float32)
    out = F.grid_sample(img, grid, mode="bilinear", padding_mode="border", align_corners=False)
    return out.reshape(B, T, H, W)


def own_displacement(T_far: torch.Tensor, T_cur: torch.Tensor) -> torch.Tensor:
    """``(B, 3)`` the body's displacement from the far frame to the current one, in the
    current body frame: ``R_cur^T (p_cur - p_far)`` from composed poses ``(B, 4, 4)``."""
    d = (T_cur[:, :3, 3] - T_far[:, :3, 3])[..., None]
    return (T_cur[:, :3, :3].transpose(-1, -2) @ d)[..., 0]


def translation_correction(xi: torch.Tensor, delta: torch.Tensor) -> torch.Tensor:
    """``xi`` with ``R_pair @ delta`` added to its translation.

    ``delta`` ``(B, 3)`` is a change of the pair's end position in the end frame; in the
    pair's start frame it is ``exp(omega) delta``, and the se(3) translation ``rho`` moves
    by ``V(omega)^-1`` of that.
    """
    f64 = torch.float64
    omega = xi[:, :3].to(f64)
    moved = lie.so3_exp(omega) @ delta.to(f64)[..., None]
    rho = xi[:, 3:].to(f64) + (lie.left_jacobian_inv(omega) @ moved)[..., 0]
    return torch.cat([xi[:, :3], rho.to(xi.dtype)], dim=-1)
