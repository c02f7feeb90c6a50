"""The sensor-quality perturbation kinds: IMU noise, dropped frames, intrinsics, pixel noise.

Frozen dataclasses like the calibration kinds in :mod:`.kinds` (which also lists them all).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import ClassVar

from vio_bench.core.errors import PerturbSpecError
from vio_bench.perturb import syntax as sx
from vio_bench.perturb.quantities import bare, bounded, check_options, with_unit


@dataclass(frozen=True)
class ImuNoiseScale:
    """``imu-noise=FACTOR``: IMU white noise and bias random walk become FACTOR x nominal.

    The data are assumed to carry the calibration's nominal noise already; independent noise
    of density ``σ √(F² − 1)`` is added (variances add). On noiseless data (a simulator run
    without IMU noise) the result therefore has ``√(F² − 1)`` x the nominal densities.

    Attributes:
        factor: total noise relative to the calibration's densities, ``>= 1``.
    """

    KEY: ClassVar[str] = "imu-noise"
    HELP: ClassVar[str] = "imu-noise=FACTOR(>=1)"
    factor: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "factor", bounded("imu-noise", self.factor, 1.0, 1e4))

    @classmethod
    def from_text(cls, value: str | None, options: Mapping[str, str]) -> ImuNoiseScale:
        check_options(options, (), cls.KEY)
        if value is None:
            raise PerturbSpecError("'imu-noise' needs a factor, e.g. imu-noise=2")
        return cls(bare(value, "imu-noise factor"))

    def canonical(self) -> str:
        return f"imu-noise={sx.fmt_number(self.factor)}"

    def magnitude(self) -> float:
        return self.factor


@dataclass(frozen=True)
class FrameDrop:
    """``frame-drop=FRACTION``: that fraction of the camera frames is dropped (never the first).

    Attributes:
        fraction: ``[0, 1)``.
    """

    KEY: ClassVar[str] = "frame-drop"
    HELP: ClassVar[str] = "frame-drop=FRACTION(0..1)"
    fraction: float

    def __post_init__(self) -> None:
        v = bounded("frame-drop", self.fraction, 0.0, 1.0, hi_open=True)
        object.__setattr__(self, "fraction", v)

    @classmethod
    def from_text(cls, value: str | None, options: Mapping[str, str]) -> FrameDrop:
        check_options(options, (), cls.KEY)
        if value is None:
            raise PerturbSpecError("'frame-drop' needs a fraction, e.g. frame-drop=0.1")
        return cls(bare(value, "frame-drop fraction"))

    def canonical(self) -> str:
        return f"frame-drop={sx.fmt_number(self.fraction)}"

    def magnitude(self) -> float:
        return self.fraction


@dataclass(frozen=True)
class FocalError:
    """``focal=PERCENT%``: the true focal lengths are ``(1 + percent/100)`` x the calibration's.

    Attributes:
        percent: signed relative error in percent (``focal=2%`` -> 2.0), ``-50 < percent < 50``.
    """

    KEY: ClassVar[str] = "focal"
    HELP: ClassVar[str] = "focal=PERCENT%"
    percent: float

    def __post_init__(self) -> None:
        v = bounded("focal", self.percent, -50.0, 50.0, hi_open=True)
        if v == -50.0:
            raise PerturbSpecError("focal must be > -50%")
        object.__setattr__(self, "percent", v)

    @property
    def scale(self) -> float:
        """True over told focal length."""
        return 1.0 + self.percent / 100.0

    @classmethod
    def from_text(cls, value: str | None, options: Mapping[str, str]) -> FocalError:
        check_options(options, (), cls.KEY)
        if value is None:
            raise PerturbSpecError("'focal' needs a percentage, e.g. focal=2%")
        return cls(with_unit(value, "%", "focal"))

    def canonical(self) -> str:
        return f"focal={sx.fmt_number(self.percent)}%"

    def magnitude(self) -> float:
        return self.percent


@dataclass(frozen=True)
class PrincipalPointError:
    """``pp=PIXELSpx``: the true principal point is ``shift_px`` away (uniform direction).

    Attributes:
        shift_px: displacement length in pixels, ``>= 0``.
    """

    KEY: ClassVar[str] = "pp"
    HELP: ClassVar[str] = "pp=PIXELSpx"
    shift_px: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "shift_px", bounded("pp", self.shift_px, 0.0, 1e4))

    @classmethod
    def from_text(cls, value: str | None, options: Mapping[str, str]) -> PrincipalPointError:
        check_options(options, (), cls.KEY)
        if value is None:
            raise PerturbSpecError("'pp' needs a shift, e.g. pp=5px")
        return cls(with_unit(value, "px", "pp shift"))

    def canonical(self) -> str:
        return f"pp={sx.fmt_number(self.shift_px)}px"

    def magnitude(self) -> float:
        return self.shift_px


@dataclass(frozen=True)
class ImageNoise:
    """``image-noise=SIGMA``: additive Gaussian noise on the images, in 8-bit grey levels.

    Attributes:
        sigma: standard deviation in grey levels (0..255 scale), ``>= 0``.
    """

    KEY: ClassVar[str] = "image-noise"
    HELP: ClassVar[str] = "image-noise=SIGMA(grey levels)"
    sigma: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "sigma", bounded("image-noise", self.sigma, 0.0, 255.0))

    @classmethod
    def from_text(cls, value: str | None, options: Mapping[str, str]) -> ImageNoise:
        check_options(options, (), cls.KEY)
        if value is None:
            raise PerturbSpecError("'image-noise' needs a sigma, e.g. image-noise=5")
        return cls(bare(value, "image-noise sigma"))

    def canonical(self) -> str:
        return f"image-noise={sx.fmt_number(self.sigma)}"

    def magnitude(self) -> float:
        return self.sigma
