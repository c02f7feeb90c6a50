"""Trajectory metrics: association, alignment, ATE, RPE, KITTI errors, NEES, the metric row.

numpy only (no evo at run time); numbers agree with evo where evo computes the same quantity.
The usual entry point is :func:`evaluate`; its module documents the row's keys.
"""

from vio_bench.metrics.alignment import (
    Alignment,
    AlignmentResult,
    align,
    apply_similarity,
    umeyama,
    yaw_alignment,
)
from vio_bench.metrics.association import (
    DEFAULT_MAX_DIFF_NS,
    AssociationMethod,
    MatchedPair,
    associate,
)
from vio_bench.metrics.ate import AteResult, absolute_errors, ate
from vio_bench.metrics.common import ErrorStats, MetricError
from vio_bench.metrics.evaluate import METRIC_KEYS, evaluate
from vio_bench.metrics.kitti import KITTI_LENGTHS_M, KITTI_STEP, KittiResult, kitti_segment_errors
from vio_bench.metrics.nees import NEES_DOF, NEES_KEYS, NeesResult, nees
from vio_bench.metrics.rpe import (
    RPG_FRACTIONS,
    DeltaUnit,
    RpeDistanceResult,
    RpeResult,
    RpeWindow,
    pairs_by_distance_window,
    pairs_by_frames,
    pairs_by_path,
    relative_errors,
    rpe_by_distance,
    rpe_delta,
)

# Version of the metric values (definitions, alignment, association). Stored rows record it
# and are run again when it changes, so bump it with any change of a metric's value;
# ``tests/test_metrics_version.py`` fails until then.
METRICS_VERSION = 2

__all__ = [
    "DEFAULT_MAX_DIFF_NS",
    "KITTI_LENGTHS_M",
    "KITTI_STEP",
    "METRICS_VERSION",
    "METRIC_KEYS",
    "NEES_DOF",
    "NEES_KEYS",
    "RPG_FRACTIONS",
    "Alignment",
    "AlignmentResult",
    "AssociationMethod",
    "AteResult",
    "DeltaUnit",
    "ErrorStats",
    "KittiResult",
    "MatchedPair",
    "MetricError",
    "NeesResult",
    "RpeDistanceResult",
    "RpeResult",
    "RpeWindow",
    "absolute_errors",
    "align",
    "apply_similarity",
    "associate",
    "ate",
    "evaluate",
    "kitti_segment_errors",
    "nees",
    "pairs_by_distance_window",
    "pairs_by_frames",
    "pairs_by_path",
    "relative_errors",
    "rpe_by_distance",
    "rpe_delta",
    "umeyama",
    "yaw_alignment",
]
