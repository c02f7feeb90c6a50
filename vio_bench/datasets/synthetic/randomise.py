"""Per-sequence randomisation of what the sensors record and of the surfaces they see: the
camera's photometry, its lens, the room's textures and the IMU's noise and biases (the
``appearance=1``, ``lens=1``, ``texture=1`` and ``imu=mems`` options of the synthetic
dataset).

Each sequence draws its own values once, from its own seeded stream, so a sequence is the same
on every machine and two sequences differ. The ranges are in :data:`APPEARANCE_RANGES`,
:data:`LENS_RANGES`, :data:`TEXTURE_RANGES` and :data:`MEMS_RANGES` (docs/data.md has the
table). The world's geometry, the trajectory and the resolution are not drawn: the same
sequence with and without these options moves along the same path through the same room. A
drawn lens is handed over in the calibration, as a calibrated real camera's is.
"""

from __future__ import annotations

import functools
from dataclasses import asdict, dataclass
from typing import ClassVar, Self

import numpy as np

from vio_bench.core.errors import ConfigError
from vio_bench.core.types import ImuNoise, PinholeCamera

#: name -> (low, high, "uniform" | "log"): the appearance draw of a sequence.
APPEARANCE_RANGES: dict[str, tuple[float, float, str]] = {
    "gamma": (0.6, 1.7, "log"),  # x -> x ** gamma on [0, 1]
    "contrast": (0.6, 1.3, "uniform"),  # about mid grey
    "brightness": (-0.15, 0.15, "uniform"),  # offset, fraction of full scale
    "vignette": (0.0, 0.5, "uniform"),  # fraction of light lost in the corners
    "blur_px": (0.0, 1.5, "uniform"),  # Gaussian sigma, pixels
    "noise_std": (0.0, 6.0, "uniform"),  # additive Gaussian noise, grey levels
    "flicker": (0.0, 0.05, "uniform"),  # std of a per-frame exposure gain
}

#: name -> (low, high, "uniform" | "log"): the lens draw of a sequence (``lens=1``).
LENS_RANGES: dict[str, tuple[float, float, str]] = {
    "focal_factor": (0.85, 1.25, "log"),  # times the preset's focal length
    "aspect": (0.97, 1.03, "log"),  # fy / fx
    "cx_shift": (-0.03, 0.03, "uniform"),  # principal point offset, fraction of the width
    "cy_shift": (-0.03, 0.03, "uniform"),  # ... of the height
    "k1": (-0.3, 0.0, "uniform"),  # radial distortion (barrel)
    "k2_ratio": (0.2, 0.4, "uniform"),  # k2 = -k1 * k2_ratio (EuRoC's camera: 0.26)
    "p1": (-1e-3, 1e-3, "uniform"),  # tangential distortion
    "p2": (-1e-3, 1e-3, "uniform"),
}

#: name -> (low, high, "uniform" | "log"): the texture draw of a sequence (``texture=1``);
#: each surface also draws its family from :data:`~.textures.FAMILIES`.
TEXTURE_RANGES: dict[str, tuple[float, float, str]] = {
    "scale": (0.4, 2.5, "log"),  # times the sizes of the surfaces' shapes
    "contrast": (0.5, 1.4, "log"),  # times the surfaces' contrast
}
#: The surface kinds whose family, scale and contrast ``texture=1`` draws (the room's).
RETEXTURED_KINDS = ("wall", "floor", "ceiling", "object")

#: The ``imu`` option's values: the preset's IMU, or one drawn per sequence (:class:`MemsImu`).
IMU_GRADES = ("preset", "mems")


def check_grade(grade: str) -> str:
    """``grade`` if it is one of :data:`IMU_GRADES`; else a :class:`ConfigError`."""
    if grade not in IMU_GRADES:
        raise ConfigError(f"imu grade '{grade}': expected one of {', '.join(IMU_GRADES)}")
    return grade

#: name -> (low, high, "uniform" | "log"): the IMU draw of a sequence (``imu=mems``); the
#: factors scale the preset's noise densities and random walks.
MEMS_RANGES: dict[str, tuple[float, float, str]] = {
    "gyro_noise_factor": (0.5, 4.0, "log"),
    "accel_noise_factor": (0.5, 4.0, "log"),
    "gyro_walk_factor": (0.5, 4.0, "log"),
    "accel_walk_factor": (0.5, 4.0, "log"),
    "gyro_bias0_std": (0.002, 0.04, "log"),  # rad/s per axis: biases reach ~0.08 rad/s
    "accel_bias0_std": (0.02, 0.2, "log"),  # m/s^2 per axis
}


def _draw(ranges: dict[str, tuple[float, float, str]], rng: np.random.Generator) -> dict:
    out = {}
    for name, (lo, hi, kind) in ranges.items():
        u = float(rng.uniform())
        out[name] = lo * (hi / lo) ** u if kind == "log" else lo + (hi - lo) * u
    return out


