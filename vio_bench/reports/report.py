"""``report``: the whole report of a results store as one self-contained folder.

The folder (what ``vio-bench report`` writes)::

    index.html            tables, figures and provenance; opens offline (inline CSS, relative
                          image paths, no external resources)
    README.md             the same content for GitHub (relative image links)
    tables/<kind>.{md,tex,html,csv}             each robustness table (csv: numeric columns)
    tables/<kind>_robustness.{md,tex,csv}       its robustness summary
    tables/consistency.{md,tex,html,csv}        the NEES table, when some estimator reports
                                                pose covariances
    tables/kitti{,-by-sequence}.{md,tex,html,csv}   the KITTI segment errors, when runs on
                                                KITTI-like sequences are in the store
    figures/*.png                               the figures
    provenance.csv        one line per (table cell, store row): job id (spec hash), run id,
                          status, sequence, seed, perturbation, metric value, failure
                          reason, trajectory file (relative to the results folder)
    provenance.json       the runs that wrote the cited rows; per cell, its job ids and run ids

A table or figure whose data the store lacks is a placeholder section that says why; nothing
is left out silently. Tables show the paper's layout (0/5/10/15°; 0/5/10/20/50/100 ms and
unsync), ``—`` where a size was not run.
"""

from __future__ import annotations

import csv
import html
import io
import json
import logging
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vio_bench.core.errors import ConfigError, VioBenchError
from vio_bench.reports import consistency_section as nees
from vio_bench.reports import figures as figs
from vio_bench.reports import kitti_section as kitti_sec
from vio_bench.reports.summary import render_summary, summarise
from vio_bench.reports.tables import (
    DECLARED_KINDS,
    PERTURBATION_NAMES,
    ROBUSTNESS_KINDS,
    Table,
    build_table,
    render,
    table_datasets,
)

log = logging.getLogger(__name__)

TABLES_DIR, FIGURES_DIR = "tables", "figures"
TABLE_NAMES = {k.name: k.section_title for k in DECLARED_KINDS}


@dataclass(frozen=True)
class TableItem:
    """One table section: the table and its files, or the reason it is missing."""

    kind: str
    title: str
    table: Table | None = None
    files: Mapping[str, str] = field(default_factory=dict)
    html: str = ""
    md: str = ""
    summary_html: str = ""
    summary_md: str = ""
    missing: str = ""
    dataset: str = ""
    stem: str = ""

    @property
    def key(self) -> str:
        """File stem and page anchor: the kind, suffixed by the dataset when a store has
        sweeps of one kind on several datasets."""
        return self.stem or self.kind


@dataclass(frozen=True)
class FigureItem:
    """One figure section: a PNG path relative to the report, or the reason it is missing."""

    key: str
    title: str
    caption: str
    path: str = ""
    missing: str = ""


def report(
    results_dir: str | Path,
    out_dir: str | Path,
    *,
    training_logs: str | Path | Mapping[str, str | Path] | None = None,
    metric: str = "ate_posyaw",
    datasets: Any = None,
    svg: bool = False,
) -> Path:
    """Write the report of a results store into ``out_dir``.

    Args:
        results_dir: results folder or SQLite file.
        out_dir: the report folder (created; files of the same names are replaced).
        training_logs: CSV training logs for the training-curve figure (a folder of
            ``f2f.csv``/``se3.csv``/``joint.csv``, a file, or ``{label: path}``).
        metric: the metric of the tables and curves.
        datasets: a ``DatasetRegistry`` to load ground truth from (default: installed plugins).
        svg: also write SVG figures.

    Returns:
        The path of ``index.html``.

    Raises:
        ConfigError: no results store at ``results_dir``.
    """
    from vio_bench.runner.store import ResultsStore

    store = ResultsStore(results_dir, create=False)
    out = Path(out_dir)
    (out / TABLES_DIR).mkdir(parents=True, exist_ok=True)
    (out / FIGURES_DIR).mkdir(parents=True, exist_ok=True)
    rows = store.rows()
    tables = [item for kind in ROBUSTNESS_KINDS
              for item in _table_items(store.path, kind, metric, out)]
    figures = _figures(store, out, tables, training_logs, metric, datasets, svg)
    runs = store.runs()
    consistency = nees.consistency_items(store.path, out, TABLES_DIR)
    kitti = kitti_sec.kitti_items(store.path, out, TABLES_DIR, datasets)
    cells = _provenance(out, tables, rows, runs, metric, consistency, kitti)
    context = {"store": str(results_dir), "rows": rows, "runs": runs, "metric": metric,
               "n_cells": len(cells), "consistency": consistency, "kitti": kitti}
    (out / "index.html").write_text(_html_page(context, tables, figures), encoding="utf-8")
    (out / "README.md").write_text(_markdown_page(context, tables, figures), encoding="utf-8")
    log.info("report of %s written to %s", store.path, out)
    return out / "index.html"


