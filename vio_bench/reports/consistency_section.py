"""The report's consistency section: the NEES table of each dataset with NEES rows.

Files: ``tables/consistency.{md,tex,html,csv}`` (``consistency-<dataset>.*`` when several
datasets have NEES rows; csv: the numeric columns). Without any estimator that reports pose
covariances the section is a placeholder that says so.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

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
