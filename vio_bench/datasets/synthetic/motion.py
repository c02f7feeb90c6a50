"""Random smooth trajectories with a preset's dynamics: a MAV in a room, a car on streets.

Both generators draw control points of quintic B-splines (C^4 position and orientation) whose
steps keep the speed, angular-rate and acceleration limits; a final check over the whole
trajectory stretches time (with a warning) in the rare case that a limit is still exceeded.
:func:`traffic_rate` slows a car's clock for stops and slow traffic (the ``traffic`` option).
"""

from __future__ import annotations

import logging

import numpy as np

from vio_bench.datasets.synthetic.presets import Dynamics, StreetGrid
from vio_bench.datasets.synthetic.trajectory import DEGREE, SplineTrajectory, uniform_bspline
from vio_bench.datasets.synthetic.world import World

log = logging.getLogger(__name__)

PITCH_MEAN = 0.08  # rad; the MAV's camera looks slightly down on average
LOOK_MIN_M = 3.0  # the MAV prefers to look where the nearest surface is at least this far


def _time_scale(traj: SplineTrajectory, dyn: Dynamics, t_end: float) -> float:
    """Factor by which time must be stretched so that ``traj`` respects ``dyn``."""
    t = np.linspace(0.0, t_end, max(200, int(t_end * 50)))
    k = traj.kinematics(t)
    v = np.linalg.norm(k.v_W, axis=1).max()
    w = np.linalg.norm(k.omega_I, axis=1).max()
    a = np.linalg.norm(k.a_W, axis=1).max()
    return float(max(v / dyn.max_speed, w / dyn.max_angular_rate, np.sqrt(a / dyn.max_accel)))


def _look_distance(world: World, p: np.ndarray, yaw: np.ndarray, reach: float = 5.0) -> np.ndarray:
    """Free distance along horizontal directions ``yaw`` (``(M,)``) from point ``p``."""
    steps = np.arange(0.2, reach + 1e-9, 0.2)
    d = np.stack([np.cos(yaw), np.sin(yaw), np.zeros_like(yaw)], axis=1)
    pts = p[None, None, :] + steps[None, :, None] * d[:, None, :]
    blocked = world.clearance(pts.reshape(-1, 3)).reshape(len(yaw), len(steps)) <= 0.05
    first = np.argmax(blocked, axis=1)
    return np.where(blocked.any(axis=1), steps[first] - 0.2, reach)