# tables -----------------------------------------------------------------------------------
def _table_items(store_path: Path, kind: str, metric: str, out: Path) -> list[TableItem]:
    """The ``kind`` table of every dataset of the store that has a sweep of that kind (one
    table per dataset; a dataset with only unperturbed runs measures no robustness)."""
    perturbed, _ = table_datasets(store_path, kind)
    if not perturbed:
        return [TableItem(kind, TABLE_NAMES[kind], missing=(
            f"the store has only unperturbed runs for this table; no "
            f"{PERTURBATION_NAMES[kind]} was swept"))]
    several = len(perturbed) > 1
    return [_table_item(store_path, kind, metric, out, ds, suffixed=several) for ds in perturbed]


def _slug(text: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "-" for c in text).strip("-")


def _table_item(store_path: Path, kind: str, metric: str, out: Path, dataset: str,
                suffixed: bool = False) -> TableItem:
    title = TABLE_NAMES[kind] + (f" — {dataset}" if suffixed else "")
    stem = f"{kind}-{_slug(dataset)}" if suffixed else kind
    try:
        t = build_table(store_path, kind, metric, dataset, standard_columns=True)
    except ConfigError as exc:
        return TableItem(kind, title, missing=str(exc), dataset=dataset, stem=stem)
    files = {}
    for fmt, ext in (("md", "md"), ("tex", "tex"), ("html", "html"), ("csv-num", "csv")):
        rel = f"{TABLES_DIR}/{stem}.{ext}"
        (out / rel).write_text(render(t, fmt, counts=True), encoding="utf-8")
        files[fmt] = rel
    summary = summarise(t)
    for fmt in ("md", "tex", "csv"):
        rel = f"{TABLES_DIR}/{stem}_robustness.{fmt}"
        (out / rel).write_text(render_summary(summary, fmt), encoding="utf-8")
        files[f"summary-{fmt}"] = rel
    return TableItem(kind, title, t, files, render(t, "html", counts=True),
                     render(t, "md", counts=True), render_summary(summary, "html"),
                     render_summary(summary, "md"), dataset=dataset, stem=stem)


