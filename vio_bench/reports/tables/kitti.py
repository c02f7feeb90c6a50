"""The KITTI table: the KITTI odometry protocol's segment errors per estimator and length.

For every done run on a KITTI-like sequence (a ``kitti`` dataset or the simulator's
``kitti-like`` preset) the stored trajectory is matched to the ground truth and cut into
segments of each length, as the KITTI devkit does (:func:`vio_bench.metrics.kitti_segment_errors`:
translation error in percent of the length, rotation error in degrees per 100 m). A row pools
every segment of every run of one estimator at one perturbation (with ``by_sequence``, of one
sequence): the mean per length, and the average over all segments (the devkit's figure).

Lengths: 100, 200, …, 800 m, or, when the shortest path is under 1 km, eight steps scaled to
fit it (:func:`~vio_bench.reports.stored.segment_lengths`). A row whose runs all failed is
``FAILS``; failed runs of a row that has done ones are counted in its note.
"""

from __future__ import annotations

import csv
import html
import io
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vio_bench.core.errors import ConfigError
from vio_bench.reports.stored import (
    GroundTruthFn,
    GroundTruthLoader,
    is_kitti_like,
    read_estimate,
    segment_lengths,
)
from vio_bench.reports.tables.consistency import perturbation_key
from vio_bench.reports.tables.query import one_per_experiment
from vio_bench.reports.tables.render import tex_escape

FAILS = "FAILS"


@dataclass(frozen=True)
class RunSegments:
    """The segments of one stored run: nominal lengths and errors (% and deg/100 m)."""

    job_id: str
    estimator: str
    sequence: str
    perturbation: str
    length_m: np.ndarray
    t_pct: np.ndarray
    r_deg: np.ndarray


@dataclass(frozen=True)
class KittiRow:
    """One estimator at one perturbation (and, by sequence, on one sequence).

    Attributes:
        t_pct, r_deg: mean translation (%) and rotation (deg/100 m) error per length (NaN
            where no segment fits).
        n_segments: segments per length.
        t_avg, r_avg: mean over every segment of every length (the devkit's average).
        n_runs, n_failed: runs with segments, and failed runs.
        job_ids: every run's job id.
    """

    estimator: str
    perturbation: str
    sequence: str | None
    t_pct: tuple[float, ...] = ()
    r_deg: tuple[float, ...] = ()
    n_segments: tuple[int, ...] = ()
    t_avg: float = math.nan
    r_avg: float = math.nan
    n_runs: int = 0
    n_failed: int = 0
    job_ids: tuple[str, ...] = ()

    @property
    def fails(self) -> bool:
        return self.n_runs == 0 and self.n_failed > 0


@dataclass(frozen=True)
class KittiTable:
    """The KITTI table, independent of its output format."""

    rows: tuple[KittiRow, ...]
    lengths_m: tuple[float, ...]
    datasets: tuple[str, ...] = ()
    by_sequence: bool = False
    skipped: tuple[str, ...] = field(default=())  # job ids without a usable trajectory

    @property
    def scaled(self) -> bool:
        return self.lengths_m != tuple(100.0 * k for k in range(1, 9))

    @property
    def title(self) -> str:
        return "KITTI segment errors: translation [%] / rotation [deg/100 m]"

    @property
    def note(self) -> str:
        lo, hi = self.lengths_m[0], self.lengths_m[-1]
        text = (f"KITTI odometry protocol ({', '.join(self.datasets)}): every segment of "
                f"{lo:g}–{hi:g} m of every run, pooled per row; avg: mean over all segments")
        if self.scaled:
            text += " (segment lengths scaled to the shortest path, which is under 1 km)"
        failed = sum(r.n_failed for r in self.rows if not r.fails)
        if failed:
            text += f"; {failed} failed run(s) of rows with finished runs not counted"
        if any(r.fails for r in self.rows):
            text += f"; {FAILS}: every run of the row failed"
        if self.skipped:
            text += f"; {len(self.skipped)} run(s) without a usable trajectory not counted"
        return text


def run_segments(folder: Path, rows: Sequence[Mapping[str, Any]],
                 groundtruth: GroundTruthFn,
                 lengths_m: Sequence[float] | None = None
                 ) -> tuple[list[RunSegments], tuple[float, ...], list[str]]:
    """Segments of the done ``rows``' stored trajectories against their ground truth.

    Returns:
        ``(runs, lengths, skipped job ids)``; lengths default to
        :func:`~vio_bench.reports.stored.segment_lengths` of the shortest matched path.

    Raises:
        ConfigError: no run with a trajectory that overlaps its ground truth, or a path too
            short for any segment.
    """
    from vio_bench.metrics import associate, kitti_segment_errors
    from vio_bench.metrics.common import MetricError
    from vio_bench.reports.missing import MissingData

    pairs, skipped = [], []
    for r in rows:
        est = read_estimate(folder, r)
        if est is None or len(est) < 2:
            skipped.append(r["job_id"])
            continue
        try:
            pairs.append((r, associate(est, groundtruth(r["dataset"], r["sequence"]))))
        except MetricError:
            skipped.append(r["job_id"])
    if not pairs:
        raise ConfigError("no stored KITTI-like trajectory overlaps its ground truth")
    try:
        lengths = tuple(lengths_m) if lengths_m else segment_lengths(
            min(p.reference.path_length() for _, p in pairs))
    except MissingData as exc:
        raise ConfigError(str(exc)) from None
    out = []
    for r, pair in pairs:
        res = kitti_segment_errors(pair.estimate, pair.reference, lengths_m=lengths)
        out.append(RunSegments(r["job_id"], r["estimator"], r["sequence"],
                               perturbation_key(r["perturbation"])[0], res.segment_length_m,
                               res.segment_t_pct, res.segment_r_deg_per_100m))
    return out, lengths, skipped


