"""Robustness tables from the results store: estimators x perturbation size, mean ± std.

Three kinds:

- ``calibration``: columns are the camera-IMU rotation errors present (degrees); a job
  counts when its perturbation is ``rot`` alone or ``none`` (0°). The paper's Table 1 layout
  (0, 5, 10, 15°) is :data:`STANDARD_COLUMNS` ``["calibration"]``.
- ``sync``: columns are the camera time offsets present (milliseconds), then ``unsync``; a job
  counts when its perturbation is ``dt`` alone, ``unsync`` alone or ``none`` (0 ms).
- ``translation``: columns are the camera-IMU translation errors present (centimetres); a job
  counts when its perturbation is ``trans`` alone or ``none`` (0 cm).

Jobs with any other perturbation (e.g. ``rot=5deg,dt=5ms``) belong to no table. A cell
pools every seed and sequence of its estimator and column: ``mean ± std`` of the metric over the
done runs (sample standard deviation; just the mean for one run), with ``(k/n failed)`` appended
when some runs failed, and ``FAILS`` when more than half of them failed. ``—`` marks a
combination that was not run. Rows still ``started`` (a sweep in progress) are left out.
With ``counts=True`` (what the report uses) every cell also shows its run count and a FAILS
cell its failure share: ``0.12 ± 0.02 (n=6)``, ``0.30 (n=5, 1/5 failed)``,
``FAILS (2/3 failed)``.

Formats: ``md``, ``tex`` (booktabs), ``html`` and ``csv`` hold the cell texts; ``csv-num`` is
the numeric form for analysis: per column ``<size>_mean``, ``<size>_std``, ``<size>_n`` (runs)
and ``<size>_n_failed`` (``<size>`` such as ``5deg``, ``-10ms``, ``2cm``, ``unsync``), empty
where undefined. Every cell keeps the job ids (spec hashes) and run ids of its rows, so a
report can trace each number back to the store.
"""

from __future__ import annotations

import csv
import html
import io
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vio_bench.core.errors import ConfigError

KINDS = ("calibration", "sync", "translation")
FORMATS = ("md", "csv", "tex", "html", "csv-num")
FAILS = "FAILS"
MISSING = "—"

#: Perturbation specs of the paper-style layout of each kind (shown even when not run).
STANDARD_COLUMNS: dict[str, tuple[str, ...]] = {
    "calibration": ("none", "rot=5deg", "rot=10deg", "rot=15deg"),
    "sync": ("none", "dt=5ms", "dt=10ms", "dt=20ms", "dt=50ms", "dt=100ms", "unsync"),
    "translation": (),
}


@dataclass(frozen=True)
class Column:
    """One perturbation size.

    Attributes:
        key: sort and lookup key, e.g. ``"rot=5"``, ``"dt=-10"``, ``"trans=2"``, ``"unsync"``.
        value: the size in the table unit (degrees, milliseconds, centimetres), ``None`` for
            ``unsync``.
        unit: ``"deg"``, ``"ms"``, ``"cm"`` or ``""``.
    """

    key: str
    value: float | None
    unit: str

    def label(self, fmt: str = "md") -> str:
        """Header text in ``fmt`` (``"5°"``, ``"10 ms"``; LaTeX ``$5^\\circ$``)."""
        if self.value is None:
            return "unsync"
        num = _num(self.value)
        if self.unit == "deg":
            return f"${num}^\\circ$" if fmt == "tex" else f"{num}°"
        return f"{num}\\,{self.unit}" if fmt == "tex" else f"{num} {self.unit}"

    @property
    def token(self) -> str:
        """A plain name for CSV headers and file names: ``"5deg"``, ``"-10ms"``, ``"unsync"``."""
        return "unsync" if self.value is None else f"{_num(self.value)}{self.unit}"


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
        return len(self.values) + self.n_failed + self.n_missing

    @property
    def mean(self) -> float:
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


