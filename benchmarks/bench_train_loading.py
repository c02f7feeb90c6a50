"""Loading the training frames in this process and in worker processes, side by side.

Training renders every frame of its training sequences at the model's input size before the
first iteration (:func:`vio_bench.learned.train_data.preload_frames`). This loads the same
``euroc-like`` training sequences once with ``load_workers=1`` and once with ``--workers``
processes, each in a fresh interpreter, and prints a Markdown table: wall time, seconds per
sequence, and the growth of the loading process's resident memory per sequence (the frames
themselves are ``frames x 96 x 128`` bytes). The sequences' IMU and ground truth are
simulated into the sequence cache before either run, so both time the rendering.

Usage::

    python benchmarks/bench_train_loading.py [--sequences 24] [--duration 30] [--workers 2]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys

_CHILD = r"""
import json, sys, time
from vio_bench.learned.train_data import FrameCache, load_split, preload_frames, synthetic_spec

def rss_mb():
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS"):
                return int(line.split()[1]) / 1024
    return float("nan")

n, duration, workers = int(sys.argv[1]), float(sys.argv[2]), int(sys.argv[3])
spec = synthetic_spec("synthetic:euroc-like", n, 1, duration, duration)
seqs = load_split(spec, "train")
cache = FrameCache((96, 128))
before = rss_mb()
tic = time.perf_counter()
preload_frames(cache, spec, "train", seqs, workers)
wall = time.perf_counter() - tic
frames = sum(len(s.camera) for s in seqs)
print(json.dumps({"wall": wall, "rss_per_seq": (rss_mb() - before) / n,
                  "frame_mb_per_seq": frames * 96 * 128 / 1e6 / n}))
"""


def _run(n: int, duration: float, workers: int) -> dict[str, float]:
    out = subprocess.run([sys.executable, "-c", _CHILD, str(n), str(duration), str(workers)],
                         check=True, capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sequences", type=int, default=24)
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args(argv)
    from vio_bench.learned.train_data import load_split, synthetic_spec

    load_split(synthetic_spec("synthetic:euroc-like", args.sequences, 1, args.duration,
                              args.duration), "train")
    rows = [(w, _run(args.sequences, args.duration, w)) for w in (1, args.workers)]
    base = rows[0][1]["wall"]
    print(f"{args.sequences} training sequences of {args.duration:g} s, frames at 96 x 128\n")
    print("| load_workers | wall (s) | s per sequence | speed-up | RSS growth per sequence "
          "(MB) | frames per sequence (MB) |")
    print("|---:|---:|---:|---:|---:|---:|")
    for w, r in rows:
        print(f"| {w} | {r['wall']:.1f} | {r['wall'] / args.sequences:.2f} | "
              f"{base / r['wall']:.2f}x | {r['rss_per_seq']:.1f} | "
              f"{r['frame_mb_per_seq']:.1f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
