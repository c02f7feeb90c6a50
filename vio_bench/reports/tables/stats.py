"""The statistics of one table cell: mean ± std over runs, run counts and the FAILS rule.

A cell pools every run (seed and sequence) of one estimator at one column. Its text is
``mean ± std`` of the metric over the done runs (sample standard deviation; just the mean for
one run), with ``(k/n failed)`` appended when some runs failed, and ``FAILS`` when more than
half of them failed. ``—`` marks a combination that was not run; ``n/a`` one whose done runs
have no finite value of the metric. With ``counts=True`` every cell also shows its run count
and a FAILS cell its failure share: ``0.12 ± 0.02 (n=6)``, ``0.30 (n=5, 1/5 failed)``,
``FAILS (2/3 failed)``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

FAILS = "FAILS"
MISSING = "—"


@dataclass(frozen=True)
class Cell:
    """Statistics of one estimator at one perturbation size.

    Attributes:
        values: the metric of each done run (finite values only).
        n_failed: failed runs.
        n_missing: done runs without a finite value of the metric.
        job_ids: job ids (spec hashes) of every run in the cell, in store order.
        run_ids: the distinct ``vio-bench run`` ids that wrote those rows, sorted.
    """

    values: tuple[float, ...] = ()
    n_failed: int = 0
    n_missing: int = 0
    job_ids: tuple[str, ...] = ()
    run_ids: tuple[str, ...] = ()

    @property
    def n_runs(self) -> int:
        """Runs in the cell: done (with or without a value) and failed."""
        return len(self.values) + self.n_failed + self.n_missing

    @property
    def mean(self) -> float:
        """Mean of :attr:`values`; NaN when there are none."""
        return math.fsum(self.values) / len(self.values) if self.values else math.nan

    @property
    def std(self) -> float:
        """Sample standard deviation (ddof=1); NaN for fewer than two values."""
        n = len(self.values)
        if n < 2:
            return math.nan
        m = self.mean
        return math.sqrt(math.fsum((v - m) ** 2 for v in self.values) / (n - 1))

    @property
    def fails(self) -> bool:
        """More than half of the runs failed."""
        return self.n_failed * 2 > self.n_runs

    @property
    def fail_share(self) -> float:
        """Failed runs / runs (NaN for an empty cell)."""
        return self.n_failed / self.n_runs if self.n_runs else math.nan

    def text(self, precision: int = 2, pm: str = "±", *, counts: bool = False) -> str:
        """The cell as text: ``"0.12 ± 0.03 (1/6 failed)"``, ``"FAILS"`` or ``"—"``.

        Args:
            precision: decimals of mean and std.
            pm: the plus-minus sign.
            counts: also show the run count and, for FAILS, the failure share
                (``"0.12 ± 0.03 (n=6, 1/6 failed)"``, ``"FAILS (2/3 failed)"``).
        """
        if self.n_runs == 0:
            return MISSING
        failed = f"{self.n_failed}/{self.n_runs} failed"
        if self.fails:
            return f"{FAILS} ({failed})" if counts else FAILS
        notes = [f"n={self.n_runs}"] if counts else []
        if self.n_failed:
            notes.append(failed)
        if not self.values:
            return "n/a" + (f" ({', '.join(notes)})" if counts else "")
        out = f"{self.mean:.{precision}f}"
        if len(self.values) >= 2:
            out += f" {pm} {self.std:.{precision}f}"
        if notes:
            out += f" ({', '.join(notes)})"
        return out


def cell_of_rows(rows: Iterable[Mapping[str, Any]], metric: str) -> Cell:
    """The cell of some store rows (``done`` or ``failed``, one per experiment).

    Args:
        rows: store rows (``status``, ``metrics``, ``job_id``, ``run_id``), in store order.
        metric: the metric key whose values are pooled.

    Returns:
        A failed row counts in ``n_failed``; a done row gives a value when its metric is a
        finite number (booleans are not), else it counts in ``n_missing``.
    """
    from vio_bench.runner.store import FAILED

    members = list(rows)
    values, n_failed, n_missing = [], 0, 0
    for r in members:
        if r["status"] == FAILED:
            n_failed += 1
            continue
        v = (r["metrics"] or {}).get(metric)
        if isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v):
            values.append(float(v))
        else:
            n_missing += 1
    job_ids = tuple(r["job_id"] for r in members)
    run_ids = tuple(sorted({r["run_id"] for r in members if r.get("run_id")}))
    return Cell(tuple(values), n_failed, n_missing, job_ids, run_ids)
