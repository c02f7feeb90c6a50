"""The multi-state constraint Kalman filter (``msckf``, ``msckf-calib``).

What makes an MSCKF correct, checked on in-code geometry: the null-space projection removes
the feature; the analytic measurement and propagation Jacobians agree with finite
differences; with First-Estimates Jacobians the four unobservable directions (global position,
yaw) stay in the null space of every measurement Jacobian of a run and are carried by the
propagation. Then the estimators on short simulated sequences (the long target runs are in
``benchmarks/bench_msckf.py``).
"""

from __future__ import annotations

import numpy as np
import pytest

from vio_bench.baselines.msckf import Msckf, MsckfCalib
from vio_bench.baselines.msckf.features import (
    feature_jacobians,
    left_null_space,
    project_pose_blocks,
    triangulate,
)
from vio_bench.baselines.msckf.filter import Extrinsic, MsckfFilter
from vio_bench.baselines.msckf.propagation import (
    N_IMU,
    TH,
    ImuState,
    NoiseDensities,
    P,
    V,
    propagate,
)
from vio_bench.core import se3, so3
from vio_bench.core.errors import ConfigError, EstimatorFailure
from vio_bench.core.types import GRAVITY_W, ImuNoise, ImuSeries
from vio_bench.testing.analytic import SinusoidMotion, analytic_sequence

G = np.asarray(GRAVITY_W, float)
# a forward-looking camera on a MAV-like rig: z_C along x_I, small lever arm
T_I_C = se3.make(so3.exp(np.array([0.0, 0.0, -np.pi / 2])) @ so3.exp(np.array([-np.pi / 2, 0, 0])),
                 np.array([0.06, -0.01, 0.02]))