@functools.lru_cache(maxsize=4)
def _radius2(shape: tuple[int, int]) -> np.ndarray:
    """Squared distance from the image centre, 1 in the corners."""
    h, w = shape
    yy, xx = np.mgrid[0:h, 0:w]
    cy, cx = (h - 1) / 2.0, (w - 1) / 2.0
    r2 = ((xx - cx) ** 2 + (yy - cy) ** 2) / (cx**2 + cy**2)
    r2.setflags(write=False)
    return r2


class _Drawn:
    """A per-sequence draw: one field per entry of the class's ``RANGES``."""

    RANGES: ClassVar[dict[str, tuple[float, float, str]]]

    @classmethod
    def draw(cls, rng: np.random.Generator) -> Self:
        """A draw over ``RANGES``."""
        return cls(**_draw(cls.RANGES, rng))

    def to_dict(self) -> dict[str, float]:
        return asdict(self)  # type: ignore[call-overload]


@dataclass(frozen=True)
class Appearance(_Drawn):
    """One sequence's photometry (see :data:`APPEARANCE_RANGES` for each field)."""

    RANGES: ClassVar = APPEARANCE_RANGES

    gamma: float
    contrast: float
    brightness: float
    vignette: float
    blur_px: float
    noise_std: float
    flicker: float

    def apply(self, img: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """``img`` (``(H, W) uint8``) as this camera records it; ``rng`` draws the frame's
        flicker and noise."""
        from scipy.ndimage import gaussian_filter

        x = np.asarray(img, dtype=np.float64) / 255.0
        x = x * (1.0 - self.vignette * _radius2(x.shape))  # light lost in the lens
        x = x * (1.0 + self.flicker * float(rng.standard_normal()))  # exposure
        x = np.clip(x, 0.0, 1.0) ** self.gamma  # the sensor's response
        x = 0.5 + self.contrast * (x - 0.5) + self.brightness
        if self.blur_px > 0:
            x = gaussian_filter(x, self.blur_px, mode="nearest")
        x = 255.0 * x + rng.normal(0.0, self.noise_std, x.shape)
        return np.clip(np.rint(x), 0, 255).astype(np.uint8)


@dataclass(frozen=True)
class Lens(_Drawn):
    """One sequence's camera intrinsics and distortion (see :data:`LENS_RANGES`)."""

    RANGES: ClassVar = LENS_RANGES

    focal_factor: float
    aspect: float
    cx_shift: float
    cy_shift: float
    k1: float
    k2_ratio: float
    p1: float
    p2: float

    def camera(self, base: PinholeCamera) -> PinholeCamera:
        """``base`` (the preset's pinhole at the sequence's resolution) with this lens."""
        fx = base.fx * self.focal_factor
        return PinholeCamera(
            base.width, base.height, fx, fx * self.aspect,
            base.cx + self.cx_shift * base.width, base.cy + self.cy_shift * base.height,
            (self.k1, -self.k1 * self.k2_ratio, self.p1, self.p2),
        )


@dataclass(frozen=True)
class Textures(_Drawn):
    """One sequence's surfaces (see :data:`TEXTURE_RANGES`)."""

    RANGES: ClassVar = TEXTURE_RANGES

    scale: float
    contrast: float

    @classmethod
    def of(cls, preset: str, seed: int) -> Textures:
        """The draw of sequence ``seed`` of ``preset`` (its own seeded stream)."""
        from vio_bench.datasets.synthetic.seeding import rng_for

        return cls.draw(rng_for(preset, seed, "texture"))

    def retexture(self, world, words: tuple):
        """``world`` with every room surface's recipe given a family (drawn per surface from
        ``(*words, k)``), this draw's scale and contrast; the geometry is the same."""
        from dataclasses import replace

        from vio_bench.datasets.synthetic.seeding import rng_for
        from vio_bench.datasets.synthetic.textures import FAMILIES

        specs = []
        for k, spec in enumerate(world.texture_specs):
            if spec.kind in RETEXTURED_KINDS:
                family = FAMILIES[int(rng_for(*words, k).integers(len(FAMILIES)))]
                extra = (("family", family), ("scale", self.scale),
                         ("contrast_factor", self.contrast))
                spec = replace(spec, params=tuple(spec.params) + extra)
            specs.append(spec)
        return replace(world, texture_specs=tuple(specs))


@dataclass(frozen=True)
class MemsImu(_Drawn):
    """One sequence's IMU grade (see :data:`MEMS_RANGES` for each field)."""

    RANGES: ClassVar = MEMS_RANGES

    gyro_noise_factor: float
    accel_noise_factor: float
    gyro_walk_factor: float
    accel_walk_factor: float
    gyro_bias0_std: float
    accel_bias0_std: float

    def noise(self, base: ImuNoise) -> ImuNoise:
        """``base`` with this unit's factors (what the calibration hands over)."""
        return ImuNoise(
            gyro_noise_density=base.gyro_noise_density * self.gyro_noise_factor,
            gyro_random_walk=base.gyro_random_walk * self.gyro_walk_factor,
            accel_noise_density=base.accel_noise_density * self.accel_noise_factor,
            accel_random_walk=base.accel_random_walk * self.accel_walk_factor,
        )