# figures ----------------------------------------------------------------------------------
def _figures(store: Any, out: Path, tables: list[TableItem], training_logs: Any, metric: str,
             datasets: Any, svg: bool) -> list[FigureItem]:
    gt = figs.GroundTruthLoader(datasets)
    items = []

    def add(key: str, title: str, caption: str, draw: Any) -> None:
        rel = f"{FIGURES_DIR}/{key}.png"
        try:
            draw(out / rel)
        except figs.MissingData as exc:
            items.append(FigureItem(key, title, caption, missing=str(exc)))
            return
        except (VioBenchError, OSError) as exc:  # e.g. a dataset that cannot be loaded here
            log.warning("figure %s not drawn: %s", key, exc)
            items.append(FigureItem(key, title, caption,
                                    missing=f"could not be drawn: {type(exc).__name__}: {exc}"))
            return
        items.append(FigureItem(key, title, caption, path=rel))

    add("trajectories_calibration", "Trajectories at each rotation error (Fig. 4)",
        "Top view (x–y) of the ground truth and of every estimator at each camera–IMU "
        "rotation error; first seed; estimates posyaw-aligned as for ate_posyaw.",
        lambda p: figs.trajectory_overlays(store, p, groundtruth=gt, svg=svg))
    for item in tables:
        def draw(p: Path, item: TableItem = item) -> Path:
            if item.table is None:
                raise figs.MissingData(item.missing)
            return figs.error_vs_perturbation(store, p, table=item.table, svg=svg)

        where = f" — {item.dataset}" if item.stem and item.stem != item.kind else ""
        add(f"{metric}_vs_{item.key}", f"{metric} vs. {PERTURBATION_NAMES[item.kind]}{where}",
            "Mean ± std over seeds and sequences, one line per estimator; × marks a size "
            "where the estimator FAILS (more than half of its runs failed).", draw)
    add("kitti_segments", "KITTI-style segment errors (Fig. 6)",
        "Translation (%) and rotation (deg/100 m) error vs. segment length, unperturbed runs "
        "on KITTI-like sequences, pooled over all segments of all runs; segment lengths are "
        "100–800 m, or scaled down to fit shorter paths (8 steps, longest ≤ 80 % of the "
        "shortest path).",
        lambda p: figs.kitti_segment_figure(store, p, groundtruth=gt, svg=svg))

    def training(p: Path) -> Path:
        if training_logs is None:
            raise figs.MissingData(
                "no training logs given (report(..., training_logs=DIR) with f2f.csv, "
                "se3.csv, joint.csv: columns epoch or step, train_loss, val_loss / val_ate)")
        return figs.training_curves(training_logs, p, svg=svg)

    add("training_curves", "Training curves (Fig. 5)",
        "Training loss and validation curves of the learned model for each loss kind "
        "(f2f, se3, joint).", training)
    return items


# provenance -------------------------------------------------------------------------------
_PROV_COLUMNS = ("table", "estimator", "column", "job_id", "run_id", "status", "dataset",
                 "sequence", "seed", "perturbation", "metric", "value", "reason",
                 "trajectory_path", "fingerprint", "harness_fingerprint")


def _provenance(out: Path, tables: list[TableItem], rows: list[dict[str, Any]],
                runs: list[dict[str, Any]], metric: str,
                consistency: list[nees.ConsistencyItem],
                kitti: list[kitti_sec.KittiItem]) -> list[dict[str, Any]]:
    by_id = {r["job_id"]: r for r in rows}
    cells, lines = [], []
    for item in tables:
        t = item.table
        if t is None:
            continue
        for est in t.estimators:
            for col in t.columns:
                cell = t.cell(est, col.key)
                if not cell.n_runs:
                    continue
                cells.append({"table": item.key, "estimator": est, "column": col.label(),
                              "n": cell.n_runs, "n_failed": cell.n_failed,
                              "text": cell.text(counts=True), "job_ids": list(cell.job_ids),
                              "run_ids": list(cell.run_ids)})
                for jid in cell.job_ids:
                    r = by_id[jid]
                    value = (r.get("metrics") or {}).get(metric)
                    lines.append([item.key, est, col.label(), jid, r.get("run_id") or "",
                                  r["status"], r["dataset"], r["sequence"], r["seed"],
                                  r["perturbation"], metric, "" if value is None else value,
                                  r.get("reason") or "", r.get("trajectory_path") or "",
                                  r.get("fingerprint") or r.get("estimator_version") or "",
                                  r.get("harness_fingerprint") or ""])
    for more_cells, more_lines in (nees.provenance(consistency, by_id),
                                   kitti_sec.provenance(kitti, by_id)):
        cells, lines = cells + more_cells, lines + more_lines
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(_PROV_COLUMNS)
    w.writerows(lines)
    (out / "provenance.csv").write_text(buf.getvalue(), encoding="utf-8")
    # the runs that wrote a cited row: a store's every invocation (most of which found their
    # jobs done) would grow this file by each rerun of the report's sweeps
    wrote = {by_id[jid].get("run_id") for cell in cells for jid in cell["job_ids"]}
    runs_out = [{k: r.get(k) for k in ("run_id", "started_at", "finished_at", "config",
                                       "summary")} for r in runs if r["run_id"] in wrote]
    (out / "provenance.json").write_text(json.dumps(
        {"metric": metric, "runs": runs_out, "cells": cells}, indent=1, default=str),
        encoding="utf-8")
    return cells


