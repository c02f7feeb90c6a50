"""Figures from the results store (matplotlib, drawn off-screen with the Agg canvas).

Each figure is a function ``(store, out_path, ...) -> Path`` that writes a PNG (and, with
``svg=True``, an SVG beside it) and returns the PNG's path:

- :func:`trajectory_overlays` — top view (x-y) of the ground truth and every estimator at each
  rotation error, one panel per size, first seed (the VINet paper's Fig. 4);
- :func:`error_vs_perturbation` — mean ± std of a metric against the perturbation size, one
  line per estimator (calibration, sync or translation);
- :func:`kitti_segment_figure` — KITTI-style translation % and rotation deg/100 m against
  segment length (Fig. 6), recomputed from the stored trajectories;
- :func:`training_curves` — training and validation curves from CSV logs (Fig. 5).

A figure whose data is not there raises :class:`MissingData` with the reason, so a report can
say why the figure is absent instead of leaving it out silently. Nothing here uses pyplot:
figures are drawn on ``matplotlib.figure.Figure`` objects with the Agg canvas, so no display
and no global backend state are involved.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from vio_bench import perturb
from vio_bench.core.errors import ConfigError
from vio_bench.core.trajectory import Trajectory
from vio_bench.reports.missing import MissingData
from vio_bench.reports.stored import (  # noqa: F401  (re-exported)
    GroundTruthFn,
    GroundTruthLoader,
    Rows,
    is_kitti_like,
    read_estimate,
    segment_lengths,
)
from vio_bench.reports.stored import store_rows as _store_rows
from vio_bench.reports.tables import Table, build_table, column_of
from vio_bench.reports.tables.consistency import UNPERTURBED
from vio_bench.reports.training_logs import (  # noqa: F401  (re-exported)
    LOSS_KINDS,
    X_COLUMNS,
    TrainingLog,
    read_training_log,
    read_training_logs,
)

log = logging.getLogger(__name__)

DPI = 120


def _covering(gt: Trajectory, estimates: list[Trajectory]) -> Trajectory:
    """The ground truth over the time the estimates span (all of it when none has poses),
    so a few seconds of estimate are not drawn under a whole flight."""
    if not estimates:
        return gt
    part = gt.slice_time(min(int(t.t_ns[0]) for t in estimates),
                         max(int(t.t_ns[-1]) for t in estimates))
    return part if len(part) >= 2 else gt


def _aligned(est: Trajectory, gt: Trajectory) -> tuple[Trajectory, Trajectory, bool]:
    """Matched estimate (posyaw-aligned, as ``ate_posyaw``) and reference; ``False`` when the
    alignment was impossible and the estimate is shown as it is."""
    from vio_bench.metrics import align, associate
    from vio_bench.metrics.common import MetricError

    try:
        pair = associate(est, gt)
    except MetricError:
        return est, gt, False
    try:
        return align(pair.estimate, pair.reference, "posyaw").trajectory, pair.reference, True
    except MetricError:
        return pair.estimate, pair.reference, False


def estimator_colors(names: Sequence[str]) -> dict[str, Any]:
    """A fixed colour per estimator name (sorted order through the tab10/tab20 cycle)."""
    from matplotlib import colormaps

    ordered = sorted(set(names))
    cmap = colormaps["tab10" if len(ordered) <= 10 else "tab20"]
    return {n: cmap(i % cmap.N) for i, n in enumerate(ordered)}


def _figure(width_in: float, height_in: float) -> Any:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in, height_in), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Any, out_path: str | Path, svg: bool) -> Path:
    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, format="png", dpi=DPI)
    if svg:
        fig.savefig(out.with_suffix(".svg"), format="svg")
    return out


# Fig. 4: trajectory overlays --------------------------------------------------------------
def trajectory_overlays(
    store: Any,
    out_path: str | Path,
    *,
    rows: Rows | None = None,
    kind: str = "calibration",
    dataset: str | None = None,
    sequence: str | None = None,
    groundtruth: GroundTruthFn | None = None,
    svg: bool = False,
) -> Path:
    """Top views of the ground truth and every estimator, one panel per perturbation size.

    The sequence is ``(dataset, sequence)`` when given, else the one with runs at the most
    sizes (ties: sorted order). Each panel shows the lowest seed's done run of every
    estimator, posyaw-aligned to the ground truth as ``ate_posyaw`` is (dotted: alignment
    impossible, shown as estimated); estimators whose run at that size failed are listed in
    the panel. The view is 1.5 times the ground truth's extent (at least 1 m), centred on it, so
    one drifting estimate does not shrink the others to a dot; what leaves it is clipped.

    Args:
        store: a ``ResultsStore``, results folder or SQLite file.
        out_path: the PNG to write.
        rows: the rows to draw from (default: all of the store's).
        kind: which table's perturbations make the panels (``calibration`` by default).
        dataset, sequence: the sequence to show.
        groundtruth: ``(dataset, sequence) -> Trajectory`` (default: load the sequence).
        svg: also write an SVG beside the PNG.

    Returns:
        ``out_path``.

    Raises:
        MissingData: no run of this kind with a stored trajectory.
    """
    folder, all_rows = _store_rows(store, rows)
    gt_fn = groundtruth or GroundTruthLoader()
    sized = [(r, column_of(kind, r["perturbation"])) for r in all_rows
             if r["status"] in ("done", "failed")]
    sized = [(r, c) for r, c in sized if c is not None
             and (dataset is None or r["dataset"] == dataset)
             and (sequence is None or r["sequence"] == sequence)]
    usable = [(r, c) for r, c in sized if r["status"] == "done" and r.get("trajectory_path")]
    if not usable:
        raise MissingData(f"no finished {kind} run with a stored trajectory"
                          + (f" for {dataset}/{sequence}" if sequence else ""))
    per_seq: dict[tuple[str, str], set[str]] = {}
    for r, c in usable:
        per_seq.setdefault((r["dataset"], r["sequence"]), set()).add(c.key)
    ds, sq = sorted(per_seq, key=lambda k: (-len(per_seq[k]), k))[0]
    here = [(r, c) for r, c in sized if (r["dataset"], r["sequence"]) == (ds, sq)]
    columns = sorted({c.key: c for _, c in here}.values(),
                     key=lambda c: (c.value is None, c.value or 0.0))
    names = sorted({r["estimator"] for r, _ in here})
    shown_runs: dict[tuple[str, str], Trajectory | None] = {}  # first seed's estimate
    for col in columns:
        for est in names:
            done = sorted((r for r, c in here if c.key == col.key and r["estimator"] == est
                           and r["status"] == "done" and r.get("trajectory_path")),
                          key=lambda r: r["seed"])
            if done:
                shown_runs[col.key, est] = read_estimate(folder, done[0])
    gt = _covering(gt_fn(ds, sq), [t for t in shown_runs.values() if t is not None and len(t)])
    lo, hi = gt.p[:, :2].min(axis=0), gt.p[:, :2].max(axis=0)
    half = max(0.75 * float((hi - lo).max()), 0.5)  # 1.5 times the ground truth's size
    window = [(c - half, c + half) for c in (lo + hi) / 2]
    colors = estimator_colors(names)
    ncols = min(4, len(columns))
    nrows = math.ceil(len(columns) / ncols)
    fig = _figure(3.6 * ncols + 0.6, 3.4 * nrows + 0.4 + 0.25 * math.ceil((len(names) + 1) / 5))
    axes = np.atleast_1d(fig.subplots(nrows, ncols, squeeze=False)).ravel()
    drawn: set[str] = set()
    for ax, col in zip(axes, columns, strict=False):
        ax.plot(gt.p[:, 0], gt.p[:, 1], color="black", lw=2.0, label="ground truth")
        failed = []
        for est in names:
            if (col.key, est) not in shown_runs:
                if any(c.key == col.key and r["estimator"] == est for r, c in here):
                    failed.append(est)
                continue
            traj = shown_runs[col.key, est]
            if traj is None or len(traj) == 0:
                failed.append(est)
                continue
            shown, _, ok = _aligned(traj, gt)
            ax.plot(shown.p[:, 0], shown.p[:, 1], color=colors[est], lw=1.2,
                    ls="-" if ok else ":", label=est)
            drawn.add(est)
        ax.set_title(col.label(), fontsize=11)
        ax.set_xlim(*window[0])
        ax.set_ylim(*window[1])
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.grid(True, alpha=0.3)
        if failed:
            ax.text(0.02, 0.02, "failed: " + ", ".join(failed), transform=ax.transAxes,
                    fontsize=8, color="firebrick", va="bottom")
    for ax in axes[len(columns):]:
        ax.set_visible(False)
    handles, labels = axes[0].get_legend_handles_labels()
    for ax in axes[1:len(columns)]:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    fig.legend(handles, labels, loc="outside lower center", ncols=min(len(labels), 5),
               fontsize=9)
    fig.suptitle(f"{ds}/{sq}: top view, first seed, posyaw-aligned", fontsize=11)
    return _save(fig, out_path, svg)


# error vs perturbation --------------------------------------------------------------------
def error_vs_perturbation(
    store: Any,
    out_path: str | Path,
    *,
    kind: str = "calibration",
    metric: str = "ate_posyaw",
    dataset: str | None = None,
    table: Table | None = None,
    svg: bool = False,
) -> Path:
    """Mean ± std (error bars) of ``metric`` against the perturbation size, one line per
    estimator; ``unsync`` is a separate point at the right; a FAILS cell is an ``×`` at the
    top edge. Only sizes that were run are shown; when they are far from evenly spaced (the
    largest gap over 4 times the smallest, e.g. 0, 5, 10, 20, 50, 100 ms) they are placed
    evenly and labelled with their values. The y axis is logarithmic when the values are all
    positive and span more than a factor 30.

    Args:
        store: results folder or SQLite file (ignored when ``table`` is given).
        out_path: the PNG to write.
        kind, metric, dataset: as :func:`~vio_bench.reports.tables.build_table`.
        table: an already built table.
        svg: also write an SVG beside the PNG.

    Raises:
        MissingData: the store has no run of this kind at a non-zero size.
    """
    from matplotlib.transforms import blended_transform_factory

    try:
        t = table or build_table(_store_path(store), kind, metric, dataset)
    except MissingData:
        raise
    except ConfigError as exc:
        raise MissingData(str(exc)) from exc
    if not t.has_perturbed_runs:
        raise MissingData(f"no {t.kind} run at a non-zero perturbation size")
    run = [c for c in t.columns if any(t.cell(e, c.key).n_runs for e in t.estimators)]
    sized = [c for c in run if c.value is not None]
    xs = [float(c.value) for c in sized if c.value is not None]
    gaps = np.diff(xs)
    if len(gaps) and gaps.max() > 4 * gaps.min():  # e.g. 0, 5, 10, 20, 50, 100 ms
        xs = [float(i) for i in range(len(xs))]    # evenly spaced, labelled with the sizes
    span = (max(xs) - min(xs)) if len(xs) > 1 else 1.0
    x_of = {c.key: x for c, x in zip(sized, xs, strict=True)}
    unsync = next((c for c in run if c.value is None), None)
    if unsync is not None:
        x_of[unsync.key] = (max(xs) if xs else 0.0) + 0.25 * span
    colors = estimator_colors(t.estimators)
    fig = _figure(8.0, 4.4)
    ax = fig.subplots()
    top = blended_transform_factory(ax.transData, ax.transAxes)
    finite: list[float] = []
    n = len(t.estimators)
    for i, est in enumerate(t.estimators):
        dodge = (i - (n - 1) / 2) * 0.012 * span
        pts = []
        for c in run:
            cell = t.cell(est, c.key)
            if cell.n_runs == 0:
                continue
            x = x_of[c.key] + dodge
            if cell.fails or not cell.values:
                ax.plot([x], [0.97], marker="x", ms=8, color=colors[est], transform=top,
                        clip_on=False)
                continue
            std = cell.std if math.isfinite(cell.std) else 0.0
            pts.append((x, cell.mean, std, c.value is None))
            finite.append(cell.mean)
        line = [(x, m, s) for x, m, s, is_unsync in pts if not is_unsync]
        if line:
            lx, lm, ls = zip(*line, strict=True)
            ax.errorbar(lx, lm, yerr=ls, color=colors[est], marker="o", ms=4, capsize=3,
                        lw=1.4, label=est)
        for x, m, s, is_unsync in pts:
            if is_unsync:
                ax.errorbar([x], [m], yerr=[s], color=colors[est], marker="s", ms=5,
                            capsize=3, label=None if line else est)
        if not pts:  # FAILS everywhere: still name it in the legend
            ax.plot([], [], color=colors[est], marker="x", ls="none", label=f"{est} (FAILS)")
    if finite and min(finite) > 0 and max(finite) / min(finite) > 30:  # zeros: stay linear
        ax.set_yscale("log")
    ticks = sorted(x_of.values())
    labels = [next(c.label() for c in run if x_of[c.key] == x) for x in ticks]
    ax.set_xticks(ticks, labels, rotation=0 if len(ticks) < 8 else 45)
    from vio_bench.reports.tables import PERTURBATION_NAMES

    ax.set_xlabel(PERTURBATION_NAMES[t.kind])
    ax.set_ylabel(t.metric + (f" [{t.unit}]" if t.unit else ""))
    ax.grid(True, alpha=0.3)
    fig.legend(fontsize=8, loc="outside right upper", title="× = FAILS", title_fontsize=8)
    ax.set_title(t.title, fontsize=11)
    return _save(fig, out_path, svg)


def _store_path(store: Any) -> Path:
    from vio_bench.runner.store import ResultsStore

    return store.path if isinstance(store, ResultsStore) else Path(store)


# Fig. 6: KITTI-style segment errors -------------------------------------------------------
KITTI_SYNC = "kitti-sync"  # the preset of KITTI's camera-IMU timing, drawn dashed

def kitti_segment_figure(
    store: Any,
    out_path: str | Path,
    *,
    rows: Rows | None = None,
    lengths_m: Sequence[float] | None = None,
    groundtruth: GroundTruthFn | None = None,
    svg: bool = False,
) -> Path:
    """Translation (%) and rotation (deg/100 m) error against segment length, per estimator.

    Uses the done runs on KITTI-like sequences (:func:`is_kitti_like`), unperturbed or with
    KITTI's timing (the ``kitti-sync`` preset, dashed, "ESTIMATOR (kitti-sync)"), unless
    ``rows`` are given; errors are computed with
    :func:`vio_bench.metrics.kitti_segment_errors` from the stored trajectories against the
    ground truth interpolated at their stamps, and pooled over every segment of every run of
    an estimator (the devkit's averaging). Lengths default to :func:`segment_lengths` of the
    shortest matched path.

    Raises:
        MissingData: no such run, or no segment fits.
    """
    from vio_bench.reports.tables.kitti import pooled_row, run_segments

    folder, all_rows = _store_rows(store, rows)
    chosen = [r for r in all_rows if r["status"] == "done" and r.get("trajectory_path")]
    if rows is None:
        chosen = [r for r in chosen if is_kitti_like(r) and (
            r["perturbation"] == "none" or perturb.preset_name(r["perturbation"]) == KITTI_SYNC)]
    if not chosen:
        raise MissingData("no finished unperturbed run on a KITTI-like sequence "
                          "(dataset 'kitti' or 'synthetic:kitti-like') with a stored trajectory")
    try:
        runs, lengths, _ = run_segments(folder, chosen, groundtruth or GroundTruthLoader(),
                                        lengths_m)
    except ConfigError as exc:
        raise MissingData(str(exc)) from None
    lines = sorted({(r.estimator, r.perturbation) for r in runs},
                   key=lambda k: (k[0], k[1] != UNPERTURBED))
    colors = estimator_colors(sorted({est for est, _ in lines}))
    fig = _figure(10.0, 4.0)
    ax_t, ax_r = fig.subplots(1, 2)
    any_segment = False
    for est, pert in lines:
        row = pooled_row(est, pert, None, [r for r in runs if (r.estimator, r.perturbation)
                                           == (est, pert)], lengths)
        any_segment |= bool(np.isfinite(row.t_pct).any())
        style = dict(marker="o", color=colors[est], ls="-" if pert == UNPERTURBED else "--",
                     label=est if pert == UNPERTURBED else f"{est} ({pert})")
        ax_t.plot(lengths, row.t_pct, **style)
        ax_r.plot(lengths, row.r_deg, **style)
    if not any_segment:
        raise MissingData(f"no segment of {lengths[0]:g}–{lengths[-1]:g} m fits in the paths")
    unit = "m"
    ax_t.set_ylabel("translation error [%]")
    ax_r.set_ylabel("rotation error [deg/100 m]")
    for ax in (ax_t, ax_r):  # log: the floors sit orders of magnitude above the estimators
        ax.set_xlabel(f"segment length [{unit}]")
        ax.set_yscale("log")
        ax.grid(True, which="both", alpha=0.3)
    ax_t.legend(fontsize=7, ncol=2)
    scaled = "" if tuple(lengths) == tuple(100.0 * k for k in range(1, 9)) else (
        f" (segments scaled to the path: {lengths[0]:g}–{lengths[-1]:g} m)")
    fig.suptitle(f"KITTI-style segment errors, {len(runs)} run(s){scaled}")
    return _save(fig, out_path, svg)


# Fig. 5: training curves ------------------------------------------------------------------


def training_curves(
    logs: str | Path | Mapping[str, str | Path],
    out_path: str | Path,
    *,
    svg: bool = False,
) -> Path:
    """Training loss and validation curves of one or more training runs.

    Args:
        logs: a folder of CSV logs (one per loss kind, named ``f2f``/``se3``/``joint``…), one
            CSV file, or ``{label: csv path}``; columns as :func:`read_training_log`
            describes.
        out_path: the PNG to write.
        svg: also write an SVG beside the PNG.

    Raises:
        MissingData: no readable log with a loss column.
    """
    runs = read_training_logs(logs)
    colors = estimator_colors([r.label for r in runs])
    has_val = any(r.val for r in runs)
    fig = _figure(10.0 if has_val else 6.0, 4.0)
    axes = fig.subplots(1, 2 if has_val else 1, squeeze=False).ravel()
    styles = ("-", "--", ":", "-.")
    for r in runs:
        for k, (name, y) in enumerate(r.train.items()):
            ok = np.isfinite(y)
            axes[0].plot(r.x[ok], y[ok], color=colors[r.label], lw=1.3, ls=styles[k % 4],
                         label=r.label if len(r.train) == 1 else f"{r.label}: {name}")
        if has_val:
            for name, y in r.val.items():
                ok = np.isfinite(y)
                axes[1].plot(r.x[ok], y[ok], color=colors[r.label], marker="o", ms=3, lw=1.3,
                             label=f"{r.label}: {name}")
    axes[0].set_ylabel("training loss")
    axes[0].set_title("training loss")
    if all((np.nan_to_num(y, nan=1.0) > 0).all() for r in runs for y in r.train.values()):
        axes[0].set_yscale("log")
    if has_val:
        axes[1].set_title("validation")
        axes[1].set_ylabel(", ".join(sorted({n for r in runs for n in r.val})))
    for ax in axes:
        ax.set_xlabel(" / ".join(sorted({r.x_label for r in runs})))
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("Training curves: " + ", ".join(r.label for r in runs))
    return _save(fig, out_path, svg)
