"""The learned estimators ``vinet``, ``vinet-aug`` and ``vnet`` (plugins).

Each loads a checkpoint (default ``vio_bench/learned/checkpoints/<name>.pt`` with its model
card ``<name>.json``; ``--param checkpoint=PATH`` selects another), starts from the initial
state of the shared policy (:mod:`vio_bench.estimator.initial`) and consumes the
sequence through the time-ordered event stream: at every frame after the start frame it runs
one step of the network on the pair (previous frame, this frame) with every IMU sample since
the previous frame, carrying the recurrent state, so it is causal by construction. By
default the initial state's IMU biases are taken off every sample first (``imu_bias``), as
the classical estimators start from them. The shipped ``vinet`` was trained on samples with
those biases removed, ``vinet-aug`` and ``vnet`` on raw samples (their recipes are in
``vio_bench/learned/recipes/``).

Convention: the network predicts the IMU body frame's motion ``T_I0_I(k)`` relative to the
start frame (the ground truth is ``T_W_I``), so the estimate is ``T_W_I(k) = T_W_I0 @
T_I0_I(k)`` with ``T_W_I0`` from the initial state; it reports one ``T_W_I`` per frame at the
frame time in the IMU clock. ``vinet-aug`` is ``vinet`` trained with calibration augmentation
(and, shipped, with the learned gyro alignment).
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from vio_bench.core.errors import ConfigError, EstimatorFailure
from vio_bench.core.events import FrameEvent, ImuEvent, event_stream
from vio_bench.core.types import Estimate, Sequence
from vio_bench.estimator.initial import DEFAULT_INIT, check_init_mode, initialise
from vio_bench.estimator.output import PoseCollector, check_divergence
from vio_bench.estimator.param_docs import INIT_DOC, MAX_POSITION_DOC
from vio_bench.estimator.params import merge_params
from vio_bench.learned.data import bias_vector, check_imu_bias_mode

log = logging.getLogger(__name__)

CHECKPOINT_DIR = Path(__file__).resolve().parent / "checkpoints"


class StepRunner:
    """One network step per frame pair, with the recurrent state carried.

    Args:
        model: a :class:`~vio_bench.learned.model.VINet` (eval mode).
        velocity, gravity: ``(3,)`` velocity (m/s) and gravity (m/s^2) in the body frame at the
            start, from the initial state: needed by a model with ``imu_translation``.
        camera: ``(2, 3, 3)`` the nominal camera at the model input size
            (:func:`~vio_bench.learned.data.model_camera`): needed by a model with
            ``far_gap``.
    """

    def __init__(self, model, velocity: np.ndarray | None = None,
                 gravity: np.ndarray | None = None, camera: np.ndarray | None = None) -> None:
        import torch

        self.model = model
        self.hw = model.cfg.input_hw
        self.state = None
        self.camera = None
        if model.cfg.far_gap:
            if camera is None:
                raise ValueError("far_gap: StepRunner needs the camera")
            self.camera = torch.from_numpy(np.asarray(camera, np.float64))[None]
        if model.cfg.imu_translation:
            if velocity is None or gravity is None:
                raise ValueError("imu_translation: StepRunner needs the start velocity and "
                                 "gravity")
            self.state = model.initial_state(
                1, None, torch.tensor(np.asarray(velocity, np.float64)[None]),
                torch.tensor(np.asarray(gravity, np.float64)[None]))
        self.n_imu = 0
        self.align: np.ndarray | None = None  # the learned gyro alignment at the last pair

    def step(self, img_prev: np.ndarray, img: np.ndarray, t_prev_ns: int, t_ns: int,
             imu_t_ns: np.ndarray, imu: np.ndarray, before: tuple[int, np.ndarray] | None
             ) -> np.ndarray:
        """Advance by the pair ending at ``t_ns``.

        Args:
            img_prev, img: ``(H, W) uint8`` frames at the model input size.
            t_prev_ns, t_ns: their times (IMU clock).
            imu_t_ns: ``(n,)`` stamps of the samples with ``t_prev < t <= t``.
            imu: ``(n, 6)`` those samples ``(gyro, accel)``.
            before: ``(t_ns, (6,) sample)`` of the last sample at or before ``t_prev_ns``.

        Returns:
            ``(4, 4)`` composed ``T_I0_I`` after the pair.
        """
        import torch

        from vio_bench.learned.data import integrate_pairs

        n = int(imu_t_ns.shape[0])
        self.n_imu += n
        x = np.zeros((1, 1, max(n, 1), 6), np.float32)
        x[0, 0, :n] = imu
        if before is not None:
            t_all = np.concatenate([[before[0]], imu_t_ns]).astype(np.int64)
            s_all = np.concatenate([before[1][None], imu])
        else:
            t_all, s_all = np.asarray(imu_t_ns, np.int64), imu
        s_all = s_all.reshape(-1, 6)
        accel = s_all[:, 3:] if self.model.cfg.imu_translation else None
        rv, delta = integrate_pairs(t_all, s_all[:, :3], np.array([t_prev_ns, t_ns], np.int64),
                                    accel)
        rv = rv[1]
        if delta is not None:
            delta = torch.from_numpy(delta[1:])[None]
        images = torch.from_numpy(np.stack([img_prev, img]))[None]
        with torch.no_grad():
            out, self.state = self.model(
                images, torch.from_numpy(x), torch.tensor([[n]]),
                torch.from_numpy(rv.astype(np.float32))[None, None], state=self.state,
                imu_delta=delta, camera=self.camera,
            )
        if out.align is not None:
            self.align = out.align[0, -1].cpu().numpy().astype(np.float64)
        return out.poses[0, -1].cpu().numpy()


class LearnedEstimator:
    """Base of the VINet-family plugins (subclasses set ``name``, ``arch``, ``train_args``)."""

    name = "learned"
    version = "1.1.0"  # 1.1.0: the initial state's IMU biases come off the samples (imu_bias)
    arch = "vinet"
    train_args = ""
    dataset = "synthetic:euroc-like"  # what the shipped model was trained on

    def default_params(self) -> dict[str, Any]:
        """Parameters and their defaults (:meth:`describe_params` says what each means)."""
        return {"checkpoint": "", "init": DEFAULT_INIT, "imu_bias": "imu", "threads": 1,
                "max_position_m": 1.0e6}

    def describe_params(self) -> dict[str, str]:
        """``key -> meaning [unit]`` for every key of :meth:`default_params`."""
        return {
            "checkpoint": f"weights file (.pt, its .json model card beside it); '' means the "
                          f"shipped vio_bench/learned/checkpoints/{self.name}.pt",
            "init": INIT_DOC,
            "imu_bias": self._imu_bias_doc(),
            "threads": "torch CPU threads (jobs run in parallel processes)",
            "max_position_m": MAX_POSITION_DOC,
        }

    def _imu_bias_doc(self) -> str:
        return ("what comes off every IMU sample before the network and its gyro prior see "
                "it: 'imu' (the initial state's gyro [rad/s] and accelerometer [m/s^2] "
                "biases, as the classical estimators start from them), 'gyro' (its gyro bias "
                "only) or 'none' (the raw samples); with init=groundtruth-pose-only the "
                "biases are zero")

    def train_command(self, out_dir: Path) -> str:
        return (f"vio-bench train {self.arch} --preset small --dataset {self.dataset} "
                f"{self.train_args}--out {out_dir} --name {self.name}")

    def checkpoint_path(self, params: Mapping[str, Any]) -> Path:
        """The weights file selected by ``params`` (checked to exist with its card)."""
        from vio_bench.learned.checkpoint import card_path

        given = str(params.get("checkpoint") or "")
        path = Path(given) if given else CHECKPOINT_DIR / f"{self.name}.pt"
        missing = [p for p in (path, card_path(path)) if not p.is_file()]
        if missing:
            what = " and ".join(str(p) for p in missing)
            msg = (f"{self.name}: checkpoint file missing: {what}; remake the shipped one "
                   f"with: vio-bench train --recipe {self.name} --out DIR (its stages: "
                   f"vio_bench/learned/checkpoints/README.md), or train a short one with: "
                   f"{self.train_command(path.parent)}")
            if given:
                raise ConfigError(msg)
            raise EstimatorFailure(msg)
        return path

    def check_params(self, params: Mapping[str, Any]) -> dict[str, Any]:
        """The defaults merged with ``params``, checked. Files are not looked at: the jobs may
        run where the paths mean something else (a remote cluster); :meth:`run` says when the
        checkpoint is missing.

        Raises:
            ConfigError: an unknown key or an invalid value.
        """
        p = merge_params(self.default_params(), params, self.name)
        if p["threads"] < 1:
            raise ConfigError(f"{self.name}: parameter 'threads' must be >= 1")
        check_init_mode(p["init"])
        check_imu_bias_mode(p["imu_bias"], self.name)
        return p

    def fingerprint(self, params: Mapping[str, Any]) -> str:
        """``version`` plus the first 16 hex digits of the selected weights' sha256: the
        results store reruns a job whose row was made with other weights.

        Raises:
            EstimatorFailure, ConfigError: as :meth:`checkpoint_path`.
        """
        from vio_bench.learned.checkpoint import file_sha256

        path = self.checkpoint_path(merge_params(self.default_params(), params, self.name))
        return f"{self.version}+weights.{file_sha256(path)[:16]}"

    def load(self, params: Mapping[str, Any]):
        """``(model, card, path)`` of the selected checkpoint, checked against ``arch``."""
        from vio_bench.learned.checkpoint import load_checkpoint

        path = self.checkpoint_path(params)
        model, card = load_checkpoint(path)
        if model.cfg.kind != self.arch:
            raise ConfigError(
                f"{self.name}: checkpoint {path} holds a '{model.cfg.kind}' model, "
                f"expected '{self.arch}'"
            )
        return model, card, path

    def run(self, seq: Sequence, params: Mapping[str, Any]) -> Estimate:
        """Estimate ``T_W_I`` at every frame from the start frame on.

        Raises:
            EstimatorFailure: no checkpoint, no ground truth to start from, divergence.
            ConfigError: invalid parameters or a checkpoint of the wrong kind.
        """
        import time

        import torch

        from vio_bench.learned.data import model_camera, resize_frame

        p = self.check_params(params)
        torch.set_num_threads(int(p["threads"]))
        model, card, path = self.load(p)
        init = initialise(seq, p["init"])
        T0 = np.asarray(init.state.T_W_I, dtype=np.float64)
        bias = bias_vector(init.state.gyro_bias, init.state.accel_bias, p["imu_bias"])
        R0 = T0[:3, :3]
        hw = model.cfg.input_hw
        runner = StepRunner(model, R0.T @ np.asarray(init.state.v_W, np.float64),
                            R0.T @ np.asarray(seq.calib.gravity_W, np.float64),
                            model_camera(seq, hw))
        out = PoseCollector()
        trained_rate = card.get("data", {}).get("camera_rate_hz")
        if trained_rate and abs(seq.calib.camera_rate_hz / trained_rate - 1.0) > 0.2:
            log.warning("%s: camera rate %.1f Hz, the model was trained at %.1f Hz",
                        self.name, seq.calib.camera_rate_hz, trained_rate)
        t_buf: list[int] = []
        s_buf: list[np.ndarray] = []
        before: tuple[int, np.ndarray] | None = None
        last_sample: tuple[int, np.ndarray] | None = None
        prev: tuple[int, np.ndarray] | None = None
        t_net = 0.0
        for ev in event_stream(seq):
            if isinstance(ev, ImuEvent):
                sample = np.concatenate([ev.gyro, ev.accel]).astype(np.float64) - bias
                t_buf.append(ev.t_ns)
                s_buf.append(sample)
                last_sample = (ev.t_ns, sample)
                continue
            if not isinstance(ev, FrameEvent) or ev.index < init.frame_index:
                t_buf, s_buf, before = [], [], last_sample
                continue
            img = resize_frame(ev.image(), hw)
            if prev is None:
                out.add(ev.t_ns, T0[:3, :3], T0[:3, 3])
            else:
                tic = time.perf_counter()
                imu = np.array(s_buf, np.float64).reshape(-1, 6)
                pose = runner.step(prev[1], img, prev[0], ev.t_ns, np.array(t_buf, np.int64),
                                   imu, before)
                t_net += time.perf_counter() - tic
                T = T0 @ pose
                check_divergence(ev.t_ns, T[:3, 3], {"R_W_I": T[:3, :3]}, T0[:3, 3],
                                 p["max_position_m"])
                out.add(ev.t_ns, T[:3, :3], T[:3, 3])
            prev = (ev.t_ns, img)
            t_buf, s_buf, before = [], [], last_sample
        extras = {
            "initial_state": init.as_extras(),
            "checkpoint": _recorded_path(path),
            "checkpoint_name": card.get("name"),
            "weights_sha256": card.get("weights_sha256"),
            "model_kind": model.cfg.kind,
            "input_hw": list(hw),
            "predicts": "T_I0_I (IMU body frame, relative to the start frame)",
            "n_imu_samples": int(runner.n_imu),
        }
        if model.cfg.use_imu:  # a vision-only model never sees the samples
            extras["imu_bias_removed"] = [float(v) for v in bias]
        if runner.align is not None:  # the model's estimate of log(R_I_S) at the last frame
            extras["gyro_align_rotvec_rad"] = [float(v) for v in runner.align]
            extras["gyro_align_deg"] = float(np.degrees(np.linalg.norm(runner.align)))
        return out.estimate(extras, {"network": t_net})


def _recorded_path(path: Path) -> str:
    """The checkpoint as a result row records it: a shipped one relative to the package
    (``vio_bench/learned/checkpoints/vinet.pt``), so rows do not depend on where the project
    is installed; any other as given."""
    try:
        rel = path.resolve().relative_to(CHECKPOINT_DIR.resolve())
    except ValueError:
        return str(path)
    return str(Path("vio_bench", "learned", "checkpoints", rel).as_posix())


class VINetEstimator(LearnedEstimator):
    """``vinet``: VINet trained without calibration augmentation."""

    name = "vinet"
    arch = "vinet"


class VINetAugEstimator(LearnedEstimator):
    """``vinet-aug``: VINet trained with calibration augmentation (e.g. ``rot=0:20deg,dt=0:50ms``;
    the checkpoint's card records the spec it was trained with). The shipped model has the
    learned gyro alignment (``gyro_align = "gravity"``); its final estimate is reported in the
    extras (``gyro_align_rotvec_rad``, ``gyro_align_deg``)."""

    name = "vinet-aug"
    arch = "vinet"
    train_args = "--augment rot=0:20deg,dt=0:50ms --model gyro_align=gravity "


class VNetEstimator(LearnedEstimator):
    """``vnet``: the vision-only ablation (the paper's Method A)."""

    name = "vnet"
    arch = "vnet"
    version = "1.0.0"  # without the IMU branch, imu_bias changes nothing

    def _imu_bias_doc(self) -> str:
        return "no effect: vnet reads no IMU samples (kept so that one --param sets every model)"


class VINetKittiEstimator(VINetEstimator):
    """``vinet-kitti``: VINet for streets, the shipped ``vinet`` fine-tuned on ``kitti-like``
    (the paper's Method B on KITTI)."""

    name = "vinet-kitti"
    dataset = "synthetic:kitti-like"
    run_by_default = False  # a street model: the main job's rooms are not its data


class VNetKittiEstimator(VNetEstimator):
    """``vnet-kitti``: the vision-only ablation for streets, the shipped ``vnet`` fine-tuned on
    ``kitti-like`` (the paper's Method A on KITTI)."""

    name = "vnet-kitti"
    dataset = "synthetic:kitti-like"
    run_by_default = False
