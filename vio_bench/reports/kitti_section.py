"""The report's KITTI section: the segment-error table of the runs on KITTI-like sequences.

Files: ``tables/kitti.{md,tex,html,csv}`` (every estimator and perturbation, pooled over the
sequences) and ``tables/kitti-by-sequence.*`` (a row per sequence too). Without a finished run
on a KITTI-like sequence the section is a placeholder that says so. The figure beside it
(translation and rotation error against segment length) is the report's ``kitti_segments``
figure. Its rows are in the report's provenance like every table cell.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vio_bench.core.errors import ConfigError
from vio_bench.reports.tables.kitti import KittiTable, build_kitti_table, render_kitti

TITLE = "KITTI segment errors"


@dataclass(frozen=True)
class KittiItem:
    """One KITTI table section: the table and its files, or the reason it is missing."""

    key: str
    title: str
    table: KittiTable | None = None
    files: Mapping[str, str] = field(default_factory=dict)
    html: str = ""
    md: str = ""
    missing: str = ""


def kitti_items(store_path: Path, out: Path, tables_dir: str,
                datasets: Any = None) -> list[KittiItem]:
    """Write the KITTI tables of the store under ``out / tables_dir``: the pooled one and the
    one by sequence, or one placeholder item."""
    items = []
    for key, title, by_sequence in (("kitti", TITLE, False),
                                    ("kitti-by-sequence", TITLE + ", per sequence", True)):
        try:
            t = build_kitti_table(store_path, by_sequence=by_sequence, datasets=datasets)
        except ConfigError as exc:
            return [KittiItem("kitti", TITLE, missing=str(exc))]
        files = {}
        for fmt, ext in (("md", "md"), ("tex", "tex"), ("html", "html"), ("csv-num", "csv")):
            rel = f"{tables_dir}/{key}.{ext}"
            (out / rel).write_text(render_kitti(t, fmt), encoding="utf-8")
            files[fmt] = rel
        items.append(KittiItem(key, title, t, files, render_kitti(t, "html"),
                               render_kitti(t, "md")))
    return items


def _column(row: Any) -> str:
    return row.perturbation + (f" {row.sequence}" if row.sequence else "")


def _text(row: Any) -> str:
    if row.fails:
        return "FAILS"
    return f"{row.t_avg:.2f} % / {row.r_avg:.2f} deg/100 m"


def provenance(items: list[KittiItem], by_id: Mapping[str, Mapping[str, Any]]
               ) -> tuple[list[dict[str, Any]], list[list[Any]]]:
    """The KITTI rows as provenance: ``(cells, lines)`` in the report's ``provenance.json``
    / ``provenance.csv`` layout, one line per (row, job)."""
    cells: list[dict[str, Any]] = []
    lines: list[list[Any]] = []
    for item in items:
        if item.table is None:
            continue
        for row in item.table.rows:
            cells.append({"table": item.key, "estimator": row.estimator, "column": _column(row),
                          "n": row.n_runs + row.n_failed, "n_failed": row.n_failed,
                          "text": _text(row), "job_ids": list(row.job_ids)})
            for jid in row.job_ids:
                r = by_id[jid]
                lines.append([item.key, row.estimator, _column(row), jid, r.get("run_id") or "",
                              r["status"], r["dataset"], r["sequence"], r["seed"],
                              r["perturbation"], "kitti_t_pct", row.t_avg,
                              r.get("reason") or "", r.get("trajectory_path") or "",
                              r.get("fingerprint") or r.get("estimator_version") or "",
                              r.get("harness_fingerprint") or ""])
    return cells, lines


def trace_rows(items: list[KittiItem]) -> list[list[str]]:
    """Rows of the report's "job ids per cell" table for the KITTI rows."""
    return [[item.key, row.estimator, _column(row), _text(row),
             " ".join(j[:12] for j in row.job_ids)]
            for item in items if item.table is not None for row in item.table.rows]
