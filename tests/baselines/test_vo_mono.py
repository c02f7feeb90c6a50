"""Monocular VO: two-view geometry, PnP, windowed bundle adjustment, the odometry and ``vo-mono``.

Geometry pieces are checked on in-code random scenes with known poses; the odometry and the
estimator on short simulated sequences and on the real EuRoC V1_01 segment.
"""

from __future__ import annotations

import numpy as np
import pytest

from vio_bench.baselines.vo_mono import VoMono
from vio_bench.baselines.vo_mono.bundle import bundle_adjust
from vio_bench.baselines.vo_mono.geometry import solve_pnp, triangulate
from vio_bench.core import se3

F_PX = 200.0


def scene(seed: int, n_points: int = 150, n_views: int = 5):
    """Points 3-6 m in front of cameras moving sideways; returns (T_C_V (K,4,4), X (N,3))."""
    rng = np.random.default_rng(seed)
    X = rng.uniform([-2.0, -1.5, 3.0], [2.0, 1.5, 6.0], (n_points, 3))
    T = []
    for k in range(n_views):
        xi = np.r_[rng.normal(0, 0.03, 3), 0.15 * k, 0.03 * k, 0.02 * k]
        T.append(se3.inverse(se3.exp(xi)))
    return np.stack(T), X


def project(T_C_V, X):
    Xc = X @ T_C_V[:3, :3].T + T_C_V[:3, 3]
    return Xc[:, :2] / Xc[:, 2:3]


def test_triangulation_recovers_points_and_flags_bad_ones():
    T, X = scene(0)
    n0, n1 = project(T[0], X), project(T[4], X)
    tri = triangulate(T[0], T[4], n0, n1, 1.0, 1.0, F_PX)
    np.testing.assert_allclose(tri.X_V[tri.ok], X[tri.ok], atol=1e-8)
    assert tri.ok.mean() > 0.8
    # a mismatched correspondence fails the reprojection check
    n1_bad = n1.copy()
    n1_bad[:10, 1] += 20.0 / F_PX
    assert not triangulate(T[0], T[4], n0, n1_bad, 1.0, 1.0, F_PX).ok[:10].any()
    # a narrow baseline fails the ray-angle check
    narrow = triangulate(T[0], T[1], n0, project(T[1], X), 1.0, 10.0, F_PX)
    assert not narrow.ok.any()


def test_pnp_recovers_the_pose_despite_outliers():
    rng = np.random.default_rng(1)
    T, X = scene(1, n_points=120)
    z = project(T[3], X) + rng.normal(0, 0.3 / F_PX, (120, 2))
    z[:25] = rng.uniform(-0.5, 0.5, (25, 2))  # gross outliers
    res = solve_pnp(X, z, T[2], 2.0, F_PX, 100, 15)
    assert res.T_C_V is not None
    err = se3.log(res.T_C_V @ se3.inverse(T[3]))
    assert np.linalg.norm(err[:3]) < np.radians(0.3)
    assert np.linalg.norm(err[3:]) < 0.02
    assert res.inliers[25:].mean() > 0.95 and res.inliers[:25].mean() < 0.2


def test_pnp_with_too_few_points_fails_cleanly():
    T, X = scene(2, n_points=8)
    res = solve_pnp(X, project(T[1], X), None, 2.0, F_PX, 50, 15)
    assert res.T_C_V is None and not res.inliers.any()


def test_bundle_adjustment_keeps_fixed_poses_and_recovers_the_others():
    rng = np.random.default_rng(3)
    T, X = scene(3)
    kf, pt, z = [], [], []
    for k in range(T.shape[0]):
        seen = rng.random(X.shape[0]) < 0.8
        kf.append(np.full(seen.sum(), k))
        pt.append(np.flatnonzero(seen))
        z.append(project(T[k], X[seen]) + rng.normal(0, 0.2 / F_PX, (seen.sum(), 2)))
    kf, pt, z = np.concatenate(kf), np.concatenate(pt), np.concatenate(z)
    T0 = T.copy()
    for k in range(2, T.shape[0]):
        T0[k] = se3.exp(rng.normal(0, 0.01, 6)) @ T[k]
    X0 = X + rng.normal(0, 0.05, X.shape)
    res = bundle_adjust(T0, X0, kf, pt, z, 2, F_PX)
    np.testing.assert_array_equal(res.T_C_V[:2], T0[:2])
    assert res.cost_px2[1] < 0.2 * res.cost_px2[0]
    for k in range(2, T.shape[0]):
        err = se3.log(res.T_C_V[k] @ se3.inverse(T[k]))
        assert np.linalg.norm(err[:3]) < np.radians(0.2)
        assert np.linalg.norm(err[3:]) < 0.01
    assert np.median(res.obs_error_px) < 0.4


