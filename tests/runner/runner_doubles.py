"""Test doubles for the runner: a tiny in-code dataset and deliberately simple estimators.

These are not the project's real plugins: they exist so the runner tests exercise the harness
(processes, time-outs, failures, the store) without depending on the simulator or the real
estimators. They are module-level classes so a job's child process can import them (the
registries holding them are pickled by reference).

Every estimator writes one marker file per invocation into ``params["marker_dir"]`` (when
set), so tests can count how often each job really ran.
"""

from __future__ import annotations

import os
import signal
import sys
import time
import uuid
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from vio_bench.core import so3
from vio_bench.core.errors import EstimatorFailure
from vio_bench.core.trajectory import Trajectory
from vio_bench.core.types import (
    GRAVITY_W,
    Calibration,
    CameraStream,
    Estimate,
    GroundTruth,
    ImuSeries,
    PinholeCamera,
    Sequence,
)
from vio_bench.registry import DatasetRegistry, EstimatorRegistry

SEQUENCES = ("walk-0", "walk-1")
IMU_STEP_NS = 5_000_000
FRAME_STEP = 20  # one frame every 20 IMU samples: 10 Hz


def frame_image(k: int) -> np.ndarray:
    """Image of frame ``k``: blank but for its index written into the first two pixels."""
    img = np.zeros((24, 32), dtype=np.uint8)
    img[0, 0], img[0, 1] = k % 256, k // 256
    return img


def tiny_sequence(name: str, duration_s: float = 4.0) -> Sequence:
    """A circle walked at constant speed with exact IMU data; 200 Hz IMU, 10 Hz camera.

    Convention: ground truth is ``T_W_I``; the yaw follows the direction of travel.
    """
    radius = 1.0 + 0.5 * SEQUENCES.index(name) if name in SEQUENCES else 1.0
    w = 0.6
    t_ns = np.arange(0, int(duration_s * 1e9) + 1, IMU_STEP_NS, dtype=np.int64)
    t = t_ns / 1e9
    p = np.stack([radius * np.cos(w * t), radius * np.sin(w * t), np.ones_like(t)], axis=1)
    v = np.stack([-radius * w * np.sin(w * t), radius * w * np.cos(w * t), 0 * t], axis=1)
    a = np.stack([-radius * w**2 * np.cos(w * t), -radius * w**2 * np.sin(w * t), 0 * t], axis=1)
    yaw = w * t + np.pi / 2
    q = so3.rotvec_to_quat(np.stack([0 * t, 0 * t, yaw], axis=1))
    R = so3.quat_to_matrix(q)
    accel = np.einsum("nji,nj->ni", R, a - GRAVITY_W)
    gyro = np.tile([0.0, 0.0, w], (len(t), 1))
    cam_t = t_ns[::FRAME_STEP]
    camera = PinholeCamera(32, 24, 20.0, 20.0, 15.5, 11.5)
    return Sequence(
        id=f"tiny/{name}",
        imu=ImuSeries(t_ns, gyro, accel),
        camera=CameraStream(cam_t, frame_image, 32, 24),
        calib=Calibration(np.eye(4), camera),
        groundtruth=GroundTruth(Trajectory(t_ns, p, q), v_W=v),
        meta={"dataset": "tiny"},
    )


class TinyDataset:
    """Two short circle sequences; ``tiny:SECONDS`` sets their duration."""

    name = "tiny"

    def __init__(self, arg: str | None = None) -> None:
        self.duration_s = float(arg) if arg else 4.0

    def sequence_names(self) -> list[str]:
        return list(SEQUENCES)

    def load(self, name: str) -> Sequence:
        if name not in SEQUENCES:
            raise KeyError(f"no sequence '{name}' in tiny")
        return tiny_sequence(name, self.duration_s)


def open_tiny(arg: str | None) -> TinyDataset:
    return TinyDataset(arg)


