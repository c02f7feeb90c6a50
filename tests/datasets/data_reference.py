"""The output of the data sources that make sequences, as recorded for their data versions.

``test_data_versions.py`` compares the simulator (``synthetic``) and the semi-real datasets
(``semireal``, ``semireal-kitti``; they need the real data beside the repository) with the
file this writes (``data_reference.json`` beside it). A stored result records these versions
as its data fingerprint, so a result stays current exactly while its data does. After a
change that alters a source's output on purpose, give its ``DATA_VERSION`` a new value
(``vio_bench/datasets/synthetic/data_version.py``, ``semireal.py``, ``semireal_kitti.py``),
then record::

    python tests/datasets/data_reference.py --write

Each case is a sequence: its IMU and ground truth (50 rows spread over it), 20 of its camera
stamps (and, simulated, poses), and its first and last frames (8×8 block means of the grey
levels). A source whose real data is absent keeps what was recorded.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

REFERENCE = Path(__file__).with_name("data_reference.json")
REPO = Path(__file__).resolve().parents[2]
SAMPLES = 50  # IMU and ground-truth rows kept per case, evenly spaced
POSES = 20  # camera stamps and poses kept per case


def shared_data() -> Path:
    env = os.environ.get("VIO_BENCH_SHARED_DATA")
    return Path(env) if env else REPO.parent / "shared" / "data"


def _sim(preset: str, split: tuple[str, int], duration_s: float = 2.0, **options):
    def make():
        from vio_bench.datasets.synthetic.presets import split_seed
        from vio_bench.datasets.synthetic.simulator import simulate

        return simulate(preset, split_seed(*split), duration_s, **options)
    return make


def _spec(spec: str, needs: str):
    def make():
        from vio_bench.datasets.resolve import load_sequence

        return load_sequence(spec.replace("DATA", str(shared_data())))
    make.needs = needs  # type: ignore[attr-defined]
    return make


# source -> case name -> a function that makes the sequence
CASES = {
    "synthetic": {
        "euroc-like test-0": _sim("euroc-like", ("test", 0), 60.0),
        "euroc-like val-1 distortion, 160x120, pixel noise, no IMU noise": _sim(
            "euroc-like", ("val", 1), distortion=True, resolution=(160, 120),
            image_noise_std=2.0, imu_noise=False),
        "kitti-like test-0": _sim("kitti-like", ("test", 0), 60.0),
        "kitti-like train-3 distortion": _sim("kitti-like", ("train", 3), distortion=True),
        "kitti-like test-1 traffic": _sim("kitti-like", ("test", 1), 40.0, traffic=True),
        "euroc-like train-5 appearance, mems IMU": _sim("euroc-like", ("train", 5),
                                                       appearance=True, imu="mems"),
        "euroc-like val-2 lens": _sim("euroc-like", ("val", 2), lens=True),
        "euroc-like val-3 texture": _sim("euroc-like", ("val", 3), texture=True),
    },
    "semireal": {
        "V1_01_easy scale 0.25": _spec("semireal:DATA/euroc/V1_01_easy?scale=0.25/V1_01_easy",
                                       "euroc/V1_01_easy"),
    },
    "semireal-kitti": {
        "00-s3 scale 0.5": _spec("semireal-kitti:DATA/kitti/odometry_00?segment=60&scale=0.5"
                                 "/00-s3", "kitti/odometry_00"),
    },
}


def version(source: str) -> str:
    """The data version ``source`` has now."""
    if source == "synthetic":
        from vio_bench.datasets.synthetic.data_version import DATA_VERSION
    elif source == "semireal":
        from vio_bench.datasets.semireal import DATA_VERSION
    else:
        from vio_bench.datasets.semireal_kitti import DATA_VERSION
    return DATA_VERSION


def available(source: str) -> bool:
    """Whether the data ``source``'s cases need is here."""
    return all((shared_data() / make.needs).exists() for make in CASES[source].values()
               if hasattr(make, "needs"))


def _blocks(img: np.ndarray, n: int = 8) -> list[float]:
    h, w = img.shape
    return [float(img[i * h // n:(i + 1) * h // n, j * w // n:(j + 1) * w // n]
                  .astype(np.float64).mean()) for i in range(n) for j in range(n)]


def case_output(source: str, name: str) -> dict:
    """What the reference records of one case."""
    seq = CASES[source][name]()
    gt = seq.groundtruth
    rows = np.linspace(0, len(seq.imu.t_ns) - 1, SAMPLES).round().astype(int)
    g = np.linspace(0, len(gt.trajectory.t_ns) - 1, SAMPLES).round().astype(int)
    last = len(seq.camera) - 1
    frames = np.linspace(0, last, POSES).round().astype(int)
    out = {
        "n_imu": len(seq.imu.t_ns),
        "imu_t_ns": seq.imu.t_ns[rows].tolist(),
        "gyro": seq.imu.gyro[rows].tolist(),
        "accel": seq.imu.accel[rows].tolist(),
        "n_gt": len(gt.trajectory.t_ns),
        "gt_t_ns": gt.trajectory.t_ns[g].tolist(),
        "gt_p": gt.trajectory.p[g].tolist(),
        "gt_q_xyzw": gt.trajectory.q_xyzw[g].tolist(),
        "n_frames": len(seq.camera),
        "cam_t_ns": seq.camera.t_ns[frames].tolist(),
        "frame_0": _blocks(seq.camera.frame(0)),
        "frame_last": _blocks(seq.camera.frame(last)),
    }
    for key, value in (("gt_v", gt.v_W), ("gt_bg", gt.gyro_bias), ("gt_ba", gt.accel_bias)):
        if value is not None:
            out[key] = value[g].tolist()
    if source == "synthetic":
        from vio_bench.datasets.synthetic.simulator import exposure_poses

        out["cam_T_W_C"] = exposure_poses(seq)[frames, :3, :].reshape(-1, 12).tolist()
    return out


def current(source: str) -> dict:
    """``source``'s version and every case's output as the code makes them now."""
    return {"data_version": version(source),
            "cases": {name: case_output(source, name) for name in CASES[source]}}


def _format(doc: dict) -> str:
    """JSON with one line per recorded array."""
    def source(name: str, part: dict) -> str:
        cases = ",\n".join(
            f"  {json.dumps(case)}: {{\n" + ",\n".join(
                f"   {json.dumps(k)}: {json.dumps(v, separators=(',', ':'))}"
                for k, v in out.items()) + "\n  }" for case, out in part["cases"].items())
        return (f' {json.dumps(name)}: {{"data_version": {json.dumps(part["data_version"])}, '
                f'"cases": {{\n{cases}\n }}}}')
    return "{\n" + ",\n".join(source(k, v) for k, v in doc.items()) + "\n}\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write", action="store_true", help=f"write {REFERENCE.name}")
    args = ap.parse_args(argv)
    os.environ.setdefault("VIO_BENCH_CACHE_DIR", tempfile.mkdtemp(prefix="vio-bench-ref-"))
    old = json.loads(REFERENCE.read_text(encoding="utf-8")) if REFERENCE.is_file() else {}
    doc = {}
    for source in CASES:
        if available(source):
            doc[source] = current(source)
        elif source in old:
            print(f"{source}: its data is absent ({shared_data()}); kept as recorded")
            doc[source] = old[source]
    text = _format(doc)
    if args.write:
        REFERENCE.write_text(text, encoding="utf-8")
        print(f"wrote {REFERENCE}: " + ", ".join(f"{k} {v['data_version']}"
                                                  for k, v in doc.items()))
    else:
        sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
