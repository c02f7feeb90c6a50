"""The robustness table as data: estimators x columns of cells, independent of any format."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

from vio_bench.reports.tables.kinds import Column, table_kind
from vio_bench.reports.tables.stats import FAILS, MISSING, Cell


def metric_unit(metric: str) -> str:
    """Unit of a metric key from its name (``"m"``, ``"deg"``, ``"%"`` or ``""``)."""
    if metric.endswith("_deg") or metric == "rpe_rot":
        return "deg"
    if metric.endswith("_pct"):
        return "%"
    if metric.startswith(("ate_", "rpe_trans")) or metric in ("final_position_error",
                                                             "path_length"):
        return "m"
    return ""


@dataclass(frozen=True)
class Table:
    """A robustness table, independent of its output format.

    Attributes:
        kind: the table kind's name (``"calibration"``, ``"sync"``, ``"translation"``).
        metric: the metric key (e.g. ``"ate_posyaw"``).
        unit: the metric's unit (``"m"``, ``"deg"``, ``"%"`` or ``""``).
        columns: perturbation sizes, in display order.
        estimators: row names, sorted.
        cells: ``{(estimator, column key): Cell}``.
        n_rows_used: store rows that went into the table.
        datasets: datasets of those rows.
        n_input_failed: rows left out because their job failed before the estimator ran (its
            input did not load): no result of the estimator, so not a FAILS either.
        mixed_fingerprints: estimators whose rows here were made by more than one version
            (their fingerprints, sorted): rows kept with ``--keep-stale``, pooled.
        mixed_harness: versions of the metric or perturbation code, when the rows here were
            made by more than one of either (e.g. ``("metrics.1", "metrics.2")``).
    """

    kind: str
    metric: str
    unit: str
    columns: tuple[Column, ...]
    estimators: tuple[str, ...]
    cells: Mapping[tuple[str, str], Cell] = field(default_factory=dict)
    n_rows_used: int = 0
    datasets: tuple[str, ...] = ()
    n_input_failed: int = 0
    mixed_fingerprints: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    mixed_harness: tuple[str, ...] = ()

    def cell(self, estimator: str, key: str) -> Cell:
        """The cell of ``estimator`` at the column ``key``; an empty cell when not run."""
        return self.cells.get((estimator, key), Cell())

    @property
    def title(self) -> str:
        """``"ate_posyaw [m] vs. camera-IMU rotation error"``."""
        unit = f" [{self.unit}]" if self.unit else ""
        return f"{self.metric}{unit} vs. {table_kind(self.kind).perturbation_name}"

    @property
    def has_perturbed_runs(self) -> bool:
        """Some run of the table's perturbation kind has a non-zero size (a table of
        unperturbed runs alone measures no robustness)."""
        return any(self.cell(est, c.key).n_runs
                   for est in self.estimators for c in self.columns if c.value != 0.0)

    @property
    def job_ids(self) -> tuple[str, ...]:
        """Every job id in the table, each once, in row/column order."""
        seen: dict[str, None] = {}
        for est in self.estimators:
            for col in self.columns:
                seen.update(dict.fromkeys(self.cell(est, col.key).job_ids))
        return tuple(seen)

    @property
    def note(self) -> str:
        """The table's footnote: what a cell is, the FAILS and ``—`` marks, and what was left
        out or pooled."""
        text = (f"mean ± std over seeds and sequences ({', '.join(self.datasets)}); "
                f"{FAILS}: more than half of the runs failed; {MISSING}: not run")
        if self.n_input_failed:
            text += (f"; {self.n_input_failed} job(s) whose input failed to load are not "
                     "counted (run the sweep again once it loads)")
        for est, fps in sorted(self.mixed_fingerprints.items()):
            text += f"; {est} pools rows of {len(fps)} versions ({', '.join(fps)})"
        if self.mixed_harness:
            text += (f"; rows of several metric or perturbation code versions are pooled "
                     f"({', '.join(self.mixed_harness)})")
        return text
