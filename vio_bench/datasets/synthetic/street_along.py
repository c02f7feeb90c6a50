"""A street built along a given path: buildings and poles on both sides of a real drive.

For rendering along a real car trajectory (the KITTI odometry poses): the ``kitti-like``
facades and poles of :mod:`.street`, placed beside the path instead of on a grid. Walking the
path every few metres, each side gets a building (8-18 m wide, 8-14 m deep, 5-22 m tall,
turned to the local heading) set back from the road, unless some part of it would come
within ``road_clear_m`` of the path anywhere (junctions, loops, the other carriageway) or
its centre is near one placed before (a street driven twice is built once). Sidewalks carry
poles the same way. The ground is one wrapping asphalt-like tile over the path's extent.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from vio_bench.datasets.synthetic.seeding import rng_for
from vio_bench.datasets.synthetic.street import (
    FACADE_COLS,
    FACADE_ROWS,
    FACADE_TEXEL_M,
    N_FACADES,
    POLE_TEXEL_M,
)
from vio_bench.datasets.synthetic.textures import TextureSpec
from vio_bench.datasets.synthetic.world import FaceBuilder, World

GROUND_TEXEL_M = 0.032
GROUND_TILE_M = 64.0
ROAD_CLEAR_M = 5.5  # no building or pole nearer the path than this
SETBACK_M = (6.5, 9.0)  # building front from the path
POLE_OFFSET_M = 5.8
STEP_M = 1.0  # path resampling


def _resample(path_xy: np.ndarray, step_m: float) -> np.ndarray:
    """The path at equal arc-length steps (consecutive duplicates dropped)."""
    p = np.asarray(path_xy, float)
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    keep = np.concatenate([[True], seg > 1e-6])
    p, s = p[keep], np.concatenate([[0.0], np.cumsum(seg[seg > 1e-6])])
    if s[-1] < step_m:
        return p[[0, -1]] if len(p) > 1 else p
    q = np.arange(0.0, s[-1], step_m)
    return np.column_stack([np.interp(q, s, p[:, 0]), np.interp(q, s, p[:, 1])])


def _footprint(c: np.ndarray, yaw: float, hx: float, hy: float, n: int = 5) -> np.ndarray:
    """Points on the outline and inside of an ``2hx x 2hy`` rectangle (for clearance)."""
    u = np.linspace(-1.0, 1.0, n)
    gx, gy = np.meshgrid(u * hx, u * hy)
    cs, sn = np.cos(yaw), np.sin(yaw)
    local = np.column_stack([gx.ravel(), gy.ravel()])
    return c + local @ np.array([[cs, sn], [-sn, cs]])


def build_street_along(path_xy: np.ndarray, seed: int, *, ground_z: float = 0.0,
                       road_clear_m: float = ROAD_CLEAR_M) -> World:
    """A street world along ``path_xy`` (the vehicle's path on the ground, metres).

    Args:
        path_xy: ``(N, 2)`` ground positions of the drive, in W (z up).
        seed: world seed (layout and textures).
        ground_z: height of the ground plane in W.
        road_clear_m: the free corridor's half width around the path.

    Returns:
        a ``street`` World; ``info`` counts the buildings and poles.
    """
    rng = rng_for("street-along", seed)
    path = _resample(path_xy, STEP_M)
    tree = cKDTree(path)
    heading = np.gradient(path, axis=0)
    heading /= np.maximum(np.linalg.norm(heading, axis=1, keepdims=True), 1e-9)
    normal = np.column_stack([-heading[:, 1], heading[:, 0]])  # left of the direction
    fb = FaceBuilder()
    lo, hi = path.min(axis=0) - 120.0, path.max(axis=0) + 120.0
    n_tile = int(round(GROUND_TILE_M / GROUND_TEXEL_M))
    ground = fb.add_spec(TextureSpec(
        "floor", n_tile, n_tile, GROUND_TEXEL_M, ("street-along", seed, "ground"),
        (("mean", 100.0), ("contrast", 0.9), ("mats", 40)), wrap=True))
    centre = np.array([*(lo + hi) / 2, ground_z])
    # the tile's origin is the face's corner: a wrapping tile needs no alignment
    fb.add_face(centre, [0.0, 0.0, 1.0], [0.0, -1.0, 0.0], float(hi[0] - lo[0]),
                float(hi[1] - lo[1]), ground, gain=1.0)
    facades = [fb.add_spec(TextureSpec("facade", FACADE_ROWS, FACADE_COLS, FACADE_TEXEL_M,
                                       ("street-along", seed, "facade", k)))
               for k in range(N_FACADES)]
    pole_tex = fb.add_spec(TextureSpec("object", 700, 40, POLE_TEXEL_M,
                                       ("street-along", seed, "pole"),
                                       (("mean", 150.0), ("contrast", 0.8))))
    tex_h, tex_w = FACADE_ROWS * FACADE_TEXEL_M, FACADE_COLS * FACADE_TEXEL_M
    placed: dict[tuple[int, int], list[tuple[np.ndarray, float]]] = {}  # 20 m cells
    n_buildings = n_poles = 0

    def clear(points: np.ndarray) -> bool:
        return bool(np.all(tree.query(points)[0] >= road_clear_m))

    def cell(c: np.ndarray) -> tuple[int, int]:
        return int(np.floor(c[0] / 20.0)), int(np.floor(c[1] / 20.0))

    def near_placed(c: np.ndarray, r: float) -> bool:
        cx, cy = cell(c)
        return any(np.linalg.norm(q - c) < r + rq
                   for dx in (-1, 0, 1) for dy in (-1, 0, 1)
                   for q, rq in placed.get((cx + dx, cy + dy), ()))

    def place(c: np.ndarray, r: float) -> None:
        placed.setdefault(cell(c), []).append((c, r))

    for side in (1.0, -1.0):
        i = int(rng.integers(0, 4))
        while i < len(path):
            width = rng.uniform(8.0, 18.0)
            depth = rng.uniform(8.0, 14.0)
            height = rng.uniform(5.0, 22.0)
            k = min(len(path) - 1, i + int(width / (2 * STEP_M)))
            yaw = float(np.arctan2(heading[k, 1], heading[k, 0]))
            front = rng.uniform(*SETBACK_M)
            c = path[k] + side * normal[k] * (front + depth / 2)
            r = 0.5 * min(width, depth)
            if clear(_footprint(c, yaw, width / 2, depth / 2)) and not near_placed(c, r):
                faces = [int(facades[int(rng.integers(0, N_FACADES))]) for _ in range(4)]
                widths = [depth, width, depth, width]
                offs = [(float(rng.uniform(0, max(tex_w - w, 0.0))), tex_h - height)
                        for w in widths]
                fb.add_box(np.array([c[0], c[1], ground_z + height / 2]),
                           np.array([width / 2, depth / 2, height / 2]), yaw, faces, offs,
                           top=False)
                place(c, r)
                n_buildings += 1
            gap = rng.uniform(2.0, 6.0) if rng.random() < 0.3 else 0.0
            i += max(1, int((width + gap) / STEP_M))
        i = int(rng.integers(0, 15))
        while i < len(path):
            c = path[i] + side * normal[i] * POLE_OFFSET_M
            if clear(c[None, :] + 0.1) and not near_placed(c, 1.0):
                h = rng.uniform(3.5, 7.0)
                fb.add_box(np.array([c[0], c[1], ground_z + h / 2]), np.array([0.1, 0.1, h / 2]),
                           0.0, [pole_tex] * 4, top=False)
                place(c, 0.5)
                n_poles += 1
            i += max(1, int(rng.uniform(15.0, 40.0) / STEP_M))
    info = {"builder": "street_along", "buildings": n_buildings, "poles": n_poles,
            "road_clear_m": float(road_clear_m), "path_length_m": float(len(path) * STEP_M)}
    return fb.build("street", seed, sky=200, far_m=400.0, info=info)
