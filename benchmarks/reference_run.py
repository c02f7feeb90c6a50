"""The reference run: every estimator through the calibration and sync sweeps, then the report.

For every registered estimator (``external`` excepted: it imports trajectories computed
elsewhere and has nothing to run) on the default synthetic test sequences, with 3 seeds:

- calibration sweep: camera-IMU rotation error 0, 5, 10, 15°;
- sync sweep: camera time offset 0, 5, 10, 20, 50, 100 ms, and ``unsync``;
- runs on the ``kitti-like`` test sequences for the KITTI table and figure (one seed by
  default, ``--kitti-seeds``; ``--no-kitti`` skips them): every estimator unperturbed, and the
  tightly coupled ones (``--kitti-sync-estimators``) with KITTI's camera-IMU timing as well
  (the ``kitti-sync`` preset), to see whether the paper's "could not run OK-VIS" holds;
  the street models (``--street-estimators``, trained for ``kitti-like``) run there only.

The 0° and 0 ms cells are the same unperturbed jobs (``none``), run once and shared by both
tables. Everything goes through ``vio_bench.runner.run_sweep`` into one results store, so an
interrupted run resumes where it stopped; then ``vio_bench.reports.report`` writes the report
folder (``reports/`` by default). Each estimator's sweeps run one after the other (its jobs in
parallel), so the wall time of each estimator is measured on its own; the script prints a
Markdown table of each estimator's share of the wall time for BENCHMARKS.md.

Usage::

    python benchmarks/reference_run.py [--results vio-bench-results/reference]
        [--out reports] [--seeds 3] [--jobs N] [--estimators a,b] [--timeout 3600]
        [--training-logs DIR] [--kitti-seeds 1] [--no-kitti]
        [--kitti-sync-estimators a,b] [--street-estimators a,b] [--check]

The training-curve figure reads ``benchmarks/training-curves/`` (the shipped VINet run and
its ``--loss f2f|se3`` counterparts) unless ``--training-logs`` names another folder.
"""

from __future__ import annotations

import argparse
import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from vio_bench.reports.report import report
from vio_bench.runner import DEFAULT_DATASET, DEFAULT_TIMEOUT_S, ResultsStore, run_sweep

log = logging.getLogger("reference_run")

ROT_DEG = (5, 10, 15)
DT_MS = (5, 10, 20, 50, 100)
KITTI_DATASET = "synthetic:kitti-like"
KITTI_SYNC = "kitti-sync"
KITTI_SYNC_ESTIMATORS = ("ekf-weiss", "gtsam-vio", "gtsam-vio-calib", "msckf", "msckf-calib",
                         "vinet-kitti")
STREET_ESTIMATORS = ("vinet-kitti", "vnet-kitti")
EXCLUDED = ("external",)
TRAINING_CURVES = Path(__file__).resolve().parent / "training-curves"


@dataclass(frozen=True)
class EstimatorTiming:
    """Where one estimator's share of the reference run went.

    Attributes:
        estimator: its name.
        n_jobs, n_done, n_failed: jobs in its grid, and their stored outcomes.
        wall_s: wall time of its sweeps in this invocation, s.
        job_s: summed wall time of its jobs as stored (process start to end), s.
        estimator_s: summed ``Estimator.run`` time of its jobs as stored, s.
    """

    estimator: str
    n_jobs: int
    n_done: int
    n_failed: int
    wall_s: float
    job_s: float
    estimator_s: float


@dataclass(frozen=True)
class ReferenceRun:
    """Outcome of :func:`reference_run`: the store, the report and the timings."""

    results: Path
    index_html: Path
    timings: tuple[EstimatorTiming, ...]
    wall_s: float
    report_s: float

    def markdown(self) -> str:
        """The timing table for BENCHMARKS.md."""
        total = sum(t.wall_s for t in self.timings) or 1.0
        lines = ["| estimator | jobs | done | failed | wall s | share of wall time | "
                 "job s (sum) | estimator s (sum) |",
                 "|:---|---:|---:|---:|---:|---:|---:|---:|"]
        for t in sorted(self.timings, key=lambda t: -t.wall_s):
            lines.append(f"| {t.estimator} | {t.n_jobs} | {t.n_done} | {t.n_failed} | "
                         f"{t.wall_s:.1f} | {100 * t.wall_s / total:.1f} % | {t.job_s:.1f} | "
                         f"{t.estimator_s:.1f} |")
        lines.append(f"| **total** | {sum(t.n_jobs for t in self.timings)} | "
                     f"{sum(t.n_done for t in self.timings)} | "
                     f"{sum(t.n_failed for t in self.timings)} | {total:.1f} | 100 % | "
                     f"{sum(t.job_s for t in self.timings):.1f} | "
                     f"{sum(t.estimator_s for t in self.timings):.1f} |")
        lines += ["", f"Report written in {self.report_s:.1f} s; whole run {self.wall_s:.1f} s."]
        return "\n".join(lines) + "\n"


