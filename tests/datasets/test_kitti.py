"""KITTI readers: odometry poses/times, raw calibration chain, OXTS IMU log and metadata.

Real-data tests use ``../shared/data/kitti``; error and round-trip tests write small files
made in code into ``tmp_path``.
"""

from __future__ import annotations

import calendar
import datetime as dt
import logging
import shutil

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vio_bench.core import se3, so3
from vio_bench.core.errors import ConfigError, DataFormatError, VioBenchError
from vio_bench.core.trajectory import Trajectory
from vio_bench.datasets import kitti
from vio_bench.datasets.info import find_gaps


@pytest.fixture(scope="module")
def kdir(shared_data):
    return shared_data / "kitti"


# --- odometry ---------------------------------------------------------------------------------


def test_odometry_00_poses_and_times(kdir):
    traj = kitti.read_kitti_poses(kdir / "odometry_00/poses_00.txt",
                                  kdir / "odometry_00/times_00.txt")
    assert len(traj) == 4541
    assert traj.t_ns[1] == 103_735_900  # "1.037359e-01", exact
    assert traj.t_ns[-1] == 470_581_600_000  # "4.705816e+02"
    np.testing.assert_allclose(traj.as_matrices()[0], np.eye(4), atol=1e-6)
    # line 2: t = (-4.690294e-02, -2.839928e-02, 8.586941e-01); last line: -5.583931,
    # -3.562758, 96.96153; last R[0, 2] = -4.575093e-02
    np.testing.assert_allclose(traj.p[1], [-0.04690294, -0.02839928, 0.8586941])
    np.testing.assert_allclose(traj.p[-1], [-5.583931, -3.562758, 96.96153])
    assert traj.R[-1][0, 2] == pytest.approx(-4.575093e-02, abs=1e-6)
    assert traj.path_length() == pytest.approx(3724.19, abs=0.05)  # the 3.7 km of sequence 00


def test_poses_without_times_are_10hz(kdir):
    traj = kitti.read_kitti_poses(kdir / "odometry_00/poses_00.txt")
    assert traj.t_ns[:3].tolist() == [0, 100_000_000, 200_000_000]
    assert traj.t_ns[-1] == 4540 * 100_000_000


def test_poses_write_read_round_trip(tmp_path):
    rng = np.random.default_rng(3)
    T = se3.make(so3.exp(rng.normal(size=(20, 3))), rng.normal(size=(20, 3)) * 50)
    traj = Trajectory.from_matrices(np.arange(20) * 103_735_917 + 5, T)
    kitti.write_kitti_poses(tmp_path / "p.txt", traj, tmp_path / "t.txt")
    back = kitti.read_kitti_poses(tmp_path / "p.txt", tmp_path / "t.txt")
    assert np.array_equal(back.t_ns, traj.t_ns)
    np.testing.assert_allclose(back.as_matrices(), T, atol=1e-12)


@pytest.mark.parametrize(
    ("line2", "field", "match"),
    [
        ("1 0 0 0 0 1 0 0 0 0 1", "T23", "truncated"),
        ("1 0 0 0 0 1 0 0 0 0 1 x", "T23", "expected a number"),
        ("1 0 0 nan 0 1 0 0 0 0 1 0", "T03", "finite"),
        ("2 0 0 0 0 1 0 0 0 0 1 0", "T00..T22", "not orthonormal"),
    ],
)
def test_pose_errors(tmp_path, line2, field, match):
    p = tmp_path / "poses.txt"
    p.write_text("1 0 0 0 0 1 0 0 0 0 1 0\n" + line2 + "\n")
    with pytest.raises(DataFormatError, match=match) as e:
        kitti.read_kitti_poses(p)
    assert (e.value.line, e.value.field) == (2, field)


def test_times_must_match_poses_and_increase(tmp_path):
    p = tmp_path / "poses.txt"
    p.write_text("1 0 0 0 0 1 0 0 0 0 1 0\n" * 3)
    t = tmp_path / "times.txt"
    t.write_text("0\n0.1\n")
    with pytest.raises(DataFormatError, match="2 stamps, expected 3"):
        kitti.read_kitti_poses(p, t)
    t.write_text("0\n0.1\n0.1\n")
    with pytest.raises(DataFormatError, match="strictly increasing") as e:
        kitti.read_kitti_poses(p, t)
    assert e.value.line == 3