def mav_trajectory(
    world: World,
    rng: np.random.Generator,
    duration_s: float,
    dyn: Dynamics,
    R_F_I: np.ndarray,
    knot_dt_s: float = 0.7,
) -> SplineTrajectory:
    """A MAV flying through the room, clear of walls and boxes, looking mostly forward or
    sideways, preferably across the room (free view of at least ``LOOK_MIN_M`` where the room
    allows), with smooth small pitch and roll.

    The limits hold by construction: a uniform B-spline's derivative is bounded by its
    control points' differences over the knot spacing, so horizontal steps of at most 0.95 m
    (plus a small vertical one) and yaw, pitch and roll steps of at most 0.7, 0.15 and 0.15 rad
    per 0.7 s knot keep the speed near or below 1.4 m/s and the angular rate below about
    1.1 rad/s; a final check stretches time if a limit is still exceeded. When no step is free
    the MAV flies back to its previous control point, so it never gets stuck.

    Args:
        world: a ``room`` world.
        rng: the trajectory's random stream.
        duration_s: the trajectory is valid on at least ``[0, duration_s]``.
        dyn: speed, angular-rate and acceleration limits.
        R_F_I: body rotation in the flight frame.
        knot_dt_s: knot spacing.
    """
    lo, hi = world.room_lo, world.room_hi
    if lo is None or hi is None:
        raise ValueError("mav_trajectory needs a room world")
    z_lo, z_hi = lo[2] + 0.7, hi[2] - 0.7
    ctrl_margin, seg_margin = 0.9, 0.75

    def clear(a: np.ndarray, b: np.ndarray) -> bool:
        s = np.linspace(0.0, 1.0, 6)[:, None]
        return bool(world.clearance(a + s * (b - a)).min() >= seg_margin)

    # start at the freest of many random points
    cand = rng.uniform(lo + 0.5, hi - 0.5, (512, 3))
    cand[:, 2] = rng.uniform(z_lo, z_hi, 512)
    free = world.clearance(cand)
    p0 = cand[int(np.argmax(free))]
    if free.max() < ctrl_margin:
        raise ValueError(f"room of world seed {world.seed} has no free space to fly in")
    n = int(np.ceil(duration_s / knot_dt_s)) + DEGREE + 2
    P = np.empty((n, 3))
    P[0] = p0
    heading = np.empty(n)
    heading[0] = rng.uniform(-np.pi, np.pi)
    for k in range(1, n):
        prev, h = P[k - 1], heading[k - 1]
        for attempt in range(40):
            th = h + float(np.clip(rng.normal(0.0, 0.35 + 0.1 * attempt), -1.1, 1.1))
            L = rng.uniform(0.45, 0.95)
            p = prev + np.array([L * np.cos(th), L * np.sin(th), rng.normal(0.0, 0.12)])
            p[2] = np.clip(p[2], z_lo, z_hi)
            if world.clearance(p[None])[0] >= ctrl_margin and clear(prev, p):
                break
        else:  # boxed in: fly back to the previous control point (a known free path)
            p = P[k - 2] if k >= 2 else prev.copy()
        P[k] = p
        step = p[:2] - prev[:2]
        heading[k] = np.arctan2(step[1], step[0]) if np.hypot(*step) > 1e-6 else h
    heading = np.unwrap(heading)
    # yaw follows the direction of travel plus a bounded offset steered away from walls that
    # would fill the view from up close; every control step is rate-limited
    ang = np.empty((n, 3))
    offset = 0.0
    ang[0] = (heading[0], PITCH_MEAN, 0.0)
    steer = np.array([0.0, 0.4, -0.4, 0.8, -0.8, 1.2, -1.2])
    for k in range(n):
        cand = np.clip(offset + rng.normal(0.0, 0.25) + steer, -1.4, 1.4)
        look = _look_distance(world, P[k], heading[k] + cand, reach=6.0)
        good = np.flatnonzero(look >= LOOK_MIN_M)
        offset = float(cand[good[0]] if good.size else cand[np.argmax(look)])
        if k == 0:
            ang[0, 0] = heading[0] + offset
            continue
        y_prev, p_prev, r_prev = ang[k - 1]
        ang[k, 0] = y_prev + np.clip(heading[k] + offset - y_prev, -0.7, 0.7)
        # pitch and roll: mean-reverting random walks (about 5 deg std around 4.6 deg down
        # and level), rate- and range-limited
        dp = -0.15 * (p_prev - PITCH_MEAN) + rng.normal(0.0, 0.05)
        dr = -0.15 * r_prev + rng.normal(0.0, 0.05)
        ang[k, 1] = np.clip(p_prev + np.clip(dp, -0.15, 0.15), -0.2, 0.35)
        ang[k, 2] = np.clip(r_prev + np.clip(dr, -0.15, 0.15), -0.2, 0.2)
    unit = SplineTrajectory(uniform_bspline(P, 1.0), uniform_bspline(ang, 1.0), R_F_I)
    scale = _time_scale(unit, dyn, unit.t_end_s)
    dt = knot_dt_s
    if 1.02 * scale > knot_dt_s:
        log.warning("MAV trajectory stretched by %.3f to respect the limits", scale / knot_dt_s)
        dt = 1.02 * scale
    return SplineTrajectory(uniform_bspline(P, dt), uniform_bspline(ang, dt), R_F_I)


def _turn_left(d: tuple[int, int]) -> tuple[int, int]:
    return (-d[1], d[0])


def _turn_right(d: tuple[int, int]) -> tuple[int, int]:
    return (d[1], -d[0])


