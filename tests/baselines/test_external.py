"""The ``external`` estimator: finding a job's file, reading TUM/EuRoC/KITTI, frames, clocks.

The unit tests use a closed-form sequence made in code; the round trip through the runner
(export -> a stand-in external system -> ``run_sweep`` -> the calibration table) uses the
simulator.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from vio_bench import perturb
from vio_bench.baselines.external import External, candidate_paths, detect_format
from vio_bench.core import se3, so3
from vio_bench.core.errors import ConfigError, DataFormatError, EstimatorFailure
from vio_bench.core.trajectory import Trajectory
from vio_bench.core.types import GroundTruth, ImuSeries, Sequence
from vio_bench.datasets.export import external_result_relpath, path_safe
from vio_bench.datasets.kitti_files import write_kitti_poses
from vio_bench.datasets.tum import write_tum
from vio_bench.estimator import Estimator
from vio_bench.testing.analytic import SinusoidMotion, analytic_sequence


@pytest.fixture(scope="module")
def seq() -> Sequence:
    return analytic_sequence(SinusoidMotion.random(5), 4.0, resolution=(64, 48),
                             t_offset_ns=3_000_000, seq_id="analytic/sinusoid-5")


def _frames_gt(seq: Sequence) -> Trajectory:
    """Ground truth ``T_W_I`` at the frame times (IMU clock)."""
    return seq.groundtruth.trajectory.interpolate(seq.camera_t_imu_ns())


def _run(seq: Sequence, **params):
    est = External()
    return est.run(seq, {**est.default_params(), **params})


def test_follows_the_protocol_and_says_it_is_not_causal():
    est = External()
    assert isinstance(est, Estimator) and est.name == "external" and est.causal is False
    assert "seed" in est.default_params()  # so the runner passes the job's seed
    json.dumps(est.default_params())


def test_without_dir_or_file_it_fails_naming_where_it_looked(seq, tmp_path):
    with pytest.raises(EstimatorFailure, match="'dir' is not set"):
        _run(seq)
    with pytest.raises(EstimatorFailure) as err:
        _run(seq, dir=str(tmp_path), seed=2)
    msg = str(err.value)
    assert "no external result for analytic/sinusoid-5 (perturbation none, seed 2)" in msg
    assert str(tmp_path / "analytic_sinusoid-5" / "none" / "seed-2.tum") in msg
    assert str(tmp_path / "sinusoid-5.csv") in msg


def test_tum_result_at_the_export_path_round_trips(seq, tmp_path):
    truth = _frames_gt(seq)
    write_tum(tmp_path / external_result_relpath(seq.id, "none", 0), truth)
    est = _run(seq, dir=str(tmp_path))
    assert est.status == "ok"
    np.testing.assert_array_equal(est.trajectory.t_ns, truth.t_ns)
    np.testing.assert_array_equal(est.trajectory.p, truth.p)
    np.testing.assert_allclose(est.trajectory.R, truth.R, atol=1e-15)
    assert est.extras["format"] == "tum" and est.extras["anchor"] == "none"
    assert est.extras["initial_state"]["source"].startswith("external result")
    json.dumps(dict(est.extras))


def test_perturbed_job_reads_its_own_seed_and_never_the_unperturbed_file(seq, tmp_path):
    pseq = perturb.apply(seq, "rot=5deg", seed=3)
    assert pseq.meta["perturbation"]["spec"] == "rot=5deg"
    truth = _frames_gt(seq)
    write_tum(tmp_path / "sinusoid-5.tum", truth)  # a per-sequence file: unperturbed only
    with pytest.raises(EstimatorFailure, match="no external result"):
        _run(pseq, dir=str(tmp_path), seed=3)
    shifted = Trajectory(truth.t_ns, truth.p + [1.0, 0.0, 0.0], truth.q_xyzw)
    write_tum(tmp_path / "analytic_sinusoid-5" / "rot=5deg" / "seed-3.tum", shifted)
    write_tum(tmp_path / "analytic_sinusoid-5" / "rot=5deg" / "seed-4.tum", truth)
    est = _run(pseq, dir=str(tmp_path), seed=3)
    np.testing.assert_array_equal(est.trajectory.p, shifted.p)
    assert est.extras["perturbation"] == "rot=5deg" and est.extras["seed"] == 3
    # the unperturbed job takes the per-sequence file
    np.testing.assert_array_equal(_run(seq, dir=str(tmp_path)).trajectory.p, truth.p)


def test_euroc_csv_with_ns_stamps_and_w_first_quaternions(seq, tmp_path):
    truth = _frames_gt(seq)
    q_wxyz = so3.quat_xyzw_to_wxyz(truth.q_xyzw)
    rows = ["#timestamp [ns],p_x,p_y,p_z,q_w,q_x,q_y,q_z,v_x,v_y,v_z"]
    rows += [f"{t}," + ",".join(repr(float(x)) for x in (*p, *q, 0.0, 0.0, 0.0))
             for t, p, q in zip(truth.t_ns, truth.p, q_wxyz, strict=True)]
    (tmp_path / "sinusoid-5.csv").write_text("\n".join(rows) + "\n")
    est = _run(seq, dir=str(tmp_path))
    assert est.extras["format"] == "euroc"
    np.testing.assert_array_equal(est.trajectory.t_ns, truth.t_ns)
    np.testing.assert_allclose(est.trajectory.q_xyzw, truth.q_xyzw, atol=1e-15)


def test_tum_with_integer_nanosecond_stamps(seq, tmp_path):
    truth = _frames_gt(seq)
    lines = [f"{t} " + " ".join(repr(float(x)) for x in (*p, *q))
             for t, p, q in zip(truth.t_ns, truth.p, truth.q_xyzw, strict=True)]
    path = tmp_path / "sinusoid-5.txt"
    # stamps near 1e9 ns are ambiguous; shift the sequence into the EuRoC era (1.4e18 ns)
    big = 1_403_715_273_000_000_000
    lines = [f"{int(ln.split()[0]) + big} " + ln.split(" ", 1)[1] for ln in lines]
    path.write_text("\n".join(lines) + "\n")
    assert detect_format(path, path.read_text()) == "tum-ns"
    late = seq.with_(imu=ImuSeries(seq.imu.t_ns + big, seq.imu.gyro, seq.imu.accel),
                     camera=seq.camera.with_stamps(seq.camera.t_ns + big),
                     groundtruth=GroundTruth(seq.groundtruth.trajectory.shift_time(big)))
    est = _run(late, dir=str(tmp_path))
    np.testing.assert_array_equal(est.trajectory.t_ns, truth.t_ns + big)


def test_camera_poses_in_camera_clock_become_imu_poses_in_imu_clock(seq, tmp_path):
    truth = _frames_gt(seq)
    cam = truth.transform_right(seq.calib.T_I_C).shift_time(seq.calib.t_offset_ns)
    write_tum(tmp_path / "sinusoid-5.tum", cam)
    est = _run(seq, dir=str(tmp_path), frame="camera", clock="camera")
    np.testing.assert_array_equal(est.trajectory.t_ns, truth.t_ns)
    np.testing.assert_allclose(est.trajectory.p, truth.p, atol=1e-12)
    np.testing.assert_allclose(est.trajectory.R, truth.R, atol=1e-12)
    # without the clock conversion the stamps are off by the time offset
    off = _run(seq, dir=str(tmp_path), frame="camera")
    assert off.trajectory.t_ns[0] == truth.t_ns[0] + seq.calib.t_offset_ns


def test_kitti_poses_take_the_frame_stamps_and_are_anchored(seq, tmp_path):
    truth = _frames_gt(seq)
    T_W_C = truth.as_matrices() @ seq.calib.T_I_C
    T_C0_C = se3.inverse(T_W_C[0]) @ T_W_C  # the KITTI convention: relative to camera 0
    write_kitti_poses(tmp_path / "sinusoid-5.txt", Trajectory.from_matrices(truth.t_ns, T_C0_C))
    est = _run(seq, dir=str(tmp_path))
    assert est.extras["format"] == "kitti"
    assert est.extras["frame"] == "camera" and est.extras["anchor"] == "first-pose"
    np.testing.assert_array_equal(est.trajectory.t_ns, seq.camera_t_imu_ns())
    np.testing.assert_allclose(est.trajectory.p, truth.p, atol=1e-9)
    np.testing.assert_allclose(est.trajectory.R, truth.R, atol=1e-9)
    assert est.extras["initial_state"]["source"].startswith("groundtruth")


def test_kitti_pose_count_must_match_the_frames(seq, tmp_path):
    truth = _frames_gt(seq).select(slice(0, 10))
    write_kitti_poses(tmp_path / "sinusoid-5.txt", truth)
    with pytest.raises(EstimatorFailure, match="10 KITTI poses, expected one per camera frame"):
        _run(seq, dir=str(tmp_path))


def test_stamps_outside_the_sequence_fail_with_a_hint(seq, tmp_path):
    truth = _frames_gt(seq).shift_time(3_600 * 10**9)
    write_tum(tmp_path / "sinusoid-5.tum", truth)
    with pytest.raises(EstimatorFailure, match="wrong clock or units"):
        _run(seq, dir=str(tmp_path))


def test_malformed_files_and_bad_params(seq, tmp_path):
    f = tmp_path / "sinusoid-5.tum"
    f.write_text("1.0 2.0 3.0\n")
    with pytest.raises(EstimatorFailure, match="3 fields separated by spaces"):
        _run(seq, dir=str(tmp_path))
    with pytest.raises(DataFormatError, match="no data lines"):
        detect_format(f, "# only a comment\n")
    write_tum(f, _frames_gt(seq))
    with pytest.raises(EstimatorFailure, match="format 'kitti' was asked for"):
        _run(seq, dir=str(tmp_path), format="kitti")
    with pytest.raises(ConfigError, match="parameter 'frame'"):
        _run(seq, dir=str(tmp_path), frame="world")


def test_candidate_paths_are_path_safe():
    paths = candidate_paths(Path("/r"), "synthetic:x/euroc-like/test-0", "rot=5deg:kappa=2", 1)
    assert paths[0] == Path("/r/synthetic_x_euroc-like_test-0/rot=5deg_kappa=2/seed-1.tum")
    assert Path("/r/test-0/rot=5deg_kappa=2/seed-1.csv") in paths
    assert not any(p.parent == Path("/r") for p in paths)  # perturbed: no per-sequence file
    assert path_safe("a/b") == "a_b"
    with pytest.raises(ConfigError):
        path_safe("//")


# --- round trip: export -> an external system -> the runner -> the calibration table ---------

RT_DATASET = "synthetic:euroc-like/test,duration=4,resolution=64x48"
RT_SEQUENCE = "test-0"


def _stand_in_external_system(export_dir: Path, result_root: Path) -> float:
    """A test double of an external VIO: reads the exported TUM files, answers with the ground
    truth at the frame times plus noise that grows with the rotation error the data carry
    (taken from the sidecar, as a real system's accuracy would degrade), and writes the
    result where the sidecar says. Returns the noise std, m."""
    from vio_bench.datasets.export import read_export_meta
    from vio_bench.datasets.textio import Column, read_table
    from vio_bench.datasets.tum import read_tum

    meta = read_export_meta(export_dir)
    rec = meta["perturbation_record"] or {}
    angle_deg = float(rec.get("draws", {}).get("rot", {}).get("angle_deg", 0.0))
    sigma = 0.01 + 0.01 * angle_deg
    t_cam = read_table(export_dir / "camera.csv", (Column("timestamp", "int"),))["timestamp"]
    t_imu = t_cam - meta["calibration"]["t_offset_ns"]
    gt = read_tum(export_dir / "groundtruth.tum")
    poses = gt.interpolate(t_imu[gt.covers(t_imu)])
    rng = np.random.default_rng(int(meta["seed"]) + int(10 * angle_deg))
    noisy = Trajectory(poses.t_ns, poses.p + rng.normal(0.0, sigma, poses.p.shape),
                       poses.q_xyzw)
    write_tum(result_root / meta["external_result"], noisy)
    return sigma


def test_external_results_round_trip_through_the_runner_into_the_table(tmp_path):
    from vio_bench.datasets.export import export_sequence
    from vio_bench.registry import EstimatorRegistry
    from vio_bench.reports.tables import build_table, render
    from vio_bench.runner import ResultsStore, perturbation_list, run_sweep

    sweep = ["rot=0,5deg"]
    results_dir = tmp_path / "external-results"
    sigma = {}
    for pert in perturbation_list(None, sweep):
        out = export_sequence(f"{RT_DATASET}/{RT_SEQUENCE}", tmp_path / "export" / pert,
                              fmt="tum", perturb=pert, seed=0)
        sigma[pert] = _stand_in_external_system(out, results_dir)
    assert sigma == {"rot=0deg": 0.01, "rot=5deg": pytest.approx(0.06)}

    reg = EstimatorRegistry()
    reg.register("external", External)
    summary = run_sweep(dataset=RT_DATASET, sequences=[RT_SEQUENCE], estimators=["external"],
                        sweeps=sweep, seeds=1, params=[f"external.dir={results_dir}"],
                        results=tmp_path / "res", jobs=1, timeout_s=300,
                        estimator_registry=reg)
    assert (summary.n_done, summary.n_failed) == (2, 0), summary.failures
    rows = {r["perturbation"]: r for r in ResultsStore(tmp_path / "res").rows()}
    for pert, r in rows.items():
        assert r["extras"]["perturbation"] == pert and r["extras"]["seed"] == 0
        assert r["extras"]["source_file"].startswith(str(results_dir))
        # ground truth plus white noise: ATE close to sqrt(3) sigma (alignment absorbs a bit)
        assert 0.6 < r["metrics"]["ate_posyaw"] / (np.sqrt(3) * sigma[pert]) < 1.2

    table = build_table(tmp_path / "res", "calibration")
    assert table.estimators == ("external",)
    assert [c.value for c in table.columns] == [0.0, 5.0]
    at0, at5 = table.cell("external", "rot=0"), table.cell("external", "rot=5")
    assert at0.values == (rows["rot=0deg"]["metrics"]["ate_posyaw"],)
    assert at5.mean > 3 * at0.mean
    text = render(table, "md")
    assert "external" in text and "5°" in text


def test_the_fingerprint_changes_when_the_results_are_replaced(tmp_path):
    import os

    est = External()
    assert est.fingerprint({}) == est.version
    (tmp_path / "euroc" / "V1").mkdir(parents=True)
    result = tmp_path / "euroc" / "V1" / "none.tum"
    result.write_text("0 0 0 0 0 0 0 1\n")
    first = est.fingerprint({"dir": str(tmp_path)})
    assert first.startswith(f"{est.version}+files.") and first == est.fingerprint(
        {"dir": str(tmp_path)})
    result.write_text("0 1 0 0 0 0 0 1\n")  # the external system was rerun
    os.utime(result, ns=(result.stat().st_atime_ns, result.stat().st_mtime_ns + 10**9))
    assert est.fingerprint({"dir": str(tmp_path)}) != first
    with pytest.raises(ConfigError, match="is not a folder"):
        est.fingerprint({"dir": str(tmp_path / "nope")})