def _store_facts(rows: list[dict[str, Any]]) -> list[list[str]]:
    status = Counter(r["status"] for r in rows)
    versions = sorted({(r.get("versions") or {}).get("vio-bench", "") for r in rows} - {""})
    revs = sorted({r.get("git_rev") or "" for r in rows} - {""})
    libraries: dict[str, set[str]] = {}
    for r in rows:
        for name, v in (r.get("versions") or {}).items():
            if name != "vio-bench":
                libraries.setdefault(name, set()).add(str(v))

    def names(key: str) -> str:
        return ", ".join(sorted({str(r[key]) for r in rows})) or "—"

    return [
        ["", "in the store"],
        ["rows", ", ".join(f"{n} {s}" for s, n in sorted(status.items())) or "none"],
        ["estimators", names("estimator")],
        ["datasets", names("dataset")],
        ["sequences", names("sequence")],
        ["seeds", names("seed")],
        ["vio-bench versions", ", ".join(versions) or "—"],
        ["git revisions", ", ".join(r[:12] for r in revs) or "—"],
        ["libraries (in the rows)", "; ".join(
            f"{name} {', '.join(sorted(v))}" for name, v in sorted(libraries.items())) or "—"],
    ]


def _runs_grid(runs: list[dict[str, Any]]) -> list[list[str]]:
    """The runs that wrote rows or did not finish; the ones that found every job already in
    the store (a resumed sweep with nothing left) are counted in a last line."""
    grid = [["run id", "started (UTC)", "finished (UTC)", "git revision", "jobs", "ran"]]
    idle = 0
    for r in runs:
        cfg, summ = r.get("config") or {}, r.get("summary") or {}
        if summ and not (summ.get("n_done") or summ.get("n_failed")):
            idle += 1
            continue
        stale = cfg.get("n_stale") or 0
        again = f" ({stale} stale rows run again)" if stale else ""
        ran = (f"{summ.get('n_done', 0)} done, {summ.get('n_failed', 0)} failed, "
               f"{summ.get('n_skipped', 0)} skipped{again}") if summ else "unfinished"
        grid.append([r["run_id"], str(r.get("started_at") or "")[:19],
                     str(r.get("finished_at") or "")[:19], str(cfg.get("git_rev") or "—")[:12],
                     str(cfg.get("n_jobs", "")), ran])
    if idle:
        grid.append([f"{idle} more", "", "", "", "", "every job already in the store"])
    return grid


def _trace_grid(tables: list[TableItem]) -> list[list[str]]:
    grid = [["table", "estimator", "column", "cell", "job ids (first 12 hex digits)"]]
    for item in tables:
        t = item.table
        if t is None:
            continue
        for est in t.estimators:
            for col in t.columns:
                cell = t.cell(est, col.key)
                if cell.n_runs:
                    grid.append([item.key, est, col.label(), cell.text(counts=True),
                                 " ".join(j[:12] for j in cell.job_ids)])
    return grid


# HTML -------------------------------------------------------------------------------------
_CSS = """
body{font-family:-apple-system,"Segoe UI",Helvetica,Arial,sans-serif;margin:0;color:#1f2328;
background:#fff}main{max-width:1200px;margin:0 auto;padding:1.5rem}
h1{margin-top:0}h2{border-bottom:1px solid #d0d7de;padding-bottom:.3rem;margin-top:2.2rem}
table{border-collapse:collapse;margin:.8rem 0;font-size:.9rem}
th,td{border:1px solid #d0d7de;padding:.3rem .6rem;text-align:right}
th:first-child,td:first-child{text-align:left}thead th{background:#f6f8fa}
caption{font-weight:600;text-align:left;padding:.3rem 0}
tfoot td{text-align:left;font-size:.8rem;color:#57606a;border:none}
td.fails{color:#b42318;font-weight:600}.meta{color:#57606a}.files{font-size:.85rem}
figure{margin:1rem 0}figure img{max-width:100%;border:1px solid #d0d7de}
figcaption{font-size:.85rem;color:#57606a}.placeholder{border:2px dashed #d4a72c;
background:#fff8c5;padding:.8rem 1rem;margin:1rem 0}img.broken{outline:4px solid #b42318}
code{font-size:.85rem}details{margin:.6rem 0}
"""