def car_route(
    grid: StreetGrid, rng: np.random.Generator, length_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """Centre line of the driving lane along a random walk on the street grid.

    At every junction the car goes straight (p=0.5), left or right (0.25 each), never leaving
    the city; turns are circular arcs (radius 9 m turning right, 12.5 m turning left).

    Returns:
        ``(xy, arcs)``: ``(K, 2)`` polyline vertices in W (metres, about 1 m apart on arcs),
        and ``(M, 2)`` arclength intervals of the turns.
    """
    N = grid.half_blocks
    P = grid.period_m
    o = grid.lane_offset_m
    dirs = [(1, 0), (0, 1), (-1, 0), (0, -1)]
    node = (int(rng.integers(-N + 2, N - 1)), int(rng.integers(-N + 2, N - 1)))
    d = dirs[int(rng.integers(0, 4))]

    def right(dd: tuple[int, int]) -> np.ndarray:
        return np.array([dd[1], -dd[0]], float)

    pts = [np.array(node, float) * P - 0.5 * P * np.array(d, float) + o * right(d)]
    arcs_xy: list[tuple[int, int]] = []
    travelled = 0.5 * P
    while travelled < length_m:
        options = []
        for turn, prob in ((0, 0.5), (1, 0.25), (-1, 0.25)):
            nd = d if turn == 0 else (_turn_left(d) if turn == 1 else _turn_right(d))
            nxt = (node[0] + nd[0], node[1] + nd[1])
            if abs(nxt[0]) <= N - 1 and abs(nxt[1]) <= N - 1:
                options.append((nd, prob))
        probs = np.array([p for _, p in options])
        nd = options[int(rng.choice(len(options), p=probs / probs.sum()))][0]
        if nd != d:
            corner = np.array(node, float) * P + o * (right(d) + right(nd))
            left = nd == _turn_left(d)
            R = 12.5 if left else 9.0
            d1, d2 = np.array(d, float), np.array(nd, float)
            centre = corner - R * d1 + R * d2
            a1 = np.arctan2(*(corner - R * d1 - centre)[::-1])
            sweep = np.linspace(0.0, (np.pi / 2) * (1 if left else -1), int(R * np.pi / 2) + 2)
            first = len(pts)
            for a in a1 + sweep:
                pts.append(centre + R * np.array([np.cos(a), np.sin(a)]))
            arcs_xy.append((first, len(pts) - 1))
        d = nd
        node = (node[0] + d[0], node[1] + d[1])
        travelled += P
    pts.append(np.array(node, float) * P + o * right(d))
    xy = np.array(pts)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))])
    arcs = np.array([(s[a], s[b]) for a, b in arcs_xy]).reshape(-1, 2)
    return xy, arcs