@dataclass(frozen=True)
class Table:
    """A robustness table, independent of its output format.

    Attributes:
        kind: ``"calibration"`` or ``"sync"``.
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
        return self.cells.get((estimator, key), Cell())

    @property
    def title(self) -> str:
        unit = f" [{self.unit}]" if self.unit else ""
        return f"{self.metric}{unit} vs. {PERTURBATION_NAMES[self.kind]}"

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


PERTURBATION_NAMES = {
    "calibration": "camera-IMU rotation error",
    "sync": "camera-IMU time offset",
    "translation": "camera-IMU translation error",
}


def metric_unit(metric: str) -> str:
    """Unit of a metric key from its name."""
    if metric.endswith("_deg") or metric == "rpe_rot":
        return "deg"
    if metric.endswith("_pct"):
        return "%"
    if metric.startswith(("ate_", "rpe_trans")) or metric in ("final_position_error",
                                                             "path_length"):
        return "m"
    return ""


def _num(x: float) -> str:
    return f"{x:.6g}"


def column_of(kind: str, perturbation: str) -> Column | None:
    """The column a job with this canonical perturbation spec belongs to (``None``: not in
    this kind of table)."""
    from vio_bench import perturb

    spec = perturb.parse(perturbation)
    kinds = set(spec.kinds)
    if kind == "calibration":
        if kinds <= {"rot"}:
            v = round(spec.magnitude("rot") or 0.0, 6)
            return Column(f"rot={_num(v)}", v, "deg")
        return None
    if kind == "sync":
        if kinds <= {"dt"}:
            v = round(spec.magnitude("dt") or 0.0, 6)
            return Column(f"dt={_num(v)}", v, "ms")
        if kinds == {"unsync"}:
            return Column("unsync", None, "")
        return None
    if kind == "translation":
        if kinds <= {"trans"}:
            v = round(100.0 * (spec.magnitude("trans") or 0.0), 6)
            return Column(f"trans={_num(v)}", v, "cm")
        return None
    raise ConfigError(f"unknown table '{kind}'; expected one of: {', '.join(KINDS)}")


def table_datasets(store_path: str | Path, kind: str) -> tuple[list[str], list[str]]:
    """``(datasets with a perturbed run of this table's kind, datasets with only unperturbed
    rows for it)`` in the store, each sorted: a table pools rows of one dataset only.
    """
    from vio_bench.runner.store import DONE, FAILED, ResultsStore

    if kind not in KINDS:
        raise ConfigError(f"unknown table '{kind}'; expected one of: {', '.join(KINDS)}")
    perturbed, plain = set(), set()
    for r in ResultsStore(store_path, create=False).rows():
        if r["status"] not in (DONE, FAILED):
            continue
        col = column_of(kind, r["perturbation"])
        if col is not None:
            (plain if col.value == 0.0 else perturbed).add(r["dataset"])
    return sorted(perturbed), sorted(plain - perturbed)


def build_table(
    store_path: str | Path,
    kind: str,
    metric: str = "ate_posyaw",
    dataset: str | None = None,
    *,
    standard_columns: bool = False,
) -> Table:
    """Aggregate the store's rows into a table.

    Args:
        store_path: results folder or SQLite file.
        kind: ``"calibration"``, ``"sync"`` or ``"translation"``.
        metric: metric key of ``metrics.evaluate``.
        dataset: only rows of this dataset spec. Default: the one dataset of the store with a
            run of this table's perturbation kind (or with rows for it at all); with several
            such datasets, one must be chosen, since pooling, e.g., the ``kitti-like``
            unperturbed runs into the ``euroc-like`` 0° column would mix two populations.
        standard_columns: also show the columns of :data:`STANDARD_COLUMNS` that were not
            run (their cells read ``—``), so the table has the paper's layout.

    Raises:
        ConfigError: unknown kind, no store, no rows for this table, or a metric the store's
            rows do not have.
    """
    from vio_bench.runner.store import DONE, FAILED, ResultsStore

    if kind not in KINDS:
        raise ConfigError(f"unknown table '{kind}'; expected one of: {', '.join(KINDS)}")
    store = ResultsStore(store_path, create=False)
    if dataset is None:
        perturbed, plain = table_datasets(store.path, kind)
        candidates = perturbed or plain
        if len(candidates) > 1:
            raise ConfigError(
                f"{store.path}: the {kind} table would pool rows of {len(candidates)} datasets "
                f"({', '.join(candidates)}); choose one (CLI: --dataset)")
        dataset = candidates[0] if candidates else None
    rows = [r for r in store.rows(dataset=dataset) if r["status"] in (DONE, FAILED)]
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    columns: dict[str, Column] = {}
    known_metrics: set[str] = set()
    n_input_failed = 0
    for r in rows:
        col = column_of(kind, r["perturbation"])
        if col is None:
            continue
        if r["status"] == FAILED and r.get("failure_stage") == "input":
            n_input_failed += 1
            continue
        columns[col.key] = col
        groups.setdefault((r["estimator"], col.key), []).append(r)
        known_metrics.update(r["metrics"] or {})
    if not groups:
        need = {"calibration": "rot=... or none", "sync": "dt=..., unsync or none",
                "translation": "trans=... or none"}[kind]
        where = f" for dataset '{dataset}'" if dataset else ""
        broken = [r for r in rows if r.get("failure_stage") == "input"
                  and column_of(kind, r["perturbation"]) is not None]
        why = (f"; {len(broken)} job(s) whose input failed to load (first: "
               f"{broken[0]['reason']})" if broken else "")
        raise ConfigError(
            f"{store.path}: no finished jobs{where} for the {kind} table "
            f"(it needs perturbations {need}){why}")
    if known_metrics and metric not in known_metrics:
        raise ConfigError(
            f"unknown metric '{metric}'; the store has: {', '.join(sorted(known_metrics))}")
    cells: dict[tuple[str, str], Cell] = {}
    used: list[dict[str, Any]] = []
    for key in groups:
        groups[key] = _one_per_experiment(groups[key])
    for key, members in groups.items():
        values, n_failed, n_missing = [], 0, 0
        job_ids = tuple(r["job_id"] for r in members)
        run_ids = tuple(sorted({r["run_id"] for r in members if r.get("run_id")}))
        for r in members:
            used.append(r)
            if r["status"] == FAILED:
                n_failed += 1
                continue
            v = (r["metrics"] or {}).get(metric)
            if isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v):
                values.append(float(v))
            else:
                n_missing += 1
        cells[key] = Cell(tuple(values), n_failed, n_missing, job_ids, run_ids)
    if standard_columns:
        for spec in STANDARD_COLUMNS[kind]:
            col = column_of(kind, spec)
            if col is not None:
                columns.setdefault(col.key, col)
    ordered = sorted(columns.values(), key=lambda c: (c.value is None, c.value or 0.0))
    return Table(
        kind=kind,
        metric=metric,
        unit=metric_unit(metric),
        columns=tuple(ordered),
        estimators=tuple(sorted({e for e, _ in groups})),
        cells=cells,
        n_rows_used=len(used),
        datasets=tuple(sorted({r["dataset"] for r in used})),
        n_input_failed=n_input_failed,
        mixed_fingerprints=_mixed_fingerprints(used),
        mixed_harness=_mixed_harness(used),
    )


def _mixed_fingerprints(rows: list[dict[str, Any]]) -> dict[str, tuple[str, ...]]:
    """Estimators whose rows carry more than one estimator fingerprint (or version)."""
    seen: dict[str, set[str]] = {}
    for r in rows:
        fp = r.get("fingerprint") or r.get("estimator_version")
        if fp:
            seen.setdefault(r["estimator"], set()).add(str(fp))
    return {est: tuple(sorted(fps)) for est, fps in seen.items() if len(fps) > 1}


def _mixed_harness(rows: list[dict[str, Any]]) -> tuple[str, ...]:
    """The metric and perturbation code versions of ``rows`` of which there is more than one
    (``metrics.1+perturb.1`` counts as ``metrics.1`` and ``perturb.1``)."""
    seen: dict[str, set[str]] = {}
    for r in rows:
        for part in (r.get("harness_fingerprint") or "").split("+"):
            if part:
                seen.setdefault(part.partition(".")[0], set()).add(part)
    return tuple(sorted(v for parts in seen.values() if len(parts) > 1 for v in parts))


def _one_per_experiment(members: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The rows of one cell, one per experiment (sequence, seed, parameters): specs that
    differ in text but not in effect (``none`` and ``rot=0deg`` in the 0° column, from a plain
    run and a sweep) are one experiment, counted once — its most recently finished row."""
    import json

    latest: dict[tuple[Any, ...], dict[str, Any]] = {}
    for r in members:
        key = (r["sequence"], r["seed"], json.dumps(r.get("params") or {}, sort_keys=True))
        kept = latest.get(key)
        if kept is None or str(r.get("finished_at") or "") > str(kept.get("finished_at") or ""):
            latest[key] = r
    chosen = {id(r) for r in latest.values()}
    return [r for r in members if id(r) in chosen]