def perturbation_groups(rot_deg: Sequence[float] = ROT_DEG, dt_ms: Sequence[float] = DT_MS,
                        unsync: bool = True) -> list[tuple[str | None, list[str]]]:
    """``(perturb, sweeps)`` arguments of the sweeps: unperturbed, rotation, offset, unsync."""
    def values(v: Sequence[float]) -> str:
        return ",".join(f"{x:g}" for x in v)

    groups: list[tuple[str | None, list[str]]] = [(None, [])]
    if rot_deg:
        groups.append((None, [f"rot={values(rot_deg)}deg"]))
    if dt_ms:
        groups.append((None, [f"dt={values(dt_ms)}ms"]))
    if unsync:
        groups.append(("unsync", []))
    return groups


def reference_run(
    results: str | Path = "vio-bench-results/reference",
    out: str | Path = "reports",
    *,
    dataset: str = DEFAULT_DATASET,
    sequences: Sequence[str] | None = None,
    estimators: Sequence[str] | None = None,
    exclude: Sequence[str] = EXCLUDED,
    seeds: int = 3,
    rot_deg: Sequence[float] = ROT_DEG,
    dt_ms: Sequence[float] = DT_MS,
    unsync: bool = True,
    kitti_dataset: str | None = KITTI_DATASET,
    kitti_seeds: int = 1,
    kitti_sync_estimators: Sequence[str] = KITTI_SYNC_ESTIMATORS,
    street_estimators: Sequence[str] = STREET_ESTIMATORS,
    jobs: int | None = None,
    timeout_s: float = DEFAULT_TIMEOUT_S,
    training_logs: str | Path | None = None,
    estimator_registry: Any = None,
    dataset_registry: Any = None,
    progress: Callable[[Any], None] | None = None,
) -> ReferenceRun:
    """Run the reference sweeps into ``results`` and write the report into ``out``.

    Args:
        results: results folder (resumable: finished jobs are not run again).
        out: report folder.
        dataset, sequences: the sweep's sequences (default: the synthetic test split).
        estimators: estimator names (default: every registered one but ``exclude``).
        exclude: estimators left out of the default list.
        seeds: seeds per job (>= 3 for the reference numbers).
        rot_deg, dt_ms, unsync: the non-zero sizes of the two sweeps (0 is ``none``).
        kitti_dataset: dataset of the unperturbed KITTI-like runs (``None``: none).
        kitti_seeds: seeds of those runs.
        kitti_sync_estimators: the estimators also run there with ``kitti-sync`` (those of
            them that are in the run).
        street_estimators: estimators run on ``kitti_dataset`` only (and added to the default
            list when registered).
        jobs, timeout_s: as :func:`vio_bench.runner.run_sweep`.
        training_logs: CSV training logs for the training-curve figure.
        estimator_registry, dataset_registry: registries instead of the installed plugins.
        progress: ``run_sweep`` progress callback.
    """
    from vio_bench import registry

    est_reg = estimator_registry or registry.default_estimators()
    names = list(estimators or []) or [n for n in est_reg.default_names() if n not in exclude]
    if not estimators:  # the street models do not run by default: add them
        names += [n for n in street_estimators if n in est_reg and n not in names]
    streets = {n for n in names if n in street_estimators}
    common = dict(seeds=seeds, results=results, jobs=jobs, timeout_s=timeout_s,
                  estimator_registry=estimator_registry, dataset_registry=dataset_registry,
                  progress=progress)
    t_start = time.perf_counter()
    walls: dict[str, float] = {}
    job_ids: dict[str, list[str]] = {}
    for name in names:
        t0 = time.perf_counter()
        ids: list[str] = []
        for perturb, sweeps in perturbation_groups(rot_deg, dt_ms, unsync) \
                if name not in streets else ():
            s = run_sweep(dataset=dataset, sequences=sequences, estimators=[name],
                          perturb=perturb, sweeps=sweeps, **common)
            ids += s.job_ids
        if kitti_dataset:
            kitti = {**common, "seeds": kitti_seeds}
            ids += run_sweep(dataset=kitti_dataset, estimators=[name], **kitti).job_ids
            if name in kitti_sync_estimators:
                ids += run_sweep(dataset=kitti_dataset, estimators=[name], perturb=KITTI_SYNC,
                                 **kitti).job_ids
        walls[name] = time.perf_counter() - t0
        job_ids[name] = ids
        log.info("%s: %d jobs in %.1f s", name, len(ids), walls[name])
    rows = {r["job_id"]: r for r in ResultsStore(results, create=False).rows()}
    timings = []
    for name in names:
        mine = [rows[j] for j in job_ids[name] if j in rows]
        timings.append(EstimatorTiming(
            name, len(job_ids[name]), sum(r["status"] == "done" for r in mine),
            sum(r["status"] == "failed" for r in mine), walls[name],
            sum(r["wall_time_s"] or 0.0 for r in mine),
            sum(r["estimator_time_s"] or 0.0 for r in mine)))
    t_rep = time.perf_counter()
    index = report(results, out, training_logs=training_logs, datasets=dataset_registry)
    now = time.perf_counter()
    return ReferenceRun(Path(results), index, tuple(timings), now - t_start, now - t_rep)