def _clone_poses(m: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """``m`` IMU poses along a short arc, cameras looking roughly along +x of the world."""
    rng = np.random.default_rng(seed)
    R = np.stack([so3.exp(rng.normal(0, 0.05, 3)) for _ in range(m)])
    p = np.stack([np.array([0.0, 0.1 * k, 0.02 * k]) + rng.normal(0, 0.01, 3) for k in range(m)])
    return R, p


def _observe(X: np.ndarray, R: np.ndarray, p: np.ndarray, T: np.ndarray = T_I_C) -> np.ndarray:
    R_I_C, p_I_C = T[:3, :3], T[:3, 3]
    pc = np.einsum("mji,mj->mi", R @ R_I_C, X - (p + R @ p_I_C))
    return pc[:, :2] / pc[:, 2:3]


X_TRUE = np.array([4.0, 0.3, -0.2])


def _jacobians(R, p, X, xy, T=T_I_C, R_lin=None, p_lin=None):
    R_lin = R if R_lin is None else R_lin
    p_lin = p if p_lin is None else p_lin
    return feature_jacobians(X[None], R[None], p[None], R_lin[None], p_lin[None],
                             T[:3, :3], T[:3, 3], xy[None])


# --------------------------------------------------------------------------- measurement model
def test_triangulation_recovers_the_feature_and_its_parallax():
    R, p = _clone_poses(6)
    xy = _observe(X_TRUE, R, p) + np.random.default_rng(1).normal(0, 1e-4, (6, 2))
    R_W_C = R @ T_I_C[:3, :3]
    p_W_C = p + R @ T_I_C[:3, 3]
    tri = triangulate(R_W_C[None], p_W_C[None], xy[None])
    assert tri.ok[0]
    assert np.linalg.norm(tri.p_W[0] - X_TRUE) < 0.02
    assert np.degrees(tri.parallax_rad[0]) > 1.0
    # one ray repeated: no parallax, and no solution
    same = triangulate(R_W_C[None, [0, 0, 0]], p_W_C[None, [0, 0, 0]], xy[None, [0, 0, 0]])
    assert not same.ok[0] or np.degrees(same.parallax_rad[0]) < 1e-6


def test_projected_jacobian_has_no_feature_component():
    R, p = _clone_poses(7)
    xy = _observe(X_TRUE, R, p)
    J = _jacobians(R, p, X_TRUE, xy)
    A = left_null_space(J.H_f)
    assert A.shape == (1, 14, 11)
    np.testing.assert_allclose(np.swapaxes(A, 1, 2) @ J.H_f, 0.0, atol=1e-12)
    np.testing.assert_allclose(np.swapaxes(A, 1, 2) @ A, np.eye(11)[None], atol=1e-12)
    # the projection keeps the pose information: the projected pose Jacobian has full row rank
    H_o = project_pose_blocks(A, J.H_pose)
    assert np.linalg.matrix_rank(H_o[0]) == 11


def _perturbed_residual(R, p, X, xy, T, k, dx):
    """Residual with clone ``k`` (or the feature, k = -1; the extrinsic, k = -2) moved."""
    R, p, X, T = R.copy(), p.copy(), X.copy(), T.copy()
    if k >= 0:
        R[k] = so3.exp(dx[:3]) @ R[k]
        p[k] = p[k] + dx[3:]
    elif k == -1:
        X = X + dx[:3]
    else:
        T[:3, :3] = so3.exp(dx[:3]) @ T[:3, :3]
        T[:3, 3] = T[:3, 3] + dx[3:]
    return _jacobians(R, p, X, xy, T).r[0]


def test_measurement_jacobians_match_finite_differences():
    R, p = _clone_poses(5, seed=3)
    xy = _observe(X_TRUE, R, p) + 0.002  # away from the zero residual
    J = _jacobians(R, p, X_TRUE, xy)
    r0 = J.r[0]
    eps = 1e-6
    H_pose_num = np.zeros((5, 10, 6))
    for k in range(5):
        for j in range(6):
            d = np.zeros(6)
            d[j] = eps
            H_pose_num[k, :, j] = -(_perturbed_residual(R, p, X_TRUE, xy, T_I_C, k, d) - r0) / eps
    for k in range(5):
        block = np.zeros((10, 6))
        block[2 * k:2 * k + 2] = J.H_pose[0, k]
        np.testing.assert_allclose(H_pose_num[k], block, atol=1e-5)
    H_f_num = np.stack([
        -(_perturbed_residual(R, p, X_TRUE, xy, T_I_C, -1, eps * np.eye(6)[j]) - r0) / eps
        for j in range(3)], axis=1)
    np.testing.assert_allclose(H_f_num, J.H_f[0], atol=1e-5)
    H_c_num = np.stack([
        -(_perturbed_residual(R, p, X_TRUE, xy, T_I_C, -2, eps * np.eye(6)[j]) - r0) / eps
        for j in range(6)], axis=1)
    np.testing.assert_allclose(H_c_num, J.H_calib[0], atol=1e-5)


# ----------------------------------------------------------------------------- propagation
MOTION = SinusoidMotion.default()
NOISE = NoiseDensities.from_imu_noise(ImuNoise(), 1.0)


def _samples(t0_s: float, t1_s: float, rate_hz: float = 200.0):
    ts = np.arange(t0_s, t1_s, 1.0 / rate_hz)
    w = MOTION.body_rate(ts)
    f = MOTION.specific_force(ts, G)
    return [(int(round(t * 1e9)), w[i], f[i]) for i, t in enumerate(ts)]


def _state_at(t_s: float, bg=None, ba=None) -> ImuState:
    bg = np.zeros(3) if bg is None else bg
    ba = np.zeros(3) if ba is None else ba
    return ImuState(int(round(t_s * 1e9)), MOTION.rotation(np.array([t_s]))[0],
                    MOTION.position(np.array([t_s]))[0], MOTION.velocity(np.array([t_s]))[0],
                    bg.astype(float), ba.astype(float))


def _error(a: ImuState, b: ImuState) -> np.ndarray:
    """The 15 error states taking ``b`` to ``a`` (world-frame attitude error)."""
    return np.concatenate([so3.log(a.R @ b.R.T), a.p - b.p, a.v - b.v, a.bg - b.bg,
                           a.ba - b.ba])


def _retract(x: ImuState, dx: np.ndarray) -> ImuState:
    y = x.copy()
    y.R = so3.exp(dx[TH]) @ y.R
    y.p, y.v = y.p + dx[P], y.v + dx[V]
    y.bg, y.ba = y.bg + dx[9:12], y.ba + dx[12:15]
    return y


def test_noise_free_propagation_follows_the_motion():
    x0 = _state_at(1.0)
    x1, _, _, _ = propagate(x0, _samples(1.0, 1.5, 1000.0), int(1.5e9), G, NOISE, None)
    truth = _state_at(1.5)
    assert np.linalg.norm(x1.p - truth.p) < 5e-3
    assert np.degrees(so3.angle_between(x1.R, truth.R)) < 0.05


def test_propagation_transition_matches_finite_differences():
    x0 = _state_at(2.0, np.array([0.01, -0.02, 0.005]), np.array([0.1, 0.05, -0.08]))
    samples = _samples(2.0, 2.05)
    t1 = int(2.05e9)
    x1, Phi, Q, _ = propagate(x0, samples, t1, G, NOISE, None)
    eps = 1e-6
    num = np.zeros((N_IMU, N_IMU))
    for j in range(N_IMU):
        y1, *_ = propagate(_retract(x0, eps * np.eye(N_IMU)[j]), samples, t1, G, NOISE, None)
        num[:, j] = _error(y1, x1) / eps
    np.testing.assert_allclose(Phi, num, atol=2e-4)
    assert np.all(np.linalg.eigvalsh(Q) > -1e-18)
    assert np.all(np.diag(Q)[:9] > 0)


def test_a_clone_back_in_time_is_the_earlier_pose():
    """The start frame of an image taken before its stamp is cloned back from the stamp."""
    x = _state_at(1.0)
    filt = MsckfFilter(x, np.eye(N_IMU) * 1e-4, Extrinsic(T_I_C[:3, :3], T_I_C[:3, 3]),
                       NOISE, G, P_calib=np.eye(7) * 1e-4)
    for t, w, f in _samples(0.95, 1.05):
        filt.add_imu(t, w, f)
    clone = filt.clone(back_s=0.04)
    earlier = _state_at(0.96)
    assert clone.t_ns == earlier.t_ns
    # extrapolated with the rates at the stamp: closer to the earlier pose than the pose at
    # the stamp is (to first order: this motion's rate changes by 40 % in those 40 ms)
    assert so3.angle_between(clone.R, earlier.R) < 0.3 * so3.angle_between(x.R, earlier.R)
    assert np.linalg.norm(clone.p - earlier.p) < 0.05 * np.linalg.norm(x.p - earlier.p)


def test_fej_propagation_carries_the_unobservable_directions():
    """``N(t1) = Phi N(t0)`` for position and yaw when Phi uses the first estimates."""
    x0 = _state_at(3.0, np.array([0.01, 0.0, 0.0]), np.zeros(3))
    # a first estimate that differs from the (updated) state the propagation starts from
    fej = (x0.p + np.array([0.05, -0.02, 0.01]), x0.v + np.array([0.02, 0.01, -0.03]))
    x1, Phi, _, _ = propagate(x0, _samples(3.0, 3.05), int(3.05e9), G, NOISE, fej)
    g = G / np.linalg.norm(G)

    def basis(p, v):
        N = np.zeros((N_IMU, 4))
        N[P, 0:3] = np.eye(3)
        N[TH, 3] = g
        N[P, 3] = -np.cross(p, g)
        N[V, 3] = -np.cross(v, g)
        return N

    np.testing.assert_allclose(Phi @ basis(*fej), basis(x1.p, x1.v), atol=1e-9)
    # without the first estimates the directions are not carried
    _, Phi_now, _, _ = propagate(x0, _samples(3.0, 3.05), int(3.05e9), G, NOISE, None)
    assert np.abs(Phi_now @ basis(*fej) - basis(x1.p, x1.v)).max() > 1e-3


# ------------------------------------------------------------------------- whole estimator
def _short(seed: int = 5, duration_s: float = 6.0):
    from vio_bench.datasets.synthetic import simulate

    return simulate("euroc-like", seed=seed, duration_s=duration_s, resolution=(240, 180))


@pytest.fixture(scope="module")
def short_seq():
    return _short(duration_s=4.0)


def _record_null_space(monkeypatch) -> list[float]:
    """Patch the filter's update to record ``|H N| / |H|`` for every measurement Jacobian."""
    ratios: list[float] = []
    original = MsckfFilter.update

    def update(self, H, r, sigma2):
        N = self.unobservable_basis()
        ratios.append(float(np.abs(H @ N).max() / np.abs(H).max()))
        return original(self, H, r, sigma2)

    monkeypatch.setattr(MsckfFilter, "update", update)
    return ratios


@pytest.mark.parametrize("cls", [Msckf, MsckfCalib])
def test_with_fej_the_unobservable_directions_stay_unobservable(short_seq, monkeypatch, cls):
    ratios = _record_null_space(monkeypatch)
    est = cls().run(short_seq, {})
    assert est.extras["n_updates"] == len(ratios) > 50
    assert max(ratios) < 1e-9


def test_without_fej_the_measurement_jacobians_see_the_unobservable_directions(
        short_seq, monkeypatch):
    ratios = _record_null_space(monkeypatch)
    Msckf().run(short_seq, {"fej": False})
    assert np.median(ratios) > 1e-6


def test_a_flight_is_accurate_and_beats_dead_reckoning():
    from vio_bench.baselines.imu_only import ImuOnly
    from vio_bench.metrics import evaluate

    seq = _short(seed=7, duration_s=15.0)
    est = Msckf().run(seq, {})
    ate = evaluate(est, seq.groundtruth)["ate_posyaw"]
    imu = evaluate(ImuOnly().run(seq, {}), seq.groundtruth)["ate_posyaw"]
    assert ate < 0.1, ate
    assert ate * 5 < imu, (ate, imu)
    assert est.extras["n_features_used"] > 1000


def test_calibrating_filter_estimates_the_rotation_error_and_the_offset():
    from vio_bench.metrics import evaluate
    from vio_bench.perturb import apply

    seq = apply(_short(seed=6, duration_s=20.0), "rot=10deg,dt=40ms", 0)
    est = MsckfCalib().run(seq, {})
    fixed = Msckf().run(seq, {})
    # the alignment finds the rotation and the offset, the filter keeps them, and the
    # calibrating filter beats the fixed one
    assert est.extras["aligned"]
    ex = est.extras
    assert ex["align_rot_change_deg"] == pytest.approx(10.0, abs=3 * ex["align_sigma_rot_deg"])
    assert ex["align_t_offset_ms"] == pytest.approx(40.0, abs=3 * ex["align_sigma_td_ms"])
    assert ex["calib_rot_change_deg"] == pytest.approx(10.0, abs=0.5), ex
    assert ex["t_offset_est_ms"] == pytest.approx(40.0, abs=3.0), ex
    ate = evaluate(est, seq.groundtruth)["ate_posyaw"]
    assert ate < 0.5 * evaluate(fixed, seq.groundtruth)["ate_posyaw"], ate


def test_a_filter_broken_before_the_alignment_gives_way_to_the_aligned_one(monkeypatch):
    """The first filter, on a calibration far off, may fail before the aligner answers: the
    run goes on tracking for the aligner and the aligned filter takes over; without the
    alignment the failure ends the run."""
    from vio_bench.baselines.msckf import estimator as mod
    from vio_bench.core.errors import EstimatorFailure
    from vio_bench.perturb import apply

    seq = apply(_short(seed=6, duration_s=12.0), "rot=10deg", 0)
    check = mod._Run._check_state

    def fails_unaligned(self):
        if self.alignment is None and len(self.feature_counts) >= 8:
            raise EstimatorFailure("diverged: a stand-in failure of the unaligned filter")
        check(self)

    monkeypatch.setattr(mod._Run, "_check_state", fails_unaligned)
    est = MsckfCalib().run(seq, {})
    assert est.extras["aligned"]
    assert len(est.trajectory) == len(seq.camera)  # a pose per frame: none lost in the gap
    ex = est.extras
    assert ex["align_rot_change_deg"] == pytest.approx(10.0, abs=3 * ex["align_sigma_rot_deg"])
    assert ex["calib_rot_change_deg"] == pytest.approx(10.0, abs=1.5)
    with pytest.raises(EstimatorFailure, match="stand-in failure"):
        MsckfCalib().run(seq, {"align": False})


def _standing_still(duration_s: float = 3.0):
    """A simulated room seen by a camera that does not move: its first frame repeated, the
    IMU reading gravity alone, the ground truth constant (noise-free IMU)."""
    from vio_bench.core.trajectory import Trajectory
    from vio_bench.core.types import CameraStream, GroundTruth

    seq = _short(duration_s=1.0)
    T0 = seq.initial_state().T_W_I
    image = seq.camera.frame(0)
    t_imu = np.arange(0, int(duration_s * 1e9), 5_000_000, dtype=np.int64)
    f = T0[:3, :3].T @ (-np.asarray(seq.calib.gravity_W, float))
    imu = ImuSeries(t_imu, np.zeros((len(t_imu), 3)), np.tile(f, (len(t_imu), 1)))
    t_cam = np.arange(0, int(duration_s * 1e9), 50_000_000, dtype=np.int64)
    camera = CameraStream(t_cam, lambda k: image, seq.camera.width, seq.camera.height)
    n = len(t_imu)
    q = so3.matrix_to_quat(T0[:3, :3])
    gt = GroundTruth(Trajectory(t_imu, np.tile(T0[:3, 3], (n, 1)), np.tile(q, (n, 1))),
                     np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3)))
    return seq.with_(imu=imu, camera=camera, groundtruth=gt)