class VersionedTiny(TinyDataset):
    """The tiny sequences, with a data fingerprint read from the file ``arg`` names (as the
    simulator's code version is part of a synthetic sequence's)."""

    name = "versioned-tiny"

    def __init__(self, arg: str | None = None) -> None:
        super().__init__(None)
        self.version_file = Path(arg or "")

    def fingerprint(self, name: str) -> str:
        return self.version_file.read_text().strip()


def open_versioned_tiny(arg: str | None) -> VersionedTiny:
    return VersionedTiny(arg)


class FragileTiny(TinyDataset):
    """The tiny sequences, unreadable while the file ``arg`` names says ``corrupt`` (as a
    dataset folder with a broken file the user then repairs)."""

    name = "fragile-tiny"

    def __init__(self, arg: str | None = None) -> None:
        super().__init__(None)
        self.state_file = Path(arg or "")

    def load(self, name: str) -> Sequence:
        if self.state_file.read_text().strip() == "corrupt":
            from vio_bench.core.errors import DataFormatError

            raise DataFormatError(self.state_file, "expected a number", line=3, field="gyro_x")
        return super().load(name)


def open_fragile_tiny(arg: str | None) -> FragileTiny:
    return FragileTiny(arg)


def _frame_poses(seq: Sequence) -> Trajectory:
    gt = seq.groundtruth.trajectory
    t = seq.camera_t_imu_ns()
    return gt.interpolate(t[gt.covers(t)])


def _mark(name: str, seq: Sequence, params: dict[str, Any]) -> None:
    folder = params.get("marker_dir") or ""
    if folder:
        text = f"{name}|{seq.id}|seed={params.get('seed')}|noise={params.get('noise_m')}\n"
        Path(folder, f"{name}-{uuid.uuid4().hex}.mark").write_text(text)


class NoisyTruth:
    """Ground truth at the frame stamps plus seeded Gaussian position noise (``noise_m``)."""

    name = "noisy-truth"
    version = "1.0"

    def default_params(self) -> dict[str, Any]:
        return {"marker_dir": "", "noise_m": 0.02, "sleep_s": 0.0, "seed": 0}

    def run(self, seq: Sequence, params: dict[str, Any]) -> Estimate:
        _mark(self.name, seq, params)
        if params["sleep_s"]:
            time.sleep(params["sleep_s"])
        poses = _frame_poses(seq)
        rng = np.random.default_rng([params["seed"], zlib.crc32(seq.id.encode())])
        p = poses.p + rng.normal(0.0, params["noise_m"], poses.p.shape)
        return Estimate(Trajectory(poses.t_ns, p, poses.q_xyzw), extras={"answer": 42})


class Covariant(NoisyTruth):
    """As :class:`NoisyTruth`, with the pose covariance its noise has (position sigma
    ``noise_m``, rotation sigma 0.01 rad) on every pose. Not in :data:`ALL`."""

    name = "covariant"

    def run(self, seq: Sequence, params: dict[str, Any]) -> Estimate:
        est = super().run(seq, params)
        cov = np.diag([1e-4] * 3 + [params["noise_m"] ** 2] * 3)
        return Estimate(est.trajectory, extras=est.extras,
                        pose_covariance=np.tile(cov, (len(est.trajectory), 1, 1)))


class Slow(NoisyTruth):
    """As :class:`NoisyTruth`, but sleeps first (for jobs that are in flight when killed)."""

    name = "slow"

    def default_params(self) -> dict[str, Any]:
        return {**super().default_params(), "sleep_s": 0.4}


class Unseeded:
    """Returns the ground truth; declares no ``seed`` parameter."""

    name = "unseeded"
    version = "0.1"
    reads_images = False

    def default_params(self) -> dict[str, Any]:
        return {"marker_dir": ""}

    def run(self, seq: Sequence, params: dict[str, Any]) -> Estimate:
        _mark(self.name, seq, params)
        if "seed" in params:
            raise AssertionError("an estimator without a seed parameter got one")
        return Estimate(_frame_poses(seq))