@settings(max_examples=200, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.tuples(st.integers(0, 1), st.integers(0, 11),
                          st.sampled_from(["", "x", "nan", "1e999", "-", "0.5", "1 2", "2"])),
                min_size=1, max_size=4))
def test_fuzzed_pose_rows_raise_only_project_errors(tmp_path, edits):
    """Fields of a valid two-pose file replaced by junk, removed or split."""
    rows = [["1", "0", "0", "0", "0", "1", "0", "0", "0", "0", "1", str(k)] for k in range(2)]
    for r, c, v in edits:
        rows[r][c] = v
    p = tmp_path / "fuzz_poses.txt"
    p.write_text("\n".join(" ".join(r) for r in rows))
    try:
        kitti.read_kitti_poses(p)
    except VioBenchError:
        pass


# --- raw calibration ----------------------------------------------------------------------------


def test_raw_calibration_chain(kdir):
    """Hand computation from the 2011_09_26 files (rounded to mm):

    - cam0 centre in velo = -R_cv^T T_cv = (0.273, -0.002, -0.072) m
      (calib_velo_to_cam: R rows (0.0075, -1, -0.0006), (0.0148, 0.0007, -1), (1, 0.0075,
      0.0148), T = (-0.0041, -0.0763, -0.2718));
    - IMU origin in velo = T_vi = (-0.809, 0.320, -0.800) (calib_imu_to_velo);
    - cam0 centre in IMU = R_vi^T (cam0_velo - T_vi) = (1.084, -0.310, 0.730) m;
    - image_02: b = K^-1 P_rect_02[:, 3] = (0.0599, -0.0004, 0.0027), so its centre is 6 cm
      to the left of cam0 (camera -x = IMU +y) and 3 mm behind: (1.081, -0.250, 0.729) m;
    - axes: camera z (forward) = IMU x, camera x (right) = IMU -y, camera y (down) = IMU -z.
    """
    c0 = kitti.read_raw_calibration(kdir / "raw_calib_2011_09_26", "image_00")
    c2 = kitti.read_raw_calibration(kdir / "raw_calib_2011_09_26", "image_02")
    for c in (c0, c2):
        assert so3.is_rotation(c.T_I_C[:3, :3], tol=1e-12)
        R_nominal = np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]], dtype=float)
        assert np.degrees(so3.angle_between(c.T_I_C[:3, :3], R_nominal)) < 1.0
    np.testing.assert_allclose(c0.T_I_C[:3, 3], [1.084, -0.310, 0.730], atol=2e-3)
    np.testing.assert_allclose(c2.T_I_C[:3, 3], [1.081, -0.250, 0.729], atol=2e-3)
    np.testing.assert_allclose(c2.b_rect, [0.0599, -0.0004, 0.0027], atol=1e-4)
    assert np.array_equal(c0.b_rect, np.zeros(3))
    # the devkit's x-only baseline P[0, 3] / fx = 44.85728 / 721.5377 = 0.0622 m differs by 2 mm
    assert abs(c2.b_rect[0] - 44.85728 / 721.5377) == pytest.approx(0.0023, abs=2e-4)
    cam = c2.camera
    assert (cam.width, cam.height) == (1242, 375)
    assert (cam.fx, cam.fy, cam.cx, cam.cy) == (721.5377, 721.5377, 609.5593, 172.854)
    assert not cam.has_distortion


