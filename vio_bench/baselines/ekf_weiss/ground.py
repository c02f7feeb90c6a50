"""The camera's height above the ground as a measurement of the visual scale.

A car's camera is bolted to a body that rides on its wheels: its height above the road
stays constant to a few millimetres, while a monocular odometry's unit of length drifts.
The odometry's map points on the road, seen from the current camera, lie a distance ``d``
(VO units) below it; with ``h`` the camera's height in metres and ``lambda`` the visual
scale (VO units per metre), ``d = lambda * h``. The filter keeps ``h`` as a state, unknown
at the start (it is initialised from the first measurement and the scale of that moment),
so the constraint assumes no mounting height, only that it does not change: the scale
information the IMU gives early on is kept in ``h`` and carried forward, instead of being
forgotten by the scale's random walk. This is the ground-plane cue of monocular driving
odometry (e.g. LIBVISO2's monocular mode, which assumes a known height and pitch).

Ground points: the map points below the camera (along gravity, from the filter's attitude)
whose rays point at least ``min_depression_deg`` below the horizon; the densest cluster of
their depths below the camera (within ``inlier_rel``) is the road, provided it has
``min_points`` members spread across the direction of travel (a row of points along one
facade, at one height, is a line, not a road). Gravity, not a fitted plane, gives the
normal: with a handful of points a fitted normal is noisier than the filter's attitude.

Convention: camera frame C, VO units; ``up_C`` the unit vector opposite gravity in C.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vio_bench.baselines.ekf_weiss.lie import skew
from vio_bench.baselines.ekf_weiss.state import NominalState, StateLayout


@dataclass(frozen=True)
class GroundFit:
    """A ground distance found among the map points.

    Attributes:
        distance: camera height above the ground points, VO units.
        n_inliers: points in the ground cluster.
        spread: lateral standard deviation of the cluster over ``distance``.
        centroid_C: ``(3,)`` mean of the cluster's points in the camera frame, VO units
            (where the distance depends on the attitude: see :func:`ground_jacobian`).
    """

    distance: float
    n_inliers: int
    spread: float
    centroid_C: np.ndarray


def ground_distance(
    points_C: np.ndarray,
    up_C: np.ndarray,
    min_points: int = 5,
    inlier_rel: float = 0.03,
    min_depression_deg: float = 3.0,
    min_spread: float = 0.25,
) -> GroundFit | None:
    """The camera's distance above the ground points among ``points_C``, or ``None``.

    Args:
        points_C: ``(N, 3)`` map points in the camera frame.
        up_C: ``(3,)`` the up direction (opposite gravity) in the camera frame.
        min_points: fewest points a ground cluster must have.
        inlier_rel: a point belongs to a cluster when its depth below the camera is within
            this fraction of the cluster's.
        min_depression_deg: smallest angle below the horizon of a candidate's ray (far points
            near the horizon say little about their height).
        min_spread: smallest lateral standard deviation of the cluster, as a fraction of the
            distance (the horizontal extent across the camera's viewing direction).

    Returns:
        The fit, or ``None`` when no cluster passes the checks.
    """
    P = np.asarray(points_C, dtype=float).reshape(-1, 3)
    up = np.asarray(up_C, dtype=float)
    up = up / np.linalg.norm(up)
    if len(P) < min_points:
        return None
    depth = -(P @ up)
    rng = np.linalg.norm(P, axis=1)
    cand = (depth > 0) & (depth > rng * np.sin(np.radians(min_depression_deg)))
    if cand.sum() < min_points:
        return None
    d, Pc = depth[cand], P[cand]
    members = np.abs(d[None, :] - d[:, None]) < inlier_rel * d[:, None]
    counts = members.sum(axis=1)
    best = int(np.argmax(counts))
    if counts[best] < min_points:
        return None
    inl = members[best]
    distance = float(np.median(d[inl]))
    # lateral extent: across the horizontal viewing direction
    forward = np.array([0.0, 0.0, 1.0]) - up[2] * up
    if np.linalg.norm(forward) < 1e-6:
        return None  # looking straight down or up: no horizontal viewing direction
    forward /= np.linalg.norm(forward)
    lateral = np.cross(up, forward)
    spread = float(np.std(Pc[inl] @ lateral)) / distance
    if spread < min_spread:
        return None
    return GroundFit(distance, int(inl.sum()), spread, Pc[inl].mean(axis=0))


def ground_jacobian(x: NominalState, layout: StateLayout, centroid_C: np.ndarray,
                    up_W: np.ndarray) -> np.ndarray:
    """``(1, layout.dim)`` Jacobian of the ground distance w.r.t. the error state.

    The distance is measured along the filter's up direction, ``d = -up_C . p`` with
    ``up_C = R_W_C^T up_W``, so besides ``d = lambda h`` it depends on the attitude: an
    attitude error tilts the direction the depths are taken along (for points ten metres
    ahead, 0.05 deg of pitch is 0.5 % of a 1.65 m height). With the filter's right-perturbed
    rotations, ``dd/dtheta = p^T R_I_C^T skew(u_I)`` (``u_I = R_W_I^T up_W``) and, with
    calibration states, ``dd/dtheta_IC = p^T skew(up_C)``, at the cluster's centroid ``p``.
    """
    H = np.zeros((1, layout.dim))
    H[0, layout.LAM] = x.h
    H[0, layout.GH] = x.lam
    u_I = x.R_W_I.T @ np.asarray(up_W, dtype=float)
    p = np.asarray(centroid_C, dtype=float)
    H[0, layout.TH] = p @ x.R_I_C.T @ skew(u_I)
    if layout.calib:
        H[0, layout.TH_IC] = p @ skew(x.R_I_C.T @ u_I)
    return H


def up_in_camera(R_W_C: np.ndarray, gravity_W: np.ndarray) -> np.ndarray:
    """``(3,)`` the unit vector opposite gravity, in the camera frame."""
    g = np.asarray(gravity_W, dtype=float)
    return -(np.asarray(R_W_C).T @ g) / np.linalg.norm(g)