class FrameReader(Unseeded):
    """Reads each image (which tells when it was really taken) and reports the true pose
    of that moment at the frame's stamp: like a vision-only method, it sees time offsets."""

    name = "frame-reader"
    reads_images = True

    def run(self, seq: Sequence, params: dict[str, Any]) -> Estimate:
        _mark(self.name, seq, params)
        gt = seq.groundtruth.trajectory
        stamps = seq.camera_t_imu_ns()
        keep = gt.covers(stamps)
        taken = np.array([int(img[0, 0]) + 256 * int(img[0, 1])
                          for img in (seq.camera.frame(k) for k in np.flatnonzero(keep))])
        poses = gt.interpolate(taken * FRAME_STEP * IMU_STEP_NS)
        return Estimate(Trajectory(stamps[keep], poses.p, poses.q_xyzw))


class PixelSum(Unseeded):
    """Returns the ground truth and a checksum of every pixel it read (extras)."""

    name = "pixel-sum"
    reads_images = True

    def run(self, seq: Sequence, params: dict[str, Any]) -> Estimate:
        total = sum(int(seq.camera.frame(k).sum(dtype=np.int64)) for k in range(len(seq.camera)))
        est = super().run(seq, params)
        return Estimate(est.trajectory, extras={"pixel_sum": total, "n_frames": len(seq.camera)})


class Raiser(Unseeded):
    name = "raiser"

    def run(self, seq: Sequence, params: dict[str, Any]) -> Estimate:
        _mark(self.name, seq, params)
        raise EstimatorFailure("lost tracking at frame 3")


class Buggy(Unseeded):
    name = "buggy"

    def run(self, seq: Sequence, params: dict[str, Any]) -> Estimate:
        _mark(self.name, seq, params)
        return {"not": "an estimate"}["missing"]  # KeyError


class Hang(Unseeded):
    name = "hang"

    def run(self, seq: Sequence, params: dict[str, Any]) -> Estimate:
        _mark(self.name, seq, params)
        time.sleep(3600)
        raise AssertionError("unreachable")


class NanPoses(Unseeded):
    name = "nan-poses"

    def run(self, seq: Sequence, params: dict[str, Any]) -> Estimate:
        _mark(self.name, seq, params)
        poses = _frame_poses(seq)
        p = poses.p.copy()
        p[5:] = np.nan
        return Estimate(Trajectory(poses.t_ns, p, poses.q_xyzw))


class Diverge(Unseeded):
    """Drifts away quadratically: hundreds of metres after a few seconds."""

    name = "diverge"

    def run(self, seq: Sequence, params: dict[str, Any]) -> Estimate:
        _mark(self.name, seq, params)
        poses = _frame_poses(seq)
        t = (poses.t_ns - poses.t_ns[0]) / 1e9
        p = poses.p + np.stack([50.0 * t**2, 0 * t, 30.0 * t**2], axis=1)
        return Estimate(Trajectory(poses.t_ns, p, poses.q_xyzw))


class FloorDrift(Diverge):
    """The same drift from an estimator that declares itself a floor row."""

    name = "floor-drift"
    divergence_check = False


class Segfault(Unseeded):
    name = "segfault"

    def run(self, seq: Sequence, params: dict[str, Any]) -> Estimate:
        _mark(self.name, seq, params)
        os.kill(os.getpid(), signal.SIGSEGV)
        time.sleep(10)
        raise AssertionError("unreachable")


class OomKilled(Unseeded):
    """Dies by SIGKILL, as a process the kernel's OOM killer picked."""

    name = "oom-killed"

    def run(self, seq: Sequence, params: dict[str, Any]) -> Estimate:
        _mark(self.name, seq, params)
        os.kill(os.getpid(), signal.SIGKILL)
        time.sleep(10)
        raise AssertionError("unreachable")


class Exits(Unseeded):
    name = "exits"

    def run(self, seq: Sequence, params: dict[str, Any]) -> Estimate:
        _mark(self.name, seq, params)
        print("fatal: native library gave up", file=sys.stderr, flush=True)
        os._exit(3)


