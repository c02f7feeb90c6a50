"""Robustness tables from the results store: estimators x perturbation size, mean ± std.

The kinds (:mod:`.kinds`, one declaration each):

- ``calibration``: columns are the camera-IMU rotation errors present (degrees); a job
  counts when its perturbation is ``rot`` alone or ``none`` (0°). The paper's Table 1 layout
  (0, 5, 10, 15°) is :data:`STANDARD_COLUMNS` ``["calibration"]``.
- ``sync``: columns are the camera time offsets present (milliseconds), then ``unsync``; a job
  counts when its perturbation is ``dt`` alone, ``unsync`` alone or ``none`` (0 ms).
- ``translation``: columns are the camera-IMU translation errors present (centimetres); a job
  counts when its perturbation is ``trans`` alone or ``none`` (0 cm).
- ``consistency``: not a robustness table; one row per estimator with pose covariances and
  per perturbation, the mean NEES of position and orientation with its 95 % bounds
  (:mod:`.consistency`).
- ``kitti``: not a robustness table either; the KITTI odometry protocol's segment errors
  (translation %, rotation deg/100 m) per estimator and segment length, from the stored
  trajectories of the runs on KITTI-like sequences (:mod:`.kitti`).

The pieces: :mod:`.kinds` (which perturbation is a column), :mod:`.query` (rows from the
store, one per experiment), :mod:`.stats` (a cell's mean ± std, counts and FAILS rule),
:mod:`.table` (the table as data) and :mod:`.render` (``md``, ``csv``, ``csv-num``, ``tex``,
``html``).
"""

from vio_bench.reports.tables.consistency import (
    ConsistencyRow,
    ConsistencyTable,
    build_consistency_table,
    consistency_datasets,
    nees_bounds,
    render_consistency,
)
from vio_bench.reports.tables.kinds import (
    BY_NAME,
    CONSISTENCY,
    DECLARED_KINDS,
    KITTI,
    PERTURBATION_NAMES,
    ROBUSTNESS_KINDS,
    STANDARD_COLUMNS,
    TABLE_KINDS,
    Column,
    TableKind,
    column_of,
    table_kind,
)
from vio_bench.reports.tables.kitti import KittiRow, KittiTable, build_kitti_table, render_kitti
from vio_bench.reports.tables.query import build_table, table_datasets
from vio_bench.reports.tables.render import FORMATS, render, tex_escape
from vio_bench.reports.tables.stats import FAILS, MISSING, Cell
from vio_bench.reports.tables.table import Table, metric_unit

#: The kinds' names (the same as :data:`TABLE_KINDS`).
KINDS = TABLE_KINDS

__all__ = [
    "BY_NAME",
    "CONSISTENCY",
    "DECLARED_KINDS",
    "FAILS",
    "FORMATS",
    "KINDS",
    "KITTI",
    "MISSING",
    "PERTURBATION_NAMES",
    "ROBUSTNESS_KINDS",
    "STANDARD_COLUMNS",
    "TABLE_KINDS",
    "Cell",
    "Column",
    "ConsistencyRow",
    "ConsistencyTable",
    "KittiRow",
    "KittiTable",
    "Table",
    "TableKind",
    "build_consistency_table",
    "build_kitti_table",
    "build_table",
    "column_of",
    "consistency_datasets",
    "metric_unit",
    "nees_bounds",
    "render",
    "render_consistency",
    "render_kitti",
    "table_datasets",
    "table_kind",
    "tex_escape",
]
