"""The camera's rotation between two tracked frames, from the epipolar geometry."""

from __future__ import annotations

import numpy as np

from vio_bench.baselines.frontend.types import TrackedFrame


def relative_rotation(
    ref: TrackedFrame,
    cur: TrackedFrame,
    focal_px: float,
    threshold_px: float = 1.0,
    min_points: int = 15,
) -> np.ndarray | None:
    """``R_cur_ref`` (``v_cur = R_cur_ref @ v_ref``) from the tracks two frames share.

    An essential matrix is fitted with RANSAC on the undistorted normalised coordinates and
    decomposed (``cv2.recoverPose``); the rotation does not need the unknown scale.

    Args:
        ref, cur: the two frames.
        focal_px: focal length that converts ``threshold_px`` to normalised units.
        threshold_px: epipolar RANSAC threshold.
        min_points: fewest shared tracks, and fewest inliers, for an answer.

    Returns:
        The ``(3, 3)`` rotation, or ``None`` when the frames share too few tracks or the
        fit fails.
    """
    import cv2

    _, i_ref, i_cur = np.intersect1d(ref.ids, cur.ids, return_indices=True)
    if len(i_ref) < min_points:
        return None
    n0 = np.ascontiguousarray(ref.norm[i_ref], dtype=np.float64)
    n1 = np.ascontiguousarray(cur.norm[i_cur], dtype=np.float64)
    try:
        E, mask = cv2.findEssentialMat(n0, n1, np.eye(3), method=cv2.RANSAC, prob=0.999,
                                       threshold=float(threshold_px) / float(focal_px))
        if E is None or mask is None or E.shape != (3, 3):
            return None
        n_inl, R, _, _ = cv2.recoverPose(E, n0, n1, np.eye(3), mask=mask)
    except cv2.error:
        return None
    if int(n_inl) < min_points:
        return None
    return np.asarray(R, dtype=float)