class Picky(Unseeded):
    """Refuses a ``mode`` other than ``a`` or ``b`` with a ``ConfigError``, inside ``run`` (as
    an estimator that checks its parameters only when it starts)."""

    name = "picky"

    def default_params(self) -> dict[str, Any]:
        return {"marker_dir": "", "mode": "a"}

    def run(self, seq: Sequence, params: dict[str, Any]) -> Estimate:
        from vio_bench.core.errors import ConfigError

        if params["mode"] not in ("a", "b"):
            raise ConfigError(f"picky: parameter 'mode' must be 'a' or 'b', got {params['mode']!r}")
        return super().run(seq, params)


class Checked(Picky):
    """:class:`Picky` with the optional ``check_params`` hook: a sweep refuses a bad ``mode``
    before any job starts; ``mode=boom`` makes the hook itself fail (a plugin's bug). Records
    every call in ``checked`` (a class attribute)."""

    name = "checked"
    checked: list[dict[str, Any]] = []

    def check_params(self, params: dict[str, Any]) -> dict[str, Any]:
        from vio_bench.core.errors import ConfigError

        Checked.checked.append(dict(params))
        if params["mode"] == "boom":
            raise KeyError("a bug in the hook")
        if params["mode"] not in ("a", "b"):
            raise ConfigError(f"parameter 'mode' must be 'a' or 'b', got {params['mode']!r}")
        return dict(params)


class Weighted(Unseeded):
    """Returns the ground truth, shifted by the number in its ``weights`` file; the file's
    text is part of its fingerprint, as a learned estimator's weights are. The text
    ``broken`` makes it fail."""

    name = "weighted"

    def default_params(self) -> dict[str, Any]:
        return {"marker_dir": "", "weights": ""}

    def fingerprint(self, params: dict[str, Any]) -> str:
        return f"{self.version}+{Path(params['weights']).read_text().strip()}"

    def run(self, seq: Sequence, params: dict[str, Any]) -> Estimate:
        _mark(self.name, seq, params)
        text = Path(params["weights"]).read_text().strip()
        if text == "broken":
            raise EstimatorFailure("weights are broken")
        poses = _frame_poses(seq)
        return Estimate(Trajectory(poses.t_ns, poses.p + float(text), poses.q_xyzw))


class WorkerKiller(NoisyTruth):
    """Kills the process that started its job (a Dask worker) on its first ``kills`` runs of a
    job, as a worker machine that dies would; then returns the noisy truth."""

    name = "worker-killer"

    def default_params(self) -> dict[str, Any]:
        return {**super().default_params(), "kills": 1}

    def run(self, seq: Sequence, params: dict[str, Any]) -> Estimate:
        folder = Path(params["marker_dir"])
        tag = f"{self.name}-{seq.id.replace('/', '_')}-{params['seed']}"
        if len(list(folder.glob(f"{tag}-*.kill"))) < params["kills"]:
            Path(folder, f"{tag}-{uuid.uuid4().hex}.kill").write_text("")
            os.kill(os.getppid(), signal.SIGKILL)
            time.sleep(60)  # the job process exits once it sees its parent gone
            raise AssertionError("unreachable")
        return super().run(seq, params)


class WorkerKillerAlways(WorkerKiller):
    """:class:`WorkerKiller` that kills every worker that runs its job."""

    name = "worker-killer-always"

    def default_params(self) -> dict[str, Any]:
        return {**super().default_params(), "kills": 1000}


