"""The report's consistency section: the NEES table of each dataset with NEES rows.

Files: ``tables/consistency.{md,tex,html,csv}`` (``consistency-<dataset>.*`` when several
datasets have NEES rows; csv: the numeric columns). Without any estimator that reports pose
covariances the section is a placeholder that says so. Its rows are in the report's
provenance like every table cell.
"""

from __future__ import annotations

import html
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vio_bench.core.errors import ConfigError
from vio_bench.reports.tables.consistency import (
    ConsistencyTable,
    build_consistency_table,
    consistency_datasets,
    render_consistency,
)

TITLE = "Consistency (NEES)"


@dataclass(frozen=True)
class ConsistencyItem:
    """One consistency section: the table and its files, or the reason it is missing."""

    key: str
    title: str
    table: ConsistencyTable | None = None
    files: Mapping[str, str] = field(default_factory=dict)
    html: str = ""
    md: str = ""
    missing: str = ""


def _slug(text: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "-" for c in text).strip("-")


def consistency_items(store_path: Path, out: Path, tables_dir: str) -> list[ConsistencyItem]:
    """Write the consistency table(s) of the store under ``out / tables_dir``; one item per
    dataset with NEES rows, or one placeholder item."""
    found = consistency_datasets(store_path)
    if not found:
        return [ConsistencyItem("consistency", TITLE, missing=(
            "no estimator in the store reports pose covariances, so no run has a NEES"))]
    several = len(found) > 1
    items = []
    for ds in found:
        key = f"consistency-{_slug(ds)}" if several else "consistency"
        title = TITLE + (f" — {ds}" if several else "")
        try:
            t = build_consistency_table(store_path, ds)
        except ConfigError as exc:
            items.append(ConsistencyItem(key, title, missing=str(exc)))
            continue
        files = {}
        for fmt, ext in (("md", "md"), ("tex", "tex"), ("html", "html"), ("csv-num", "csv")):
            rel = f"{tables_dir}/{key}.{ext}"
            (out / rel).write_text(render_consistency(t, fmt), encoding="utf-8")
            files[fmt] = rel
        items.append(ConsistencyItem(key, title, t, files, render_consistency(t, "html"),
                                     render_consistency(t, "md")))
    return items


def provenance(items: list[ConsistencyItem], by_id: Mapping[str, Mapping[str, Any]]
               ) -> tuple[list[dict[str, Any]], list[list[Any]]]:
    """The consistency rows as provenance: ``(cells, lines)`` in the report's
    ``provenance.json`` / ``provenance.csv`` layout, one line per (row, job, NEES key)."""
    cells: list[dict[str, Any]] = []
    lines: list[list[Any]] = []
    for item in items:
        if item.table is None:
            continue
        for row in item.table.rows:
            cells.append({"table": item.key, "estimator": row.estimator,
                          "column": row.perturbation, "n": row.n, "n_failed": row.n_failed,
                          "text": f"{row.value_text(row.mean_pos, 2)} / "
                                  f"{row.value_text(row.mean_rot, 2)}",
                          "job_ids": list(row.job_ids)})
            for jid in row.job_ids:
                r = by_id[jid]
                for key in ("nees_pos", "nees_rot"):
                    value = (r.get("metrics") or {}).get(key)
                    lines.append([item.key, row.estimator, row.perturbation, jid,
                                  r.get("run_id") or "", r["status"], r["dataset"],
                                  r["sequence"], r["seed"], r["perturbation"], key,
                                  "" if value is None else value, r.get("reason") or "",
                                  r.get("trajectory_path") or "",
                                  r.get("fingerprint") or r.get("estimator_version") or "",
                                  r.get("harness_fingerprint") or ""])
    return cells, lines


def trace_rows(items: list[ConsistencyItem]) -> list[list[str]]:
    """Rows of the report's "job ids per cell" table for the consistency rows."""
    return [[item.key, row.estimator, row.perturbation,
             f"{row.value_text(row.mean_pos, 2)} / {row.value_text(row.mean_rot, 2)}",
             " ".join(j[:12] for j in row.job_ids)]
            for item in items if item.table is not None for row in item.table.rows]


def section_html(c: Any) -> str:
    """The section on the report's web page: the table (marked for the page check) and its
    files, or a placeholder. ``c``: a :class:`ConsistencyItem` or an item of the same fields
    (the KITTI section's)."""
    e = html.escape
    head = f'<section id="table-{e(c.key)}"><h3>{e(c.title)}</h3>'
    if c.table is None:
        return (head + f'<div class="placeholder"><strong>Not available:</strong> '
                f"{e(c.missing)}</div></section>")
    links = " · ".join(f'<a href="{e(rel)}">{e(fmt)}</a>' for fmt, rel in c.files.items())
    return (head + c.html.replace("<table ", '<table data-vb="table" ', 1)
            + f'<p class="files">Files: {links}</p></section>')


def section_md(c: Any) -> list[str]:
    """The section in the report's README, as lines (``c`` as in :func:`section_html`)."""
    if c.table is None:
        return [f"### {c.title}", "", f"> **Not available:** {c.missing}", ""]
    links = " · ".join(f"[{fmt}]({rel})" for fmt, rel in c.files.items())
    return [f"### {c.title}", "", c.md, f"Files: {links}", ""]
