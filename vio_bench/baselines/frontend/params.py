"""Parameters of the feature front-end (detection, KLT tracking, outlier rejection, keyframes)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from typing import Any

from vio_bench.core.errors import ConfigError
from vio_bench.core.keyvalue import coerce_value
from vio_bench.estimator.param_docs import param


@dataclass(frozen=True)
class FrontendParams:
    """Tuning of :class:`~vio_bench.baselines.frontend.tracker.FeatureTracker` and
    :class:`~vio_bench.baselines.frontend.keyframe.KeyframeSelector`; each field states its
    meaning and unit.

    Pixel quantities are in pixels of the image being tracked (distorted image).
    """

    max_features: int = param(150, "feature budget (live tracks kept at most)")
    min_distance_px: float = param(10.0, "minimum distance between two features", "px")
    quality_level: float = param(
        0.01, "Shi-Tomasi quality relative to the best corner (0..1)")
    # Each grid cell holds about max_features / (rows * cols) features, so features spread
    # over the image.
    grid_rows: int = param(4, "rows of the detection bucketing grid")
    grid_cols: int = param(5, "columns of the detection bucketing grid")
    redetect_ratio: float = param(
        0.8, "detect new corners when live tracks fall below redetect_ratio * max_features")
    detector: str = param("shi-tomasi", "corner detector: 'shi-tomasi' or 'fast'")
    fast_threshold: int = param(20, "FAST intensity threshold (detector 'fast')")
    klt_window_px: int = param(21, "side of the KLT search window (odd)", "px")
    klt_levels: int = param(3, "KLT pyramid levels above the base image")
    klt_max_iterations: int = param(30, "KLT iterations at most")
    klt_epsilon: float = param(0.01, "KLT convergence epsilon")
    fb_check_px: float = param(
        1.0, "forward-backward KLT consistency threshold (<= 0: off)", "px")
    ransac_threshold_px: float = param(
        1.0, "epipolar RANSAC threshold (<= 0: no check)", "px")
    ransac_confidence: float = param(0.999, "RANSAC confidence (0..1)")
    gyro_check_px: float = param(
        0.0, "reject tracks further than this from the gyro-predicted (infinite homography) "
        "position (<= 0: off; the prediction still seeds KLT)", "px")
    border_px: int = param(4, "features closer than this to the image border are dropped", "px")
    keyframe_min_parallax_px: float = param(
        10.0, "rotation-compensated median parallax since the last keyframe that makes a new "
        "keyframe", "px")
    keyframe_min_interval_s: float = param(
        0.0, "no keyframe sooner than this after the previous one", "s")
    keyframe_max_interval_s: float = param(
        0.25, "a keyframe at the latest this long after the previous one", "s")
    keyframe_min_track_ratio: float = param(
        0.6, "new keyframe when fewer than this fraction of the last keyframe's features are "
        "still tracked")

    def __post_init__(self) -> None:
        if self.max_features < 8:
            raise ConfigError(f"max_features must be >= 8, got {self.max_features}")
        if self.grid_rows < 1 or self.grid_cols < 1:
            raise ConfigError("grid_rows and grid_cols must be >= 1")
        if self.klt_window_px < 5:
            raise ConfigError(f"klt_window_px must be >= 5, got {self.klt_window_px}")
        if self.detector not in ("shi-tomasi", "fast"):
            raise ConfigError(f"detector must be 'shi-tomasi' or 'fast', got '{self.detector}'")
        if not 0.0 < self.quality_level < 1.0:
            raise ConfigError(f"quality_level must be in (0, 1), got {self.quality_level}")

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any], prefix: str = "") -> FrontendParams:
        """Build from a flat mapping, taking keys ``prefix + field`` and coercing types.

        Keys without a matching field are ignored, so one flat estimator parameter dict can
        feed several components. Values may be strings (from the command line).

        Raises:
            ConfigError: when a value cannot be converted to the field's type.
        """
        return cls().updated(values, prefix)

    def updated(self, values: Mapping[str, Any], prefix: str = "") -> FrontendParams:
        """A copy with the fields found in ``values`` (see :meth:`from_mapping`)."""
        changes: dict[str, Any] = {}
        for f in fields(self):
            key = prefix + f.name
            if key in values:
                changes[f.name] = coerce_value(values[key], getattr(self, f.name), key)
        return replace(self, **changes)
