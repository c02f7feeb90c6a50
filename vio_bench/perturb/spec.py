"""Perturbation specs: parsing ``"rot=10deg,dt=5ms"`` into a frozen dataclass and back.

Syntax (whitespace ignored, case-insensitive)::

    spec   := "none" | "" | item ("," item)*
    item   := KEY "=" VALUE (":" NAME "=" VALUE)*   |   FLAG (":" NAME "=" VALUE)*

    rot=ANGLE[deg|rad][:kappa=K][:mu=X,Y,Z]   IMU rotated by exactly ANGLE, axis ~ vMF(mu, K)
    trans=DIST[mm|cm|m]                       IMU origin displaced by exactly DIST
    dt=TIME[ns|us|ms|s]                       camera stamps + TIME (signed)
    unsync[:offset=LO:HI<time>][:drift=LO:HIppm][:jitter=<time>]
    imu-noise=FACTOR                          total IMU noise FACTOR x nominal (>= 1)
    frame-drop=FRACTION                       drop that fraction of frames (never the first)
    focal=PERCENT%                            true focal lengths differ by PERCENT
    pp=PIXELSpx                               true principal point PIXELS away
    image-noise=SIGMA                         additive Gaussian image noise, grey levels
    kitti-sync                                a preset: KITTI's timing, an unsync (PRESETS)

Quantities with a physical unit must be written with one (``rot=10`` is an error). Each kind
appears at most once. The canonical text orders items alphabetically by key, writes each
value in a fixed or shortest exact unit and omits default options, so
``parse(s).canonical()`` is the same for every spelling of the same perturbation and
``parse(x.canonical()) == x``.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, fields
from typing import Any

from vio_bench.core.errors import PerturbSpecError
from vio_bench.perturb import kinds as kd
from vio_bench.perturb import syntax as sx

ACCEPTED_HELP = (
    ", ".join(cls.HELP for cls in (kd.RotationError, kd.TranslationError, kd.TimeOffset,
                                   kd.Unsync, kd.ImuNoiseScale, kd.FrameDrop, kd.FocalError,
                                   kd.PrincipalPointError, kd.ImageNoise))
    + ", a preset (" + ", ".join(kd.PRESETS) + "), or none; items joined by commas, units "
    "required"
)


def _field(key: str) -> str:
    return key.replace("-", "_")


@dataclass(frozen=True)
class PerturbationSpec:
    """A set of perturbations, at most one of each kind; ``PerturbationSpec()`` is none.

    Attributes:
        dt, focal, frame_drop, image_noise, imu_noise, pp, rot, trans, unsync: the kind's
            parameters or ``None`` when absent (see :mod:`vio_bench.perturb.kinds`).
    """

    dt: kd.TimeOffset | None = None
    focal: kd.FocalError | None = None
    frame_drop: kd.FrameDrop | None = None
    image_noise: kd.ImageNoise | None = None
    imu_noise: kd.ImuNoiseScale | None = None
    pp: kd.PrincipalPointError | None = None
    rot: kd.RotationError | None = None
    trans: kd.TranslationError | None = None
    unsync: kd.Unsync | None = None

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            want = kd.KINDS[f.name.replace("_", "-")]
            if v is not None and not isinstance(v, want):
                raise PerturbSpecError(f"PerturbationSpec.{f.name} must be {want.__name__}")

    @property
    def is_empty(self) -> bool:
        """True when no perturbation is set (the spec ``"none"``)."""
        return all(getattr(self, f.name) is None for f in fields(self))

    @property
    def kinds(self) -> tuple[str, ...]:
        """Keys of the kinds present, in canonical order (e.g. ``("dt", "rot")``)."""
        return tuple(k for k in kd.KINDS if getattr(self, _field(k)) is not None)

    def get(self, kind: str) -> Any:
        """The parameters of one kind (``"imu-noise"`` or ``"imu_noise"``) or ``None``."""
        key = kind.replace("_", "-")
        if key not in kd.KINDS:
            raise PerturbSpecError(
                f"unknown perturbation kind '{kind}'; known: {', '.join(kd.KINDS)}"
            )
        return getattr(self, _field(key))

    def canonical(self) -> str:
        """Canonical text, e.g. ``"dt=5ms,rot=10deg"``; ``"none"`` when empty."""
        parts = [self.get(k).canonical() for k in self.kinds]
        return ",".join(parts) if parts else "none"

    def magnitude(self, kind: str) -> float | None:
        """The size of one kind in its table unit, or ``None`` when it is absent.

        Units: rot degrees, trans metres, dt milliseconds, imu-noise factor, frame-drop
        fraction, unsync 1.0 when present, focal percent, pp pixels, image-noise grey levels.

        Raises:
            PerturbSpecError: for an unknown kind name.
        """
        item = self.get(kind)
        return None if item is None else float(item.magnitude())

    def combined(self, other: PerturbationSpec) -> PerturbationSpec:
        """Union of two specs; raises :class:`PerturbSpecError` when a kind is in both."""
        both = [k for k in self.kinds if k in other.kinds]
        if both:
            raise PerturbSpecError(
                f"cannot combine '{self.canonical()}' and '{other.canonical()}': "
                f"{', '.join(both)} appears in both"
            )
        merged = {_field(k): self.get(k) for k in self.kinds}
        merged.update({_field(k): other.get(k) for k in other.kinds})
        return PerturbationSpec(**merged)

    def __str__(self) -> str:
        return self.canonical()


def parse(spec: str | PerturbationSpec) -> PerturbationSpec:
    """Parse a spec string (``""`` or ``"none"`` give the empty spec).

    Args:
        spec: text such as ``"rot=10deg:kappa=5:mu=0,0,1,dt=-5ms"``; a spec object is
            returned unchanged.

    Raises:
        PerturbSpecError: one line naming the problem and listing the accepted forms.
    """
    if isinstance(spec, PerturbationSpec):
        return spec
    if not isinstance(spec, str):
        raise PerturbSpecError(f"a perturbation spec must be a string, got {type(spec).__name__}")
    text = sx.normalise_text(spec)
    if text in ("", "none"):
        return PerturbationSpec()
    found: dict[str, Any] = {}
    for raw in sx.split_items(text, ACCEPTED_HELP):
        key, item = parse_item(raw, spec)
        if key in found:
            raise sx.spec_error(f"'{key}' appears twice", spec, ACCEPTED_HELP)
        found[key] = item
    return PerturbationSpec(**{_field(k): v for k, v in found.items()})


def parse_item(raw: sx.RawItem, spec: str) -> tuple[str, Any]:
    """Interpret one split item; errors are re-raised in the one-line format."""
    if raw.key == "none":
        raise sx.spec_error("'none' cannot be combined with other items", spec, ACCEPTED_HELP)
    if raw.key in kd.PRESETS:
        expansion = kd.PRESETS[raw.key]
        if raw.value is not None or raw.options:
            raise sx.spec_error(f"the preset '{raw.key}' takes no value or options; to change "
                                f"them, write its expansion '{expansion}'", spec, ACCEPTED_HELP)
        return parse_item(sx.split_items(expansion, ACCEPTED_HELP)[0], spec)
    cls = kd.KINDS.get(raw.key)
    if cls is None:
        raise sx.spec_error(f"unknown perturbation '{raw.key}'", spec, ACCEPTED_HELP)
    if raw.value is not None and "," in raw.value:
        raise sx.spec_error(
            f"several values for '{raw.key}' ({raw.value}); a list of values is a sweep "
            "(expand_sweep / --sweep)", spec, ACCEPTED_HELP,
        )
    if raw.value is not None and ":" in raw.value:
        raise sx.spec_error(
            f"range '{raw.value}' for '{raw.key}'; ranges are for augmentation specs "
            "(parse_augment)", spec, ACCEPTED_HELP,
        )
    opts: dict[str, str] = {}
    for name, value in raw.options:
        if name in opts:
            raise sx.spec_error(f"option '{name}' of '{raw.key}' given twice", spec, ACCEPTED_HELP)
        opts[name] = value
    try:
        return raw.key, cls.from_text(raw.value, opts)
    except PerturbSpecError as exc:
        raise sx.spec_error(str(exc), spec, ACCEPTED_HELP) from None


@functools.cache
def _preset_of_canonical() -> dict[str, str]:
    return {parse(expansion).canonical(): name for name, expansion in kd.PRESETS.items()}


def preset_name(spec: str | PerturbationSpec) -> str | None:
    """The preset whose expansion ``spec`` is (``"kitti-sync"``), or ``None``."""
    return _preset_of_canonical().get(parse(spec).canonical())


def canonical(spec: str | PerturbationSpec) -> str:
    """Canonical text of a spec string or object (``canonical("rot=10deg,dt=5ms")``)."""
    return parse(spec).canonical()


def combine(a: str | PerturbationSpec, b: str | PerturbationSpec) -> str:
    """Canonical text of the union of two specs (``"none"`` is neutral).

    Raises:
        PerturbSpecError: when a kind appears in both, or either cannot be parsed.
    """
    return parse(a).combined(parse(b)).canonical()