def test_params_are_prefixed_and_checked():
    params = VoMono().default_params()
    assert "init" in params
    assert all(k == "init" or k.startswith(("vo_", "frontend_")) for k in params)
    from vio_bench.core.errors import ConfigError

    with pytest.raises(ConfigError):
        VoMono().run(None, {"vo_pnp_min_inliers": "many"})  # type: ignore[arg-type]


def test_real_euroc_segment_without_parallax_is_a_failure_not_a_held_pose(euroc_v101):
    # the MAV sits still in these 4.7 s: no parallax, so no session starts; holding the
    # initial pose would score as the best row of a table (it is zero-motion's answer)
    from vio_bench.core.errors import EstimatorFailure
    from vio_bench.datasets.euroc import read_euroc

    seq = read_euroc(euroc_v101, groundtruth="groundtruth/vicon2gt_20hz.csv")
    with pytest.raises(EstimatorFailure, match="never initialised: no pose in 95 frames"):
        VoMono().run(seq, {})


# on a simulated flight ------------------------------------------------------------------
@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    """20 s of the euroc-like preset (seed 7), frames rendered once."""
    from vio_bench.core.types import CameraStream
    from vio_bench.datasets.synthetic import simulate

    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("VIO_BENCH_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "sim-cache"))
        seq = simulate("euroc-like", 7, 20.0)
        frames = np.stack([seq.camera.frame(k) for k in range(len(seq.camera))])
    cam = CameraStream(seq.camera.t_ns, frames.__getitem__, seq.camera.width, seq.camera.height)
    return seq.with_(camera=cam)


def test_a_session_starts_in_the_first_keyframe_s_frame(flight):
    from vio_bench.baselines.vo_mono import build_vo, vo_default_params
    from vio_bench.core import so3

    seq = flight
    vo = build_vo(seq, vo_default_params())
    T_W_C = seq.groundtruth.trajectory.interpolate(seq.camera.t_ns).as_matrices()
    T_W_C = T_W_C @ seq.calib.T_I_C
    for k in range(60):
        out = vo.process(seq.camera.frame(k), int(seq.camera.t_ns[k]), k)
        if out.event == "init":
            break
    else:
        pytest.fail("no session started within 3 s")
    assert out.session == 0 and out.ref_index < out.index
    assert np.linalg.norm(out.T_V_C[:3, 3]) == pytest.approx(1.0)  # the unit is this baseline
    T_true = se3.inverse(T_W_C[out.ref_index]) @ T_W_C[out.index]
    # the pair spans tens of degrees of rotation: a wrong convention would be off by as much
    # (measured 1.2 deg with the odometry's 11-px KLT window)
    assert np.degrees(so3.angle_between(out.T_V_C[:3, :3], T_true[:3, :3])) < 2.0
    cos = out.T_V_C[:3, 3] @ T_true[:3, 3] / np.linalg.norm(T_true[:3, 3])
    # a wrong convention would point it elsewhere entirely; measured 8.6 deg with the 11-px
    # KLT window (4.4 with 21 px, 10.4 with 15 px: one two-view estimate, noisy)
    assert np.degrees(np.arccos(min(cos, 1.0))) < 15.0


def test_each_pose_comes_with_its_map_points_in_the_camera_frame(flight):
    from vio_bench.baselines.vo_mono import build_vo, vo_default_params

    seq = flight
    vo = build_vo(seq, vo_default_params())
    n_checked = 0
    for k in range(80):
        out = vo.process(seq.camera.frame(k), int(seq.camera.t_ns[k]), k)
        if out.T_V_C is None:
            assert out.points_C.shape == (0, 3)
            continue
        P = out.points_C
        assert len(P) >= 15 and np.all(P[:, 2] > 0)  # in front of this camera
        if out.event == "init":
            continue
        # mapped back through the pose they are the odometry's map points
        X_V = P @ out.T_V_C[:3, :3].T + out.T_V_C[:3, 3]
        stored = np.stack(list(vo._map.points.values()))
        gap = np.min(np.linalg.norm(X_V[:, None, :] - stored[None, :, :], axis=2), axis=1)
        np.testing.assert_allclose(gap, 0.0, atol=1e-9)
        n_checked += 1
    assert n_checked > 30


def test_vo_mono_follows_a_short_flight(flight):
    from vio_bench.metrics import evaluate

    seq = flight
    est = VoMono().run(seq, {})
    np.testing.assert_array_equal(est.trajectory.t_ns, seq.camera_t_imu_ns())
    assert est.extras["n_sessions"] >= 1 and est.extras["metres_per_unit"] > 0
    assert est.extras["n_frames_without_pose"] < 40  # start-up (and any restart) only
    # measured: 0.35 m after yaw alignment, 0.10 m after a similarity alignment (scale drift)
    assert evaluate(est, seq.groundtruth, alignment="sim3")["ate_rmse"] < 0.2
    assert evaluate(est, seq.groundtruth)["ate_posyaw"] < 0.6