def test_calib_file_errors(tmp_path):
    d = tmp_path
    (d / "calib_imu_to_velo.txt").write_text("calib_time: x\nR: 1 0 0 0 1 0 0 0 1\n")
    with pytest.raises(DataFormatError, match="missing entry") as e:
        kitti.read_raw_calibration(d)
    assert e.value.field == "T"
    (d / "calib_imu_to_velo.txt").write_text("R: 1 0 0 0 1 0 0 0 1\nT: 0 0\n")
    with pytest.raises(DataFormatError, match="2 numbers, expected 3"):
        kitti.read_raw_calibration(d)
    (d / "calib_imu_to_velo.txt").write_text("R 1 0 0\n")
    with pytest.raises(DataFormatError, match="key: values") as e:
        kitti.read_raw_calibration(d)
    assert e.value.line == 1
    (d / "calib_imu_to_velo.txt").write_text("R: 1 0 0 0 1 0 0 0 1\nT: 0 0 0\n")
    with pytest.raises(DataFormatError, match="calib_velo_to_cam.txt: KITTI calibration file"):
        kitti.read_raw_calibration(d)
    with pytest.raises(DataFormatError, match="unknown camera"):
        kitti.read_raw_calibration(d, "image_05")


# --- raw IMU log ---------------------------------------------------------------------------------


def test_raw_imu_log(kdir, caplog):
    with caplog.at_level(logging.WARNING, logger="vio_bench.datasets.kitti_files"):
        imu = kitti.read_kitti_imu(kdir / "raw_imu_2011_10_03/KittiEquivBiasedImu.txt")
    assert len(imu) == 46_968
    assert imu.rate_hz() == pytest.approx(100.0, abs=0.1)
    assert imu.t_ns[0] == 46_534_478_375_790  # GPS seconds of day "46534.47837579"
    np.testing.assert_allclose(imu.accel[0], [1.7114864219577, 0.1717911743144, 9.80533438749])
    np.testing.assert_allclose(imu.gyro[0], [-0.0032006241515747, 0.031231284764596,
                                             -0.0063569265706488])
    gaps = find_gaps(imu.t_ns)
    assert len(gaps) == 1 and gaps[0].index == 0
    assert gaps[0].duration_ns == 1_919_595_343  # 46536.397971133 - 46534.47837579
    assert any("1.920 s gap" in r.message for r in caplog.records)
    # at rest-ish the specific force is ~g upwards (z up, m/s^2)
    assert np.median(imu.accel[:, 2]) == pytest.approx(9.8, abs=0.3)


def test_declared_forward_axis_matches_the_real_oxts_log(kdir, tmp_path):
    """The readers declare the OXTS x axis the car's forward one (for motion constraints).
    On the real 2011_10_03 log, in turns the specific force towards the car's left
    (``z x forward``, z up) is speed times yaw rate: it must follow the yaw rate."""
    drive, _, _ = make_raw_drive(tmp_path, calib_src=kdir / "raw_calib_2011_09_26")
    forward = kitti.read_kitti_raw(drive).vehicle_forward_axis()
    imu = kitti.read_kitti_imu(kdir / "raw_imu_2011_10_03/KittiEquivBiasedImu.txt")
    assert np.median(imu.accel[:, 2]) > 9.0  # z is up
    left = np.cross([0.0, 0.0, 1.0], forward)
    r = np.corrcoef(imu.accel @ left, imu.gyro[:, 2])[0, 1]
    assert r > 0.8, r  # measured 0.91 (the other axis: -0.03)
    assert abs(np.corrcoef(imu.accel @ forward, imu.gyro[:, 2])[0, 1]) < 0.2


def test_raw_imu_metadata(kdir):
    m = kitti.read_kitti_imu_metadata(kdir / "raw_imu_2011_10_03/KittiEquivBiasedImu_metadata.txt")
    assert np.array_equal(m.T_B_I, np.eye(4))
    assert m.noise.accel_noise_density == 0.01 and m.noise.gyro_noise_density == 0.000175
    assert m.noise.accel_random_walk == 0.000167 and m.noise.gyro_random_walk == 2.91e-6
    assert m.rate_hz == pytest.approx(1 / 0.0100395199348279)