def test_standing_still_is_a_zero_velocity_update():
    seq = _standing_still()
    # a wrong accelerometer bias makes dead reckoning drift; the zero-velocity updates hold
    # the filter in place
    biased = seq.with_(imu=ImuSeries(seq.imu.t_ns, seq.imu.gyro, seq.imu.accel + 0.05))
    on = Msckf().run(biased, {})
    off = Msckf().run(biased, {"zupt": False})
    assert on.extras["n_zupt"] > 30
    assert off.extras["n_zupt"] == 0
    drift_on = np.linalg.norm(on.trajectory.p[-1] - on.trajectory.p[0])
    drift_off = np.linalg.norm(off.trajectory.p[-1] - off.trajectory.p[0])
    assert drift_on < 0.01 < 0.1 < drift_off, (drift_on, drift_off)


def test_blank_images_fail_as_lost_tracking():
    seq = analytic_sequence(SinusoidMotion.random(11), 2.0, resolution=(160, 120))
    with pytest.raises(EstimatorFailure, match="lost tracking"):
        Msckf().run(seq, {"max_lost_frames": 5})


def test_a_covariance_that_is_not_positive_definite_is_a_failure():
    x = _state_at(1.0)
    filt = MsckfFilter(x, -np.eye(N_IMU) * 1e-4, None, NOISE, G)  # type: ignore[arg-type]
    H = np.zeros((3, N_IMU))
    H[:, 3:6] = np.eye(3)
    with pytest.raises(EstimatorFailure, match="positive definite"):
        filt.update(H, np.zeros(3), 1e-6)


def test_params_are_documented_and_checked():
    for cls in (Msckf, MsckfCalib):
        est = cls()
        assert set(est.describe_params()) == set(est.default_params())
        with pytest.raises(ConfigError, match="no_such_key"):
            est.check_params({"no_such_key": 1})
        with pytest.raises(ConfigError, match="max_clones"):
            est.check_params({"max_clones": "2"})
        assert est.check_params({"max_clones": "15"})["max_clones"] == 15
    assert "calib_sigma_rot_deg" in MsckfCalib().default_params()
    assert "calib_sigma_rot_deg" not in Msckf().default_params()