class Hog(Unseeded):
    """Takes ``hog_mb`` MiB of memory, 8 MiB at a time (each page touched), then returns the
    ground truth."""

    name = "hog"

    def default_params(self) -> dict[str, Any]:
        return {"marker_dir": "", "hog_mb": 0}

    def run(self, seq: Sequence, params: dict[str, Any]) -> Estimate:
        _mark(self.name, seq, params)
        held = []
        for _ in range(int(params["hog_mb"]) // 8):
            held.append(np.ones(8 * 1024 * 1024, dtype=np.uint8))
            time.sleep(0.005)
        return super().run(seq, params)


class NoMemory(Unseeded):
    """Raises ``MemoryError`` as numpy does when an allocation fails."""

    name = "no-memory"

    def run(self, seq: Sequence, params: dict[str, Any]) -> Estimate:
        _mark(self.name, seq, params)
        raise MemoryError("Unable to allocate 80.0 GiB for an array with shape (10737418240,)")


class FrameVanisher(PixelSum):
    """Deletes the file ``delete`` (one of the sequence's frames) and then reads every frame,
    as a dataset folder cleaned up while a sweep runs."""

    name = "frame-vanisher"

    def default_params(self) -> dict[str, Any]:
        return {"marker_dir": "", "delete": ""}

    def run(self, seq: Sequence, params: dict[str, Any]) -> Estimate:
        if params["delete"]:
            Path(params["delete"]).unlink(missing_ok=True)
        return super().run(seq, params)


class FrameSkipper(Unseeded):
    """Reads every frame, skips those that fail to load, and returns the ground truth: an
    estimator that hides input faults."""

    name = "frame-skipper"
    reads_images = True

    def run(self, seq: Sequence, params: dict[str, Any]) -> Estimate:
        for k in range(len(seq.camera)):
            try:
                seq.camera.frame(k)
            except Exception:  # noqa: BLE001 - the point of this double
                continue
        return super().run(seq, params)


FAULTS = (PixelSum, WorkerKiller, WorkerKillerAlways, Hog, NoMemory, FrameVanisher,
          FrameSkipper)

ALL = (NoisyTruth, Slow, Unseeded, FrameReader, Raiser, Buggy, Hang, NanPoses, Diverge,
       FloorDrift, Segfault, OomKilled, Exits)
BROKEN = ("raiser", "buggy", "hang", "nan-poses", "diverge", "segfault", "oom-killed", "exits")


def estimators(*names: str) -> EstimatorRegistry:
    """A registry of the named doubles (all of them by default)."""
    reg = EstimatorRegistry()
    for cls in ALL:
        if not names or cls.name in names:
            reg.register(cls.name, cls, "tests")
    return reg


def fault_estimators(*names: str) -> EstimatorRegistry:
    """A registry of the named doubles of :data:`ALL` and :data:`FAULTS` and the installed
    ``zero-motion`` and ``imu-only`` floors."""
    from vio_bench.baselines.imu_only import ImuOnly
    from vio_bench.baselines.zero_motion import ZeroMotion

    reg = EstimatorRegistry()
    for cls in (*ALL, *FAULTS, ZeroMotion, ImuOnly):
        if cls.name in names:
            reg.register(cls.name, cls, "tests")
    return reg


def datasets() -> DatasetRegistry:
    reg = DatasetRegistry()
    reg.register("tiny", open_tiny, "tests")
    reg.register("versioned-tiny", open_versioned_tiny, "tests")
    reg.register("fragile-tiny", open_fragile_tiny, "tests")
    return reg


def plugin_env(site: Path, estimators: dict[str, str]) -> dict[str, str]:
    """Environment of a process that sees the doubles as installed plugins: the datasets
    ``tiny`` and ``fragile-tiny`` and ``estimators`` (``{name: "module:Class"}``)."""
    dist = Path(site) / "vio_bench_test_doubles-0.0.dist-info"
    dist.mkdir(parents=True, exist_ok=True)
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: vio-bench-test-doubles\n"
                                   "Version: 0.0\n")
    lines = ["[vio_bench.estimators]", *(f"{k} = {v}" for k, v in estimators.items()),
             "[vio_bench.datasets]", "tiny = runner_doubles:open_tiny",
             "fragile-tiny = runner_doubles:open_fragile_tiny"]
    (dist / "entry_points.txt").write_text("\n".join(lines) + "\n")
    env = os.environ.copy()
    here = str(Path(__file__).resolve().parent)
    env["PYTHONPATH"] = os.pathsep.join(
        [str(site), here] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    return env


def markers(folder: Path) -> list[str]:
    """Contents of every marker file (one line per estimator invocation)."""
    return sorted(p.read_text().strip() for p in Path(folder).glob("*.mark"))