def test_raw_imu_errors(tmp_path):
    p = tmp_path / "imu.txt"
    head = "Time dt accelX accelY accelZ omegaX omegaY omegaZ\n"
    p.write_text(head + "1.0 1.0 0 0 9.8 0 0 0\n1.0 0.01 0 0 9.8 0 0 0\n")
    with pytest.raises(DataFormatError, match="strictly increasing") as e:
        kitti.read_kitti_imu(p)
    assert (e.value.line, e.value.field) == (3, "Time")
    p.write_text(head.replace("dt", "delta") + "1.0 1.0 0 0 9.8 0 0 0\n")
    with pytest.raises(DataFormatError, match="header") as e:
        kitti.read_kitti_imu(p)
    assert e.value.line == 1


# --- raw drives and odometry sequences (fixture folders built in tmp_path) -----------------------

LAT0, LON0, ALT0 = 49.011, 8.4236, 112.5


def _stamp_text(t_ns: int) -> str:
    s, ns = divmod(int(t_ns), 1_000_000_000)
    return dt.datetime.fromtimestamp(s, dt.UTC).strftime("%Y-%m-%d %H:%M:%S") + \
        f".{ns:09d}"


def _motion(t_s: np.ndarray):
    """A car on a 50 m circle at 10 m/s in east-north-up, slight constant roll and pitch."""
    w = 10.0 / 50.0
    x, y = 50 * np.sin(w * t_s), 50 * (1 - np.cos(w * t_s))
    z = 0.3 * t_s
    yaw = w * t_s
    return np.stack([x, y, z], 1), yaw, 0.02 + 0 * t_s, -0.01 + 0 * t_s


def _latlon(p: np.ndarray):
    er = kitti.EARTH_RADIUS_M
    s = np.cos(np.radians(LAT0))
    x0 = s * er * np.radians(LON0)
    y0 = s * er * np.log(np.tan(np.radians(90 + LAT0) / 2))
    lon = np.degrees((x0 + p[:, 0]) / (s * er))
    lat = np.degrees(2 * np.arctan(np.exp((y0 + p[:, 1]) / (s * er)))) - 90
    return lat, lon, ALT0 + p[:, 2]