def pooled_row(estimator: str, perturbation: str, sequence: str | None,
               runs: Sequence[RunSegments], lengths: Sequence[float], n_failed: int = 0,
               job_ids: Sequence[str] = ()) -> KittiRow:
    """One row from its runs' segments (the devkit's pooling)."""
    if not runs:
        return KittiRow(estimator, perturbation, sequence, n_failed=n_failed,
                        job_ids=tuple(job_ids))
    seg_len = np.concatenate([r.length_m for r in runs])
    seg_t = np.concatenate([r.t_pct for r in runs])
    seg_r = np.concatenate([r.r_deg for r in runs])
    t, rot, n = [], [], []
    for L in lengths:
        m = np.isclose(seg_len, L)
        n.append(int(m.sum()))
        t.append(float(seg_t[m].mean()) if m.any() else math.nan)
        rot.append(float(seg_r[m].mean()) if m.any() else math.nan)
    any_seg = seg_t.size > 0
    return KittiRow(estimator, perturbation, sequence, tuple(t), tuple(rot), tuple(n),
                    float(seg_t.mean()) if any_seg else math.nan,
                    float(seg_r.mean()) if any_seg else math.nan, len(runs), n_failed,
                    tuple(job_ids))


def build_kitti_table(store_path: str | Path, dataset: str | None = None, *,
                      by_sequence: bool = False, lengths_m: Sequence[float] | None = None,
                      groundtruth: GroundTruthFn | None = None,
                      datasets: Any = None) -> KittiTable:
    """The KITTI table of a results store.

    Args:
        store_path: results folder or SQLite file.
        dataset: only rows of this dataset spec (default: every KITTI-like one).
        by_sequence: one row per sequence as well as per estimator and perturbation.
        lengths_m: segment lengths (default: see the module docstring).
        groundtruth: ``(dataset, sequence) -> Trajectory`` (default: load the sequences).
        datasets: the dataset registry the default ground truth loads from.

    Raises:
        ConfigError: no store, or no finished KITTI-like run with a usable trajectory.
    """
    from vio_bench.runner.store import DONE, FAILED, ResultsStore

    store = ResultsStore(store_path, create=False)
    rows = [r for r in store.rows(dataset=dataset) if is_kitti_like(r)
            and r["status"] in (DONE, FAILED) and r.get("failure_stage") != "input"]
    if not any(r["status"] == DONE for r in rows):
        where = f" of dataset '{dataset}'" if dataset else ""
        raise ConfigError(f"{store.path}: no finished run{where} on a KITTI-like sequence "
                          "(dataset 'kitti' or 'synthetic:kitti-like')")
    groups: dict[tuple[str, str, str | None], list[dict[str, Any]]] = {}
    order: dict[str, tuple] = {}
    for r in rows:
        key, sort = perturbation_key(r["perturbation"])
        order[key] = sort
        groups.setdefault((r["estimator"], key, r["sequence"] if by_sequence else None),
                          []).append(r)
    kept = {g: one_per_experiment(members) for g, members in groups.items()}
    done = [r for members in kept.values() for r in members if r["status"] == DONE]
    segs, lengths, skipped = run_segments(store.folder, done,
                                          groundtruth or GroundTruthLoader(datasets), lengths_m)
    by_job = {s.job_id: s for s in segs}
    out = []
    for g in sorted(kept, key=lambda g: (g[0], order[g[1]] != (), order[g[1]], g[2] or "")):
        members = kept[g]
        runs = [by_job[r["job_id"]] for r in members if r["job_id"] in by_job]
        n_failed = sum(r["status"] == FAILED for r in members)
        out.append(pooled_row(*g, runs, lengths, n_failed, [r["job_id"] for r in members]))
    return KittiTable(tuple(out), lengths, tuple(sorted({r["dataset"] for r in rows})),
                      by_sequence, tuple(skipped))


# rendering --------------------------------------------------------------------------------
def _pair(t: float, r: float, precision: int) -> str:
    if not (math.isfinite(t) and math.isfinite(r)):
        return "—"
    return f"{t:.{precision}f} / {r:.{precision}f}"


