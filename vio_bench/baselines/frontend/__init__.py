"""Shared visual front-end: corner detection, KLT tracking, outlier rejection, keyframes.

Typical use by a back-end::

    tracker = FeatureTracker(seq.calib.camera, FrontendParams.from_mapping(params))
    selector = KeyframeSelector(tracker.params, tracker.undistorter.focal_px)
    frame = tracker.track(image, t_ns, index, R_cur_prev=R_from_gyro)
    decision = selector.decide(frame, R_cur_kf)
    if decision.is_keyframe:
        selector.accept(frame)

``frame.ids``, ``frame.px`` (distorted pixels) and ``frame.norm`` (undistorted normalised
coordinates) are row-aligned; ``frame.stats`` carries the quality numbers for failure checks.
"""

from vio_bench.baselines.frontend.detect import detect_corners
from vio_bench.baselines.frontend.keyframe import (
    KeyframeDecision,
    KeyframeSelector,
    median_parallax_px,
)
from vio_bench.baselines.frontend.outliers import (
    essential_inliers,
    gyro_inliers,
    rotate_normalised,
)
from vio_bench.baselines.frontend.params import FrontendParams
from vio_bench.baselines.frontend.rotation import relative_rotation
from vio_bench.baselines.frontend.tracker import FeatureTracker
from vio_bench.baselines.frontend.types import TrackedFrame, TrackingStats
from vio_bench.baselines.frontend.undistort import PointUndistorter, tracked_camera

__all__ = [
    "FeatureTracker",
    "FrontendParams",
    "KeyframeDecision",
    "KeyframeSelector",
    "PointUndistorter",
    "TrackedFrame",
    "TrackingStats",
    "detect_corners",
    "essential_inliers",
    "gyro_inliers",
    "median_parallax_px",
    "relative_rotation",
    "rotate_normalised",
    "tracked_camera",
]
