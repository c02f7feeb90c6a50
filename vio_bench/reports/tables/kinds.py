"""The table kinds: one declaration per robustness kind says which perturbation is its column.

A kind's columns are the sizes of one perturbation field that the store's jobs ran, in the
table unit, then the kind's unsized columns (e.g. ``unsync``). A job counts in a kind's table
when its perturbation is that field alone, one of the unsized kinds alone, or ``none`` (size
0). Jobs with any other perturbation (e.g. ``rot=5deg,dt=5ms``) belong to no table.

To add a table kind, add one :class:`TableKind` to :data:`DECLARED_KINDS`: the store query,
the statistics and the renderers take everything they need from it. A job with no
perturbation (``none``) is in the size-0 column of every kind. The ``consistency`` table
(:data:`CONSISTENCY`) is a table of another shape, built by its own module.
"""

from __future__ import annotations

from dataclasses import dataclass

from vio_bench.core.errors import ConfigError


def size_text(x: float) -> str:
    """A size as text, at most six significant digits (``5``, ``-2.5``, ``0.1``)."""
    return f"{x:.6g}"


@dataclass(frozen=True)
class Column:
    """One column of a table: one perturbation size, or one unsized perturbation.

    Attributes:
        key: sort and lookup key, e.g. ``"rot=5"``, ``"dt=-10"``, ``"trans=2"``, ``"unsync"``.
        value: the size in the table unit (degrees, milliseconds, centimetres); ``None`` for
            an unsized column such as ``unsync``.
        unit: ``"deg"``, ``"ms"``, ``"cm"``, or ``""`` for an unsized column.
    """

    key: str
    value: float | None
    unit: str

    def label(self, fmt: str = "md") -> str:
        """Header text in ``fmt`` (``"5°"``, ``"10 ms"``; LaTeX ``$5^\\circ$``)."""
        if self.value is None:
            return self.key
        num = size_text(self.value)
        if self.unit == "deg":
            return f"${num}^\\circ$" if fmt == "tex" else f"{num}°"
        return f"{num}\\,{self.unit}" if fmt == "tex" else f"{num} {self.unit}"

    @property
    def token(self) -> str:
        """A plain name for CSV headers and file names: ``"5deg"``, ``"-10ms"``, ``"unsync"``."""
        return self.key if self.value is None else f"{size_text(self.value)}{self.unit}"

    @property
    def sort_key(self) -> tuple[bool, float]:
        """Display order: sizes ascending, then the unsized columns."""
        return (self.value is None, self.value or 0.0)


@dataclass(frozen=True)
class TableKind:
    """The declaration of one table kind.

    Attributes:
        name: the kind's name (``vio-bench table NAME``, file stems, LaTeX labels).
        field: the perturbation kind whose size is the column (``"rot"``).
        unit: the column unit (``"deg"``, ``"ms"``, ``"cm"``).
        scale: table units per unit of ``PerturbationSpec.magnitude(field)`` (``trans``:
            100, metres to centimetres).
        perturbation_name: what the columns measure, for titles and axis labels.
        section_title: the title of the kind's section in the report.
        unsized: perturbation kinds that, alone, are a column of their own after the sizes
            (``("unsync",)``).
        standard: perturbation specs of the paper-style layout, shown even when not run.
    """

    name: str
    field: str
    unit: str
    perturbation_name: str
    section_title: str
    scale: float = 1.0
    unsized: tuple[str, ...] = ()
    standard: tuple[str, ...] = ()

    def column_of(self, perturbation: str) -> Column | None:
        """The column a job with this canonical perturbation spec belongs to (``None``: not
        in this kind of table)."""
        from vio_bench import perturb

        spec = perturb.parse(perturbation)
        kinds = set(spec.kinds)
        if kinds <= {self.field}:
            v = round(self.scale * (spec.magnitude(self.field) or 0.0), 6)
            return Column(f"{self.field}={size_text(v)}", v, self.unit)
        if len(kinds) == 1 and kinds <= set(self.unsized):  # a preset is a column of its own
            return Column(perturb.preset_name(spec) or kinds.pop(), None, "")
        return None

    @property
    def needs(self) -> str:
        """The perturbations a job of this table has, as the text of an error message."""
        return ", ".join([f"{self.field}=...", *self.unsized]) + " or none"


#: Every table kind, in report order. Each column is described in its ``perturbation_name``.
DECLARED_KINDS: tuple[TableKind, ...] = (
    # columns: angle of the camera-IMU rotation error, degrees; the paper's Table 1 layout
    TableKind("calibration", "rot", "deg", "camera-IMU rotation error",
              "Calibration robustness (Table 1 layout)",
              standard=("none", "rot=5deg", "rot=10deg", "rot=15deg")),
    # columns: camera time offset (camera clock minus IMU clock), milliseconds, then unsync
    TableKind("sync", "dt", "ms", "camera-IMU time offset",
              "Time-synchronisation robustness", unsized=("unsync",),
              standard=("none", "dt=5ms", "dt=10ms", "dt=20ms", "dt=50ms", "dt=100ms",
                        "unsync")),
    # columns: length of the camera-IMU translation error, centimetres
    TableKind("translation", "trans", "cm", "camera-IMU translation error",
              "Extrinsic translation robustness", scale=100.0),
)

BY_NAME: dict[str, TableKind] = {k.name: k for k in DECLARED_KINDS}

#: The robustness kinds' names (the declarations above), in report order.
ROBUSTNESS_KINDS: tuple[str, ...] = tuple(BY_NAME)

#: The consistency table (mean NEES per estimator and perturbation,
#: :mod:`~vio_bench.reports.tables.consistency`): no perturbation is its column, so it has no
#: declaration.
CONSISTENCY = "consistency"

#: The KITTI table (segment errors per estimator and length,
#: :mod:`~vio_bench.reports.tables.kitti`): of another shape too.
KITTI = "kitti"

#: Every table's name, e.g. for a command line's choices.
TABLE_KINDS: tuple[str, ...] = (*ROBUSTNESS_KINDS, CONSISTENCY, KITTI)

#: Perturbation specs of the paper-style layout of each kind (shown even when not run).
STANDARD_COLUMNS: dict[str, tuple[str, ...]] = {k.name: k.standard for k in DECLARED_KINDS}

#: What each kind's columns measure.
PERTURBATION_NAMES: dict[str, str] = {k.name: k.perturbation_name for k in DECLARED_KINDS}


def table_kind(name: str) -> TableKind:
    """The declaration of the kind ``name``.

    Raises:
        ConfigError: no kind of that name.
    """
    if name == CONSISTENCY:
        raise ConfigError("the consistency table is not a robustness table: build it with "
                          "build_consistency_table")
    if name == KITTI:
        raise ConfigError("the KITTI table is not a robustness table: build it with "
                          "build_kitti_table")
    try:
        return BY_NAME[name]
    except KeyError:
        raise ConfigError(
            f"unknown table '{name}'; expected one of: {', '.join(TABLE_KINDS)}") from None


def column_of(kind: str, perturbation: str) -> Column | None:
    """The column of the ``kind`` table that a job with this canonical perturbation spec
    belongs to (``None``: not in this kind of table).

    Raises:
        ConfigError: unknown kind.
    """
    return table_kind(kind).column_of(perturbation)
