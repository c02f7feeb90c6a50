"""Perturbations of calibration and synchronisation: pure functions ``Sequence -> Sequence``.

A perturbation makes the sensors' true relationship differ from the ``Calibration`` handed to
estimators by changing the sensor data, never the ground truth and never ``seq.calib``::

    from vio_bench import perturb
    spec = perturb.parse("rot=10deg,dt=5ms")       # frozen PerturbationSpec
    spec.canonical()                                # "dt=5ms,rot=10deg"
    seq2 = perturb.apply(seq, spec, seed=3)         # seq2.meta["perturbation"] records draws
    perturb.expand_sweep("rot=0,5,10,15deg")        # ["rot=0deg", ..., "rot=15deg"]
    perturb.parse("kitti-sync")                     # a preset: KITTI's camera-IMU timing
    perturb.sample(perturb.parse_augment("rot=0:20deg"), rng)   # training augmentation

Syntax: :mod:`vio_bench.perturb.spec`; sweeps: :mod:`~vio_bench.perturb.sweep`; ranges for
augmentation: :mod:`~vio_bench.perturb.augment`; seeded draws: :mod:`~vio_bench.perturb.sampling`.
numpy/scipy only.
"""

from vio_bench.perturb import kinds as _kinds
from vio_bench.perturb.apply import apply
from vio_bench.perturb.augment import AugmentItem, AugmentSpec, parse_augment, sample
from vio_bench.perturb.kinds import (
    FocalError,
    FrameDrop,
    ImageNoise,
    ImuNoiseScale,
    PrincipalPointError,
    RotationError,
    TimeOffset,
    TranslationError,
    Unsync,
)
from vio_bench.perturb.sampling import PerturbationDraw, draw, rng_for
from vio_bench.perturb.spec import (
    ACCEPTED_HELP,
    PerturbationSpec,
    canonical,
    combine,
    parse,
    preset_name,
)
from vio_bench.perturb.sweep import expand_sweep

KINDS: tuple[str, ...] = tuple(_kinds.KINDS)  # every kind's key, in canonical order
PRESETS = _kinds.PRESETS  # preset name -> the spec it stands for

# Version of what a perturbation does to a sequence (the draws for a seed and how they are
# applied). Stored rows of perturbed jobs record it and are run again when it changes, so bump
# it with any change of the perturbed data; ``tests/test_perturb_version.py`` fails until then.
PERTURBATION_VERSION = 1

__all__ = [
    "ACCEPTED_HELP",
    "KINDS",
    "PERTURBATION_VERSION",
    "PRESETS",
    "AugmentItem",
    "AugmentSpec",
    "FocalError",
    "FrameDrop",
    "ImageNoise",
    "ImuNoiseScale",
    "PerturbationDraw",
    "PerturbationSpec",
    "PrincipalPointError",
    "RotationError",
    "TimeOffset",
    "TranslationError",
    "Unsync",
    "apply",
    "canonical",
    "combine",
    "draw",
    "expand_sweep",
    "parse",
    "parse_augment",
    "preset_name",
    "rng_for",
    "sample",
]
