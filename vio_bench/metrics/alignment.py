"""Trajectory alignment before absolute errors: posyaw (4-DoF), SE(3), Sim(3) or none.

All methods solve ``p_ref ≈ s R p_est + t`` in least squares over matched positions:

- ``se3`` / ``sim3``: Umeyama (1991), the closed form evo's ``umeyama_alignment`` implements,
  with the reflection fix; ``sim3`` also estimates the scale ``s`` (monocular methods).
- ``posyaw``: translation plus a rotation about the world z axis only — the four directions
  a visual-inertial system cannot observe (roll and pitch are fixed by gravity). The yaw is
  closed form: with ``H = Σ (p_est,i - mean)(p_ref,i - mean)^T``, the angle maximising
  ``trace(Rz(θ) H)`` is ``θ = atan2(H01 - H10, H00 + H11)`` (the rpg_trajectory_evaluation
  definition). When the fitted reference positions have less horizontal spread (RMS distance
  from their mean in x-y) than :data:`POSYAW_MIN_SPREAD_M`, the positions cannot fix the yaw
  (a hovering or parked vehicle: any centimetre of estimate error then turns the fit by tens
  of degrees), so the yaw is kept at zero — the estimate's own heading, which every estimator
  starts from the reference's — and a warning says so. The same happens when the estimate
  itself does not move (every yaw fits equally well).
- ``none``: the identity.

``n_to_align`` restricts the fit to the first ``n`` matched poses (evo's ``n_to_align``;
``None`` or ``-1``: all). With ``n_to_align=1``, ``se3`` and ``posyaw`` align the first pose
itself (orientation included: ``se3`` maps the first estimated pose exactly onto the reference,
evo's ``align_origin``; ``posyaw`` uses the yaw closest to the first poses' relative rotation,
as rpg's single-pose alignment); ``sim3`` needs at least three poses.

Convention: the returned transform maps the estimate's world frame into the reference's,
``T_ref_est = [[s R, t], [0, 1]]``; aligned poses are ``T_ref_est ∘ T_est_X`` (the rotation of
each pose becomes ``R @ R_est_X``, its position ``s R p + t``). Inputs are never modified.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from vio_bench.core import so3
from vio_bench.core.trajectory import Trajectory
from vio_bench.metrics.common import MetricError, check_same_length

log = logging.getLogger(__name__)

_DEGENERATE_REL = 1e-12
#: Smallest horizontal RMS spread (m) of the reference positions that fixes a posyaw yaw.
POSYAW_MIN_SPREAD_M = 0.1


class Alignment(StrEnum):
    """Alignment of an estimate to its reference before absolute errors."""

    POSYAW = "posyaw"
    SE3 = "se3"
    SIM3 = "sim3"
    NONE = "none"

    @classmethod
    def parse(cls, value: Alignment | str) -> Alignment:
        """Member from a member or its case-insensitive value (``"posyaw"``, ``"SE3"``...)."""
        if isinstance(value, cls):
            return value
        try:
            return cls(str(value).strip().lower())
        except ValueError:
            names = ", ".join(m.value for m in cls)
            raise MetricError(f"unknown alignment {value!r}; expected one of {names}") from None


@dataclass(frozen=True, eq=False)
class AlignmentResult:
    """The aligned estimate and the transform that produced it.

    Attributes:
        trajectory: the aligned estimate (a new object).
        R: ``(3, 3)`` rotation of the alignment.
        t: ``(3,)`` translation, metres (in the reference frame).
        scale: scale factor ``s`` (1 unless ``sim3``).
        method: the alignment used.
        n_used: number of matched poses the transform was fitted on.
    """

    trajectory: Trajectory
    R: np.ndarray
    t: np.ndarray
    scale: float
    method: Alignment
    n_used: int

    @property
    def T_ref_est(self) -> np.ndarray:
        """``(4, 4)`` similarity ``[[s R, t], [0, 1]]`` mapping estimate world into reference."""
        T = np.eye(4)
        T[:3, :3] = self.scale * self.R
        T[:3, 3] = self.t
        return T


def umeyama(
    src: np.ndarray, dst: np.ndarray, *, with_scale: bool = False
) -> tuple[np.ndarray, np.ndarray, float]:
    """Least-squares similarity ``dst ≈ s R src + t`` (Umeyama 1991).

    Args:
        src: ``(N, 3)`` points (the estimate).
        dst: ``(N, 3)`` points (the reference).
        with_scale: estimate ``s``; otherwise ``s = 1``.

    Returns:
        ``(R (3, 3), t (3,), s)``.

    Raises:
        MetricError: when the points are (nearly) collinear, so the rotation is undetermined.
    """
    x = np.asarray(src, dtype=np.float64)
    y = np.asarray(dst, dtype=np.float64)
    if x.shape != y.shape or x.ndim != 2 or x.shape[1] != 3:
        raise MetricError(f"umeyama needs two (N, 3) arrays, got {x.shape} and {y.shape}")
    n = x.shape[0]
    if n < 3:
        raise MetricError(f"umeyama alignment needs at least 3 poses, got {n}")
    mean_x = x.mean(axis=0)
    mean_y = y.mean(axis=0)
    xc = x - mean_x
    yc = y - mean_y
    cov = (yc.T @ xc) / n
    u, d, vt = np.linalg.svd(cov)
    if d[1] <= max(np.finfo(np.float64).eps, _DEGENERATE_REL * d[0]):
        raise MetricError(
            f"degenerate alignment: the {n} positions are (nearly) collinear or identical "
            f"(singular values of the cross-covariance {d.tolist()})"
        )
    S = np.eye(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0.0:
        S[2, 2] = -1.0
    R = u @ S @ vt
    if with_scale:
        sigma_x = float(np.sum(xc * xc)) / n
        s = float(np.sum(d * np.diag(S))) / sigma_x
    else:
        s = 1.0
    t = mean_y - s * (R @ mean_x)
    return R, t, s


def best_yaw(H: np.ndarray) -> float:
    """Angle ``θ`` (rad) of the rotation about z that maximises ``trace(Rz(θ) H)``.

    Args:
        H: ``(3, 3)`` cross-covariance ``Σ a_i b_i^T`` (to map a onto b), or ``R_a R_b^T``.

    Raises:
        MetricError: when every yaw fits equally well (no horizontal information).
    """
    A = H[0, 1] - H[1, 0]
    B = H[0, 0] + H[1, 1]
    scale = float(np.abs(H[:2, :2]).sum())
    if np.hypot(A, B) <= _DEGENERATE_REL * scale or scale == 0.0:
        raise MetricError("degenerate posyaw alignment: no horizontal motion to fix the yaw")
    return float(np.arctan2(A, B))


def rot_z(theta: float) -> np.ndarray:
    """``(3, 3)`` rotation by ``theta`` radians about the z axis."""
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def yaw_alignment(
    src: np.ndarray, dst: np.ndarray, *, min_spread_m: float = POSYAW_MIN_SPREAD_M
) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares 4-DoF transform ``dst ≈ Rz(θ) src + t``.

    Args:
        src: ``(N, 3)`` estimate positions, ``N >= 2``.
        dst: ``(N, 3)`` reference positions.
        min_spread_m: below this horizontal RMS spread of ``dst`` the yaw is not fitted but
            kept at zero (see the module docstring); 0 always fits it.

    Returns:
        ``(R (3, 3), t (3,))`` with ``R`` a rotation about z.
    """
    x = np.asarray(src, dtype=np.float64)
    y = np.asarray(dst, dtype=np.float64)
    if x.shape != y.shape or x.ndim != 2 or x.shape[1] != 3:
        raise MetricError(f"posyaw alignment needs two (N, 3) arrays, got {x.shape}, {y.shape}")
    if x.shape[0] < 2:
        raise MetricError(f"posyaw alignment needs at least 2 poses, got {x.shape[0]}")
    mean_x = x.mean(axis=0)
    mean_y = y.mean(axis=0)
    H = (x - mean_x).T @ (y - mean_y)
    spread = float(np.sqrt(np.mean(np.sum((y[:, :2] - mean_y[:2]) ** 2, axis=1))))
    if spread < min_spread_m:
        log.warning("posyaw alignment: the reference moves %.3f m (horizontal RMS spread of "
                    "%d poses), under the %.2f m needed to fix the yaw; the yaw is kept at "
                    "zero (translation-only alignment)", spread, x.shape[0], min_spread_m)
        yaw = 0.0
    else:
        try:
            yaw = best_yaw(H)
        except MetricError:
            # Every yaw fits equally well (e.g. an estimate that never moves, the zero-motion
            # floor): the least-squares solution is not unique, so keep the estimate's heading.
            yaw = 0.0
    R = rot_z(yaw)
    return R, mean_y - R @ mean_x


