"""The command line's fixed sets of values, as ``StrEnum`` choices.

``--help`` lists them and a wrong value is a usage error. The lists are written out here, not
imported from the library, to keep ``vio-bench --help`` light; ``tests/test_cli_choices.py``
and ``tests/learned/test_learned_options.py`` check they equal the library's.
"""

from __future__ import annotations

from enum import StrEnum


class TableKind(StrEnum):
    """Robustness tables and the consistency table (``vio_bench.reports.tables``)."""

    CALIBRATION = "calibration"
    SYNC = "sync"
    TRANSLATION = "translation"
    CONSISTENCY = "consistency"
    KITTI = "kitti"


class TableFormat(StrEnum):
    """Table output formats."""

    MD = "md"
    CSV = "csv"
    CSV_NUM = "csv-num"
    TEX = "tex"
    HTML = "html"


class OutputFormat(StrEnum):
    """Output of ``estimators``, ``eval`` and ``data info``."""

    TEXT = "text"
    JSON = "json"


class AlignChoice(StrEnum):
    """Trajectory alignments (``vio_bench.metrics.Alignment``)."""

    POSYAW = "posyaw"
    SE3 = "se3"
    SIM3 = "sim3"
    NONE = "none"


class DeltaUnitChoice(StrEnum):
    """Unit of the RPE step ``--delta``, as evo's ``--delta_unit f|m``."""

    FRAMES = "frames"
    M = "m"


class ExportFormat(StrEnum):
    """Layouts ``data export`` writes (``vio_bench.datasets.export``)."""

    EUROC = "euroc"
    TUM = "tum"


class MakeKind(StrEnum):
    """What ``data make`` makes."""

    SYNTHETIC = "synthetic"


class SyntheticPreset(StrEnum):
    """Simulator presets (``vio_bench.datasets.synthetic.PRESETS``)."""

    EUROC_LIKE = "euroc-like"
    KITTI_LIKE = "kitti-like"


class TrainKind(StrEnum):
    """What ``train`` trains (``vio_bench.learned.stage.TRAIN_KINDS``)."""

    VINET = "vinet"
    VNET = "vnet"
    FLOW = "flow"


class ModelPreset(StrEnum):
    """Learned-model presets (``vio_bench.learned.config.PRESETS``)."""

    SMALL = "small"
    PAPER = "paper"
    TINY = "tiny"


class TrainLoss(StrEnum):
    """Training losses (``vio_bench.learned.losses.LOSS_MODES``)."""

    JOINT = "joint"
    F2F = "f2f"
    SE3 = "se3"
