"""The MSCKF measurement update from a batch of finished feature tracks.

For each track: triangulate from the current clone poses, check the geometry (parallax,
depths, reprojection), build the residual and Jacobians, project onto the left null space of
the feature Jacobian, and gate the projected residual with its Mahalanobis distance (threshold
``chi2_multiplier`` times the 95 % chi-square quantile, as OpenVINS does). The accepted rows of
all tracks go into one EKF update (:meth:`MsckfFilter.update`, which compresses them first).
Tracks are processed in groups of equal length (:mod:`~vio_bench.baselines.msckf.features`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vio_bench.baselines.msckf.features import (
    feature_jacobians,
    left_null_space,
    project_pose_blocks,
    triangulate,
)
from vio_bench.baselines.msckf.filter import MsckfFilter
from vio_bench.baselines.msckf.params import FilterParams
from vio_bench.baselines.msckf.propagation import N_IMU

Observations = list[tuple[int, float, float]]


@dataclass(frozen=True)
class ProjectedTracks:
    """Null-space-projected rows of ``n`` tracks of one length.

    ``r_o[i] = H_o[i] dx[cols[i]] + n``; ``usable[i]`` is False where the geometry failed
    (no solution, parallax, depths); ``max_residual[i]`` is the track's largest reprojection
    error, normalised coordinates.
    """

    H_o: np.ndarray
    r_o: np.ndarray
    cols: np.ndarray
    usable: np.ndarray
    max_residual: np.ndarray


class Updater:
    """Turns feature tracks into EKF updates of a :class:`MsckfFilter`.

    Args:
        params: the filter parameters (gating, geometry checks).
        focal_px: mean focal length, converting pixel sigmas to normalised coordinates.
    """

    def __init__(self, params: FilterParams, focal_px: float) -> None:
        self.p = params
        self.sigma = params.pixel_sigma_px / focal_px
        self.max_reproj = params.max_reprojection_px / focal_px
        # the 95 % chi-square quantiles (scipy.special: scipy.stats takes a second to import)
        from scipy.special import chdtri

        dofs = np.arange(1, 2 * params.max_clones + 2)
        self._gate = dict(zip(dofs.tolist(),
                              (params.chi2_multiplier * chdtri(dofs, 0.05)).tolist(),
                              strict=True))

    def project(self, filt: MsckfFilter, ks: np.ndarray, xy: np.ndarray,
                window: tuple[np.ndarray, ...] | None = None) -> ProjectedTracks:
        """Projected rows of tracks seen in window clones ``ks`` (``(n, m)``) at ``xy``.

        ``window``: the clones' stacked ``(R, p, R_lin, p_lin)`` (:meth:`window_poses`), when
        the caller has them.
        """
        p = self.p
        Rc, pc, Rl, pl = window if window is not None else self.window_poses(filt)
        R, pos = Rc[ks], pc[ks]
        ext = filt.calib
        tri = triangulate(R @ ext.R_I_C, pos + R @ ext.p_I_C, xy)
        R_lin, p_lin = Rl[ks], pl[ks]
        J = feature_jacobians(tri.p_W, R, pos, R_lin, p_lin, ext.R_I_C, ext.p_I_C, xy)
        usable = (tri.ok & (tri.parallax_rad >= np.radians(p.min_parallax_deg))
                  & np.all(J.depths >= p.min_depth_m, axis=1)
                  & np.all(J.depths <= p.max_depth_m, axis=1))
        A = left_null_space(J.H_f)
        At = np.swapaxes(A, 1, 2)
        H_o = project_pose_blocks(A, J.H_pose)
        n, m = ks.shape
        cols = (filt.n_base + 6 * ks[:, :, None] + np.arange(6)).reshape(n, 6 * m)
        if filt.estimate_calib:
            H_o = np.concatenate([At @ J.H_calib, H_o], axis=2)
            calib_cols = np.broadcast_to(np.arange(N_IMU, N_IMU + 6), (n, 6))
            cols = np.concatenate([calib_cols, cols], axis=1)
        r_o = np.einsum("nkj,nj->nk", At, J.r)
        return ProjectedTracks(H_o, r_o, cols, usable, np.abs(J.r).max(axis=1))

    def reprojection_limit(self, projected: list[ProjectedTracks]) -> float:
        """The largest reprojection error a track of this update may have: ``max_reprojection_px``,
        or ``reprojection_rel`` times the median over the update's tracks when that is larger
        (a poor state shifts every track, an outlier only its own)."""
        worst = [t.max_residual[t.usable] for t in projected]
        values = np.concatenate(worst) if worst else np.zeros(0)
        if values.size == 0:
            return self.max_reproj
        return max(self.max_reproj, self.p.reprojection_rel * float(np.median(values)))

    @staticmethod
    def window_poses(filt: MsckfFilter) -> tuple[np.ndarray, ...]:
        """The clones' current poses and their linearisation points (first estimates with
        FEJ), stacked: ``(R, p, R_lin, p_lin)``."""
        R = np.stack([c.R for c in filt.clones])
        pos = np.stack([c.p for c in filt.clones])
        if not filt.fej:
            return R, pos, R, pos
        return (R, pos, np.stack([c.R_fej for c in filt.clones]),
                np.stack([c.p_fej for c in filt.clones]))

    def gate(self, filt: MsckfFilter, t: ProjectedTracks) -> np.ndarray:
        """``(n,)`` whether each projected residual agrees with the state's uncertainty."""
        Pc = filt.P[t.cols[:, :, None], t.cols[:, None, :]]
        S = t.H_o @ Pc @ np.swapaxes(t.H_o, 1, 2)
        k = S.shape[1]
        S[:, np.arange(k), np.arange(k)] += self.sigma**2
        try:
            d2 = np.einsum("nk,nk->n", t.r_o, np.linalg.solve(S, t.r_o[..., None])[..., 0])
        except np.linalg.LinAlgError:
            return np.zeros(len(S), bool)
        return d2 <= self._gate.get(k, float("inf"))

    def update(self, filt: MsckfFilter, tracks: list[Observations]) -> int:
        """One EKF update from ``tracks``; returns the number of tracks used."""
        index = {c.clone_id: k for k, c in enumerate(filt.clones)}
        groups: dict[int, list[tuple[list[int], list[tuple[float, float]]]]] = {}
        st = filt.stats
        for obs in tracks:
            kept = [o for o in obs if o[0] in index]
            if len(kept) < self.p.min_track_length:
                st.n_features_rejected_geometry += 1
                continue
            groups.setdefault(len(kept), []).append(
                ([index[o[0]] for o in kept], [(o[1], o[2]) for o in kept]))
        window = self.window_poses(filt)
        projected = [self.project(filt, np.array([k for k, _ in members]),
                                  np.array([z for _, z in members]), window)
                     for members in groups.values()]
        limit = self.reprojection_limit(projected)
        accepted = []
        for t in projected:
            usable = t.usable & (t.max_residual <= limit)
            passed = self.gate(filt, t)
            st.n_features_rejected_geometry += int(np.sum(~usable))
            st.n_features_rejected_chi2 += int(np.sum(usable & ~passed))
            idx = np.flatnonzero(usable & passed)
            if idx.size:
                accepted.append((t, idx))
        if not accepted:
            return 0
        # every track's rows, scattered into the full width in one assignment per length
        n_rows = sum(idx.size * t.r_o.shape[1] for t, idx in accepted)
        H = np.zeros((n_rows, filt.dim))
        r = np.empty(n_rows)
        row = 0
        for t, idx in accepted:
            k = t.r_o.shape[1]
            rows = row + np.arange(idx.size * k).reshape(idx.size, k, 1)
            H[rows, t.cols[idx][:, None, :]] = t.H_o[idx]
            r[row:row + idx.size * k] = t.r_o[idx].reshape(-1)
            row += idx.size * k
        filt.update(H, r, self.sigma**2)
        n_used = sum(idx.size for _, idx in accepted)
        st.n_features_used += n_used
        return n_used
