"""The perturbation kinds as frozen dataclasses: their values, options, units and canonical text.

Each kind stores its value in one base unit (degrees, metres, integer nanoseconds, plain
factors and fractions) whatever unit it was written in, so two spellings of the same
perturbation (``rot=0.5rad`` and ``rot=28.64...deg``) are equal and print the same.
Constructors validate; an invalid value raises :class:`PerturbSpecError`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from fractions import Fraction
from typing import Any, ClassVar

from vio_bench.core.errors import PerturbSpecError
from vio_bench.perturb import syntax as sx
from vio_bench.perturb.kinds_sensor import (
    FocalError,
    FrameDrop,
    ImageNoise,
    ImuNoiseScale,
    PrincipalPointError,
)
from vio_bench.perturb.quantities import (
    angle_deg,
    bare,
    check_options,
    finite,
    length_m,
    split_range,
    time_ns,
    with_unit,
)

DEFAULT_MU = (0.0, 0.0, 1.0)


@dataclass(frozen=True)
class RotationError:
    """``rot=ANGLE[:kappa=K][:mu=X,Y,Z]``: the IMU is rotated by ΔR of exactly ``angle_deg``.

    Attributes:
        angle_deg: rotation angle in degrees, ``[0, 180]``.
        kappa: vMF concentration of the rotation axis; 0 draws the axis uniformly.
        mu: mean axis ``(3,)`` (unit length) when ``kappa > 0``; ``None`` when ``kappa == 0``.
            Defaults to ``(0, 0, 1)``, the IMU's z axis.

    Convention: ``mu`` is expressed in the IMU frame I.
    """

    KEY: ClassVar[str] = "rot"
    HELP: ClassVar[str] = "rot=ANGLE[deg|rad][:kappa=K][:mu=X,Y,Z]"
    angle_deg: float
    kappa: float = 0.0
    mu: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        a = finite(self.angle_deg, "rot angle")
        if not 0.0 <= a <= 180.0:
            raise PerturbSpecError(f"rot angle must be within 0..180 deg, got {a}")
        k = finite(self.kappa, "kappa")
        if k < 0:
            raise PerturbSpecError(f"kappa must be >= 0, got {k}")
        mu = None
        if k > 0:
            mu = tuple(finite(v, "mu") for v in (self.mu if self.mu is not None else DEFAULT_MU))
            if len(mu) != 3:
                raise PerturbSpecError(f"mu must have 3 components, got {len(mu)}")
            n = math.sqrt(sum(v * v for v in mu))
            if n == 0:
                raise PerturbSpecError("mu must not be the zero vector")
            if abs(n - 1.0) > 1e-12:  # keep unit input bit-exact so text round-trips
                mu = tuple(v / n for v in mu)
        object.__setattr__(self, "angle_deg", a)
        object.__setattr__(self, "kappa", k)
        object.__setattr__(self, "mu", mu)

    @classmethod
    def from_text(cls, value: str | None, options: Mapping[str, str]) -> RotationError:
        check_options(options, ("kappa", "mu"), cls.KEY)
        if value is None:
            raise PerturbSpecError("'rot' needs an angle, e.g. rot=10deg")
        kappa = bare(options["kappa"], "kappa") if "kappa" in options else 0.0
        mu = None
        if "mu" in options:
            comps = options["mu"].split(",")
            if len(comps) != 3:
                raise PerturbSpecError(f"mu '{options['mu']}' must be three numbers X,Y,Z")
            mu = tuple(bare(c, "mu component") for c in comps)
        return cls(angle_deg(value, "rot angle"), kappa, mu)  # type: ignore[arg-type]

    def canonical(self) -> str:
        text = f"rot={sx.fmt_number(self.angle_deg)}deg"
        if self.kappa > 0 and self.mu is not None:
            mu = ",".join(sx.fmt_number(v) for v in self.mu)
            text += f":kappa={sx.fmt_number(self.kappa)}:mu={mu}"
        return text

    def magnitude(self) -> float:
        return self.angle_deg


@dataclass(frozen=True)
class TranslationError:
    """``trans=DIST``: the IMU origin is displaced by exactly ``length_m`` (uniform direction).

    Attributes:
        length_m: displacement length in metres, ``>= 0``.
    """

    KEY: ClassVar[str] = "trans"
    HELP: ClassVar[str] = "trans=DIST[mm|cm|m]"
    length_m: float

    def __post_init__(self) -> None:
        v = finite(self.length_m, "trans")
        if v < 0:
            raise PerturbSpecError(f"trans must be >= 0, got {v} m")
        object.__setattr__(self, "length_m", v)

    @classmethod
    def from_text(cls, value: str | None, options: Mapping[str, str]) -> TranslationError:
        check_options(options, (), cls.KEY)
        if value is None:
            raise PerturbSpecError("'trans' needs a distance, e.g. trans=5cm")
        return cls(length_m(value, "trans distance"))

    def canonical(self) -> str:
        units = {"mm": Fraction(1, 1000), "cm": Fraction(1, 100), "m": Fraction(1)}
        return "trans=" + sx.fmt_shortest(self.length_m, units, lambda n, u: length_m(n + u))

    def magnitude(self) -> float:
        return self.length_m


@dataclass(frozen=True)
class TimeOffset:
    """``dt=TIME``: camera stamps are shifted by ``dt_ns`` relative to the IMU clock.

    Attributes:
        dt_ns: signed shift in integer nanoseconds (``t_cam' = t_cam + dt_ns``).
    """

    KEY: ClassVar[str] = "dt"
    HELP: ClassVar[str] = "dt=TIME[ns|us|ms|s]"
    dt_ns: int

    def __post_init__(self) -> None:
        if int(self.dt_ns) != self.dt_ns:
            raise PerturbSpecError(f"dt must be whole nanoseconds, got {self.dt_ns}")
        object.__setattr__(self, "dt_ns", int(self.dt_ns))

    @classmethod
    def from_text(cls, value: str | None, options: Mapping[str, str]) -> TimeOffset:
        check_options(options, (), cls.KEY)
        if value is None:
            raise PerturbSpecError("'dt' needs a time, e.g. dt=5ms")
        return cls(time_ns(value, "dt"))

    def canonical(self) -> str:
        return "dt=" + sx.fmt_ns(self.dt_ns)

    def magnitude(self) -> float:
        return self.dt_ns / 1e6


@dataclass(frozen=True)
class Unsync:
    """``unsync[:offset=LO:HI][:drift=LO:HIppm][:jitter=TIME]``: unsynchronised camera clock.

    Camera stamps become ``t + s_o*offset + s_d*drift*(t - t_0) + jitter_k`` with random signs
    ``s_o, s_d``, ``offset`` uniform in the offset range, ``drift`` uniform in the drift range
    and per-frame Gaussian jitter of standard deviation ``jitter_ns`` (clipped, see apply).

    Attributes:
        offset_lo_ns, offset_hi_ns: range of the offset magnitude, ns (default 0.5..2 s).
        drift_lo_ppm, drift_hi_ppm: range of the drift magnitude, ppm (default 100..1000).
        jitter_ns: jitter standard deviation, ns (default 2 ms).
    """

    KEY: ClassVar[str] = "unsync"
    HELP: ClassVar[str] = "unsync[:offset=LO:HI[s|ms|..]][:drift=LO:HIppm][:jitter=TIME]"
    offset_lo_ns: int = 500_000_000
    offset_hi_ns: int = 2_000_000_000
    drift_lo_ppm: float = 100.0
    drift_hi_ppm: float = 1000.0
    jitter_ns: int = 2_000_000

    def __post_init__(self) -> None:
        lo, hi = int(self.offset_lo_ns), int(self.offset_hi_ns)
        if not 0 <= lo <= hi:
            raise PerturbSpecError(f"unsync offset range must be 0 <= LO <= HI, got {lo}:{hi} ns")
        dlo, dhi = finite(self.drift_lo_ppm, "drift"), finite(self.drift_hi_ppm, "drift")
        if not 0 <= dlo <= dhi <= 1e5:
            raise PerturbSpecError(
                f"unsync drift range must be 0 <= LO <= HI <= 1e5 ppm, got {dlo}:{dhi}"
            )
        if int(self.jitter_ns) < 0:
            raise PerturbSpecError(f"unsync jitter must be >= 0, got {self.jitter_ns} ns")
        for name, v in (("offset_lo_ns", lo), ("offset_hi_ns", hi), ("drift_lo_ppm", dlo),
                        ("drift_hi_ppm", dhi), ("jitter_ns", int(self.jitter_ns))):
            object.__setattr__(self, name, v)

    @classmethod
    def from_text(cls, value: str | None, options: Mapping[str, str]) -> Unsync:
        check_options(options, ("offset", "drift", "jitter"), cls.KEY)
        if value is not None:
            raise PerturbSpecError(
                "'unsync' takes no value; set its options, e.g. unsync:offset=1s"
            )
        kw: dict[str, Any] = {}
        if "offset" in options:
            lo, hi = split_range(options["offset"], "offset")
            kw["offset_lo_ns"], kw["offset_hi_ns"] = time_ns(lo, "offset"), time_ns(hi, "offset")
        if "drift" in options:
            lo, hi = split_range(options["drift"], "drift")
            kw["drift_lo_ppm"] = with_unit(lo, "ppm", "drift")
            kw["drift_hi_ppm"] = with_unit(hi, "ppm", "drift")
        if "jitter" in options:
            kw["jitter_ns"] = time_ns(options["jitter"], "jitter")
        return cls(**kw)

    def canonical(self) -> str:
        d = Unsync()
        text = "unsync"
        if (self.offset_lo_ns, self.offset_hi_ns) != (d.offset_lo_ns, d.offset_hi_ns):
            text += ":offset=" + sx.fmt_ns_range(self.offset_lo_ns, self.offset_hi_ns)
        if (self.drift_lo_ppm, self.drift_hi_ppm) != (d.drift_lo_ppm, d.drift_hi_ppm):
            lo, hi = sx.fmt_number(self.drift_lo_ppm), sx.fmt_number(self.drift_hi_ppm)
            text += ":drift=" + (lo if lo == hi else f"{lo}:{hi}") + "ppm"
        if self.jitter_ns != d.jitter_ns:
            text += ":jitter=" + sx.fmt_ns(self.jitter_ns)
        return text

    def magnitude(self) -> float:
        return 1.0


Kind = (RotationError | TranslationError | TimeOffset | Unsync | ImuNoiseScale | FrameDrop
        | FocalError | PrincipalPointError | ImageNoise)

# Canonical order: alphabetical by key (so "dt=5ms,rot=10deg").
KINDS: dict[str, type] = {
    cls.KEY: cls
    for cls in sorted(
        (RotationError, TranslationError, TimeOffset, Unsync, ImuNoiseScale, FrameDrop,
         FocalError, PrincipalPointError, ImageNoise),
        key=lambda c: c.KEY,
    )
}

FLAGS = ("unsync",)

#: Named perturbations: a preset is another spelling of one item, parsed as its expansion
#: (the canonical text, and so the job id, is the expansion's). ``kitti-sync`` is KITTI's
#: camera-IMU timing: stamps that scatter like arrival times and an offset between the streams
#: (docs/perturbations.md#presets says where each number comes from).
PRESETS: dict[str, str] = {
    "kitti-sync": "unsync:offset=5:20ms:drift=0ppm:jitter=1ms",
}
