"""The consistency table: mean NEES per estimator and perturbation, with its 95 % bounds.

One row per estimator that reports pose covariances (a done row with a finite ``nees_pos`` or
``nees_rot``) and per perturbation it ran (the unperturbed runs first; zero-size specs such as
``rot=0deg`` count as unperturbed). A row holds the mean over runs of each run's NEES
(:mod:`vio_bench.metrics.nees`: the mean over the run's poses; 3 when consistent), the number
of runs ``n`` that have both values, and the two-sided 95 % bounds of the average of ``n``
chi-square values with 3 degrees of freedom, ``chi2.ppf(0.025, 3n) / n`` and
``chi2.ppf(0.975, 3n) / n``. A value above the upper bound is marked ``↑`` (the covariance
is too small: overconfident), one below the lower bound ``↓`` (too large: conservative).

The bounds treat each run's value as one chi-square sample; a run's mean over many
correlated poses varies less than that, so the band is wide for it and a marked value is
clearly inconsistent.
"""

from __future__ import annotations

import csv
import html
import io
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from vio_bench.core.errors import ConfigError
from vio_bench.metrics.nees import NEES_DOF
from vio_bench.reports.tables.query import one_per_experiment
from vio_bench.reports.tables.render import tex_escape

ABOVE, BELOW = "↑", "↓"
UNPERTURBED = "none"


def nees_bounds(n: int, level: float = 0.95) -> tuple[float, float]:
    """Two-sided ``level`` bounds of the mean of ``n`` chi-square(3) values (NaN for n < 1)."""
    if n < 1:
        return math.nan, math.nan
    from scipy.stats import chi2

    tail = (1.0 - level) / 2.0
    dof = NEES_DOF * n
    return float(chi2.ppf(tail, dof) / n), float(chi2.ppf(1.0 - tail, dof) / n)


@dataclass(frozen=True)
class ConsistencyRow:
    """One estimator at one perturbation.

    Attributes:
        estimator: its name.
        perturbation: the canonical perturbation (``"none"`` for the unperturbed runs).
        pos, rot: each run's ``nees_pos`` / ``nees_rot`` (runs that have both).
        n_failed: failed runs.
        n_missing: done runs without both values (a covariance unusable at some pose).
        job_ids: every run's job id, in store order.
    """

    estimator: str
    perturbation: str
    pos: tuple[float, ...] = ()
    rot: tuple[float, ...] = ()
    n_failed: int = 0
    n_missing: int = 0
    job_ids: tuple[str, ...] = ()

    @property
    def n(self) -> int:
        return len(self.pos)

    @property
    def mean_pos(self) -> float:
        return math.fsum(self.pos) / self.n if self.n else math.nan

    @property
    def mean_rot(self) -> float:
        return math.fsum(self.rot) / self.n if self.n else math.nan

    @property
    def bounds(self) -> tuple[float, float]:
        return nees_bounds(self.n)

    def mark(self, value: float) -> str:
        """``↑`` above the upper bound, ``↓`` below the lower one, else ``""``."""
        lo, hi = self.bounds
        if not math.isfinite(value) or not math.isfinite(lo):
            return ""
        return ABOVE if value > hi else BELOW if value < lo else ""

    def value_text(self, value: float, precision: int) -> str:
        if not math.isfinite(value):
            return "n/a"
        mark = self.mark(value)
        return f"{value:.{precision}f}" + (f" {mark}" if mark else "")


@dataclass(frozen=True)
class ConsistencyTable:
    """The consistency table, independent of its output format.

    Attributes:
        rows: one per (estimator, perturbation), estimators sorted, unperturbed first.
        datasets: the datasets of the rows used.
        without_covariance: estimators of the store's rows with no NEES (not listed).
    """

    rows: tuple[ConsistencyRow, ...]
    datasets: tuple[str, ...] = ()
    without_covariance: tuple[str, ...] = ()

    @property
    def title(self) -> str:
        return "NEES of position and orientation (3 when consistent)"

    @property
    def note(self) -> str:
        text = (f"mean over runs of each run's mean NEES over its poses, without alignment "
                f"({', '.join(self.datasets)}); n: runs with both values; bounds: two-sided "
                f"95 % for the mean of n chi-square(3) values; {ABOVE}: above the bound "
                f"(overconfident), {BELOW}: below it (conservative)")
        failed = sum(r.n_failed for r in self.rows)
        missing = sum(r.n_missing for r in self.rows)
        if failed:
            text += f"; {failed} failed run(s) not counted"
        if missing:
            text += f"; {missing} run(s) whose covariance was unusable at some pose not counted"
        if self.without_covariance:
            text += ("; without pose covariances, not listed: "
                     + ", ".join(self.without_covariance))
        return text