def car_trajectory(
    grid: StreetGrid, rng: np.random.Generator, duration_s: float, dyn: Dynamics,
    R_F_I: np.ndarray, knot_dt_s: float = 0.5,
) -> SplineTrajectory:
    """A car driving the streets at 5-15 m/s, slowing to about 6 m/s for turns, looking along
    its heading, with a little lane-keeping wobble, pitch and roll.

    Args:
        grid: the city layout.
        rng: the trajectory's random stream.
        duration_s: the trajectory is valid on at least ``[0, duration_s]``.
        dyn: limits (speed range, angular rate, acceleration).
        R_F_I: body rotation in the driving frame (identity for a KITTI-like IMU).
        knot_dt_s: knot spacing.
    """
    length = dyn.max_speed * (duration_s + 20 * knot_dt_s) + grid.period_m
    route, arcs = car_route(grid, rng, length)
    s_vert = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(route, axis=0), axis=1))])
    legs = np.concatenate([[0.0], arcs.ravel(), [s_vert[-1]]])
    cruise = rng.uniform(8.5, 13.0, legs.size)
    v_turn, ramp = 6.0, 0.2  # m/s in a turn; m/s gained per metre away from it

    def speed(s: float) -> float:
        v = float(cruise[int(np.searchsorted(legs, s))])
        if arcs.size:
            gap = np.maximum(arcs[:, 0] - s, 0.0) + np.maximum(s - arcs[:, 1], 0.0)
            v = min(v, v_turn + ramp * float(gap.min()))
        return min(v, 0.9 * dyn.max_speed)

    s_list = [0.0]
    while (len(s_list) - DEGREE) * knot_dt_s < duration_s + 2 * knot_dt_s:
        s_list.append(s_list[-1] + speed(s_list[-1]) * knot_dt_s)
        if s_list[-1] > s_vert[-1]:
            raise RuntimeError("car route too short for the requested duration")
    s_arr = np.array(s_list)
    xy = np.stack([np.interp(s_arr, s_vert, route[:, 0]), np.interp(s_arr, s_vert, route[:, 1])],
                  axis=1)
    n = len(s_arr)
    tangent = np.gradient(xy, axis=0)
    normal = np.stack([-tangent[:, 1], tangent[:, 0]], axis=1)
    normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-9)
    wobble = np.convolve(rng.normal(0.0, 0.12, n + 4), np.ones(5) / 5, mode="valid")
    xy = xy + normal * wobble[:, None]  # lane keeping is not perfect
    z = grid.imu_height_m + rng.normal(0.0, 0.002, n)
    P = np.column_stack([xy, z])
    ang = np.column_stack([np.zeros(n), rng.normal(0.0, 0.004, n), rng.normal(0.0, 0.004, n)])
    unit = SplineTrajectory(uniform_bspline(P, 1.0), uniform_bspline(ang, 1.0), R_F_I, True)
    scale = _time_scale(unit, dyn, unit.t_end_s)
    dt = knot_dt_s
    if scale > knot_dt_s:
        log.warning("car trajectory stretched by %.3f to respect the limits", scale / knot_dt_s)
        dt = 1.01 * scale
    return SplineTrajectory(uniform_bspline(P, dt), uniform_bspline(ang, dt), R_F_I, True)


RATE_DEGREE = 3  # the traffic clock's rate: C^2, so the accelerations it adds are continuous


def traffic_rate(rng: np.random.Generator, horizon_s: float, knot_dt_s: float = 0.5):
    """The clock rate of a car in traffic (:class:`~.trajectory.WarpedTrajectory`).

    It drives as drawn (rate 1) for 6-20 s (the first time 2-12 s), then slows over 4-7 s,
    either to a stop (half the time) or to 15-50 % of its speed, holds that for 1-8 s, and
    speeds up again over 4-7 s. At 13 m/s the braking adds at most about 3 m/s^2.

    Args:
        rng: the traffic's random stream.
        horizon_s: the rate is valid on at least ``[0, horizon_s]``.
        knot_dt_s: knot spacing of the rate's cubic B-spline.

    Returns:
        1-D B-spline of the rate; its control points lie in ``[0, 1]``, so its values do.
    """
    n = int(np.ceil(horizon_s / knot_dt_s)) + RATE_DEGREE + 1
    # a control point weighs most at this time (uniform knots starting at -degree * dt)
    t_ctrl = (np.arange(n) - (RATE_DEGREE - 1) / 2.0) * knot_dt_s
    t_k, r_k = [0.0], [1.0]  # the rate's corners: piecewise linear in time
    t = rng.uniform(2.0, 12.0)
    while t < horizon_s + 10.0:
        down, hold, up = rng.uniform(4.0, 7.0), rng.uniform(1.0, 8.0), rng.uniform(4.0, 7.0)
        level = 0.0 if rng.random() < 0.5 else rng.uniform(0.15, 0.5)
        t_k += [t, t + down, t + down + hold, t + down + hold + up]
        r_k += [1.0, level, level, 1.0]
        t += down + hold + up + rng.uniform(6.0, 20.0)
    ctrl = np.interp(t_ctrl, t_k, r_k)
    return uniform_bspline(ctrl, knot_dt_s, RATE_DEGREE)