def render(table: Table, fmt: str = "md", precision: int = 2, *, counts: bool = False) -> str:
    """The table as text in ``md``, ``csv``, ``tex`` (booktabs), ``html`` or ``csv-num``.

    Args:
        table: from :func:`build_table`.
        fmt: one of :data:`FORMATS`.
        precision: decimals in text cells (``csv-num`` writes full precision).
        counts: show run counts and failure shares in text cells (see :meth:`Cell.text`).
    """
    if fmt not in FORMATS:
        raise ConfigError(f"unknown table format '{fmt}'; expected one of: {', '.join(FORMATS)}")
    if fmt == "csv-num":
        return _csv_numeric(table)
    writer = {"md": _markdown, "csv": _csv, "tex": _latex, "html": _html}[fmt]
    return writer(table, precision, counts)


def _grid(table: Table, precision: int, fmt: str, pm: str = "±",
          counts: bool = False) -> list[list[str]]:
    head = ["estimator"] + [c.label(fmt) for c in table.columns]
    body = [[est] + [table.cell(est, c.key).text(precision, pm, counts=counts)
                     for c in table.columns]
            for est in table.estimators]
    return [head] + body


def _markdown(table: Table, precision: int, counts: bool = False) -> str:
    grid = _grid(table, precision, "md", counts=counts)
    esc = [[s.replace("|", "\\|") for s in row] for row in grid]
    lines = [f"**{table.title}**", ""]
    lines.append("| " + " | ".join(esc[0]) + " |")
    lines.append("|" + "|".join([":---"] + ["---:"] * len(table.columns)) + "|")
    lines += ["| " + " | ".join(row) + " |" for row in esc[1:]]
    lines += ["", f"_{table.note}_", ""]
    return "\n".join(lines)


