"""Pixel <-> normalised-coordinate conversion for a radial-tangential pinhole camera."""

from __future__ import annotations

import numpy as np

from vio_bench.core.types import PinholeCamera, Sequence


def tracked_camera(seq: Sequence) -> PinholeCamera:
    """The calibration's camera at the resolution of the sequence's images."""
    cam = seq.calib.camera
    if (cam.width, cam.height) != (seq.camera.width, seq.camera.height):
        cam = cam.scaled(seq.camera.width, seq.camera.height)
    return cam


class PointUndistorter:
    """Undistorts pixel coordinates into normalised camera coordinates (and back).

    Args:
        camera: intrinsics and ``(k1, k2, p1, p2)`` distortion of the tracked images.

    Convention: normalised coordinates are ``(x/z, y/z)`` of the ray in C; "undistorted
    pixels" are ``K @ [x, y, 1]`` with the same ``K`` (no new camera matrix).
    """

    def __init__(self, camera: PinholeCamera) -> None:
        self.camera = camera
        self._K = camera.K
        self._dist = np.asarray(camera.distortion, dtype=np.float64)
        self._distorted = camera.has_distortion

    @property
    def focal_px(self) -> float:
        """Mean focal length, pixels (converts normalised distances to pixels)."""
        return 0.5 * (self.camera.fx + self.camera.fy)

    def normalise(self, px: np.ndarray) -> np.ndarray:
        """Normalised coordinates ``(N, 2)`` of distorted pixels ``(N, 2)``."""
        px = np.asarray(px, dtype=np.float64).reshape(-1, 2)
        if px.shape[0] == 0:
            return np.zeros((0, 2))
        if not self._distorted:
            c = self.camera
            return np.column_stack([(px[:, 0] - c.cx) / c.fx, (px[:, 1] - c.cy) / c.fy])
        import cv2

        # OpenCV's default 5 fixed-point iterations leave ~0.03 px at the corners of a
        # strongly distorted EuRoC image; iterate to convergence instead.
        criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-12)
        out = cv2.undistortPoints(px.reshape(-1, 1, 2), self._K, self._dist, None, None, None,
                                  criteria)
        return out.reshape(-1, 2).astype(np.float64)

    def to_undistorted_px(self, norm: np.ndarray) -> np.ndarray:
        """Undistorted pixel coordinates ``K @ [x, y, 1]`` of normalised points ``(N, 2)``."""
        norm = np.asarray(norm, dtype=np.float64).reshape(-1, 2)
        c = self.camera
        return np.column_stack([c.fx * norm[:, 0] + c.cx, c.fy * norm[:, 1] + c.cy])

    def distort(self, norm: np.ndarray) -> np.ndarray:
        """Distorted pixel coordinates ``(N, 2)`` of normalised points ``(N, 2)``."""
        norm = np.asarray(norm, dtype=np.float64).reshape(-1, 2)
        x, y = norm[:, 0], norm[:, 1]
        if self._distorted:
            k1, k2, p1, p2 = self._dist
            r2 = x * x + y * y
            radial = 1.0 + k1 * r2 + k2 * r2 * r2
            xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
            yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
            x, y = xd, yd
        c = self.camera
        return np.column_stack([c.fx * x + c.cx, c.fy * y + c.cy])
