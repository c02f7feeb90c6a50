"""gtsam-vio and gtsam-vio-calib: parameters, factors, the back-end on synthetic tracks, real
EuRoC data, perturbed calibration, failure handling and causality."""

from __future__ import annotations

import json

import numpy as np
import pytest

gtsam = pytest.importorskip("gtsam")

from vio_bench.baselines.frontend import (  # noqa: E402
    FrontendParams,
    TrackedFrame,
    TrackingStats,
)
from vio_bench.baselines.gtsam_vio import GtsamVio, GtsamVioCalib  # noqa: E402
from vio_bench.baselines.gtsam_vio.backend import SlidingWindowSmoother  # noqa: E402
from vio_bench.baselines.gtsam_vio.calib import composed_pose_prior  # noqa: E402
from vio_bench.baselines.gtsam_vio.imu import preintegration_params  # noqa: E402
from vio_bench.baselines.gtsam_vio.landmarks import triangulate  # noqa: E402
from vio_bench.baselines.gtsam_vio.params import (  # noqa: E402
    BACKEND_DOCS,
    FRONTEND_DOCS,
    BackendParams,
    params_doc,
    split_params,
)
from vio_bench.baselines.gtsam_vio.pipeline import VioPipeline  # noqa: E402
from vio_bench.baselines.imu_only import ImuOnly  # noqa: E402
from vio_bench.core import se3, so3  # noqa: E402
from vio_bench.core.errors import ConfigError, EstimatorFailure  # noqa: E402
from vio_bench.core.events import ImuEvent, event_stream  # noqa: E402
from vio_bench.core.trajectory import Trajectory  # noqa: E402
from vio_bench.core.types import ImuNoise, ImuSeries, PinholeCamera  # noqa: E402
from vio_bench.metrics import evaluate  # noqa: E402
from vio_bench.testing.analytic import SinusoidMotion, analytic_sequence  # noqa: E402

FAST_FE = {"keyframe_max_interval_s": 0.5, "keyframe_min_parallax_px": 20.0}


# ------------------------------------------------------------------------------ parameters
def test_every_parameter_is_documented_and_json():
    p = GtsamVio().default_params()
    json.dumps(p)
    assert set(p) == {"init"} | set(FRONTEND_DOCS) | set(BACKEND_DOCS)
    assert list(GtsamVio().describe_params()) == list(p)
    lines = params_doc().splitlines()
    assert [line.split(" ", 1)[0] for line in lines] == list(p)
    assert GtsamVioCalib().default_params() == p


def test_parameters_from_strings_and_bad_values():
    est = GtsamVio()
    merged = {**est.default_params(), "window_keyframes": 5, "max_features": 90}
    fe, be = split_params(merged)
    assert fe.max_features == 90 and be.window_keyframes == 5
    with pytest.raises(ConfigError):
        BackendParams(robust_kernel="tukey")
    with pytest.raises(ConfigError, match="unknown parameter"):
        est.run(_tiny_blank(), {"no_such_key": 1})


def test_preintegration_takes_squared_continuous_densities():
    from vio_bench.core.types import Calibration

    noise = ImuNoise(1e-3, 2e-4, 3e-2, 4e-3)
    calib = Calibration(np.eye(4), PinholeCamera(32, 24, 20, 20, 16, 12), imu_noise=noise)
    p = preintegration_params(calib, BackendParams(imu_noise_scale=2.0))
    np.testing.assert_allclose(np.diag(p.getGyroscopeCovariance()), (2e-3) ** 2)
    np.testing.assert_allclose(np.diag(p.getAccelerometerCovariance()), (6e-2) ** 2)
    np.testing.assert_allclose(np.diag(p.getBiasOmegaCovariance()), (4e-4) ** 2)
    np.testing.assert_allclose(np.diag(p.getBiasAccCovariance()), (8e-3) ** 2)
    np.testing.assert_allclose(np.asarray(p.n_gravity), calib.gravity_W)
    p2 = preintegration_params(calib, BackendParams(gyro_noise_density=5e-3))
    np.testing.assert_allclose(np.diag(p2.getGyroscopeCovariance()), (5e-3) ** 2)