def apply_similarity(
    traj: Trajectory, R: np.ndarray, t: np.ndarray, scale: float = 1.0
) -> Trajectory:
    """New trajectory ``T_A_X = S ∘ T_W_X``: ``p' = s R p + t``, ``R' = R R_W_X``.

    Args:
        traj: poses ``T_W_X``.
        R: ``(3, 3)`` rotation ``R_A_W``.
        t: ``(3,)`` translation, metres.
        scale: scale of the positions.
    """
    R = np.asarray(R, dtype=np.float64)
    p = scale * (traj.p @ R.T) + np.asarray(t, dtype=np.float64)
    q = so3.quat_multiply(so3.matrix_to_quat(R)[None, :], traj.q_xyzw)
    return Trajectory(traj.t_ns, p, q)


def align(
    estimate: Trajectory,
    reference: Trajectory,
    method: Alignment | str = Alignment.SE3,
    *,
    n_to_align: int | None = None,
) -> AlignmentResult:
    """Align a matched estimate to its reference.

    Args:
        estimate: ``N`` estimated poses, matched pose by pose with ``reference``.
        reference: ``N`` reference poses.
        method: ``posyaw``, ``se3``, ``sim3`` or ``none`` (strings accepted).
        n_to_align: fit on the first ``n`` poses only (``None`` or ``-1``: all; values above
            ``N`` mean all; ``1``: align the first pose itself, see the module docstring).

    Returns:
        The aligned estimate with the transform.

    Raises:
        MetricError: unmatched lengths, too few poses or a degenerate geometry.
    """
    m = Alignment.parse(method)
    check_same_length(estimate, reference)
    n = len(estimate)
    if n_to_align is None or n_to_align == -1:
        k = n
    elif n_to_align < 1:
        raise MetricError(f"n_to_align must be >= 1, -1 or None, got {n_to_align}")
    else:
        k = min(int(n_to_align), n)
    if n == 0:
        raise MetricError("cannot align empty trajectories")
    if m is Alignment.NONE:
        R, t, s = np.eye(3), np.zeros(3), 1.0
    elif k == 1 and m is not Alignment.SIM3:
        R, t = _align_first_pose(estimate, reference, m)
        s = 1.0
    elif m is Alignment.POSYAW:
        R, t = yaw_alignment(estimate.p[:k], reference.p[:k])
        s = 1.0
    else:
        R, t, s = umeyama(estimate.p[:k], reference.p[:k], with_scale=m is Alignment.SIM3)
    aligned = apply_similarity(estimate, R, t, s)
    return AlignmentResult(aligned, R, np.asarray(t, dtype=np.float64), float(s), m, k)


def _align_first_pose(
    estimate: Trajectory, reference: Trajectory, m: Alignment
) -> tuple[np.ndarray, np.ndarray]:
    R_est0 = so3.quat_to_matrix(estimate.q_xyzw[0])
    R_ref0 = so3.quat_to_matrix(reference.q_xyzw[0])
    if m is Alignment.SE3:
        R = R_ref0 @ R_est0.T
    else:
        R = rot_z(best_yaw(R_est0 @ R_ref0.T))
    return R, reference.p[0] - R @ estimate.p[0]
