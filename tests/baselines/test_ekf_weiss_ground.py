"""The ground-height measurement of ``ekf-weiss``: finding the road among the map points, its
Jacobian, and what it does to the filter's scale.

The scenes are point sets made in the test (a flat road under a forward-looking camera,
facades beside it), not rendered images; the estimator-level checks run on the simulator.
"""

from __future__ import annotations

import numpy as np
import pytest

from vio_bench.baselines.ekf_weiss import DriftNoise, EkfWeiss, NominalState, StateLayout, WeissEkf
from vio_bench.baselines.ekf_weiss.ground import (
    GroundFit,
    ground_distance,
    ground_jacobian,
    up_in_camera,
)
from vio_bench.baselines.ekf_weiss.lie import exp3
from vio_bench.baselines.ekf_weiss.propagation import ImuNoiseDiag
from vio_bench.core import se3
from vio_bench.core.errors import ConfigError
from vio_bench.core.types import GRAVITY_W, ImuNoise

UP_C = np.array([0.0, -1.0, 0.0])  # a level camera: y points down


def _road(rng, n, height, noise_rel=0.005):
    """``n`` road points ``height`` below a level camera, 5-20 ahead, 5 either side."""
    P = np.column_stack([rng.uniform(-5, 5, n), np.full(n, height), rng.uniform(5, 20, n)])
    return P * (1 + rng.normal(0, noise_rel, (n, 1)))


def _facade(rng, n, x=-6.0, y=(-5.0, 1.2)):
    """``n`` points on a wall beside the road, from above the camera to near the ground."""
    return np.column_stack([np.full(n, x), rng.uniform(*y, n), rng.uniform(5, 30, n)])


def test_the_road_is_found_among_facade_points():
    rng = np.random.default_rng(0)
    P = np.vstack([_road(rng, 12, 2.4), _facade(rng, 40), _facade(rng, 30, x=7.0)])
    fit = ground_distance(rng.permutation(P), UP_C)
    assert fit is not None
    assert fit.distance == pytest.approx(2.4, rel=0.01)
    assert 10 <= fit.n_inliers <= 14
    # the distance is along the up direction, whatever the camera's pitch
    R = exp3(np.array([np.radians(8.0), 0.0, 0.0]))
    tilted = ground_distance(P @ R.T, R @ UP_C)
    assert tilted is not None and tilted.distance == pytest.approx(fit.distance, rel=1e-9)


def test_no_road_no_fit():
    rng = np.random.default_rng(1)
    assert ground_distance(_facade(rng, 60), UP_C) is None  # walls only
    assert ground_distance(_road(rng, 4, 2.0), UP_C) is None  # too few road points
    assert ground_distance(np.zeros((0, 3)), UP_C) is None
    # one row of facade points at one height is a line along the street, not a road
    row = _facade(rng, 30, y=(1.0, 1.0))
    assert ground_distance(row, UP_C) is None
    assert ground_distance(row, UP_C, min_spread=0.0) is not None


@pytest.mark.parametrize("calib", [False, True])
def test_ground_jacobian_matches_finite_differences(calib):
    rng = np.random.default_rng(2)
    L = StateLayout(calib=calib, ground=True)
    T_I_C = se3.make(exp3(rng.normal(size=3)), rng.normal(size=3) * 0.3)
    x = NominalState(0, np.zeros(3), np.zeros(3), exp3(rng.normal(size=3) * 0.3),
                     np.zeros(3), np.zeros(3), T_I_C)
    x.lam, x.h = 2.3, 1.6
    p = rng.normal(size=3) * 5
    up_W = np.array([0.0, 0.0, 1.0])

    def distance_along_nominal_up(true: NominalState) -> float:
        """What the filter measures (along its nominal up) when ``true`` is the truth and the
        point ``p`` lies ``lambda h`` below the true camera."""
        up_nom = (x.R_W_I @ x.R_I_C).T @ up_W
        up_true = (true.R_W_I @ true.R_I_C).T @ up_W
        return true.lam * true.h + float((up_true - up_nom) @ p)

    H = ground_jacobian(x, L, p, up_W)[0]
    eps = 1e-6
    for k in range(L.dim):
        y = x.copy()
        dx = np.zeros(L.dim)
        dx[k] = eps
        y.lam += dx[L.LAM][0]
        y.h += dx[L.GH][0]
        y.R_W_I = x.R_W_I @ exp3(dx[L.TH])
        if calib:
            y.R_I_C = x.R_I_C @ exp3(dx[L.TH_IC])
        num = (distance_along_nominal_up(y) - distance_along_nominal_up(x)) / eps
        assert H[k] == pytest.approx(num, abs=1e-4), k


def _level_filter(lam: float) -> WeissEkf:
    L = StateLayout(ground=True)
    # camera z forward along the IMU's x, camera y down
    T_I_C = se3.make(np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]),
                     np.zeros(3))
    x0 = NominalState(0, np.zeros(3), np.zeros(3), np.eye(3), np.zeros(3), np.zeros(3), T_I_C)
    ekf = WeissEkf(L, x0, np.eye(L.dim) * 1e-6, ImuNoiseDiag.from_imu_noise(ImuNoise()),
                   DriftNoise(), np.asarray(GRAVITY_W))
    ekf.set_scale(lam, 1e-4)
    return ekf


def test_the_ground_height_restores_the_scale_after_a_restart():
    ekf = _level_filter(2.0)
    up_C = up_in_camera(ekf.x.T_W_C()[:3, :3], GRAVITY_W)
    np.testing.assert_allclose(up_C, [0.0, -1.0, 0.0], atol=1e-12)
    fit = GroundFit(2.0 * 1.65, 10, 1.0, np.array([0.0, 2.0 * 1.65, 20.0]))
    ekf.init_ground(fit.distance, 0.01)
    assert ekf.x.h == pytest.approx(1.65)
    ekf.set_scale(2.3, 0.2)  # a new odometry session guessed its scale 15 % too large
    for _ in range(20):
        assert ekf.update_ground(fit, 0.05, 9.0)
    assert ekf.x.lam == pytest.approx(2.0, rel=0.01)
    assert ekf.x.h == pytest.approx(1.65, rel=0.01)
    # a distance far off the prediction is gated out and changes nothing
    lam = ekf.x.lam
    far = GroundFit(3.0 * fit.distance, 10, 1.0, fit.centroid_C)
    assert not ekf.update_ground(far, 0.01, 9.0)
    assert ekf.x.lam == lam
    with pytest.raises(ValueError, match="no ground-height state"):
        WeissEkf(StateLayout(), ekf.x, np.eye(22) * 1e-6, ekf.imu_noise, DriftNoise(),
                 np.asarray(GRAVITY_W)).init_ground(1.0, 0.1)


def test_ground_params_are_checked():
    for params, field in [({"ground_height": "known"}, "ground_height.*auto, none, estimated"),
                          ({"ground_sigma_rel": 0}, "ground_sigma_rel"),
                          ({"ground_height_rw_m": -1.0}, "ground_height_rw_m"),
                          ({"ground_min_points": 2}, "ground_min_points")]:
        with pytest.raises(ConfigError, match=field):
            EkfWeiss().run(None, params)  # type: ignore[arg-type]