def _header(t: KittiTable) -> list[str]:
    head = ["estimator", "perturbation"] + (["sequence"] if t.by_sequence else [])
    return head + [f"{L:g} m" for L in t.lengths_m] + ["avg", "runs"]


def _grid(t: KittiTable, precision: int) -> list[list[str]]:
    body = []
    for r in t.rows:
        lead = [r.estimator, r.perturbation] + ([r.sequence or ""] if t.by_sequence else [])
        if r.fails:
            cells = [FAILS] * (len(t.lengths_m) + 1)
        else:
            cells = [_pair(a, b, precision) for a, b in zip(r.t_pct, r.r_deg, strict=True)]
            cells.append(_pair(r.t_avg, r.r_avg, precision))
        runs = str(r.n_runs) + (f" ({r.n_failed} failed)" if r.n_failed else "")
        body.append(lead + cells + [runs])
    return [_header(t)] + body


def _markdown(t: KittiTable, precision: int) -> str:
    grid = [[s.replace("|", "\\|") for s in row] for row in _grid(t, precision)]
    n_lead = 3 if t.by_sequence else 2
    align = ["|:---"] * n_lead + ["|---:"] * (len(grid[0]) - n_lead)
    lines = [f"**{t.title}**", "", "| " + " | ".join(grid[0]) + " |", "".join(align) + "|"]
    lines += ["| " + " | ".join(row) + " |" for row in grid[1:]]
    return "\n".join(lines + ["", f"_{t.note}_", ""])


def _csv(t: KittiTable, precision: int) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerows(_grid(t, precision))
    return buf.getvalue()


def _csv_numeric(t: KittiTable, precision: int) -> str:
    def num(v: float) -> str:
        return format(v, ".10g") if math.isfinite(v) else ""

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["estimator", "perturbation", "sequence", "length_m", "t_pct", "r_deg_per_100m",
                "n_segments", "n_runs", "n_failed"])
    for r in t.rows:
        seq = r.sequence or ""
        for L, a, b, n in zip(t.lengths_m, r.t_pct or [math.nan] * len(t.lengths_m),
                              r.r_deg or [math.nan] * len(t.lengths_m),
                              r.n_segments or [0] * len(t.lengths_m), strict=True):
            w.writerow([r.estimator, r.perturbation, seq, format(L, "g"), num(a), num(b), n,
                        r.n_runs, r.n_failed])
        w.writerow([r.estimator, r.perturbation, seq, "avg", num(r.t_avg), num(r.r_avg),
                    sum(r.n_segments), r.n_runs, r.n_failed])
    return buf.getvalue()


def _latex(t: KittiTable, precision: int) -> str:
    grid = _grid(t, precision)
    n_lead = 3 if t.by_sequence else 2
    spec = "l" * n_lead + "r" * (len(grid[0]) - n_lead)
    cell = lambda s: tex_escape(s).replace("—", "---")  # noqa: E731
    lines = [r"\begin{table}[t]", r"\centering",
             r"\caption{" + tex_escape(t.title) + ". " + cell(t.note) + "}",
             r"\label{tab:kitti}", r"\begin{tabular}{" + spec + "}", r"\toprule",
             " & ".join(cell(h) for h in grid[0]) + r" \\", r"\midrule"]
    lines += [" & ".join(cell(v) for v in row) + r" \\" for row in grid[1:]]
    return "\n".join(lines + [r"\bottomrule", r"\end{tabular}", r"\end{table}", ""])


def _html(t: KittiTable, precision: int) -> str:
    e = html.escape
    grid = _grid(t, precision)
    lines = ['<table class="vio-bench-kitti">', f"  <caption>{e(t.title)}</caption>",
             "  <thead>", "    <tr>" + "".join(f"<th>{e(h)}</th>" for h in grid[0]) + "</tr>",
             "  </thead>", "  <tbody>"]
    for row in grid[1:]:
        tds = "".join(f'<td class="fails">{e(v)}</td>' if v == FAILS else f"<td>{e(v)}</td>"
                      for v in row[1:])
        lines.append(f"    <tr><th>{e(row[0])}</th>{tds}</tr>")
    lines += ["  </tbody>", f'  <tfoot><tr><td colspan="{len(grid[0])}">{e(t.note)}'
              "</td></tr></tfoot>", "</table>", ""]
    return "\n".join(lines)


_WRITERS: dict[str, Callable[[KittiTable, int], str]] = {
    "md": _markdown, "csv": _csv, "tex": _latex, "html": _html, "csv-num": _csv_numeric,
}


def render_kitti(table: KittiTable, fmt: str = "md", precision: int = 2) -> str:
    """The KITTI table as text in ``md``, ``csv``, ``tex``, ``html`` or ``csv-num`` (numeric:
    one line per row and length, and one ``avg`` line per row).

    Raises:
        ConfigError: unknown format.
    """
    if fmt not in _WRITERS:
        raise ConfigError(f"unknown table format '{fmt}'; expected one of: "
                          f"{', '.join(_WRITERS)}")
    return _WRITERS[fmt](table, precision)
