"""Procedural grey textures for the simulated world: multi-scale noise, dead leaves, posters.

Every generator takes a ``numpy.random.Generator`` and is deterministic given it. The patterns
are deliberately aperiodic (no checkerboards, regular tiles or stripes) so that KLT windows do
not alias, and multi-scale (shapes and noise from a few texels to metres) so that corners exist
at every viewing distance.

Convention: a texture is an ``(rows, cols)`` uint8 array; texel ``(r, c)`` covers the surface
patch ``[c, c+1) x [r, r+1)`` texels from the face origin along the face's ``U`` (columns) and
``V`` (rows) axes.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

_SHAPES = ("disc", "rect", "tri")


@dataclass(frozen=True, eq=False)
class Texture:
    """A texture with its mip pyramid.

    Attributes:
        levels: level 0 at full resolution, then each ``cv2.pyrDown`` of the previous one;
            level ``L`` texel ``x_L`` sits at level-0 texel ``x_0 = 2**L * x_L``.
        texel_m: edge of a level-0 texel on the surface, metres.
        wrap: True when the texture tiles (sampled with ``BORDER_WRAP``), else edges replicate.
    """

    levels: tuple[np.ndarray, ...]
    texel_m: float
    wrap: bool = False


def pyramid(img: np.ndarray, wrap: bool, min_size: int = 4) -> tuple[np.ndarray, ...]:
    """Mip pyramid of ``img`` by repeated Gaussian ``pyrDown``.

    Args:
        img: ``(H, W)`` uint8.
        wrap: filter across the edges periodically (for tiling textures).
        min_size: stop once a level would be smaller than this in either dimension.
    """
    levels = [np.ascontiguousarray(img)]
    while min(levels[-1].shape) // 2 >= min_size:
        src = levels[-1]
        if wrap:
            pad = np.pad(src, 4, mode="wrap")
            down = cv2.pyrDown(pad)[2:-2, 2:-2]
            down = down[: (src.shape[0] + 1) // 2, : (src.shape[1] + 1) // 2]
        else:
            down = cv2.pyrDown(src)
        levels.append(np.ascontiguousarray(down))
    return tuple(levels)


def fractal_noise(
    rng: np.random.Generator,
    shape: tuple[int, int],
    *,
    finest: float = 2.0,
    coarsest: float = 512.0,
    persistence: float = 0.6,
    wrap: bool = False,
) -> np.ndarray:
    """Sum of value-noise octaves, normalised to zero mean and unit standard deviation.

    Args:
        shape: ``(rows, cols)``.
        finest, coarsest: feature size in texels of the finest and coarsest octave.
        persistence: amplitude of an octave relative to the next coarser one; below 1 the
            coarse octaves dominate (0.6 gives a natural 1/f-like look).
        wrap: make the noise periodic over ``shape`` (grid sizes must then divide it evenly;
            the cell size is adjusted to the nearest divisor).

    Returns:
        ``(rows, cols)`` float32.
    """
    h, w = shape
    out = np.zeros(shape, np.float32)
    size = float(finest)
    amp = 1.0
    while size <= coarsest * 1.0001:
        gh = max(2, int(round(h / size)) + (0 if wrap else 2))
        gw = max(2, int(round(w / size)) + (0 if wrap else 2))
        grid = rng.standard_normal((gh, gw)).astype(np.float32)
        if wrap:
            tiled = np.pad(grid, 2, mode="wrap")
            cell_h, cell_w = h / gh, w / gw
            big = cv2.resize(
                tiled,
                (int(round((gw + 4) * cell_w)), int(round((gh + 4) * cell_h))),
                interpolation=cv2.INTER_CUBIC,
            )
            oy, ox = int(round(2 * cell_h)), int(round(2 * cell_w))
            layer = big[oy : oy + h, ox : ox + w]
        else:
            layer = cv2.resize(grid, (w, h), interpolation=cv2.INTER_CUBIC)
        out += amp * layer
        amp /= persistence
        size *= 2.0
    out -= out.mean()
    out /= max(float(out.std()), 1e-6)
    return out


def dead_leaves(
    rng: np.random.Generator,
    canvas: np.ndarray,
    *,
    r_min: float,
    r_max: float,
    coverage: float = 2.5,
    grey_mean: float = 128.0,
    grey_std: float = 50.0,
) -> np.ndarray:
    """Paint a dead-leaves pattern (random overlapping shapes, sizes ~ r^-3, random order).

    The scale-invariant size law gives occluding edges and corners at every scale, the
    statistics of natural images, without any periodicity.

    Args:
        canvas: ``(H, W)`` uint8, painted in place and returned.
        r_min, r_max: shape radius range in texels.
        coverage: expected number of layers covering a texel.
        grey_mean, grey_std: grey-level distribution of the shapes.
    """
    h, w = canvas.shape
    # E[r^2] for density r^-3 on [r_min, r_max]
    e_r2 = np.log(r_max / r_min) / (0.5 * (r_min**-2 - r_max**-2))
    n = int(coverage * h * w / (np.pi * e_r2)) + 1
    u = rng.random(n)
    # inverse CDF of p(r) ~ r^-3
    r = 1.0 / np.sqrt(r_min**-2 - u * (r_min**-2 - r_max**-2))
    # random drawing order (the dead-leaves model): large shapes falling late stay visible as
    # large regions, so the visible texture has structure at every scale
    cx = rng.uniform(-r, w + r)
    cy = rng.uniform(-r, h + r)
    grey = np.clip(rng.normal(grey_mean, grey_std, n), 0, 255).astype(int).tolist()
    kind = rng.integers(0, len(_SHAPES), n).tolist()
    ang = rng.uniform(0.0, np.pi, n)
    asp = rng.uniform(0.35, 1.0, n)
    # all vertex lists up front (fixed-point, 4 fractional bits): the loop only draws
    centre = np.round(np.stack([cx, cy], axis=1) * 16).astype(np.int32).tolist()
    axes = np.maximum(1, np.round(np.stack([r, r * asp], axis=1) * 16)).astype(np.int32).tolist()
    ang_deg = np.degrees(ang).tolist()
    polys = {}
    for m in (3, 4):
        a = ang[:, None] + np.arange(m)[None, :] * (2 * np.pi / m)
        rr = r[:, None] * np.where(np.arange(m) % 2 == 0, 1.0, asp[:, None])
        pts = np.stack([cx[:, None] + rr * np.cos(a), cy[:, None] + rr * np.sin(a)], axis=2)
        polys[m] = np.round(pts * 16).astype(np.int32)
    for i in range(n):
        k = _SHAPES[kind[i]]
        if k == "disc":
            cv2.ellipse(canvas, centre[i], axes[i], ang_deg[i], 0.0, 360.0, grey[i], -1,
                        cv2.LINE_AA, 4)
        else:
            pts = polys[4 if k == "rect" else 3][i]
            cv2.fillConvexPoly(canvas, pts, grey[i], cv2.LINE_AA, 4)
    return canvas


def to_uint8(x: np.ndarray) -> np.ndarray:
    """Round and clip a float image to uint8."""
    return np.clip(np.rint(x), 0, 255).astype(np.uint8)


def surface_texture(
    rng: np.random.Generator,
    shape: tuple[int, int],
    texel_m: float,
    *,
    contrast: float = 1.0,
    mean: float = 128.0,
    leaves_m: tuple[float, float] = (0.012, 0.6),
    wrap: bool = False,
) -> np.ndarray:
    """Generic textured surface: dead leaves + illumination-like low-frequency noise + grain.

    Args:
        shape: ``(rows, cols)`` in texels.
        texel_m: texel edge in metres (sets the physical scale of the shapes).
        contrast: overall contrast factor (1 is a well-textured surface).
        mean: mean grey level.
        leaves_m: dead-leaves radius range in metres.
        wrap: make the low-frequency noise periodic (the shapes are not wrapped).

    Returns:
        ``(rows, cols)`` uint8.
    """
    h, w = shape
    canvas = np.full(shape, int(mean), np.uint8)
    r_min = max(1.5, leaves_m[0] / texel_m)
    r_max = max(r_min * 2, leaves_m[1] / texel_m)
    dead_leaves(rng, canvas, r_min=r_min, r_max=r_max, grey_mean=mean, grey_std=45.0 * contrast)
    base = canvas.astype(np.float32)
    shade = fractal_noise(
        rng, shape, finest=0.25 / texel_m, coarsest=max(1.0 / texel_m, 8.0), wrap=wrap
    )
    grain = fractal_noise(rng, shape, finest=1.0, coarsest=4.0, wrap=wrap)
    out = mean + (base - mean) * 0.85 + shade * 20.0 * contrast + grain * 5.0 * contrast
    return to_uint8(out)


def add_posters(
    rng: np.random.Generator, tex: np.ndarray, texel_m: float, count: int, size_m=(0.35, 1.3)
) -> np.ndarray:
    """Paste ``count`` framed high-contrast posters at random places (in place, returned).

    A poster is a dark or bright frame around a dead-leaves or noise picture of its own scale,
    the kind of strongly textured patch a real lab wall has.
    """
    h, w = tex.shape
    for _ in range(count):
        pw = int(rng.uniform(*size_m) / texel_m)
        ph = int(pw * rng.uniform(0.55, 1.5))
        pw, ph = min(pw, w - 4), min(ph, h - 4)
        if pw < 12 or ph < 12:
            continue
        x0 = int(rng.integers(0, w - pw))
        y0 = int(rng.integers(0, h - ph))
        frame = max(2, int(rng.uniform(0.01, 0.04) / texel_m))
        pic = np.full((ph, pw), int(rng.uniform(60, 200)), np.uint8)
        style = rng.integers(0, 3)
        if style == 0:
            dead_leaves(rng, pic, r_min=2.0, r_max=max(4.0, pw / 4), grey_std=80.0)
        elif style == 1:
            n = fractal_noise(rng, (ph, pw), finest=2.0, coarsest=max(4.0, pw / 3))
            pic = to_uint8(128 + 55 * n)
        else:
            dead_leaves(rng, pic, r_min=1.5, r_max=max(3.0, pw / 10), grey_std=90.0, coverage=4)
        edge = int(rng.choice([20, 235]))
        tex[y0 : y0 + ph, x0 : x0 + pw] = edge
        tex[y0 + frame : y0 + ph - frame, x0 + frame : x0 + pw - frame] = pic[
            frame : ph - frame, frame : pw - frame
        ]
    return tex


def facade_texture(rng: np.random.Generator, shape: tuple[int, int], texel_m: float) -> np.ndarray:
    """Building facade: textured wall with irregular windows, a ground floor with shop fronts.

    Windows sit on floors about 3 m apart but every window's size, position, frame and pane
    content is jittered, so the facade is not periodic at the scale of a tracking window.

    Args:
        shape: ``(rows, cols)``; row 0 is the top of the facade.
    """
    h, w = shape
    wall_mean = rng.uniform(90, 190)
    tex = surface_texture(
        rng, shape, texel_m, contrast=0.7, mean=wall_mean, leaves_m=(0.1, 1.0)
    ).astype(np.float32)
    floor_h = rng.uniform(2.8, 3.4) / texel_m
    n_floors = int(h / floor_h)
    bay = rng.uniform(2.2, 3.6) / texel_m
    for f in range(n_floors):
        y_floor = h - (f + 1) * floor_h
        if f == 0:
            continue  # ground floor gets shop fronts below
        x = rng.uniform(0.2, 1.0) * bay
        while x < w - bay * 0.5:
            if rng.random() < 0.88:
                ww = bay * rng.uniform(0.35, 0.6)
                wh = floor_h * rng.uniform(0.4, 0.6)
                x0 = int(x + rng.normal(0, 0.03 * bay))
                y0 = int(y_floor + floor_h * rng.uniform(0.18, 0.3))
                x1, y1 = int(x0 + ww), int(y0 + wh)
                if x0 < 0 or y0 < 0 or x1 >= w or y1 >= h:
                    x += bay
                    continue
                frame = int(rng.choice([-1, 1])) * rng.uniform(30, 70)
                tex[y0 - 3 : y1 + 3, x0 - 3 : x1 + 3] = np.clip(wall_mean + frame, 0, 255)
                pane = fractal_noise(
                    rng, (y1 - y0, x1 - x0), finest=2.0, coarsest=max(4.0, (x1 - x0) / 2.0)
                )
                dark = rng.uniform(25, 110)
                tex[y0:y1, x0:x1] = dark + 22.0 * pane
                if rng.random() < 0.5:  # a mullion
                    xm = (x0 + x1) // 2 + int(rng.integers(-3, 4))
                    tex[y0:y1, xm - 1 : xm + 2] = np.clip(wall_mean + frame, 0, 255)
            x += bay * rng.uniform(0.9, 1.15)
    # ground floor: doors, shop windows, signs
    gy = int(h - floor_h)
    x = rng.uniform(0.0, 2.0) / texel_m
    while x < w:
        sw = rng.uniform(1.0, 4.5) / texel_m
        x0, x1 = int(x), int(min(w - 1, x + sw))
        if x1 - x0 > 8 and rng.random() < 0.75:
            top = gy + int(rng.uniform(0.1, 0.35) * floor_h)
            pane = fractal_noise(rng, (h - top, x1 - x0), finest=2.0, coarsest=64.0)
            tex[top:h, x0:x1] = rng.uniform(30, 120) + 25.0 * pane
        x += sw + rng.uniform(0.3, 2.0) / texel_m
    tex8 = to_uint8(tex)
    add_posters(rng, tex8, texel_m, int(rng.integers(1, 4)), size_m=(0.6, 2.0))
    return tex8


def street_tile(
    rng: np.random.Generator, period_m: float, texel_m: float, road_half_m: float, walk_m: float
) -> np.ndarray:
    """One period of the street-grid ground: roads along both tile edges, sidewalks, grass.

    The tile wraps: road centre lines run along row 0 and column 0 (and so along the far edges
    too). Asphalt carries grain, repair patches, stains and cracks; centre lines are solid
    (dashes would be a periodic pattern).

    Args:
        period_m: tile edge in metres (street spacing).
        texel_m: texel edge in metres.
        road_half_m: half the asphalt width.
        walk_m: sidewalk width on each side of the road.

    Returns:
        ``(n, n)`` uint8 with ``n = round(period_m / texel_m)``.
    """
    n = int(round(period_m / texel_m))
    coords = ((np.arange(n) + 0.5) * texel_m).astype(np.float32)
    d = np.minimum(coords, period_m - coords)  # distance to the nearest centre line
    dy = d[:, None]
    dx = d[None, :]
    dist = np.minimum(dy, dx)
    grain = rng.standard_normal((n, n)).astype(np.float32)
    grain = cv2.GaussianBlur(np.pad(grain, 4, mode="wrap"), (0, 0), 0.7)[4:-4, 4:-4] * 2.0
    coarse = fractal_noise(rng, (n, n), finest=0.4 / texel_m, coarsest=8.0 / texel_m, wrap=True)
    road = dist < road_half_m
    side = ~road & (dist < road_half_m + walk_m)
    tex = np.where(road, np.float32(82), np.where(side, np.float32(150), np.float32(112)))
    tex += grain * np.where(road, np.float32(14), np.float32(11))
    tex += coarse * np.where(side, np.float32(12), np.float32(18))
    tex[np.abs(dist - road_half_m) < 0.12] = 205  # curbs
    centre = ((dy < 0.06) & (dx > road_half_m + walk_m)) | (
        (dx < 0.06) & (dy > road_half_m + walk_m)
    )
    tex[centre] = 215
    tex8 = to_uint8(tex)
    # repair patches and stains on the asphalt, cracks everywhere
    patches = np.zeros((n, n), np.uint8)
    dead_leaves(
        rng, patches, r_min=0.08 / texel_m, r_max=1.5 / texel_m, coverage=0.35,
        grey_mean=128, grey_std=60,
    )
    sel = (patches > 0) & (dist < road_half_m - 0.3)
    delta = (patches[sel].astype(np.int16) - 128) // 3
    tex8[sel] = np.clip(tex8[sel].astype(np.int16) + delta, 0, 255).astype(np.uint8)
    n_cracks = int(period_m * period_m / 25)
    start = rng.uniform(0, n, (n_cracks, 2))
    for k in range(n_cracks):
        steps = int(rng.integers(3, 9))
        ang = rng.uniform(0, 2 * np.pi) + np.cumsum(rng.normal(0, 0.6, steps))
        seg = rng.uniform(0.1, 0.5, steps)[:, None] / texel_m
        pts = start[k] + np.cumsum(seg * np.stack([np.cos(ang), np.sin(ang)], axis=1), axis=0)
        poly = np.round(np.vstack([start[k], pts]) * 16).astype(np.int32)
        cv2.polylines(tex8, [poly], False, int(rng.uniform(30, 70)), 1, cv2.LINE_AA, 4)
    return tex8


@dataclass(frozen=True)
class TextureSpec:
    """Recipe of one texture: generated on first use, so building a world's geometry is cheap.

    Attributes:
        kind: ``"wall"``, ``"floor"``, ``"ceiling"``, ``"object"``, ``"facade"`` or ``"street"``.
        rows, cols: size in texels.
        texel_m: texel edge in metres.
        words: seed words of the texture's own random stream.
        params: kind-specific ``(name, value)`` pairs.
        wrap: whether the texture tiles.
    """

    kind: str
    rows: int
    cols: int
    texel_m: float
    words: tuple
    params: tuple = ()
    wrap: bool = False


#: Surface families of ``TextureSpec`` param ``family`` (the synthetic ``texture=1`` option):
#: dead leaves (the default), smooth multi-scale noise (plaster, concrete), and tiles or bricks
#: with grout lines (repetitive, as tiled floors and brick walls are).
FAMILIES = ("leaves", "noise", "tiles")


def noise_texture(rng: np.random.Generator, shape: tuple[int, int], texel_m: float, *,
                  contrast: float = 1.0, mean: float = 128.0,
                  leaves_m: tuple[float, float] = (0.012, 0.6)) -> np.ndarray:
    """Plaster-like surface: multi-scale noise over ``leaves_m`` and fine grain, no edges."""
    coarse = max(leaves_m[1] / texel_m, 8.0)
    body = fractal_noise(rng, shape, finest=max(1.0, leaves_m[0] / texel_m), coarsest=coarse)
    grain = fractal_noise(rng, shape, finest=1.0, coarsest=4.0)
    return to_uint8(mean + body * 40.0 * contrast + grain * 6.0 * contrast)


def tile_texture(rng: np.random.Generator, shape: tuple[int, int], texel_m: float, *,
                 contrast: float = 1.0, mean: float = 128.0,
                 leaves_m: tuple[float, float] = (0.012, 0.6)) -> np.ndarray:
    """Tiles or bricks: a grid of cells (each row shifted half a cell for bricks) with its own
    grey level each, dark grout lines between them, shading and grain."""
    h, w = shape
    size_m = float(np.clip(rng.uniform(0.15, 0.5) * leaves_m[1], 0.04, 1.5))
    th = max(4, int(round(size_m / texel_m)))
    tw = th * (2 if rng.random() < 0.5 else 1)
    shift = tw // 2 if tw > th else 0
    rows = np.arange(h)[:, None] // th
    cols = (np.arange(w)[None, :] + (rows % 2) * shift) // tw
    grey = rng.normal(mean, 30.0 * contrast, (int(rows.max()) + 2, int(cols.max()) + 2))
    img = grey[rows, cols].astype(np.float32)
    grout = max(1, int(round(0.008 / texel_m)))
    on_grout = ((np.arange(h)[:, None] % th) < grout) | (
        ((np.arange(w)[None, :] + (rows % 2) * shift) % tw) < grout)
    img = np.where(on_grout, mean - 60.0 * contrast, img)
    shade = fractal_noise(rng, shape, finest=0.25 / texel_m, coarsest=max(1.0 / texel_m, 8.0))
    grain = fractal_noise(rng, shape, finest=1.0, coarsest=4.0)
    return to_uint8(img + shade * 15.0 * contrast + grain * 5.0 * contrast)


def _surface(rng: np.random.Generator, shape: tuple[int, int], texel_m: float, p: dict, *,
             contrast: float, mean: float, leaves_m: tuple[float, float]) -> np.ndarray:
    """The surface of ``p``'s ``family`` (default dead leaves), its shapes' sizes times
    ``p["scale"]`` and its contrast times ``p["contrast_factor"]`` (both default 1)."""
    family = p.get("family", "leaves")
    scale = float(p.get("scale", 1.0))
    kw = dict(contrast=contrast * float(p.get("contrast_factor", 1.0)), mean=mean,
              leaves_m=(leaves_m[0] * scale, leaves_m[1] * scale))
    if family == "leaves":
        return surface_texture(rng, shape, texel_m, **kw)
    if family == "noise":
        return noise_texture(rng, shape, texel_m, **kw)
    if family == "tiles":
        return tile_texture(rng, shape, texel_m, **kw)
    raise ValueError(f"unknown texture family '{family}'; known: {', '.join(FAMILIES)}")


def generate(spec: TextureSpec) -> Texture:
    """Build the texture (with its mip pyramid) that ``spec`` describes."""
    from vio_bench.datasets.synthetic.seeding import rng_for

    rng = rng_for("texture", *spec.words)
    p = dict(spec.params)
    shape = (spec.rows, spec.cols)
    ts = spec.texel_m
    if spec.kind == "wall":
        img = _surface(rng, shape, ts, p, contrast=p.get("contrast", 1.0),
                       mean=p.get("mean", 128.0), leaves_m=(0.012, 0.6))
        add_posters(rng, img, ts, int(p.get("posters", 4)))
    elif spec.kind == "floor":
        img = _surface(rng, shape, ts, p, contrast=p.get("contrast", 0.8),
                       mean=p.get("mean", 105.0), leaves_m=(0.015, 0.9))
        add_posters(rng, img, ts, int(p.get("mats", 3)), size_m=(0.5, 1.6))
    elif spec.kind == "ceiling":
        img = _surface(rng, shape, ts, p, contrast=0.6, mean=p.get("mean", 95.0),
                       leaves_m=(0.02, 0.5))
        for _ in range(int(p.get("lamps", 6))):
            lw, lh = int(rng.uniform(0.3, 1.2) / ts), int(rng.uniform(0.2, 0.6) / ts)
            x0 = int(rng.integers(0, max(1, spec.cols - lw)))
            y0 = int(rng.integers(0, max(1, spec.rows - lh)))
            img[y0 : y0 + lh, x0 : x0 + lw] = 240
    elif spec.kind == "object":
        img = _surface(rng, shape, ts, p, contrast=p.get("contrast", 1.0),
                       mean=p.get("mean", 128.0), leaves_m=(0.01, 0.3))
        if p.get("posters", 0):
            add_posters(rng, img, ts, int(p["posters"]), size_m=(0.15, 0.5))
    elif spec.kind == "facade":
        img = facade_texture(rng, shape, ts)
    elif spec.kind == "street":
        img = street_tile(rng, p["period_m"], ts, p["road_half_m"], p["walk_m"])
    else:
        raise ValueError(f"unknown texture kind '{spec.kind}'")
    return Texture(pyramid(img, spec.wrap), ts, spec.wrap)
