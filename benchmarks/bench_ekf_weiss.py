"""Speed of ekf-weiss / ekf-weiss-calib / vo-mono: real-time factor and per-frame cost split
(visual odometry vs filter) on one CPU core, with the accuracy of the same runs. Prints a
Markdown table.

Usage::

    python benchmarks/bench_ekf_weiss.py [--duration 60] [--seed 3000000]
        [--presets euroc-like,kitti-like] [--estimators ekf-weiss,ekf-weiss-calib,vo-mono]
        [--param KEY=VALUE ...]

``--param`` overrides an estimator parameter for every run (e.g.
``--param frontend_klt_window_px=21`` for the front-end's own KLT window); the table's
``params`` column says which.

Data: the simulator's presets at their default resolutions (euroc-like 320x240 at 20 Hz,
kitti-like 620x188 at 10 Hz); the default seed is the first test-split sequence. Frames are
rendered before timing, so only the estimator is timed ("image_load" is then negligible).
Each configuration runs in a fresh process pinned to one core with single-threaded BLAS and
OpenCV. The real-time factor is the sequence's duration over the estimator's wall time.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import sys
import time

from one_core import pin_one_core, with_prerendered_frames


def _child(name: str, preset: str, seed: int, duration: float, params: dict, q) -> None:
    pin_one_core()  # before numpy loads in this fresh process
    from vio_bench.datasets.synthetic import simulate
    from vio_bench.metrics import evaluate
    from vio_bench.registry import default_estimators

    seq = simulate(preset, seed, duration)
    seq = with_prerendered_frames(seq)
    est = default_estimators().create(name)
    tic = time.perf_counter()
    out = est.run(seq, params)
    wall = time.perf_counter() - tic
    m = evaluate(out, seq.groundtruth)
    q.put({
        "name": name, "preset": preset, "res": f"{seq.camera.width}x{seq.camera.height}",
        "frames": len(seq.camera), "duration": seq.duration_s, "wall": wall,
        "vo": out.timing.get("vo", float("nan")), "filter": out.timing.get("filter", 0.0),
        "ate": m["ate_posyaw"], "kitti": m["kitti_t_pct"],
    })


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=60.0, help="sequence length, s")
    ap.add_argument("--seed", type=int, default=3_000_000, help="simulator seed")
    ap.add_argument("--presets", default="euroc-like,kitti-like")
    ap.add_argument("--estimators", default="ekf-weiss,ekf-weiss-calib,vo-mono")
    ap.add_argument("--param", action="append", default=[], metavar="KEY=VALUE",
                    help="estimator parameter override (repeatable; numbers as numbers)")
    args = ap.parse_args(argv)
    params = {}
    for item in args.param:
        key, _, value = item.partition("=")
        try:
            params[key] = int(value)
        except ValueError:
            try:
                params[key] = float(value)
            except ValueError:
                params[key] = value
    label = ", ".join(args.param) or "defaults"
    ctx = mp.get_context("spawn")
    rows = []
    for preset in args.presets.split(","):
        for name in args.estimators.split(","):
            q = ctx.Queue()
            p = ctx.Process(target=_child, args=(name, preset, args.seed, args.duration, params,
                                                    q))
            p.start()
            p.join()
            if p.exitcode != 0 or q.empty():
                print(f"{name} on {preset}: failed (exit code {p.exitcode})", file=sys.stderr)
                continue
            rows.append(q.get())
    print("| estimator | params | preset | resolution | frames | real-time factor | VO ms/frame "
          "| filter ms/frame | total ms/frame | ATE posyaw m | KITTI % |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        n = r["frames"]
        print(f"| {r['name']} | {label} | {r['preset']} | {r['res']} | {n} | "
              f"{r['duration'] / r['wall']:.1f}x | {1e3 * r['vo'] / n:.2f} | "
              f"{1e3 * r['filter'] / n:.2f} | {1e3 * r['wall'] / n:.2f} | "
              f"{r['ate']:.3f} | {r['kitti']:.2f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
