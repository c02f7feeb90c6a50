"""Reading a table's rows from the results store and pooling them into cells.

A table holds the finished rows (``done`` or ``failed``) of one dataset whose perturbation
falls in one of its kind's columns. Rows still ``started`` (a sweep in progress) are left out,
and so are failed rows whose input did not load (counted in the note instead). Each cell keeps
one row per experiment (sequence, seed, parameters) and the job ids (spec hashes) and run ids
of its rows, so a report can trace each number back to the store.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from vio_bench.core.errors import ConfigError
from vio_bench.reports.tables.kinds import Column, table_kind
from vio_bench.reports.tables.stats import Cell, cell_of_rows
from vio_bench.reports.tables.table import Table, metric_unit

Row = dict[str, Any]


def table_datasets(store_path: str | Path, kind: str) -> tuple[list[str], list[str]]:
    """``(datasets with a perturbed run of this table's kind, datasets with only unperturbed
    rows for it)`` in the store, each sorted: a table pools rows of one dataset only.

    Raises:
        ConfigError: unknown kind or no store.
    """
    from vio_bench.runner.store import DONE, FAILED, ResultsStore

    spec = table_kind(kind)
    perturbed, plain = set(), set()
    for r in ResultsStore(store_path, create=False).rows():
        if r["status"] not in (DONE, FAILED):
            continue
        col = spec.column_of(r["perturbation"])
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
        kind: a table kind's name (:data:`~vio_bench.reports.tables.kinds.TABLE_KINDS`).
        metric: metric key of ``metrics.evaluate``.
        dataset: only rows of this dataset spec. Default: the one dataset of the store with a
            run of this table's perturbation kind (or with rows for it at all); with several
            such datasets, one must be chosen, since pooling, e.g., the ``kitti-like``
            unperturbed runs into the ``euroc-like`` 0° column would mix two populations.
        standard_columns: also show the kind's paper-layout columns that were not run
            (their cells read ``—``).

    Raises:
        ConfigError: unknown kind, no store, no rows for this table, or a metric the store's
            rows do not have.
    """
    from vio_bench.runner.store import DONE, FAILED, ResultsStore

    spec = table_kind(kind)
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
    groups: dict[tuple[str, str], list[Row]] = {}
    columns: dict[str, Column] = {}
    known_metrics: set[str] = set()
    n_input_failed = 0
    for r in rows:
        col = spec.column_of(r["perturbation"])
        if col is None:
            continue
        if r["status"] == FAILED and r.get("failure_stage") == "input":
            n_input_failed += 1
            continue
        columns[col.key] = col
        groups.setdefault((r["estimator"], col.key), []).append(r)
        known_metrics.update(r["metrics"] or {})
    if not groups:
        where = f" for dataset '{dataset}'" if dataset else ""
        broken = [r for r in rows if r.get("failure_stage") == "input"
                  and spec.column_of(r["perturbation"]) is not None]
        why = (f"; {len(broken)} job(s) whose input failed to load (first: "
               f"{broken[0]['reason']})" if broken else "")
        raise ConfigError(
            f"{store.path}: no finished jobs{where} for the {kind} table "
            f"(it needs perturbations {spec.needs}){why}")
    if known_metrics and metric not in known_metrics:
        raise ConfigError(
            f"unknown metric '{metric}'; the store has: {', '.join(sorted(known_metrics))}")
    cells: dict[tuple[str, str], Cell] = {}
    used: list[Row] = []
    for key, members in groups.items():
        kept = one_per_experiment(members)
        used += kept
        cells[key] = cell_of_rows(kept, metric)
    if standard_columns:
        for text in spec.standard:
            col = spec.column_of(text)
            if col is not None:
                columns.setdefault(col.key, col)
    return Table(
        kind=kind,
        metric=metric,
        unit=metric_unit(metric),
        columns=tuple(sorted(columns.values(), key=lambda c: c.sort_key)),
        estimators=tuple(sorted({e for e, _ in groups})),
        cells=cells,
        n_rows_used=len(used),
        datasets=tuple(sorted({r["dataset"] for r in used})),
        n_input_failed=n_input_failed,
        mixed_fingerprints=mixed_fingerprints(used),
        mixed_harness=mixed_harness(used),
    )


def one_per_experiment(members: list[Row]) -> list[Row]:
    """The rows of one cell, one per experiment (sequence, seed, parameters): specs that
    differ in text but not in effect (``none`` and ``rot=0deg`` in the 0° column, from a plain
    run and a sweep) are one experiment, counted once — its most recently finished row."""
    latest: dict[tuple[Any, ...], Row] = {}
    for r in members:
        key = (r["sequence"], r["seed"], json.dumps(r.get("params") or {}, sort_keys=True))
        kept = latest.get(key)
        if kept is None or str(r.get("finished_at") or "") > str(kept.get("finished_at") or ""):
            latest[key] = r
    chosen = {id(r) for r in latest.values()}
    return [r for r in members if id(r) in chosen]


def mixed_fingerprints(rows: list[Row]) -> dict[str, tuple[str, ...]]:
    """Estimators whose rows carry more than one estimator fingerprint (or version), with
    those fingerprints, sorted."""
    seen: dict[str, set[str]] = {}
    for r in rows:
        fp = r.get("fingerprint") or r.get("estimator_version")
        if fp:
            seen.setdefault(r["estimator"], set()).add(str(fp))
    return {est: tuple(sorted(fps)) for est, fps in seen.items() if len(fps) > 1}


def mixed_harness(rows: list[Row]) -> tuple[str, ...]:
    """The metric and perturbation code versions of ``rows`` of which there is more than one
    (``metrics.1+perturb.1`` counts as ``metrics.1`` and ``perturb.1``)."""
    seen: dict[str, set[str]] = {}
    for r in rows:
        for part in (r.get("harness_fingerprint") or "").split("+"):
            if part:
                seen.setdefault(part.partition(".")[0], set()).add(part)
    return tuple(sorted(v for parts in seen.values() if len(parts) > 1 for v in parts))