def perturbation_key(perturbation: str) -> tuple[str, tuple]:
    """The perturbation as shown (a preset by its name: ``kitti-sync``) and its sort key
    (unperturbed first, then by kind and size)."""
    from vio_bench import perturb

    spec = perturb.parse(perturbation)
    sizes = [spec.magnitude(k) for k in spec.kinds]
    if all(s == 0.0 for s in sizes):  # also true for none (no kinds)
        return UNPERTURBED, ()
    return perturb.preset_name(spec) or spec.canonical(), tuple((k, math.inf if s is None else s)
                                   for k, s in zip(spec.kinds, sizes, strict=True))


def _finite(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def consistency_datasets(store_path: str | Path) -> list[str]:
    """Datasets of the store with a done row that has a NEES, sorted."""
    from vio_bench.runner.store import DONE, ResultsStore

    return sorted({r["dataset"] for r in ResultsStore(store_path, create=False).rows(DONE)
                   if _has_nees(r)})


def _has_nees(row: Mapping[str, Any]) -> bool:
    m = row.get("metrics") or {}
    return _finite(m.get("nees_pos")) or _finite(m.get("nees_rot"))


def build_consistency_table(store_path: str | Path,
                            dataset: str | None = None) -> ConsistencyTable:
    """The consistency table of a results store.

    Args:
        store_path: results folder or SQLite file.
        dataset: only rows of this dataset spec; default: the one dataset with NEES rows.

    Raises:
        ConfigError: no store, no row with a NEES, or several datasets with NEES rows and
            none chosen.
    """
    from vio_bench.runner.store import DONE, FAILED, ResultsStore

    store = ResultsStore(store_path, create=False)
    if dataset is None:
        found = consistency_datasets(store.path)
        if len(found) > 1:
            raise ConfigError(
                f"{store.path}: the consistency table would pool rows of {len(found)} "
                f"datasets ({', '.join(found)}); choose one (CLI: --dataset)")
        dataset = found[0] if found else None
    rows = [r for r in store.rows(dataset=dataset) if r["status"] in (DONE, FAILED)
            and r.get("failure_stage") != "input"]
    with_cov = {r["estimator"] for r in rows if r["status"] == DONE and _has_nees(r)}
    if not with_cov:
        where = f" of dataset '{dataset}'" if dataset else ""
        raise ConfigError(f"{store.path}: no row{where} has a NEES: no estimator in it "
                          "reports pose covariances")
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    order: dict[str, tuple] = {}
    for r in rows:
        if r["estimator"] not in with_cov:
            continue
        key, sort = perturbation_key(r["perturbation"])
        order[key] = sort
        groups.setdefault((r["estimator"], key), []).append(r)
    out, used = [], []
    for est, key in sorted(groups, key=lambda g: (g[0], order[g[1]] != (), order[g[1]])):
        kept = one_per_experiment(groups[(est, key)])
        used += kept
        out.append(_row(est, key, kept))
    return ConsistencyTable(
        rows=tuple(out),
        datasets=tuple(sorted({r["dataset"] for r in used})),
        without_covariance=tuple(sorted({r["estimator"] for r in rows} - with_cov)),
    )


def _row(estimator: str, perturbation: str, members: list[dict[str, Any]]) -> ConsistencyRow:
    from vio_bench.runner.store import FAILED

    pos, rot, n_failed, n_missing = [], [], 0, 0
    for r in members:
        if r["status"] == FAILED:
            n_failed += 1
            continue
        m = r.get("metrics") or {}
        if _finite(m.get("nees_pos")) and _finite(m.get("nees_rot")):
            pos.append(float(m["nees_pos"]))
            rot.append(float(m["nees_rot"]))
        else:
            n_missing += 1
    return ConsistencyRow(estimator, perturbation, tuple(pos), tuple(rot), n_failed, n_missing,
                          tuple(r["job_id"] for r in members))


# rendering --------------------------------------------------------------------------------
HEADER = ("estimator", "perturbation", "n", "NEES pos", "NEES rot", "95 % bounds")


def _grid(t: ConsistencyTable, precision: int) -> list[list[str]]:
    body = []
    for r in t.rows:
        lo, hi = r.bounds
        bounds = (f"[{lo:.{precision}f}, {hi:.{precision}f}]" if math.isfinite(lo) else "—")
        body.append([r.estimator, r.perturbation, str(r.n), r.value_text(r.mean_pos, precision),
                     r.value_text(r.mean_rot, precision), bounds])
    return [list(HEADER)] + body


def _markdown(t: ConsistencyTable, precision: int) -> str:
    grid = [[s.replace("|", "\\|") for s in row] for row in _grid(t, precision)]
    lines = [f"**{t.title}**", "", "| " + " | ".join(grid[0]) + " |",
             "|:---|:---|---:|---:|---:|---:|"]
    lines += ["| " + " | ".join(row) + " |" for row in grid[1:]]
    return "\n".join(lines + ["", f"_{t.note}_", ""])


def _csv(t: ConsistencyTable, precision: int) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerows(_grid(t, precision))
    return buf.getvalue()


def _csv_numeric(t: ConsistencyTable, precision: int) -> str:
    def num(v: float) -> str:
        return format(v, ".10g") if math.isfinite(v) else ""

    def side(r: ConsistencyRow, v: float) -> str:
        return {ABOVE: "1", BELOW: "-1", "": "0"}[r.mark(v)] if math.isfinite(v) else ""

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["estimator", "perturbation", "n", "n_failed", "nees_pos", "nees_rot", "lower",
                "upper", "pos_outside", "rot_outside"])
    for r in t.rows:
        lo, hi = r.bounds
        w.writerow([r.estimator, r.perturbation, r.n, r.n_failed, num(r.mean_pos),
                    num(r.mean_rot), num(lo), num(hi), side(r, r.mean_pos),
                    side(r, r.mean_rot)])
    return buf.getvalue()