# Marks images that did not load and records the result for the headless page check.
_CHECK_SCRIPT = """
window.addEventListener("load", function () {
  var imgs = document.querySelectorAll("img"), broken = [];
  for (var i = 0; i < imgs.length; i++) {
    if (!imgs[i].complete || imgs[i].naturalWidth === 0) {
      imgs[i].classList.add("broken"); broken.push(imgs[i].getAttribute("src"));
    }
  }
  var el = document.getElementById("vio-bench-check");
  el.setAttribute("data-status", "done");
  el.setAttribute("data-images", String(imgs.length));
  el.setAttribute("data-broken", broken.join(" "));
  el.setAttribute("data-height", String(document.documentElement.scrollHeight));
});
"""


def _html_grid(grid: list[list[str]], cls: str = "") -> str:
    e = html.escape
    c = f' class="{cls}"' if cls else ""
    out = [f"<table{c}><thead><tr>" + "".join(f"<th>{e(h)}</th>" for h in grid[0])
           + "</tr></thead><tbody>"]
    out += ["<tr>" + "".join(f"<td>{e(v)}</td>" for v in row) + "</tr>" for row in grid[1:]]
    return "\n".join(out + ["</tbody></table>"])


def _trace(tables: list[TableItem], ctx: dict[str, Any]) -> list[list[str]]:
    return (_trace_grid(tables) + nees.trace_rows(ctx["consistency"])
            + kitti_sec.trace_rows(ctx["kitti"]))


def _html_page(ctx: dict[str, Any], tables: list[TableItem], figures: list[FigureItem]) -> str:
    e = html.escape
    n_img = sum(1 for f in figures if f.path)
    n_tab = sum(1 for t in tables if t.table is not None) + sum(
        1 for c in ctx["consistency"] + ctx["kitti"] if c.table is not None)
    body = [f'<h1>vio-bench report</h1><p class="meta">Results store <code>{e(ctx["store"])}'
            f'</code>; metric <code>{e(ctx["metric"])}</code>.</p>',
            "<nav><strong>Contents:</strong> <a href=\"#tables\">Tables</a> · "
            "<a href=\"#figures\">Figures</a> · <a href=\"#provenance\">Provenance</a></nav>",
            "<h2>Store</h2>", _html_grid(_store_facts(ctx["rows"]), "facts"),
            '<h2 id="tables">Tables</h2>',
            "<p>Cells: mean ± std over seeds and sequences (n = runs); FAILS: more than half "
            "of the runs failed (share in brackets); — : not run. Robustness score: trapezoid "
            "area under the mean error over the measured sizes divided by the unperturbed "
            "error and the range (1 = no degradation).</p>"]
    for t in tables:
        body.append(f'<section id="table-{t.key}"><h3>{e(t.title)}</h3>')
        if t.table is None:
            body.append(f'<div class="placeholder"><strong>Not available:</strong> '
                        f'{e(t.missing)}</div></section>')
            continue
        links = " · ".join(f'<a href="{e(rel)}">{e(fmt)}</a>' for fmt, rel in t.files.items())
        body += [t.html.replace("<table ", '<table data-vb="table" ', 1),
                 t.summary_html, f'<p class="files">Files: {links}</p></section>']
    body += [nees.section_html(c) for c in ctx["consistency"] + ctx["kitti"]]
    body.append('<h2 id="figures">Figures</h2>')
    for f in figures:
        body.append(f'<section id="fig-{e(f.key)}"><h3>{e(f.title)}</h3>')
        if f.path:
            body.append(f'<figure><img data-vb="figure" src="{e(f.path)}" alt="{e(f.title)}">'
                        f"<figcaption>{e(f.caption)}</figcaption></figure></section>")
        else:
            body.append(f'<div class="placeholder"><strong>Not available:</strong> '
                        f"{e(f.missing)}</div><p class=\"meta\">{e(f.caption)}</p></section>")
    body += ['<h2 id="provenance">Provenance</h2>',
             "<p>Every cell is traceable to its rows of the results store: "
             '<a href="provenance.csv">provenance.csv</a> lists one line per (cell, job) with '
             'the job id (the spec hash, the store\'s key) and run id; <a href="provenance.json">'
             "provenance.json</a> holds the runs and each cell's job ids.</p>",
             "<h3>Runs in the store</h3>", _html_grid(_runs_grid(ctx["runs"]), "runs"),
             f"<details><summary>Job ids per cell ({ctx['n_cells']} cells)</summary>",
             _html_grid(_trace(tables, ctx), "trace"),
             "</details>",
             '<p id="vio-bench-check" data-status="pending" hidden></p>']
    return "\n".join([
        "<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f'<meta name="vio-bench-expect" content="images={n_img} tables={n_tab}">',
        "<title>vio-bench report</title>", f"<style>{_CSS}</style></head>",
        "<body><main>", *body, "</main>", f"<script>{_CHECK_SCRIPT}</script>",
        "</body></html>", ""])