def make_raw_drive(root, name="2011_09_26_drive_0001_sync", n=12, hz=10.0, calib_src=None,
                   image_size=(1242, 375), duplicate_at=None):
    """Write a raw date folder with the real 2011_09_26 calibration files and one drive whose
    OXTS packets follow :func:`_motion`; returns (drive folder, stamps, packets)."""
    date = root / name[:10]
    date.mkdir(parents=True, exist_ok=True)
    for f in ("calib_cam_to_cam.txt", "calib_imu_to_velo.txt", "calib_velo_to_cam.txt"):
        shutil.copy(calib_src / f, date / f)
    drive = date / name
    t0 = 1_317_042_145_964_389_445
    t = t0 + np.rint(np.arange(n) * 1e9 / hz).astype(np.int64) + np.arange(n) * 7
    rng = np.random.default_rng(5)
    p, yaw, roll, pitch = _motion((t - t0) / 1e9)
    lat, lon, alt = _latlon(p)
    vals = rng.normal(size=(n, 30))
    for name_, col in (("lat", lat), ("lon", lon), ("alt", alt), ("roll", roll),
                       ("pitch", pitch), ("yaw", yaw)):
        vals[:, kitti.OXTS_FIELDS.index(name_)] = col
    (drive / "oxts" / "data").mkdir(parents=True)
    stamps = list(t)
    if duplicate_at is not None:
        stamps[duplicate_at] = stamps[duplicate_at - 1]
    (drive / "oxts" / "timestamps.txt").write_text("\n".join(map(_stamp_text, stamps)) + "\n")
    for k in range(n):
        packet = " ".join(repr(float(x)) for x in vals[k])
        (drive / "oxts" / "data" / f"{k:010d}.txt").write_text(packet)
    for cam in ("image_00", "image_02"):
        (drive / cam / "data").mkdir(parents=True)
        (drive / cam / "timestamps.txt").write_text(
            "\n".join(_stamp_text(x + 3_000_000) for x in t[::int(hz // 10)]) + "\n")
        for k in range(len(t[::int(hz // 10)])):
            img = np.full((image_size[1], image_size[0]), 40 + 10 * k, np.uint8)
            img[::8] = 200
            cv2.imwrite(str(drive / cam / "data" / f"{k:010d}.png"), img)
    return drive, t, vals


def test_raw_timestamps_exact(tmp_path):
    p = tmp_path / "timestamps.txt"
    p.write_text("2011-09-26 13:02:25.964389445\n2011-09-26 13:02:26.0745\n")
    t = kitti.read_raw_timestamps(p)
    base = calendar.timegm((2011, 9, 26, 13, 2, 25)) * 1_000_000_000
    assert t.tolist() == [base + 964_389_445, base + 1_074_500_000]
    p.write_text("2011-09-26 13:02:25.964389445\n2011-13-26 13:02:26.0\n")
    with pytest.raises(DataFormatError, match="YYYY-MM-DD") as e:
        kitti.read_raw_timestamps(p)
    assert e.value.line == 2


def test_raw_sync_drive_as_sequence(tmp_path, kdir):
    """A synthetic _sync drive (real calibration files, OXTS from a known circular motion):
    IMU copied exactly, ground truth reproduces the motion in east-north-up."""
    drive, t, vals = make_raw_drive(tmp_path, calib_src=kdir / "raw_calib_2011_09_26")
    seq = kitti.read_kitti_raw(drive)
    f = kitti.OXTS_FIELDS.index
    assert np.array_equal(seq.imu.t_ns, t)
    assert np.array_equal(seq.imu.gyro, vals[:, [f("wx"), f("wy"), f("wz")]])
    assert np.array_equal(seq.imu.accel, vals[:, [f("ax"), f("ay"), f("az")]])
    p, yaw, roll, pitch = _motion((t - t[0]) / 1e9)
    gt = seq.groundtruth
    np.testing.assert_allclose(gt.trajectory.p, p - p[0], atol=1e-6)
    R = so3.exp(np.c_[0 * yaw, 0 * yaw, yaw]) @ so3.exp(np.c_[0 * yaw, pitch, 0 * yaw]) \
        @ so3.exp(np.c_[roll, 0 * yaw, 0 * yaw])
    np.testing.assert_allclose(gt.trajectory.R, R, atol=1e-12)
    np.testing.assert_allclose(gt.v_W[:, 1], vals[:, f("vn")])
    c2 = kitti.read_raw_calibration(kdir / "raw_calib_2011_09_26", "image_02")
    assert np.array_equal(seq.calib.T_I_C, c2.T_I_C) and seq.calib.camera == c2.camera
    assert len(seq.camera) == 12 and seq.camera.t_ns[0] == t[0] + 3_000_000
    img = seq.camera.frame(1)
    assert img.shape == (375, 1242) and img[1, 0] == 50
    assert seq.meta["imu_dropped"] == 0 and seq.id == "kitti/2011_09_26_drive_0001_sync"
    np.testing.assert_array_equal(seq.vehicle_forward_axis(), [1.0, 0.0, 0.0])
    ds = kitti.open_kitti_dataset(str(drive.parent))
    assert ds.sequence_names() == [drive.name]
    assert len(ds.load(drive.name).imu) == 12


def test_raw_extract_drive_rectifies_and_drops_repeated_stamps(tmp_path, kdir, caplog):
    drive, t, _ = make_raw_drive(tmp_path, "2011_09_26_drive_0001_extract", n=30, hz=100.0,
                                 calib_src=kdir / "raw_calib_2011_09_26",
                                 image_size=(1392, 512), duplicate_at=7)
    with caplog.at_level(logging.WARNING, logger="vio_bench.datasets.kitti_raw"):
        seq = kitti.read_kitti_raw(drive)
    assert len(seq.imu) == 29 and seq.meta["imu_dropped"] == 1
    assert any("dropped 1 of 30 OXTS packets" in r.message for r in caplog.records)
    assert seq.imu.rate_hz() == pytest.approx(100.0, rel=1e-3)
    assert seq.meta["rectified_from"] == "radtan"
    img = seq.camera.frame(0)
    assert img.shape == (375, 1242)  # S_rect_02, undistorted and rectified from 1392x512
    assert 30 < img.mean() < 200


def test_odometry_sequence_with_raw_drive(tmp_path, kdir):
    """Odometry 00 built from the synthetic raw drive: poses T_C0_Ck written from the OXTS
    truth at the image_00 stamps; the reader must give that truth back as T_W_I."""
    drive, t, _ = make_raw_drive(tmp_path / "raw", "2011_10_03_drive_0027_sync",
                                 calib_src=kdir / "raw_calib_2011_09_26")
    base = kitti.read_kitti_raw(drive, camera="image_00")
    t_c0 = kitti.read_raw_timestamps(drive / "image_00" / "timestamps.txt")[:10]
    truth = base.groundtruth.trajectory.interpolate(t_c0[t_c0 <= t[-1]]).as_matrices()
    T_I_C0 = base.calib.T_I_C
    T_C0_Ck = se3.inverse(T_I_C0) @ se3.inverse(truth[0]) @ truth @ T_I_C0
    seq_dir = tmp_path / "odo" / "sequences" / "00"
    (seq_dir / "image_2").mkdir(parents=True)
    n = truth.shape[0]
    (seq_dir / "times.txt").write_text("\n".join(f"{0.1 * k:e}" for k in range(n)))
    for k in range(n):
        cv2.imwrite(str(seq_dir / "image_2" / f"{k:06d}.png"), np.zeros((375, 1242), np.uint8))
    kitti.write_kitti_poses(tmp_path / "odo" / "poses" / "00.txt",
                            Trajectory.from_matrices(np.arange(n), T_C0_Ck))
    ds = kitti.open_kitti_dataset(f"{tmp_path / 'odo' / 'sequences'}?raw={tmp_path / 'raw'}")
    assert ds.sequence_names() == ["00"]
    seq = ds.load("00")
    np.testing.assert_allclose(seq.groundtruth.trajectory.as_matrices(), truth, atol=1e-9)
    assert np.array_equal(seq.groundtruth.trajectory.t_ns, t_c0[:n])
    raw_t2 = kitti.read_raw_timestamps(drive / "image_02" / "timestamps.txt")
    assert np.array_equal(seq.camera.t_ns, raw_t2[:n])
    assert seq.id == "kitti/odometry_00" and seq.meta["raw_first_frame"] == 0
    with pytest.raises(ConfigError, match="need their raw drives"):
        kitti.open_kitti_dataset(str(seq_dir)).load("00")


def test_kitti_plugin_errors(tmp_path):
    with pytest.raises(ConfigError, match="needs a path"):
        kitti.open_kitti_dataset(None)
    with pytest.raises(ConfigError, match="no KITTI data"):
        kitti.open_kitti_dataset(str(tmp_path))
    with pytest.raises(ConfigError, match="unknown dataset option 'gt'"):
        kitti.open_kitti_dataset(f"{tmp_path}?gt=x")
    with pytest.raises(ConfigError, match="frame number"):
        kitti.open_kitti_dataset(f"{tmp_path}?start=abc")


def test_posyaw_on_kitti_poses_turns_about_the_vertical(shared_data, tmp_path):
    """KITTI poses are camera-frame (y down): a copy turned about the camera's vertical axis and
    shifted must align away exactly under posyaw once re-expressed z-up, as under se3."""
    from vio_bench.runner.trajio import evaluate_files

    ref_path = shared_data / "kitti" / "odometry_00" / "poses_00.txt"
    ref = kitti.read_kitti_poses(ref_path)
    R_y = so3.exp(np.array([0.0, 0.7, 0.0]))  # about camera y = the vertical
    moved = ref.transform_left(se3.make(R_y, np.array([3.0, 0.5, -2.0])))
    est_path = kitti.write_kitti_poses(tmp_path / "est.txt", moved)
    out = evaluate_files(ref_path, est_path, "posyaw")["metrics"]
    assert out["ate_posyaw"] < 1e-6 and out["ate_se3"] < 1e-6
    # the raw camera-frame poses would have made posyaw turn about the forward axis
    z_up = kitti.kitti_poses_z_up(ref)
    np.testing.assert_allclose(z_up.p[:, 2], -ref.p[:, 1])