def _latex(t: ConsistencyTable, precision: int) -> str:
    def cell(text: str) -> str:
        return (tex_escape(text).replace(ABOVE, r"$\uparrow$").replace(BELOW, r"$\downarrow$")
                .replace("—", "---"))

    grid = _grid(t, precision)
    lines = [r"\begin{table}[t]", r"\centering",
             r"\caption{" + tex_escape(t.title) + ". " + cell(t.note) + "}",
             r"\label{tab:consistency}", r"\begin{tabular}{llrrrr}", r"\toprule",
             " & ".join(cell(h) for h in grid[0]) + r" \\", r"\midrule"]
    lines += [" & ".join(cell(v) for v in row) + r" \\" for row in grid[1:]]
    return "\n".join(lines + [r"\bottomrule", r"\end{tabular}", r"\end{table}", ""])


def _html(t: ConsistencyTable, precision: int) -> str:
    e = html.escape
    grid = _grid(t, precision)
    lines = ['<table class="vio-bench-consistency">', f"  <caption>{e(t.title)}</caption>",
             "  <thead>", "    <tr>" + "".join(f"<th>{e(h)}</th>" for h in grid[0]) + "</tr>",
             "  </thead>", "  <tbody>"]
    for row in grid[1:]:
        tds = "".join(
            f'<td class="outside">{e(v)}</td>' if v.endswith((ABOVE, BELOW)) else f"<td>{e(v)}</td>"
            for v in row[1:])
        lines.append(f"    <tr><th>{e(row[0])}</th>{tds}</tr>")
    lines += ["  </tbody>", f'  <tfoot><tr><td colspan="{len(grid[0])}">{e(t.note)}'
              "</td></tr></tfoot>", "</table>", ""]
    return "\n".join(lines)


_WRITERS: dict[str, Callable[[ConsistencyTable, int], str]] = {
    "md": _markdown, "csv": _csv, "tex": _latex, "html": _html, "csv-num": _csv_numeric,
}


def render_consistency(table: ConsistencyTable, fmt: str = "md", precision: int = 2) -> str:
    """The consistency table as text in ``md``, ``csv``, ``tex``, ``html`` or ``csv-num``
    (numeric: ``nees_pos``, ``nees_rot``, ``lower``, ``upper`` at full precision and
    ``pos_outside``/``rot_outside`` as 1 above, -1 below, 0 inside the bounds).

    Raises:
        ConfigError: unknown format.
    """
    if fmt not in _WRITERS:
        raise ConfigError(f"unknown table format '{fmt}'; expected one of: "
                          f"{', '.join(_WRITERS)}")
    return _WRITERS[fmt](table, precision)
