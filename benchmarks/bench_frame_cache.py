"""A sweep with and without the rendered-frame cache, side by side.

Runs the same grid (estimators x the two ``euroc-like`` test sequences x perturbations) twice
into fresh result folders: once with every job rendering its own frames
(``frame_cache=False``), once with each sequence rendered once before the jobs
(``frame_cache=True``, starting from an empty ``frames/`` folder, so its rendering is part of
its wall time). The simulated sequences' IMU and ground truth are cached before either run.
Prints a Markdown table: sweep wall time, summed job time, summed ``Estimator.run`` time.

Usage::

    python benchmarks/bench_frame_cache.py [--estimators vo-mono,ekf-weiss,vinet]
        [--sweep rot=0,10deg] [--jobs 2] [--repeats 1]
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

from vio_bench.datasets.resolve import load_sequence
from vio_bench.datasets.synthetic.cache import cache_root
from vio_bench.runner import ResultsStore, run_sweep

DATASET = "synthetic:euroc-like"
SEQUENCES = ("test-0", "test-1")


def _one(results: Path, cached: bool, args: argparse.Namespace) -> dict[str, float]:
    shutil.rmtree(cache_root() / "frames", ignore_errors=True)
    tic = time.perf_counter()
    summary = run_sweep(dataset=DATASET, sequences=list(SEQUENCES),
                        estimators=args.estimators.split(","), sweeps=[args.sweep],
                        results=results, jobs=args.jobs, frame_cache=cached)
    wall = time.perf_counter() - tic
    if summary.n_failed:
        print(f"warning: {summary.n_failed} job(s) failed: {summary.failures}", file=sys.stderr)
    rows = ResultsStore(results).rows()
    return {
        "jobs": len(rows),
        "wall": wall,
        "job": sum(r["wall_time_s"] or 0.0 for r in rows),
        "est": sum(r["estimator_time_s"] or 0.0 for r in rows),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--estimators", default="vo-mono,ekf-weiss,vinet")
    ap.add_argument("--sweep", default="rot=0,10deg")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=1)
    args = ap.parse_args(argv)
    for name in SEQUENCES:  # IMU, ground truth and camera poses into the sequence cache
        load_sequence(f"{DATASET}/{name}")
    results: dict[bool, list[dict[str, float]]] = {False: [], True: []}
    with tempfile.TemporaryDirectory(prefix="bench-frame-cache-") as tmp:
        for rep in range(args.repeats):
            for cached in (False, True):
                out = Path(tmp) / f"{'cached' if cached else 'rendered'}-{rep}"
                results[cached].append(_one(out, cached, args))
    print(f"{args.estimators} on {DATASET} {','.join(SEQUENCES)}, --sweep {args.sweep}, "
          f"{args.jobs} jobs at a time, {args.repeats} repeat(s) (best)\n")
    print("| frames | jobs | sweep wall s | job s (sum) | estimator s (sum) |")
    print("|---|---:|---:|---:|---:|")
    best = {}
    for cached, label in ((False, "rendered in every job"), (True, "rendered once (cache)")):
        r = min(results[cached], key=lambda x: x["wall"])
        best[cached] = r
        print(f"| {label} | {r['jobs']} | {r['wall']:.1f} | {r['job']:.1f} | {r['est']:.1f} |")
    print(f"\nspeed-up of the sweep: {best[False]['wall'] / best[True]['wall']:.2f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