def _csv(table: Table, precision: int, counts: bool = False) -> str:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerows(_grid(table, precision, "csv", counts=counts))
    return buf.getvalue()


def _csv_numeric(table: Table) -> str:
    def num(v: float) -> str:
        return format(v, ".10g") if math.isfinite(v) else ""

    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    head = ["estimator"]
    for c in table.columns:
        head += [f"{c.token}_mean", f"{c.token}_std", f"{c.token}_n", f"{c.token}_n_failed"]
    writer.writerow(head)
    for est in table.estimators:
        line = [est]
        for c in table.columns:
            cell = table.cell(est, c.key)
            line += [num(cell.mean), num(cell.std), str(cell.n_runs), str(cell.n_failed)]
        writer.writerow(line)
    return buf.getvalue()


_TEX_ESCAPES = {
    "\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#", "_": r"\_",
    "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}", "^": r"\textasciicircum{}",
}


def tex_escape(text: str) -> str:
    """``text`` with LaTeX's special characters escaped."""
    return "".join(_TEX_ESCAPES.get(ch, ch) for ch in text)


def _latex(table: Table, precision: int, counts: bool = False) -> str:
    def cell(text: str) -> str:
        if text.startswith(FAILS):
            return r"\textsc{fails}" + tex_escape(text[len(FAILS):])
        if text == MISSING:
            return "---"
        return tex_escape(text).replace("±", r"$\pm$")

    head = ["Estimator"] + [c.label("tex") for c in table.columns]
    lines = [
        r"\begin{table}[t]",
        r"\centering",
        r"\caption{" + tex_escape(table.title) + ". "
        + tex_escape(table.note).replace("±", r"$\pm$").replace(MISSING, "---") + "}",
        r"\label{tab:" + table.kind + "}",
        r"\begin{tabular}{l" + "r" * len(table.columns) + "}",
        r"\toprule",
        " & ".join(head) + r" \\",
        r"\midrule",
    ]
    for est in table.estimators:
        cells = [cell(table.cell(est, c.key).text(precision, counts=counts))
                 for c in table.columns]
        lines.append(" & ".join([tex_escape(est)] + cells) + r" \\")
    lines += [r"\bottomrule", r"\end{tabular}", r"\end{table}", ""]
    return "\n".join(lines)


def _html(table: Table, precision: int, counts: bool = False) -> str:
    grid = _grid(table, precision, "html", counts=counts)
    e = html.escape
    lines = [f'<table class="vio-bench-{table.kind}">',
             f"  <caption>{e(table.title)}</caption>",
             "  <thead>",
             "    <tr>" + "".join(f"<th>{e(h)}</th>" for h in grid[0]) + "</tr>",
             "  </thead>",
             "  <tbody>"]
    for row in grid[1:]:
        tds = "".join(
            f'<td class="fails">{e(v)}</td>' if v.startswith(FAILS) else f"<td>{e(v)}</td>"
            for v in row[1:])
        lines.append(f"    <tr><th>{e(row[0])}</th>{tds}</tr>")
    lines += ["  </tbody>", f"  <tfoot><tr><td colspan=\"{len(grid[0])}\">{e(table.note)}"
              "</td></tr></tfoot>", "</table>", ""]
    return "\n".join(lines)