# Markdown ---------------------------------------------------------------------------------
def _md_grid(grid: list[list[str]]) -> str:
    esc = [[str(v).replace("|", "\\|") for v in row] for row in grid]
    lines = ["| " + " | ".join(esc[0]) + " |", "|" + "|".join("---" for _ in esc[0]) + "|"]
    return "\n".join(lines + ["| " + " | ".join(row) + " |" for row in esc[1:]])


def _markdown_page(ctx: dict[str, Any], tables: list[TableItem],
                   figures: list[FigureItem]) -> str:
    md = ["# vio-bench report", "",
          f"Results store `{ctx['store']}`; metric `{ctx['metric']}`. "
          "Open [index.html](index.html) for the same report as a web page.", "",
          "## Store", "", _md_grid(_store_facts(ctx["rows"])),
          "", "## Tables", "",
          "Cells: mean ± std over seeds and sequences (n = runs); FAILS: more than half of "
          "the runs failed (share in brackets); — : not run. Robustness score: trapezoid area "
          "under the mean error over the measured sizes divided by the unperturbed error and "
          "the range (1 = no degradation).", ""]
    for t in tables:
        md += [f"### {t.title}", ""]
        if t.table is None:
            md += [f"> **Not available:** {t.missing}", ""]
            continue
        links = " · ".join(f"[{fmt}]({rel})" for fmt, rel in t.files.items())
        md += [t.md, t.summary_md, f"Files: {links}", ""]
    for c in ctx["consistency"] + ctx["kitti"]:
        md += nees.section_md(c)
    md += ["## Figures", ""]
    for f in figures:
        md += [f"### {f.title}", ""]
        if f.path:
            md += [f"![{f.title}]({f.path})", "", f"_{f.caption}_", ""]
        else:
            md += [f"> **Not available:** {f.missing}", "", f"_{f.caption}_", ""]
    md += ["## Provenance", "",
           "Every cell is traceable to its rows of the results store: "
           "[provenance.csv](provenance.csv) lists one line per (cell, job) with the job id "
           "(the spec hash, the store's key) and run id; [provenance.json](provenance.json) "
           "holds the runs and each cell's job ids.", "", "### Runs in the store", "",
           _md_grid(_runs_grid(ctx["runs"])), "",
           f"<details><summary>Job ids per cell ({ctx['n_cells']} cells)</summary>", "",
           _md_grid(_trace(tables, ctx)), "",
           "</details>", ""]
    return "\n".join(md)
