"""Export of (perturbed) sequences: lossless EuRoC round trip, TUM files, provenance sidecar."""

from __future__ import annotations

import json

import numpy as np
import pytest

from vio_bench import perturb
from vio_bench.core.errors import ConfigError, DataFormatError, PerturbSpecError
from vio_bench.datasets.asl_read import read_imu_csv
from vio_bench.datasets.check import check_sequence_folder, format_findings
from vio_bench.datasets.euroc import read_euroc
from vio_bench.datasets.export import (
    META_FILE,
    export_sequence,
    external_result_relpath,
    read_export_meta,
)
from vio_bench.datasets.resolve import load_sequence
from vio_bench.datasets.textio import Column, read_table
from vio_bench.datasets.tum import read_tum

# short, small and distorted, so the calibration round trip covers distortion too
SOURCE = "synthetic:euroc-like/test,duration=3,resolution=160x120,distortion=1/test-0"
PERTURB = "rot=5deg,dt=5ms,imu-noise=2,image-noise=2,frame-drop=0.1"
SEED = 7


@pytest.fixture(scope="module")
def sim_cache(tmp_path_factory):
    """The simulator cache in the session's temp dir also for these module-scoped fixtures
    (the autouse per-test setting is not yet active when they are made)."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("VIO_BENCH_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "vio-bench-cache"))
        yield


@pytest.fixture(scope="module")
def expected(sim_cache):
    """The sequence a sweep job with PERTURB and SEED sees."""
    return perturb.apply(load_sequence(SOURCE), PERTURB, seed=SEED)


@pytest.fixture(scope="module")
def exported(tmp_path_factory, sim_cache):
    out = tmp_path_factory.mktemp("export") / "seq"
    assert export_sequence(SOURCE, out, perturb=PERTURB, seed=SEED) == out
    return out


def _assert_calibration_equal(a, b):
    assert np.array_equal(a.T_I_C, b.T_I_C)
    assert a.camera == b.camera
    assert a.t_offset_ns == b.t_offset_ns and a.imu_noise == b.imu_noise
    assert a.imu_rate_hz == b.imu_rate_hz and a.camera_rate_hz == b.camera_rate_hz
    assert np.array_equal(a.gravity_W, b.gravity_W)


def test_euroc_export_reads_back_losslessly(exported, expected):
    back = read_euroc(exported)
    # IMU bit-identical (perturbed: rotated and noised), stamps exact
    for name in ("t_ns", "gyro", "accel"):
        assert getattr(back.imu, name).tobytes() == getattr(expected.imu, name).tobytes(), name
    assert not np.array_equal(back.imu.gyro, load_sequence(SOURCE).imu.gyro)
    # camera stamps shifted by dt, dropped frames gone, images identical (noised)
    np.testing.assert_array_equal(back.camera.t_ns, expected.camera.t_ns)
    assert len(back.camera) < len(load_sequence(SOURCE).camera)
    for k in range(len(back.camera)):
        assert np.array_equal(back.camera.frame(k), expected.camera.frame(k)), k
    # the NOMINAL calibration, untouched by the perturbation
    _assert_calibration_equal(back.calib, expected.calib)
    _assert_calibration_equal(back.calib, load_sequence(SOURCE).calib)
    gt, ref = back.groundtruth, expected.groundtruth
    np.testing.assert_array_equal(gt.trajectory.t_ns, ref.trajectory.t_ns)
    np.testing.assert_array_equal(gt.trajectory.p, ref.trajectory.p)
    np.testing.assert_allclose(gt.trajectory.q_xyzw, ref.trajectory.q_xyzw, atol=1e-15)
    for name in ("v_W", "gyro_bias", "accel_bias"):
        np.testing.assert_array_equal(getattr(gt, name), getattr(ref, name))


def test_a_car_stays_a_car_through_the_export(exported, tmp_path, caplog):
    car = "synthetic:kitti-like/test,duration=2,resolution=124x38/test-0"
    out = export_sequence(car, tmp_path / "car")
    back = read_euroc(out)
    np.testing.assert_array_equal(back.vehicle_forward_axis(),
                                  load_sequence(car).vehicle_forward_axis())
    assert read_euroc(exported).vehicle_forward_axis() is None  # a MAV stays one
    (out / META_FILE).write_text("{broken")
    with caplog.at_level("WARNING"):
        assert read_euroc(out).vehicle_forward_axis() is None
    assert "ignoring the export sidecar" in caplog.text and "not JSON" in caplog.text


def test_exported_folder_passes_the_linter(exported):
    findings = check_sequence_folder(exported)
    errors = [f for f in findings if f.severity == "error"]
    assert not errors, format_findings(findings)


def test_sidecar_records_the_provenance(exported, expected):
    meta = read_export_meta(exported)
    assert meta == json.loads((exported / META_FILE).read_text())
    assert meta["source"] == SOURCE and meta["format"] == "euroc"
    assert meta["sequence_id"] == expected.id
    assert meta["perturbation"] == perturb.parse(PERTURB).canonical() and meta["seed"] == SEED
    rec = meta["perturbation_record"]
    assert rec["seed"] == SEED and rec["spec"] == meta["perturbation"]
    axis = expected.meta["perturbation"]["draws"]["rot"]
    assert rec["draws"]["rot"] == json.loads(json.dumps(axis))  # the drawn axis, exactly
    assert meta["calibration"]["T_I_C"] == expected.calib.T_I_C.tolist()
    assert meta["external_result"] == external_result_relpath(expected.id,
                                                              meta["perturbation"], SEED)
    assert meta["counts"]["frames"] == len(expected.camera)
    assert meta["source_meta"]["dataset"] == "synthetic"


def test_tum_export(tmp_path, expected):
    out = export_sequence(SOURCE, tmp_path / "tum", fmt="tum", perturb=PERTURB, seed=SEED)
    assert sorted(p.name for p in out.iterdir()) == ["camera.csv", "groundtruth.tum",
                                                      "imu.csv", META_FILE]
    imu = read_imu_csv(out / "imu.csv")
    for name in ("t_ns", "gyro", "accel"):
        assert getattr(imu, name).tobytes() == getattr(expected.imu, name).tobytes(), name
    gt = read_tum(out / "groundtruth.tum")
    ref = expected.groundtruth.trajectory
    np.testing.assert_array_equal(gt.t_ns, ref.t_ns)
    np.testing.assert_array_equal(gt.p, ref.p)
    np.testing.assert_allclose(gt.q_xyzw, ref.q_xyzw, atol=1e-15)
    stamps = read_table(out / "camera.csv", (Column("timestamp", "int"),))["timestamp"]
    np.testing.assert_array_equal(stamps, expected.camera.t_ns)
    assert read_export_meta(out)["format"] == "tum"


def test_unperturbed_export_of_a_folder_is_a_copy(tmp_path, exported):
    out = export_sequence(str(exported), tmp_path / "again")
    a, b = read_euroc(exported), read_euroc(out)
    assert a.imu.gyro.tobytes() == b.imu.gyro.tobytes()
    assert np.array_equal(a.camera.frame(3), b.camera.frame(3))
    meta = read_export_meta(out)
    assert meta["perturbation"] == "none" and meta["perturbation_record"] is None
    assert meta["external_result"].endswith("/none/seed-0.tum")


def test_export_errors(tmp_path, exported):
    with pytest.raises(ConfigError, match="unknown export format 'kitti'"):
        export_sequence(SOURCE, tmp_path / "a", fmt="kitti")
    with pytest.raises(PerturbSpecError):
        export_sequence(SOURCE, tmp_path / "b", perturb="rot=5")  # units are required
    with pytest.raises(ConfigError, match="not empty"):
        export_sequence(str(exported), exported)
    with pytest.raises(ConfigError, match="neither a folder nor a dataset spec"):
        export_sequence("nosuchdataset:x/y", tmp_path / "c")
    with pytest.raises(DataFormatError, match="no export sidecar"):
        read_export_meta(tmp_path)
