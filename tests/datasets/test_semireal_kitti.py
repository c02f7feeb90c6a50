"""Semi-real KITTI: streets rendered along the real KITTI odometry 00 drive, a synthesised IMU."""

from __future__ import annotations

import numpy as np
import pytest
from test_synthetic_imu import _rk4_strapdown

from vio_bench.core import so3
from vio_bench.core.errors import ConfigError, DataFormatError
from vio_bench.datasets.semireal_kitti import (
    euler_zyx_of,
    level_rotation,
    open_semireal_kitti_dataset,
    semireal_kitti_sequence,
)
from vio_bench.datasets.synthetic.presets import get_preset
from vio_bench.datasets.synthetic.trajectory import euler_zyx
from vio_bench.registry import default_datasets


@pytest.fixture(scope="module")
def drive(shared_data):
    return shared_data / "kitti" / "odometry_00"


@pytest.fixture(scope="module")
def perfect(drive):
    return semireal_kitti_sequence(drive / "poses_00.txt", segment=(2, 60.0), imu_noise=False)


def test_euler_angles_and_levelling_are_exact():
    rng = np.random.default_rng(0)
    ang = np.column_stack([rng.uniform(-3, 3, 50), rng.uniform(-1.2, 1.2, 50),
                           rng.uniform(-3, 3, 50)])
    back = euler_zyx_of(euler_zyx(ang))
    assert np.allclose(euler_zyx(back), euler_zyx(ang), atol=1e-12)
    tilt = so3.exp(np.array([0.03, -0.02, 0.0]))
    p = np.column_stack([rng.uniform(-300, 300, 200), rng.uniform(-300, 300, 200),
                         np.zeros(200)]) @ tilt.T
    R, deg = level_rotation(p)
    assert deg == pytest.approx(np.degrees(np.hypot(0.03, 0.02)), rel=1e-6)
    assert np.ptp((p @ R.T)[:, 2]) < 1e-9


def test_segments_names_rates_and_the_fit_to_the_kitti_poses(drive, perfect):
    ds = open_semireal_kitti_dataset(f"{drive}?segment=60")
    assert ds.sequence_names() == [f"00-s{k}" for k in range(7)]  # 470.6 s
    assert open_semireal_kitti_dataset(str(drive)).sequence_names() == ["00"]
    seq = perfect
    assert seq.id == "semireal-kitti/00-s2" and len(seq.imu) == 6001
    assert seq.imu.rate_hz() == pytest.approx(100.0)
    t = seq.camera.t_ns
    assert 570 <= len(t) <= 590 and t[0] >= seq.imu.t_ns[0] and t[-1] <= seq.imu.t_ns[-1]
    assert seq.calib.camera_rate_hz == pytest.approx(1e9 / 103_600_000, rel=0.01)
    m = seq.meta
    assert m["kitti_poses"] == 4541 and 3650 < m["path_length_m"] < 3800
    assert m["fit_position_rms_m"] < 0.03 and m["fit_rotation_rms_deg"] < 0.5
    assert 0.5 < m["imu_turned_to_travel_deg"] < 5 and 1 < m["levelled_tilt_deg"] < 5
    # the rig's camera, with the IMU turned to the direction of travel
    rig = get_preset("kitti-like")
    R_fix = rig.T_I_C[:3, :3] @ seq.calib.T_I_C[:3, :3].T
    assert np.allclose(R_fix.T @ rig.T_I_C[:3, 3], seq.calib.T_I_C[:3, 3], atol=1e-12)
    angle = np.degrees(so3.angle_between(seq.calib.T_I_C[:3, :3], rig.T_I_C[:3, :3]))
    assert angle == pytest.approx(m["imu_turned_to_travel_deg"], abs=1e-6)
    assert seq.meta["vehicle_forward_axis_imu"] == [1.0, 0.0, 0.0]


def test_the_perfect_imu_integrates_to_the_groundtruth(perfect):
    from dataclasses import replace

    from vio_bench.core.types import ImuSeries

    imu = perfect.imu
    seq = replace(perfect, imu=ImuSeries(imu.t_ns[:1001], imu.gyro[:1001], imu.accel[:1001]))
    idx, p, q = _rk4_strapdown(seq)
    gt = seq.groundtruth.trajectory
    assert gt.path_length() > 50.0  # the car drives
    assert np.linalg.norm(p - gt.p[idx], axis=1).max() < 0.02
    rot = so3.angle_between(so3.quat_to_matrix(q), so3.quat_to_matrix(gt.q_xyzw[idx]))
    assert np.degrees(rot.max()) < 0.01


def test_frames_show_a_street_and_the_camera_stays_on_the_road(perfect):
    from vio_bench.datasets.synthetic.frames import frames_of

    frames = frames_of(perfect)
    world = frames._world
    cam = frames.T_W_C[:, :3, 3]
    assert world.info["buildings"] > 150 and world.info["poles"] > 50
    assert np.min(world.clearance(cam)) > 0.75  # ground and facades alike
    assert perfect.meta["camera_height_min_median_m"][0] == pytest.approx(0.8, abs=0.01)
    for k in (0, len(perfect.camera) // 2, len(perfect.camera) - 1):
        img = perfect.camera.frame(k)
        assert img.shape == (188, 620) and img[100:].std() > 10  # textured road and walls
        assert (img[:20] == 200).mean() < 0.9  # buildings rise above the horizon


def test_options_and_errors(drive, tmp_path):
    half = open_semireal_kitti_dataset(f"{drive}?segment=60&scale=0.5&imu_noise=0")
    assert half.options["scale"] == "0.5"
    with pytest.raises(ConfigError, match="segment must be at least"):
        open_semireal_kitti_dataset(f"{drive}?segment=1")
    with pytest.raises(ConfigError, match="not a number"):
        open_semireal_kitti_dataset(f"{drive}?scale=big")
    with pytest.raises(ConfigError, match="holds 0 poses"):
        open_semireal_kitti_dataset(str(tmp_path))
    with pytest.raises(ConfigError, match="unknown semireal-kitti sequence '00-s9'"):
        half.load("00-s9")
    with pytest.raises(ConfigError, match="past the end"):
        semireal_kitti_sequence(drive / "poses_00.txt", segment=(7, 60.0))
    lone = tmp_path / "poses_07.txt"
    lone.write_text((drive / "poses_00.txt").read_text())
    with pytest.raises(DataFormatError, match="no times file"):
        open_semireal_kitti_dataset(str(lone))
    assert "semireal-kitti" in default_datasets().names()
