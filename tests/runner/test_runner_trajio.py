"""Trajectory files recognised by content (TUM, EuRoC csv, KITTI) and evaluated as a pair."""

from __future__ import annotations

import numpy as np
import pytest
import runner_doubles as doubles

from vio_bench.core import so3
from vio_bench.core.errors import DataFormatError
from vio_bench.core.trajectory import Trajectory
from vio_bench.datasets.kitti import write_kitti_poses
from vio_bench.datasets.tum import write_tum
from vio_bench.runner.trajio import detect_format, evaluate_files, load_trajectory


@pytest.fixture
def truth() -> Trajectory:
    gt = doubles.tiny_sequence("walk-0").groundtruth.trajectory
    return gt.select(slice(0, None, 10))  # 20 Hz


def _write_euroc_csv(path, traj: Trajectory) -> None:
    q = so3.quat_xyzw_to_wxyz(traj.q_xyzw)
    lines = ["#timestamp [ns],p_RS_R_x [m],p_RS_R_y [m],p_RS_R_z [m],q_RS_w [],q_RS_x [],"
             "q_RS_y [],q_RS_z []"]
    lines += [",".join([str(int(t))] + [repr(float(x)) for x in (*p, *w)])
              for t, p, w in zip(traj.t_ns, traj.p, q, strict=True)]
    path.write_text("\n".join(lines) + "\n")


def test_formats_are_detected_and_read(tmp_path, truth):
    write_tum(tmp_path / "a.txt", truth)
    _write_euroc_csv(tmp_path / "b.csv", truth)
    write_kitti_poses(tmp_path / "c.txt", truth)
    assert [detect_format(tmp_path / n) for n in ("a.txt", "b.csv", "c.txt")] == [
        "tum", "euroc", "kitti"]
    for name in ("a.txt", "b.csv"):
        traj = load_trajectory(tmp_path / name)
        np.testing.assert_array_equal(traj.t_ns, truth.t_ns)
        np.testing.assert_allclose(traj.p, truth.p, atol=1e-9)
    kitti = load_trajectory(tmp_path / "c.txt")
    assert len(kitti) == len(truth) and kitti.t_ns[1] == 100_000_000  # 10 Hz from zero


def test_unrecognised_files(tmp_path):
    (tmp_path / "five.txt").write_text("# comment\n1 2 3 4 5\n")
    with pytest.raises(DataFormatError, match="five.txt, line 2: 5 fields"):
        detect_format(tmp_path / "five.txt")
    (tmp_path / "empty.txt").write_text("# nothing\n\n")
    with pytest.raises(DataFormatError, match="no data line"):
        detect_format(tmp_path / "empty.txt")
    with pytest.raises(DataFormatError, match="no such"):
        detect_format(tmp_path / "missing.txt")


def test_evaluate_files_across_formats(tmp_path, truth):
    write_tum(tmp_path / "ref.tum", truth)
    shifted = Trajectory(truth.t_ns, truth.p + [0.3, 0.0, 0.0], truth.q_xyzw)
    _write_euroc_csv(tmp_path / "est.csv", shifted)
    out = evaluate_files(tmp_path / "ref.tum", tmp_path / "est.csv", "none")
    assert out["reference"]["format"] == "tum" and out["estimate"]["format"] == "euroc"
    assert out["metrics"]["ate_none"] == pytest.approx(0.3)
    assert out["metrics"]["ate_se3"] == pytest.approx(0.0, abs=1e-9)
    assert out["alignment"] == "none" and out["metrics"]["ate_rmse"] == pytest.approx(0.3)


def test_evaluate_files_reads_the_covariance_file_beside_a_tum_estimate(tmp_path, truth):
    from vio_bench.runner.posecov import write_pose_covariance

    write_tum(tmp_path / "ref.tum", truth)
    shifted = Trajectory(truth.t_ns, truth.p + [0.3, 0.0, 0.0], truth.q_xyzw)
    write_tum(tmp_path / "est.tum", shifted)
    plain = evaluate_files(tmp_path / "ref.tum", tmp_path / "est.tum", "none")
    assert plain["estimate"]["pose_covariance"] is None
    assert np.isnan(plain["metrics"]["nees_pos"])
    cov = np.tile(np.diag([0.01] * 3 + [0.09] * 3), (len(shifted), 1, 1))
    write_pose_covariance(tmp_path / "est.cov.npz", shifted.t_ns, cov)
    out = evaluate_files(tmp_path / "ref.tum", tmp_path / "est.tum", "none")
    assert out["estimate"]["pose_covariance"] == str(tmp_path / "est.cov.npz")
    assert out["metrics"]["nees_pos"] == pytest.approx(1.0)  # 0.3 m at sigma 0.3 m
    assert out["metrics"]["nees_rot"] == pytest.approx(0.0, abs=1e-12)
    write_pose_covariance(tmp_path / "est.cov.npz", shifted.t_ns[:-1], cov[:-1])
    with pytest.raises(DataFormatError, match="not the trajectory's"):
        evaluate_files(tmp_path / "ref.tum", tmp_path / "est.tum", "none")
