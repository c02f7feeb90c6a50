"""Speed and size of the VINet presets: parameters, inference frames/s, training windows/s,
peak memory; on CPU with a fixed thread count, and on a GPU when torch sees one.

Usage::

    python benchmarks/bench_vinet.py [--presets small,paper] [--threads 2] [--frames 200]
        [--train-steps 10] [--paper-train] [--estimator] [--far-gaps 0,4]

Inference is the estimator's path: one network step per frame pair (batch 1, state carried).
Training is one joint (two-step RMSProp) update per window of ``--window`` pairs on
``--batch`` lanes, with random inputs of the preset's size. The paper preset's training step
needs ~10 GB on the CPU (0.53 G parameters, gradients and two RMSProp states), so it runs only
with ``--paper-train`` (and always on a GPU). Every configuration runs in a fresh process, so
peak RSS is its own. ``--estimator`` also times the ``vinet`` plugin end to end on a
simulated sequence (rendering and resizing included). ``--far-gaps`` adds a ``vinet`` row for
each far-frame gap (``far_gap``; 0 is the model without it) of a preset with the gyro prior
(not ``paper``). Prints a Markdown table.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import resource
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _inputs(cfg, B: int, T: int, device: str):
    import torch

    H, W = cfg.input_hw
    images = torch.randint(0, 256, (B, T + 1, H, W), dtype=torch.uint8, device=device)
    imu = torch.randn(B, T, 10, 6, device=device)
    imu_len = torch.full((B, T), 10, device=device)
    gyro = torch.randn(B, T, 3, device=device) * 0.01
    return images, imu, imu_len, gyro


def _camera(cfg, B: int, device: str):
    """A pinhole at the model input size, the camera along the IMU axes (``far_gap``)."""
    import numpy as np
    import torch

    from vio_bench.learned.far_frame import camera_matrices

    H, W = cfg.input_hw
    K = np.array([[0.6 * W, 0, (W - 1) / 2], [0, 0.6 * W, (H - 1) / 2], [0, 0, 1]])
    cam = torch.from_numpy(camera_matrices(K, np.eye(3))).to(device)
    return cam[None].expand(B, 2, 3, 3)


def _sync(device: str) -> None:
    import torch

    if device == "cuda":
        torch.cuda.synchronize()


def _job(preset: str, kind: str, device: str, threads: int, frames: int, train_steps: int,
         batch: int, window: int, far_gap: int, queue) -> None:
    import torch

    from vio_bench.learned import geometry as lie
    from vio_bench.learned.config import preset_config
    from vio_bench.learned.losses import JointSchedule, LossWeights, Updater, f2f_loss, pose_loss
    from vio_bench.learned.model import VINet

    torch.set_num_threads(threads)
    torch.manual_seed(0)
    row = {"preset": preset, "kind": kind + (f", far_gap={far_gap}" if far_gap else ""),
           "device": device, "threads": threads}
    cfg = preset_config(preset, kind, **({"far_gap": far_gap} if far_gap else {}))
    model = VINet(cfg).to(device).eval()
    row["params_M"] = sum(p.numel() for p in model.parameters()) / 1e6
    row["input"] = f"{cfg.input_hw[0]}x{cfg.input_hw[1]}"
    images, imu, imu_len, gyro = _inputs(cfg, 1, frames, device)
    cam = _camera(cfg, 1, device) if far_gap else None
    with torch.no_grad():
        state = None
        for t in range(min(3, frames)):  # warm-up
            _, state = model(images[:, t:t + 2], imu[:, t:t + 1], imu_len[:, t:t + 1],
                             gyro[:, t:t + 1], state=state, camera=cam)
        _sync(device)
        tic = time.perf_counter()
        for t in range(frames):
            _, state = model(images[:, t:t + 2], imu[:, t:t + 1], imu_len[:, t:t + 1],
                             gyro[:, t:t + 1], state=state, camera=cam)
        _sync(device)
        row["infer_fps"] = frames / (time.perf_counter() - tic)
    if train_steps > 0:
        model.train()
        up = Updater(model, "joint", JointSchedule(1e-4))
        w = LossWeights()
        imgs, im, n, g = _inputs(cfg, batch, window, device)
        cams = _camera(cfg, batch, device) if far_gap else None
        xi_gt = torch.randn(batch, window, 6, device=device) * 0.05
        T_gt = lie.se3_exp(xi_gt.double())
        state = model.initial_state(batch, device)
        times = []
        for _ in range(train_steps + 1):
            tic = time.perf_counter()
            pred, new = model(imgs, im, n, g, state=state.detach(), camera=cams)
            up.step(pose_loss(pred.poses, T_gt, w), f2f_loss(pred.xi, xi_gt, w), 0.5)
            _sync(device)
            times.append(time.perf_counter() - tic)
            state = new
        row["train_windows_s"] = batch / (sum(times[1:]) / train_steps)
        row["train_pairs_s"] = row["train_windows_s"] * window
        row["train_shape"] = f"B{batch}xT{window}"
    row["peak_rss_MB"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    if device == "cuda":
        row["peak_gpu_MB"] = torch.cuda.max_memory_allocated() / 2**20
    queue.put(row)


def _estimator_job(threads: int, duration: float, queue) -> None:
    import tempfile

    import torch

    from vio_bench.datasets.synthetic import simulate
    from vio_bench.learned.checkpoint import save_checkpoint
    from vio_bench.learned.config import preset_config
    from vio_bench.learned.estimator import VINetEstimator
    from vio_bench.learned.model import VINet

    torch.manual_seed(0)
    seq = simulate("euroc-like", 3_000_000, duration)
    with tempfile.TemporaryDirectory() as d:
        path = save_checkpoint(VINet(preset_config("small")), Path(d) / "v.pt", {"name": "v"})
        tic = time.perf_counter()
        est = VINetEstimator().run(seq, {"checkpoint": str(path), "threads": threads})
        total = time.perf_counter() - tic
    n = len(est.trajectory)
    queue.put({"preset": "small", "kind": "vinet plugin", "device": "cpu", "threads": threads,
               "infer_fps": n / total, "network_fps": n / est.timing["network"],
               "input": "320x240 -> 96x128",
               "peak_rss_MB": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024})


def _run(target, *args) -> dict:
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    p = ctx.Process(target=target, args=(*args, q))
    p.start()
    p.join()
    if p.exitcode != 0:
        return {"error": f"exit code {p.exitcode}"}
    return q.get()


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.3g}" if abs(v) < 100 else f"{v:.0f}"
    return str(v)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--presets", default="small,paper")
    ap.add_argument("--kinds", default="vinet")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--frames", type=int, default=200, help="inference frames (paper: / 40)")
    ap.add_argument("--train-steps", type=int, default=10)
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--window", type=int, default=16)
    ap.add_argument("--paper-train", action="store_true")
    ap.add_argument("--estimator", action="store_true")
    ap.add_argument("--duration", type=float, default=10.0, help="estimator sequence, s")
    ap.add_argument("--far-gaps", default="0",
                    help="comma-separated far_gap values of each vinet row (0: off)")
    args = ap.parse_args()
    import torch

    from vio_bench.learned.config import preset_config

    devices = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
    rows = []
    for device in devices:
        for preset in args.presets.split(","):
            for kind in args.kinds.split(","):
                paper = preset == "paper"
                frames = max(3, args.frames // 40) if paper and device == "cpu" else args.frames
                steps = args.train_steps
                batch, window = args.batch, args.window
                if paper:
                    batch, window = 1, 4
                    if device == "cpu" and not args.paper_train:
                        steps = 0
                    elif device == "cpu":
                        steps = min(steps, 2)
                gaps = [0]
                if kind == "vinet" and preset_config(preset, kind).gyro_residual:
                    gaps = [int(g) for g in args.far_gaps.split(",")]  # needs the gyro prior
                for gap in gaps:
                    rows.append(_run(_job, preset, kind, device, args.threads, frames, steps,
                                     batch, window, gap))
    if args.estimator:
        rows.append(_run(_estimator_job, args.threads, args.duration))
    cols = ["preset", "kind", "device", "threads", "input", "params_M", "infer_fps",
            "network_fps", "train_shape", "train_windows_s", "train_pairs_s", "peak_rss_MB",
            "peak_gpu_MB", "error"]
    cols = [c for c in cols if any(c in r for r in rows)]
    print("| " + " | ".join(cols) + " |")
    print("|" + "---|" * len(cols))
    for r in rows:
        print("| " + " | ".join(_fmt(r.get(c, "")) for c in cols) + " |")


if __name__ == "__main__":
    main()
