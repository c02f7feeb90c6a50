"""The simulator's output on a few sequences, as recorded for its data version.

``test_simulator_data_version.py`` compares the simulator with the file this writes
(``simulator_reference.json`` beside it). After a change that alters the output on purpose,
give ``vio_bench.datasets.synthetic.data_version.DATA_VERSION`` a new value, then record::

    python tests/datasets/simulator_reference.py --write

Each case is a sequence of one preset and option set: its IMU and ground truth (50 rows
spread over it), 20 of its camera stamps and poses, and its first and last frames
(8×8 block means of the grey levels).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

REFERENCE = Path(__file__).with_name("simulator_reference.json")

# name -> simulate() arguments besides the seed's split and index
CASES: dict[str, dict] = {
    "euroc-like test-0": {"preset": "euroc-like", "split": ("test", 0), "duration_s": 60.0},
    "euroc-like val-1 distortion, 160x120, pixel noise, no IMU noise": {
        "preset": "euroc-like", "split": ("val", 1), "distortion": True,
        "resolution": (160, 120), "image_noise_std": 2.0, "imu_noise": False},
    "kitti-like test-0": {"preset": "kitti-like", "split": ("test", 0), "duration_s": 60.0},
    "kitti-like train-3 distortion": {"preset": "kitti-like", "split": ("train", 3),
                                      "distortion": True},
    "kitti-like test-1 traffic": {"preset": "kitti-like", "split": ("test", 1),
                                  "duration_s": 40.0, "traffic": True},
}
DURATION_S = 2.0  # unless the case says
SAMPLES = 50  # IMU and ground-truth rows kept per case, evenly spaced
POSES = 20  # camera poses kept per case


def _blocks(img: np.ndarray, n: int = 8) -> list[float]:
    h, w = img.shape
    out = []
    for i in range(n):
        for j in range(n):
            out.append(float(img[i * h // n:(i + 1) * h // n, j * w // n:(j + 1) * w // n]
                             .astype(np.float64).mean()))
    return out


def case_output(spec: dict) -> dict:
    """What the reference records of one case."""
    from vio_bench.datasets.synthetic.presets import split_seed
    from vio_bench.datasets.synthetic.simulator import exposure_poses, simulate

    spec = dict(spec)
    seed = split_seed(*spec.pop("split"))
    seq = simulate(spec.pop("preset"), seed, spec.pop("duration_s", DURATION_S), **spec)
    gt = seq.groundtruth
    T = exposure_poses(seq)
    last = len(seq.camera) - 1
    rows = np.linspace(0, len(seq.imu.t_ns) - 1, SAMPLES).round().astype(int)
    poses = np.linspace(0, last, POSES).round().astype(int)
    return {
        "n_imu": len(seq.imu.t_ns),
        "imu_t_ns": seq.imu.t_ns[rows].tolist(),
        "gyro": seq.imu.gyro[rows].tolist(),
        "accel": seq.imu.accel[rows].tolist(),
        "gt_p": gt.trajectory.p[rows].tolist(),
        "gt_q_xyzw": gt.trajectory.q_xyzw[rows].tolist(),
        "gt_v": gt.v_W[rows].tolist(),
        "gt_bg": gt.gyro_bias[rows].tolist(),
        "gt_ba": gt.accel_bias[rows].tolist(),
        "n_frames": len(seq.camera),
        "cam_t_ns": seq.camera.t_ns[poses].tolist(),
        "cam_T_W_C": T[poses, :3, :].reshape(-1, 12).tolist(),
        "frame_0": _blocks(seq.camera.frame(0)),
        "frame_last": _blocks(seq.camera.frame(last)),
    }


def current() -> dict:
    """Every case's output from the simulator as it is now."""
    from vio_bench.datasets.synthetic.data_version import DATA_VERSION

    return {"data_version": DATA_VERSION,
            "cases": {name: case_output(spec) for name, spec in CASES.items()}}


def _format(doc: dict) -> str:
    """JSON with one line per recorded array."""
    cases = ",\n".join(
        f" {json.dumps(name)}: {{\n" + ",\n".join(
            f"  {json.dumps(k)}: {json.dumps(v, separators=(',', ':'))}" for k, v in out.items())
        + "\n }" for name, out in doc["cases"].items())
    return f'{{"data_version": {json.dumps(doc["data_version"])}, "cases": {{\n{cases}\n}}}}\n'


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write", action="store_true", help=f"write {REFERENCE.name}")
    args = ap.parse_args(argv)
    os.environ.setdefault("VIO_BENCH_CACHE_DIR", tempfile.mkdtemp(prefix="vio-bench-ref-"))
    doc = current()
    text = _format(doc)
    if args.write:
        REFERENCE.write_text(text, encoding="utf-8")
        print(f"wrote {REFERENCE} (data version {doc['data_version']})")
    else:
        sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
