"""Speed and accuracy of msckf / msckf-calib side by side with gtsam-vio and ekf-weiss.

Usage::

    python benchmarks/bench_msckf.py [--duration 60] [--seeds 3000000,3000001]
        [--resolution 320x240] [--estimators msckf,msckf-calib,gtsam-vio,ekf-weiss]
        [--param KEY=VALUE ...]

Data: simulated ``euroc-like`` sequences (20 Hz camera, 200 Hz IMU); the default seeds are the
two test-split sequences. Frames are rendered before timing, so only the estimator is timed.
Each run is a fresh process pinned to one core with single-threaded BLAS and OpenCV; the runs
go one after the other, so the estimators are compared on the same machine state. The
real-time factor is the sequence's duration over the estimator's wall time. Prints a Markdown
table per run and the mean over the seeds; with ``--param`` the overrides apply to the MSCKF
runs only.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import sys
import time

from one_core import pin_one_core, with_prerendered_frames


def _child(name: str, seed: int, duration: float, resolution: tuple[int, int], params: dict,
           q) -> None:
    pin_one_core()  # before numpy loads in this fresh process
    from vio_bench.datasets.synthetic import simulate
    from vio_bench.metrics import evaluate
    from vio_bench.registry import default_estimators

    seq = simulate("euroc-like", seed, duration, resolution=resolution)
    seq = with_prerendered_frames(seq)
    est = default_estimators().create(name)
    tic = time.perf_counter()
    out = est.run(seq, params if name.startswith("msckf") else {})
    wall = time.perf_counter() - tic
    m = evaluate(out, seq.groundtruth)
    timing = dict(out.timing)
    front = timing.get("frontend", timing.get("vo", float("nan")))
    back = timing.get("filter", timing.get("backend", float("nan")))
    q.put({"name": name, "seed": seed, "frames": len(seq.camera), "duration": seq.duration_s,
           "wall": wall, "front": front, "back": back, "ate": m["ate_posyaw"],
           "nees_pos": m.get("nees_pos"), "nees_rot": m.get("nees_rot")})


def _fmt(v: object, spec: str) -> str:
    return "—" if v is None else format(v, spec)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=60.0, help="sequence length, s")
    ap.add_argument("--seeds", default="3000000,3000001", help="simulator seeds")
    ap.add_argument("--resolution", default="320x240", help="WIDTHxHEIGHT")
    ap.add_argument("--estimators", default="msckf,msckf-calib,gtsam-vio,ekf-weiss")
    ap.add_argument("--param", action="append", default=[], metavar="KEY=VALUE",
                    help="MSCKF parameter override (repeatable)")
    args = ap.parse_args(argv)
    params = dict(item.split("=", 1) for item in args.param)
    w, h = (int(v) for v in args.resolution.lower().split("x"))
    ctx = mp.get_context("spawn")
    rows = []
    for seed in (int(s) for s in args.seeds.split(",")):
        for name in args.estimators.split(","):
            q = ctx.Queue()
            p = ctx.Process(target=_child, args=(name, seed, args.duration, (w, h), params, q))
            p.start()
            p.join()
            if p.exitcode != 0 or q.empty():
                print(f"{name} on seed {seed}: failed (exit code {p.exitcode})", file=sys.stderr)
                continue
            rows.append(q.get())
    print(f"params: {', '.join(args.param) or 'defaults'}; {args.resolution}")
    print("| estimator | seed | real-time factor | front-end ms/frame | back-end ms/frame "
          "| total ms/frame | ATE posyaw m | NEES pos | NEES rot |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        n = r["frames"]
        print(f"| {r['name']} | {r['seed']} | {r['duration'] / r['wall']:.1f}x | "
              f"{1e3 * r['front'] / n:.2f} | {1e3 * r['back'] / n:.2f} | "
              f"{1e3 * r['wall'] / n:.2f} | {r['ate']:.3f} | {_fmt(r['nees_pos'], '.2f')} | "
              f"{_fmt(r['nees_rot'], '.2f')} |")
    print("\n| estimator | runs | mean real-time factor | mean ATE posyaw m |")
    print("|---|---:|---:|---:|")
    for name in args.estimators.split(","):
        mine = [r for r in rows if r["name"] == name]
        if mine:
            rtf = sum(r["duration"] / r["wall"] for r in mine) / len(mine)
            ate = sum(r["ate"] for r in mine) / len(mine)
            print(f"| {name} | {len(mine)} | {rtf:.1f}x | {ate:.3f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