# ------------------------------------------------------------------------------ factors
def test_composed_pose_prior_jacobians_match_numerical_ones():
    rng = np.random.default_rng(1)
    A, B, M = (gtsam.Pose3.Expmap(rng.normal(size=6) * 0.5) for _ in range(3))
    f = composed_pose_prior(1, 2, M, gtsam.noiseModel.Unit.Create(6))
    v = gtsam.Values()
    v.insert(1, A)
    v.insert(2, B)
    J = f.linearize(v).jacobian()[0]

    def err(a, b):
        return gtsam.Pose3.Logmap(M.inverse().compose(a.compose(b)))

    e0, h = err(A, B), 1e-6
    Jn = np.zeros((6, 12))
    for i in range(12):
        d = np.zeros(6)
        d[i % 6] = h
        Jn[:, i] = (err(A.retract(d), B) if i < 6 else err(A, B.retract(d))) - e0
    np.testing.assert_allclose(J, Jn / h, atol=1e-5)
    assert f.error(v) > 0.1  # the poses do not satisfy it


def test_triangulation_recovers_a_point_and_rejects_bad_geometry():
    X = np.array([0.3, -0.2, 4.0])
    Ts = np.stack([se3.make(so3.exp(np.array([0, 0.05 * i, 0])), [0.2 * i, 0, 0])
                   for i in range(3)])
    p_C = np.stack([se3.transform_points(se3.inverse(T), X[None])[0] for T in Ts])
    norm = p_C[:, :2] / p_C[:, 2:]
    kw = dict(min_parallax_deg=1.0, min_depth_m=0.1, max_depth_m=100.0, max_error_norm=0.01)
    tri = triangulate(Ts, norm, **kw)
    assert tri.ok and tri.parallax_deg > 5
    np.testing.assert_allclose(tri.point_W, X, atol=1e-9)
    assert triangulate(Ts[:1].repeat(2, 0), norm[:1].repeat(2, 0), **kw).reason == "parallax"
    assert not triangulate(Ts, norm + [[0.05, 0], [0, 0], [0, 0]], **kw).ok


