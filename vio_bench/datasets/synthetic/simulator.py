"""Simulated sequences: smooth trajectory, analytic IMU, ground truth, frames rendered on demand.

Determinism: everything random comes from generators seeded by hashes of the preset, the seed
and a component name (``seeding.rng_for``), never from global state; the same arguments give a
bit-identical sequence, from the cache or not. The trajectory is generated for a horizon of
``60 * ceil(duration / 60)`` seconds and IMU noise and biases are drawn sample by sample, so a
shorter sequence is a prefix of a longer one with the same horizon (e.g. any duration up to
60 s of ``test-0``). Time starts at 0 ns: IMU sample ``k`` at ``k / imu_rate``, frame ``j``
exposed at ``j / camera_rate`` (every exposure coincides with an IMU sample) and stamped
``j / camera_rate + truth.camera_dt_ns``.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
from dataclasses import replace
from typing import Any

import numpy as np

from vio_bench.core import se3, so3
from vio_bench.core.errors import ConfigError
from vio_bench.core.trajectory import Trajectory
from vio_bench.core.types import (
    VEHICLE_FORWARD_KEY,
    CameraStream,
    GroundTruth,
    ImuSeries,
    Sequence,
)
from vio_bench.datasets.synthetic import cache, frame_cache
from vio_bench.datasets.synthetic.frames import RenderedFrames, frames_of, preset_world
from vio_bench.datasets.synthetic.imu import SensorTruth, ideal_imu, imu_errors, measure
from vio_bench.datasets.synthetic.motion import car_trajectory, mav_trajectory, traffic_rate
from vio_bench.datasets.synthetic.presets import Preset, get_preset, split_of_seed
from vio_bench.datasets.synthetic.randomise import (
    Appearance,
    Lens,
    MemsImu,
    Textures,
    check_grade,
)
from vio_bench.datasets.synthetic.seeding import rng_for
from vio_bench.datasets.synthetic.trajectory import SplineTrajectory, WarpedTrajectory

log = logging.getLogger(__name__)

HORIZON_S = 60.0
_NOMINAL = SensorTruth()


def horizon_for(duration_s: float) -> float:
    """Length of the trajectory generated for a sequence of ``duration_s`` seconds."""
    return HORIZON_S * max(1, math.ceil(duration_s / HORIZON_S - 1e-9))


def preset_trajectory(preset: str, seed: int, horizon_s: float,
                      traffic: bool = False) -> SplineTrajectory | WarpedTrajectory:
    """The trajectory of ``(preset, seed)`` valid on ``[0, horizon_s]``; with ``traffic`` (a
    car only) the same route driven with stops and slow stretches."""
    p = get_preset(preset)
    rng = rng_for(preset, seed, "trajectory", float(horizon_s))
    if p.world == "room":
        _refuse_traffic(p, traffic)
        return mav_trajectory(preset_world(preset, seed), rng, horizon_s, p.dynamics, p.R_F_I)
    car = car_trajectory(p.grid, rng, horizon_s, p.dynamics, p.R_F_I)
    if not traffic:
        return car
    rate = traffic_rate(rng_for(preset, seed, "traffic", float(horizon_s)), car.t_end_s)
    return WarpedTrajectory(car, rate)


def _refuse_traffic(p: Preset, traffic: bool) -> None:
    if traffic and p.world != "street":
        raise ConfigError(f"traffic is an option of a car's preset (kitti-like), not of {p.name}")


def sequence_name(preset: Preset, seed: int) -> tuple[str, str]:
    """``(split, name)`` of a seed: e.g. ``("test", "test-0")`` or ``("custom", "seed-7")``."""
    found = split_of_seed(seed)
    if found is None:
        return "custom", f"seed-{seed}"
    return found[0], f"{found[0]}-{found[1]}"


def _default_duration(preset: Preset, split: str) -> float:
    spec = preset.splits.get(split)
    return spec.duration_s if spec is not None else HORIZON_S


def _generate(p: Preset, seed: int, duration_ns: int, truth: SensorTruth,
              imu_noise: bool, traffic: bool, mems: MemsImu | None) -> dict[str, np.ndarray]:
    horizon = horizon_for(duration_ns / 1e9)
    traj = preset_trajectory(p.name, seed, horizon, traffic)
    imu_period = int(round(1e9 / p.imu_rate_hz))
    cam_period = int(round(1e9 / p.camera_rate_hz))
    t_imu = np.arange(duration_ns // imu_period + 1, dtype=np.int64) * imu_period
    t_exp = np.arange(duration_ns // cam_period + 1, dtype=np.int64) * cam_period
    kin = traj.kinematics(t_imu / 1e9)
    gyro_I, accel_I = ideal_imu(kin, truth)
    n = t_imu.size
    errors = None
    if imu_noise:
        rngs = {name: rng_for(p.name, seed, "imu", name)
                for name in ("gyro_noise", "accel_noise", "gyro_bias", "accel_bias")}
        if mems is None:
            errors = imu_errors(n, p.imu_rate_hz, p.imu_noise, p.gyro_bias0_std,
                                p.accel_bias0_std, rngs)
        else:
            errors = imu_errors(n, p.imu_rate_hz, mems.noise(p.imu_noise), mems.gyro_bias0_std,
                                mems.accel_bias0_std, rngs)
    gyro, accel = measure(gyro_I, accel_I, truth, errors)
    zeros = np.zeros((n, 3))
    return {
        "imu_t_ns": t_imu,
        "gyro": gyro,
        "accel": accel,
        "gt_p": kin.p_W,
        "gt_q_xyzw": so3.matrix_to_quat(kin.R_W_I),
        "gt_v": kin.v_W,
        "gt_bg": errors.gyro_bias if errors is not None else zeros,
        "gt_ba": errors.accel_bias if errors is not None else zeros,
        "cam_t_ns": t_exp + np.int64(truth.camera_dt_ns),
        "cam_T_W_C": traj.camera_poses(t_exp, p.T_I_C),
    }


def _suffix(preset: Preset, split: str, duration_s: float, truth: SensorTruth,
            imu_noise: bool, resolution: tuple[int, int], image_noise_std: float,
            distortion: bool, traffic: bool, appearance: bool, imu: str, lens: bool,
            texture: bool) -> str:
    parts = []
    if duration_s != _default_duration(preset, split):
        parts.append(f"duration={duration_s:g}")
    if tuple(resolution) != tuple(preset.resolution):
        parts.append(f"resolution={resolution[0]}x{resolution[1]}")
    if image_noise_std > 0:
        parts.append(f"image_noise={image_noise_std:g}")
    if distortion:
        parts.append("distortion=1")
    if traffic:
        parts.append("traffic=1")
    if appearance:
        parts.append("appearance=1")
    if lens:
        parts.append("lens=1")
    if texture:
        parts.append("texture=1")
    if imu != "preset":
        parts.append(f"imu={imu}")
    if not imu_noise:
        parts.append("imu_noise=0")
    if not truth.is_nominal:
        digest = hashlib.sha256(json.dumps(truth.to_dict(), sort_keys=True).encode())
        parts.append(f"truth={digest.hexdigest()[:8]}")
    return "".join("," + x for x in parts)


def simulate(
    preset: str,
    seed: int,
    duration_s: float,
    *,
    truth: SensorTruth = _NOMINAL,
    imu_noise: bool = True,
    resolution: tuple[int, int] | None = None,
    image_noise_std: float = 0.0,
    distortion: bool = False,
    traffic: bool = False,
    appearance: bool = False,
    imu: str = "preset",
    lens: bool = False,
    texture: bool = False,
) -> Sequence:
    """Simulate one sequence (cached on disk; frames are rendered when first asked for).

    Args:
        preset: ``"euroc-like"`` or ``"kitti-like"``.
        seed: sequence seed (non-negative); split seeds are in ``presets.SPLIT_SEED_BASE``.
        duration_s: length in seconds.
        truth: the true rig's deviations from the nominal calibration (IMU axes, lever arm,
            camera time shift); the returned ``calib`` stays nominal.
        imu_noise: add white noise and random-walk biases; without, the IMU is perfect (zero
            biases).
        resolution: ``(width, height)`` of the images; default the preset's.
        image_noise_std: std of additive Gaussian pixel noise in grey levels.
        distortion: render through the preset's radial-tangential distortion (and hand it
            over in the calibration).
        traffic: a car's preset only: the same route, driven with stops and slow stretches
            (:func:`~.motion.traffic_rate`).
        appearance: the camera's photometry drawn for the sequence
            (:class:`~.randomise.Appearance`: gamma, contrast, brightness, vignetting, blur,
            noise, flicker).
        imu: ``"preset"`` (the preset's IMU grade) or ``"mems"`` (noise densities, random
            walks and initial biases drawn for the sequence, :class:`~.randomise.MemsImu`;
            the calibration hands over the drawn densities, not the biases).
        lens: the camera's focal length, aspect, principal point and radial-tangential
            distortion drawn for the sequence (:class:`~.randomise.Lens`), rendered through
            and handed over in the calibration; not with ``distortion``, which it replaces.
        texture: a room's preset only: each surface's texture family, and the shapes' scale
            and contrast of all, drawn for the sequence (:class:`~.randomise.Textures`); the
            room's geometry and the path stay the same.

    Returns:
        the sequence, id ``"synthetic/<preset>/<name>[,<non-default options>]"``.

    Raises:
        ConfigError: for an unknown preset or invalid option.
    """
    p = get_preset(preset)
    if int(seed) != seed or seed < 0:
        raise ConfigError(f"seed must be a non-negative integer, got {seed!r}")
    seed = int(seed)
    if not (duration_s > 0 and math.isfinite(duration_s)):
        raise ConfigError(f"duration_s must be positive, got {duration_s!r}")
    if image_noise_std < 0:
        raise ConfigError(f"image_noise_std must be >= 0, got {image_noise_std!r}")
    if not isinstance(truth, SensorTruth):
        raise ConfigError("truth must be a SensorTruth")
    _refuse_traffic(p, traffic)
    traffic, appearance, lens, texture = bool(traffic), bool(appearance), bool(lens), bool(texture)
    if texture and p.world != "room":
        raise ConfigError(f"texture=1 draws a room's surfaces: not an option of {p.name}")
    if lens and distortion:
        raise ConfigError("lens=1 draws the distortion of each sequence; leave distortion off")
    grade = check_grade(imu)  # the name imu is the recorded series below
    mems = MemsImu.draw(rng_for(p.name, seed, "imu-grade")) if grade == "mems" else None
    look = Appearance.draw(rng_for(p.name, seed, "appearance")) if appearance else None
    res = tuple(int(x) for x in (resolution or p.resolution))
    if len(res) != 2:
        raise ConfigError(f"resolution must be (width, height), got {resolution!r}")
    calib = p.calibration(res, distortion)  # validates the resolution
    if lens:
        drawn = Lens.draw(rng_for(p.name, seed, "lens"))
        calib = replace(calib, camera=drawn.camera(calib.camera))
    if mems is not None:
        calib = replace(calib, imu_noise=mems.noise(p.imu_noise))
    duration_ns = int(round(duration_s * 1e9))
    params = {
        "preset": p.name,
        "seed": seed,
        "duration_ns": duration_ns,
        "truth": truth.to_dict(),
        "imu_noise": bool(imu_noise),
        "resolution": list(res),
        "image_noise_std": float(image_noise_std),
        "distortion": bool(distortion),
    }
    if traffic:  # absent when off: the other sequences keep their cache keys
        params["traffic"] = True
    if appearance:
        params["appearance"] = True
    if lens:  # the frames differ (the frame cache follows the key)
        params["lens"] = True
    if texture:
        params["texture"] = True
    if mems is not None:
        params["imu"] = grade
    # the draws and the photometry are in neither fingerprint: the randomisation's source
    if appearance or lens or texture or mems is not None:
        params["randomise_code"] = cache.source_fingerprint("randomise")
    key = cache.cache_key(params)
    arrays = cache.load(key, params)
    if arrays is None:
        arrays = _generate(p, seed, duration_ns, truth, imu_noise, traffic, mems)
        cache.store(key, params, arrays)
    split, name = sequence_name(p, seed)
    seq_id = f"synthetic/{p.name}/{name}" + _suffix(
        p, split, duration_s, truth, imu_noise, res, image_noise_std, distortion, traffic,
        appearance, grade, lens, texture
    )
    imu = ImuSeries(arrays["imu_t_ns"], arrays["gyro"], arrays["accel"])
    gt = GroundTruth(
        Trajectory(arrays["imu_t_ns"], arrays["gt_p"], arrays["gt_q_xyzw"]),
        arrays["gt_v"], arrays["gt_bg"], arrays["gt_ba"],
    )
    world = (p.name, seed, True) if texture else (p.name, seed)
    frames = RenderedFrames(world, calib.camera, arrays["cam_T_W_C"],
                            image_noise_std, (p.name, seed), frame_cache.path_for(key), look)
    camera = CameraStream(arrays["cam_t_ns"], frames, calib.camera.width, calib.camera.height)
    meta: dict[str, Any] = {
        "dataset": "synthetic",
        "preset": p.name,
        "seed": seed,
        "split": split,
        "name": name,
        "duration_s": float(duration_s),
        "truth": truth.to_dict(),
        "imu_noise": bool(imu_noise),
        "resolution": list(res),
        "image_noise_std": float(image_noise_std),
        "distortion": bool(distortion),
        "traffic": traffic,
        "cache_key": key,
        "format_version": cache.FORMAT_VERSION,
        "world": {"kind": p.world, "seed": seed},
    }
    if look is not None:
        meta["appearance"] = look.to_dict()
    if lens:
        meta["lens"] = drawn.to_dict()
    if texture:  # each surface's family is in the world's texture recipes
        meta["texture"] = Textures.of(p.name, seed).to_dict()
    if mems is not None:
        meta["imu_grade"] = {"grade": grade, **mems.to_dict()}
    if p.world == "street":  # a car: its driving frame's x axis is forward
        meta[VEHICLE_FORWARD_KEY] = (p.R_F_I.T @ np.array([1.0, 0.0, 0.0])).tolist()
    return Sequence(seq_id, imu, camera, calib, gt, meta)


def exposure_poses(seq: Sequence) -> np.ndarray:
    """``(M, 4, 4)`` true camera poses ``T_W_C`` at the exposures of a simulated sequence."""
    return frames_of(seq).T_W_C


def frame_depth(seq: Sequence, k: int) -> np.ndarray:
    """``(H, W) float32`` depth of frame ``k`` of a simulated sequence (camera z, metres)."""
    return frames_of(seq).depth(k)


def relative_pose(seq: Sequence, k0: int, k1: int) -> np.ndarray:
    """``(4, 4)`` true ``T_C0_C1`` between frames ``k0`` and ``k1`` of a simulated sequence."""
    T = exposure_poses(seq)
    return se3.relative(T[k0], T[k1])
