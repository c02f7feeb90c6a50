"""Consistency: the normalised estimation error squared (NEES) of position and orientation.

For pose i with the estimate ``(R_est, p_est)``, its covariance ``Sigma`` (convention of
:mod:`vio_bench.core.covariance`: world-frame ``[dtheta_W, dp_W]``, rotation first) and the
reference ``(R_ref, p_ref)`` at the same stamp:

    e_rot = Log(R_ref @ R_est.T)        (dtheta_W, rad)
    e_pos = p_ref - p_est               (dp_W, m)
    NEES_rot,i = e_rot.T @ inv(Sigma[:3, :3]) @ e_rot
    NEES_pos,i = e_pos.T @ inv(Sigma[3:, 3:]) @ e_pos

each the marginal of its own 3x3 block. A consistent estimator's NEES is chi-square with 3
degrees of freedom: its expected value is 3. The run's value is the mean over its matched
poses.

No alignment: the estimate is compared with the reference in the reference's frame, because
every estimator starts from the ground-truth initial state, so its world frame is the
reference's and its covariance describes the error in that frame. A run started from another
state (or a trajectory in a frame of its own) has a constant frame offset that its covariance
does not describe; its NEES measures that offset too and is not a consistency figure.

A covariance block that is not finite or not positive definite at any matched pose makes that
NEES NaN for the run (with a warning), rather than being skipped, which would bias the mean.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from vio_bench.core import so3
from vio_bench.core.covariance import POS, ROT, pose_covariance_array
from vio_bench.core.trajectory import Trajectory

log = logging.getLogger(__name__)

#: The row keys of :func:`nees`.
NEES_KEYS: tuple[str, ...] = ("nees_pos", "nees_rot")

#: Degrees of freedom of each NEES (3: position, orientation).
NEES_DOF = 3


@dataclass(frozen=True, eq=False)
class NeesResult:
    """Per-pose NEES of one run.

    Attributes:
        pos: ``(M,)`` position NEES of each matched pose (NaN where its block is unusable).
        rot: ``(M,)`` orientation NEES of each matched pose.
    """

    pos: np.ndarray
    rot: np.ndarray

    @property
    def mean_pos(self) -> float:
        """Mean position NEES over the poses; NaN when any pose's is NaN."""
        return _mean(self.pos, "position")

    @property
    def mean_rot(self) -> float:
        """Mean orientation NEES over the poses; NaN when any pose's is NaN."""
        return _mean(self.rot, "orientation")


def _mean(values: np.ndarray, what: str) -> float:
    if values.size == 0:
        return math.nan
    bad = ~np.isfinite(values)
    if bad.any():
        log.warning("%s NEES not computed: the %s covariance of %d of %d matched poses is not "
                    "finite and positive definite (first at matched pose %d)", what, what,
                    int(bad.sum()), values.size, int(np.flatnonzero(bad)[0]))
        return math.nan
    return float(np.mean(values))


def quadratic_forms(err: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """``err_i.T @ inv(cov_i) @ err_i`` for each i, by Cholesky; NaN where ``cov_i`` is not
    finite and positive definite.

    Args:
        err: ``(M, 3)``.
        cov: ``(M, 3, 3)`` symmetric.

    Returns:
        ``(M,)``.
    """
    out = np.full(err.shape[0], np.nan)
    finite = np.isfinite(cov).all(axis=(1, 2)) & np.isfinite(err).all(axis=1)
    idx = np.flatnonzero(finite)
    if idx.size == 0:
        return out
    try:
        L = np.linalg.cholesky(cov[idx])
        ok = np.ones(idx.size, dtype=bool)
    except np.linalg.LinAlgError:  # find which ones, one by one (rare)
        L = np.zeros((idx.size, 3, 3))
        ok = np.zeros(idx.size, dtype=bool)
        for k, i in enumerate(idx):
            try:
                L[k] = np.linalg.cholesky(cov[i])
                ok[k] = True
            except np.linalg.LinAlgError:
                continue
    # whitened error y = L^-1 e; NEES = |y|^2
    good = idx[ok]
    y = np.linalg.solve(L[ok], err[good][..., None])[..., 0]
    out[good] = np.sum(y * y, axis=1)
    return out


def nees(estimate: Trajectory, reference: Trajectory, pose_covariance: np.ndarray) -> NeesResult:
    """Per-pose NEES of an estimate whose poses are matched with the reference one to one.

    Args:
        estimate: ``M`` estimated poses ``T_W_I``.
        reference: ``M`` reference poses at the same stamps (e.g. ``associate(...).reference``).
        pose_covariance: ``(M, 6, 6)`` covariances of the estimate's poses (module convention).

    Returns:
        The per-pose position and orientation NEES.

    Raises:
        ValueError: when the lengths differ or the covariance is not ``(M, 6, 6)``.
    """
    if len(estimate) != len(reference):
        raise ValueError(f"NEES needs matched poses: {len(estimate)} estimated, "
                         f"{len(reference)} reference")
    cov = pose_covariance_array(pose_covariance, len(estimate))
    R_est = so3.quat_to_matrix(estimate.q_xyzw)
    R_ref = so3.quat_to_matrix(reference.q_xyzw)
    e_rot = so3.log(R_ref @ np.swapaxes(R_est, -1, -2))
    e_pos = reference.p - estimate.p
    return NeesResult(pos=quadratic_forms(e_pos, cov[:, POS, POS]),
                      rot=quadratic_forms(e_rot, cov[:, ROT, ROT]))