# ------------------------------------------------------------------------------ synthetic tracks
R_I_C = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def _track_scenario(duration_s: float, rot_err_deg: float = 0.0, seed: int = 0):
    """Closed-form motion in a room of point landmarks, noisy IMU, ideal tracked features.

    With ``rot_err_deg`` the IMU is physically rotated by that angle (about a random axis)
    against the calibration handed over, as the ``rot`` perturbation does.
    """
    rng = np.random.default_rng(seed)
    seq = analytic_sequence(SinusoidMotion.default(), duration_s, resolution=(320, 240))
    cam = PinholeCamera(320, 240, 200.0, 200.0, 159.5, 119.5)
    calib = seq.calib.with_(camera=cam, T_I_C=se3.make(R_I_C, [0.05, 0.0, 0.02]))
    n, dt = calib.imu_noise, 1.0 / 200.0
    g = seq.imu.gyro + rng.normal(0, n.gyro_noise_density / np.sqrt(dt), seq.imu.gyro.shape)
    a = seq.imu.accel + rng.normal(0, n.accel_noise_density / np.sqrt(dt), seq.imu.accel.shape)
    if rot_err_deg:
        axis = rng.normal(size=3)
        R_I_S = so3.exp(axis / np.linalg.norm(axis) * np.radians(rot_err_deg))
        g, a = g @ R_I_S, a @ R_I_S  # readings in the rotated sensor frame S
    seq = seq.with_(imu=ImuSeries(seq.imu.t_ns, g, a), calib=calib)
    centre, half = np.array([0.5, -0.3, 1.5]), np.array([5.0, 5.0, 2.5])
    pts = rng.uniform(-1, 1, (1200, 3)) * half
    face = rng.integers(0, 6, 1200)
    pts[np.arange(1200), face // 2] = half[face // 2] * np.where(face % 2, 1, -1)
    pts += centre
    T_W_I = seq.groundtruth.trajectory.interpolate(seq.camera_t_imu_ns()).as_matrices()
    frames = []
    for k, t in enumerate(seq.camera_t_imu_ns()):
        p_C = se3.transform_points(se3.inverse(T_W_I[k] @ calib.T_I_C), pts)
        z = p_C[:, 2]
        nrm = p_C[:, :2] / np.where(z > 0.3, z, 1.0)[:, None]
        px = nrm * 200.0 + [159.5, 119.5]
        ok = (z > 0.3) & np.all((px > 5) & (px < [315, 235]), axis=1)
        ids = np.flatnonzero(ok)[:150]
        nn = nrm[ids] + rng.normal(0, 0.5 / 200.0, (ids.size, 2))
        st = TrackingStats(ids.size, ids.size, 0, 0, 0, 0, 1.0, 0.0)
        frames.append(TrackedFrame(int(t), k, ids.astype(np.int64), nn * 200.0 + [159.5, 119.5],
                                   nn, np.zeros(ids.size, np.int64), st))
    return seq, frames


def _run_tracks(seq, frames, calib: bool = False, **backend):
    pipe = VioPipeline(seq.calib, seq.initial_state(), FrontendParams(**FAST_FE),
                       BackendParams(**backend), estimate_extrinsic=calib)
    t, T = [], []
    for ev in event_stream(seq):
        if isinstance(ev, ImuEvent):
            pipe.on_imu(ev.t_ns, ev.gyro, ev.accel)
        else:
            st = pipe.on_features(frames[ev.index])
            t.append(ev.t_ns)
            T.append(st.T_W_I)
    return Trajectory.from_matrices(np.array(t), np.array(T)), pipe


@pytest.fixture(scope="module")
def scenario():
    return _track_scenario(10.0)


def test_backend_on_ideal_tracks_beats_dead_reckoning(scenario):
    seq, frames = scenario
    traj, pipe = _run_tracks(seq, frames)
    vio = evaluate(traj, seq.groundtruth)
    imu = evaluate(ImuOnly().run(seq, {}), seq.groundtruth)
    assert len(traj) == len(seq.camera)
    # 10 s of a good IMU drifts only ~0.1 m, so the margin here is modest; the 60 s
    # simulator sequences (slow tests) check the 10x margin
    assert vio["ate_posyaw"] < 0.03, vio["ate_posyaw"]
    assert vio["ate_posyaw"] * 4 < imu["ate_posyaw"]
    assert vio["are_posyaw_deg"] < 0.5
    sm = pipe.smoother
    assert sm.n_landmarks_created > 100 and sm.n_keyframes == sm.params.window_keyframes
    # biases stay near the truth (zero)
    assert np.linalg.norm(sm.latest.gyro_bias) < 0.002
    assert np.linalg.norm(sm.latest.accel_bias) < 0.05


def test_calib_variant_recovers_a_10deg_extrinsic_error():
    seq0, fr0 = _track_scenario(10.0, 0.0, seed=3)
    seq, fr = _track_scenario(10.0, 10.0, seed=3)
    ate0 = evaluate(_run_tracks(seq0, fr0, calib=True)[0], seq0.groundtruth)["ate_posyaw"]
    traj, pipe = _run_tracks(seq, fr, calib=True)
    ate10 = evaluate(traj, seq.groundtruth)["ate_posyaw"]
    rot, _ = pipe.smoother.cam.change(pipe.smoother.values)
    assert rot == pytest.approx(10.0, abs=1.0)
    assert ate10 < 2 * max(ate0, 0.01), (ate0, ate10)
    # the fixed-extrinsic estimator is hurt by the same error: worse, or a reasoned failure
    try:
        ate_fixed = evaluate(_run_tracks(seq, fr)[0], seq.groundtruth)["ate_posyaw"]
    except EstimatorFailure as exc:
        assert exc.reason
    else:
        assert ate_fixed > 2 * ate10


def test_smoother_turns_gtsam_errors_into_failures(scenario, monkeypatch):
    seq, frames = scenario
    sm = SlidingWindowSmoother(seq.calib, seq.initial_state(), BackendParams())

    class Broken:
        def __init__(self, *a, **k):
            pass

        def optimize(self):
            raise RuntimeError("Indeterminant linear system detected while working near x0")

    monkeypatch.setattr(gtsam, "LevenbergMarquardtOptimizer", Broken)
    with pytest.raises(EstimatorFailure, match="indeterminate"):
        sm.add_keyframe(frames[0].t_ns, frames[0])


def test_divergence_is_a_failure(scenario):
    seq, frames = scenario
    with pytest.raises(EstimatorFailure, match="diverged"):
        _run_tracks(seq, frames, max_speed_mps=0.05)


# ------------------------------------------------------------------------------ whole estimator
def _tiny_blank():
    return analytic_sequence(SinusoidMotion.random(11), 2.0, resolution=(160, 120))


def test_blank_images_fail_as_lost_tracking():
    with pytest.raises(EstimatorFailure, match="lost tracking"):
        GtsamVio().run(_tiny_blank(), {"max_lost_frames": 5})


def _v101(euroc_v101):
    from vio_bench.datasets.euroc import read_euroc

    return read_euroc(euroc_v101, groundtruth=euroc_v101 / "groundtruth" / "vicon2gt_20hz.csv")


@pytest.fixture(scope="module")
def v101(euroc_v101):
    return _v101(euroc_v101)


@pytest.mark.parametrize("cls", [GtsamVio, GtsamVioCalib])
def test_real_v101_segment(v101, cls):
    est = cls()
    e = est.run(v101, {})
    assert e.status == "ok"
    np.testing.assert_array_equal(e.trajectory.t_ns, v101.camera_t_imu_ns())
    vio = evaluate(e, v101.groundtruth)
    imu = evaluate(ImuOnly().run(v101, {}), v101.groundtruth)
    assert vio["ate_posyaw"] <= 0.05, vio["ate_posyaw"]
    assert vio["ate_posyaw"] < imu["ate_posyaw"]
    ex = e.extras
    json.dumps(dict(ex))
    assert ex["initial_state"]["source"] == "groundtruth"
    assert ex["estimate_extrinsic"] is (cls is GtsamVioCalib)
    assert len(ex["T_I_C_est"]) == 16
    assert {"frontend", "backend", "total"} <= set(e.timing)
    if cls is GtsamVio:
        assert ex["calib_rot_change_deg"] == 0.0


def test_v101_is_causal(v101):
    """Poses up to a cut are the same when the data after the cut does not exist."""
    t_all = v101.camera_t_imu_ns()
    t_cut = int(t_all[40]) + 1_234_567
    keep = t_all <= t_cut
    part = v101.with_(imu=v101.imu.slice_time(None, t_cut), camera=v101.camera.select(keep))
    full = GtsamVio().run(v101, {}).trajectory.slice_time(None, t_cut)
    cut = GtsamVio().run(part, {}).trajectory
    np.testing.assert_array_equal(cut.t_ns, full.t_ns)
    np.testing.assert_allclose(cut.p, full.p, atol=1e-9, rtol=0)


def test_registry_creates_both_variants():
    from vio_bench.registry import default_estimators

    reg = default_estimators()
    for name in ("gtsam-vio", "gtsam-vio-calib"):
        assert name in reg.names()
        assert reg.create(name).name == name


# ------------------------------------------------------------------------------ simulator
def _simulate(seed: int, duration_s: float):
    synthetic = pytest.importorskip("vio_bench.datasets.synthetic")
    return synthetic.simulate("euroc-like", seed, duration_s)


def test_short_simulated_flight():
    seq = _simulate(7, 8.0)
    e = GtsamVio().run(seq, {})
    np.testing.assert_array_equal(e.trajectory.t_ns, seq.camera_t_imu_ns())
    vio = evaluate(e, seq.groundtruth)
    imu = evaluate(ImuOnly().run(seq, {}), seq.groundtruth)
    # 8 s is short for dead reckoning to go far; the 60 s test split checks the 10x margin
    assert vio["ate_posyaw"] < 0.06, vio["ate_posyaw"]
    assert vio["ate_posyaw"] * 2 < imu["ate_posyaw"]
    assert e.extras["n_landmarks_created"] > 100
    assert e.extras["mean_features"] > 80


@pytest.fixture(scope="module")
def test_split():
    synthetic = pytest.importorskip("vio_bench.datasets.synthetic")
    ds = synthetic.open_dataset(None)
    return [ds.load(name) for name in ds.sequence_names()]


@pytest.mark.slow
def test_default_test_split_accuracy(test_split):
    assert len(test_split) >= 2
    for seq in test_split:
        vio = evaluate(GtsamVio().run(seq, {}), seq.groundtruth)["ate_posyaw"]
        imu = evaluate(ImuOnly().run(seq, {}), seq.groundtruth)["ate_posyaw"]
        assert vio <= 0.10, (seq.id, vio)
        assert vio * 10 <= imu, (seq.id, vio, imu)


@pytest.mark.slow
def test_rotation_error_degrades_fixed_but_not_calib_variant(test_split):
    from vio_bench.perturb import apply

    seq = test_split[0]
    e0 = GtsamVioCalib().run(seq, {})
    ate0 = evaluate(e0, seq.groundtruth)["ate_posyaw"]
    pert = apply(seq, "rot=10deg", 0)
    e10 = GtsamVioCalib().run(pert, {})
    ate10 = evaluate(e10, pert.groundtruth)["ate_posyaw"]
    assert ate10 <= 2 * ate0, (ate0, ate10)
    assert e10.extras["calib_rot_change_deg"] == pytest.approx(10.0, abs=1.0)
    fixed0 = evaluate(GtsamVio().run(seq, {}), seq.groundtruth)["ate_posyaw"]
    try:
        fixed10 = evaluate(GtsamVio().run(pert, {}), pert.groundtruth)["ate_posyaw"]
    except EstimatorFailure as exc:
        assert exc.reason
    else:
        assert fixed10 > 3 * fixed0, (fixed0, fixed10)