def missing_figures(out: str | Path, kitti: bool = True, metric: str = "ate_posyaw") -> list[str]:
    """The figure files of the reference report that are not in ``out``: the trajectory
    overlays, the error against both sweeps, the training curves and (with ``kitti``) the
    KITTI segment errors. A report shows a missing figure as a placeholder, which the page
    check accepts; the reference report must have them all."""
    names = ["trajectories_calibration", f"{metric}_vs_calibration", f"{metric}_vs_sync",
             "training_curves"] + (["kitti_segments"] if kitti else [])
    figures = Path(out) / "figures"  # a kind swept on several datasets: one figure each
    return [n for n in names
            if not (figures / f"{n}.png").is_file() and not any(figures.glob(f"{n}-*.png"))]


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--results", default="vio-bench-results/reference")
    ap.add_argument("--out", default="reports")
    ap.add_argument("--dataset", default=DEFAULT_DATASET)
    ap.add_argument("--estimators", default="", help="comma-separated (default: all)")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--jobs", type=int, default=None)
    ap.add_argument("--timeout", type=float, default=DEFAULT_TIMEOUT_S)
    ap.add_argument("--training-logs", default=None)
    ap.add_argument("--kitti-seeds", type=int, default=1)
    ap.add_argument("--no-kitti", action="store_true")
    ap.add_argument("--kitti-sync-estimators", default=",".join(KITTI_SYNC_ESTIMATORS),
                    help="comma-separated: also run on kitti-like with kitti-sync")
    ap.add_argument("--street-estimators", default=",".join(STREET_ESTIMATORS),
                    help="comma-separated: run on kitti-like only")
    ap.add_argument("--check", action="store_true", help="check the page in headless Chromium")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    run = reference_run(
        args.results, args.out, dataset=args.dataset,
        estimators=[e for e in args.estimators.split(",") if e] or None, seeds=args.seeds,
        jobs=args.jobs, timeout_s=args.timeout,
        training_logs=args.training_logs or (TRAINING_CURVES if TRAINING_CURVES.is_dir() else None),
        kitti_dataset=None if args.no_kitti else KITTI_DATASET, kitti_seeds=args.kitti_seeds,
        kitti_sync_estimators=[e for e in args.kitti_sync_estimators.split(",") if e],
        street_estimators=[e for e in args.street_estimators.split(",") if e])
    print(run.markdown())
    print(f"report: {run.index_html}")
    if args.check:
        from vio_bench.reports.pagecheck import check_page

        res = check_page(run.index_html, screenshot=Path(args.out) / "screenshot.png")
        absent = missing_figures(args.out, kitti=not args.no_kitti)
        problems = list(res.problems) + [f"figure {n} missing" for n in absent]
        print("page check:", "; ".join(problems) or "ok")
        return 1 if problems else 0
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
