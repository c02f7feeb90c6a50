"""Perturbation spec syntax: units, errors, canonical form, sweeps, combination, augmentation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vio_bench.core.errors import PerturbSpecError
from vio_bench.perturb import (
    ACCEPTED_HELP,
    FocalError,
    FrameDrop,
    ImageNoise,
    ImuNoiseScale,
    PerturbationSpec,
    PrincipalPointError,
    RotationError,
    TimeOffset,
    TranslationError,
    Unsync,
    combine,
    expand_sweep,
    parse,
    parse_augment,
    sample,
)

# ---------------------------------------------------------------- units and values


@pytest.mark.parametrize(
    "text, kind, value",
    [
        ("rot=10deg", "rot", 10.0),
        ("rot=0.5rad", "rot", math.degrees(0.5)),
        ("trans=5cm", "trans", 0.05),
        ("trans=12mm", "trans", 0.012),
        ("trans=0.3m", "trans", 0.3),
        ("dt=5ms", "dt", 5.0),
        ("dt=-250us", "dt", -0.25),
        ("dt=1s", "dt", 1000.0),
        ("dt=7ns", "dt", 7e-6),
        ("imu-noise=2.5", "imu-noise", 2.5),
        ("frame-drop=0.1", "frame-drop", 0.1),
        ("unsync", "unsync", 1.0),
        ("focal=-2%", "focal", -2.0),
        ("pp=3px", "pp", 3.0),
        ("image-noise=4", "image-noise", 4.0),
    ],
)
def test_units_and_magnitudes(text, kind, value):
    spec = parse(text)
    assert spec.magnitude(kind) == pytest.approx(value, rel=1e-15)
    for other in ("rot", "trans", "dt", "imu-noise", "frame-drop", "unsync"):
        if other != kind:
            assert spec.magnitude(other) is None


def test_time_values_are_exact_integer_nanoseconds():
    assert parse("dt=0.1ms").dt == TimeOffset(100_000)
    assert parse("dt=1.5s").dt.dt_ns == 1_500_000_000
    assert parse("dt=-3us").dt.dt_ns == -3_000
    assert isinstance(parse("dt=20ms").dt.dt_ns, int)


def test_spellings_of_one_perturbation_are_equal():
    assert parse("trans=5cm") == parse("trans=50mm") == parse("trans=0.05m")
    assert parse("dt=5ms") == parse("dt=5000us") == parse("dt=0.005s")
    assert parse("rot=180deg") == parse(f"rot={math.pi!r}rad")
    assert parse(" Rot = 10 DEG , dt=5ms ") == parse("dt=5ms,rot=10deg")


def test_empty_spec():
    for text in ("", "none", " NONE "):
        spec = parse(text)
        assert spec.is_empty and spec == PerturbationSpec()
        assert spec.canonical() == "none"
    assert not parse("rot=0deg").is_empty


def test_canonical_order_and_form():
    assert parse("rot=10deg,dt=5ms").canonical() == "dt=5ms,rot=10deg"
    assert parse("unsync,trans=0.1m,imu-noise=2.0").canonical() == "imu-noise=2,trans=10cm,unsync"
    assert parse("dt=-0.5ms").canonical() == "dt=-500us"
    assert parse("dt=0s").canonical() == "dt=0ms"
    assert parse("trans=1000mm").canonical() == "trans=1m"
    assert parse("rot=10deg:kappa=5:mu=0,0,2").canonical() == "rot=10deg:kappa=5:mu=0,0,1"
    # kappa=0 draws the axis uniformly, so a mean direction means nothing and is dropped
    assert parse("rot=10deg:kappa=0:mu=1,0,0") == parse("rot=10deg")
    assert parse("unsync:offset=0.5:2s:drift=100:1000ppm:jitter=2ms").canonical() == "unsync"
    assert (
        parse("unsync:jitter=0ms:offset=1s").canonical() == "unsync:offset=1s:jitter=0ms"
    )


def test_rotation_options():
    r = parse("rot=10deg:kappa=50:mu=0,0,-1,dt=1ms").rot
    assert r == RotationError(10.0, 50.0, (0.0, 0.0, -1.0))
    assert parse("rot=5deg:kappa=3").rot.mu == (0.0, 0.0, 1.0)  # default mean axis: z of I
    mu = parse("rot=5deg:kappa=3:mu=1,1,0").rot.mu
    assert np.linalg.norm(mu) == pytest.approx(1.0, abs=1e-15)


# ---------------------------------------------------------------- errors


@pytest.mark.parametrize(
    "text, fragment",
    [
        ("rott=10deg", "unknown perturbation 'rott' in 'rott=10deg'"),
        ("rot=10", "needs a unit"),
        ("trans=5", "needs a unit"),
        ("dt=5", "needs a unit"),
        ("rot=10m", "expected deg|rad"),
        ("dt=0.5ns", "whole number of nanoseconds"),
        ("rot=10deg,rot=5deg", "appears twice"),
        ("rot=0,5deg", "sweep"),
        ("rot=0:20deg", "augmentation"),
        ("rot=-5deg", "0..180"),
        ("rot=181deg", "0..180"),
        ("rot=10deg:kappa=-1", "kappa"),
        ("rot=10deg:mu=0,1", "three numbers"),
        ("rot=10deg:kappa=1:mu=0,0,0", "zero vector"),
        ("rot=10deg:spin=1", "no option 'spin'"),
        ("trans=-1cm", ">= 0"),
        ("imu-noise=0.5", "imu-noise"),
        ("imu-noise=2x", "plain number"),
        ("frame-drop=1", "frame-drop"),
        ("focal=2", "needs a unit"),
        ("unsync=1", "takes no value"),
        ("unsync:offset=2:1s", "LO <= HI"),
        ("rot", "needs an angle"),
        ("rot=", "no value"),
        ("dt=5ms,,rot=1deg", "empty item"),
        ("dt=5ms,", "empty item"),
        ("5,rot=1deg", "without a key"),
        ("rot=nandeg", "not a number"),
        ("rot=infdeg", "not a number"),
        ("rot=1e400deg", "too large"),
        ("dt=1e999s", "beyond"),
        ("none,rot=1deg", "'none' cannot be combined"),
    ],
)
def test_malformed_specs_raise_one_line_with_the_accepted_forms(text, fragment):
    with pytest.raises(PerturbSpecError) as info:
        parse(text)
    msg = str(info.value)
    assert fragment in msg
    assert "\n" not in msg
    assert msg.endswith("; accepted: " + ACCEPTED_HELP)


def test_accepted_help_is_one_line_naming_every_kind():
    assert "\n" not in ACCEPTED_HELP
    for form in ("rot=ANGLE[deg|rad]", "trans=DIST[mm|cm|m]", "dt=TIME[ns|us|ms|s]", "unsync",
                 "imu-noise=FACTOR", "frame-drop=FRACTION", "focal=", "pp=", "image-noise="):
        assert form in ACCEPTED_HELP


def test_magnitude_of_an_unknown_kind_raises():
    with pytest.raises(PerturbSpecError, match="unknown perturbation kind"):
        parse("rot=1deg").magnitude("rotation")
    assert parse("imu-noise=3").magnitude("imu_noise") == 3.0


def test_dataclass_constructors_validate():
    with pytest.raises(PerturbSpecError):
        RotationError(200.0)
    with pytest.raises(PerturbSpecError):
        TimeOffset(1.5)
    with pytest.raises(PerturbSpecError):
        PerturbationSpec(rot=TimeOffset(5))


# ---------------------------------------------------------------- round trip (property)

finite = dict(allow_nan=False, allow_infinity=False)
kinds_st = {
    "rot": st.builds(
        RotationError,
        st.floats(0, 180, **finite),
        st.one_of(st.just(0.0), st.floats(1e-3, 1e4, **finite)),
        st.tuples(*[st.floats(-1, 1, **finite)] * 3).filter(lambda v: sum(x * x for x in v) > 1e-6),
    ),
    "trans": st.builds(TranslationError, st.floats(0, 10, **finite)),
    "dt": st.builds(TimeOffset, st.integers(-10**13, 10**13)),
    "unsync": st.builds(
        lambda a, b, c, d, j: Unsync(min(a, b), max(a, b), min(c, d), max(c, d), j),
        st.integers(0, 10**10), st.integers(0, 10**10),
        st.floats(0, 1e5, **finite), st.floats(0, 1e5, **finite), st.integers(0, 10**8),
    ),
    "imu_noise": st.builds(ImuNoiseScale, st.floats(1, 1e4, **finite)),
    "frame_drop": st.builds(FrameDrop, st.floats(0, 0.999, **finite)),
    "focal": st.builds(FocalError, st.floats(-49.9, 49.9, **finite)),
    "pp": st.builds(PrincipalPointError, st.floats(0, 1e3, **finite)),
    "image_noise": st.builds(ImageNoise, st.floats(0, 255, **finite)),
}


@st.composite
def specs(draw):
    chosen = draw(st.sets(st.sampled_from(sorted(kinds_st))))
    return PerturbationSpec(**{k: draw(kinds_st[k]) for k in chosen})


@settings(max_examples=300, deadline=None)
@given(specs())
def test_canonical_round_trip(spec):
    text = spec.canonical()
    assert parse(text) == spec
    assert parse(text).canonical() == text


@st.composite
def spec_texts(draw):
    """Random spellings: values in random units, random order, random case and spaces."""
    parts = []
    if draw(st.booleans()):
        deg = draw(st.integers(0, 180))
        parts.append(draw(st.sampled_from([f"rot={deg}deg", f"rot={math.radians(deg)!r}rad"])))
    if draw(st.booleans()):
        mm = draw(st.integers(0, 5000))
        parts.append(draw(st.sampled_from([f"trans={mm}mm", f"trans={mm / 10}cm",
                                           f"trans={mm / 1000}m"])))
    if draw(st.booleans()):
        us = draw(st.integers(-10**6, 10**6))
        parts.append(draw(st.sampled_from([f"dt={us}us", f"dt={us * 1000}ns",
                                           f"dt={us / 1000}ms"])))
    if draw(st.booleans()):
        parts.append("unsync")
    if draw(st.booleans()):
        parts.append(f"imu-noise={draw(st.integers(10, 100)) / 10}")
    order = draw(st.permutations(parts))
    text = " , ".join(order) if draw(st.booleans()) else ",".join(order)
    return text.upper() if draw(st.booleans()) else text


@settings(max_examples=200, deadline=None)
@given(spec_texts())
def test_parse_canonical_parse_is_stable(text):
    spec = parse(text)
    assert parse(spec.canonical()) == spec
    assert parse(text.lower().replace(" ", "")) == spec


# ---------------------------------------------------------------- combine and sweeps


def test_combine():
    assert combine("rot=10deg", "dt=5ms") == "dt=5ms,rot=10deg"
    assert combine("none", "trans=1cm") == "trans=1cm"
    assert combine("rot=1deg,unsync", "") == "rot=1deg,unsync"
    with pytest.raises(PerturbSpecError, match="rot appears in both"):
        combine("rot=10deg", "dt=1ms,rot=5deg")


def test_expand_sweep_single_key():
    assert expand_sweep("rot=0,5,10,15deg") == ["rot=0deg", "rot=5deg", "rot=10deg", "rot=15deg"]
    assert expand_sweep("dt=0,500us,1,2ms") == ["dt=0ms", "dt=500us", "dt=1ms", "dt=2ms"]
    assert expand_sweep("dt=-5,5ms") == ["dt=-5ms", "dt=5ms"]
    assert expand_sweep("trans=1cm,0.05m") == ["trans=1cm", "trans=5cm"]
    assert expand_sweep("rot=5,10deg:kappa=20:mu=1,0,0") == [
        "rot=5deg:kappa=20:mu=1,0,0", "rot=10deg:kappa=20:mu=1,0,0"]
    assert expand_sweep("unsync") == ["unsync"]
    assert expand_sweep("none") == ["none"]
    assert expand_sweep("rot=5,5deg") == ["rot=5deg"]


def test_expand_sweep_grid():
    grid = ["dt=0ms,rot=0deg", "dt=5ms,rot=0deg", "dt=0ms,rot=10deg", "dt=5ms,rot=10deg"]
    assert expand_sweep(["rot=0,10deg", "dt=0,5ms"]) == grid
    assert expand_sweep("rot=0,10deg,dt=0,5ms") == grid
    assert len(expand_sweep(["rot=0,5,10deg", "trans=0,1cm", "imu-noise=1,2"])) == 12


@pytest.mark.parametrize(
    "sweep, fragment",
    [
        ("rot=0,5,10", "needs a unit"),
        ("rot=0,5deg,rot=10deg", "swept twice"),
        ("rott=0,5deg", "unknown perturbation"),
        ("rot=0,,5deg", "empty item"),
    ],
)
def test_expand_sweep_errors(sweep, fragment):
    with pytest.raises(PerturbSpecError, match=fragment) as info:
        expand_sweep(sweep)
    assert "\n" not in str(info.value)


def test_expand_sweep_list_with_a_key_twice():
    with pytest.raises(PerturbSpecError, match="swept twice"):
        expand_sweep(["rot=0,5deg", "rot=10deg"])


# ---------------------------------------------------------------- augmentation ranges


def test_parse_augment_round_trip_and_errors():
    aug = parse_augment("rot=0:20deg:kappa=5,dt=-50:50ms:p=0.5,unsync:p=0.2,trans=0.5:2cm")
    assert [i.key for i in aug.items] == ["dt", "rot", "trans", "unsync"]
    assert parse_augment(aug.canonical()) == aug
    assert aug.items[0].value_range() == (-50_000_000, 50_000_000)
    assert aug.items[2].value_range() == (0.005, 0.02)  # unit at the end applies to both ends
    assert parse_augment("rot=5deg").items[0].value_range() == (5.0, 5.0)
    assert parse_augment("none").is_empty
    for bad, fragment in [("rot=20:0deg", "LO > HI"), ("dt=0:5ms:p=0", "p must be"),
                          ("rot=0:20", "needs a unit"), ("rott=0:1deg", "unknown")]:
        with pytest.raises(PerturbSpecError, match=fragment):
            parse_augment(bad)


def test_sample_draws_within_ranges_with_the_stated_probability():
    aug = parse_augment("rot=2:20deg:kappa=5:mu=1,0,0,dt=-50:50ms:p=0.5,imu-noise=1:3")
    rng = np.random.default_rng(7)
    draws = [sample(aug, rng) for _ in range(2000)]
    angles = np.array([s.rot.angle_deg for s in draws])
    assert angles.min() >= 2 and angles.max() <= 20
    assert np.mean(angles) == pytest.approx(11.0, abs=0.5)  # uniform in [2, 20]
    assert all(s.rot.kappa == 5 and s.rot.mu == (1.0, 0.0, 0.0) for s in draws)
    has_dt = np.array([s.dt is not None for s in draws])
    assert has_dt.mean() == pytest.approx(0.5, abs=0.05)
    dts = np.array([s.dt.dt_ns for s in draws if s.dt is not None])
    assert dts.min() >= -50_000_000 and dts.max() <= 50_000_000 and dts.min() < 0 < dts.max()
    factors = np.array([s.imu_noise.factor for s in draws])
    assert factors.min() >= 1 and factors.max() <= 3


def test_sample_is_deterministic_per_seed():
    aug = "rot=0:20deg,trans=0:5cm:p=0.5"
    assert sample(aug, 3) == sample(aug, 3)
    assert [sample(aug, s) for s in range(5)] != [sample(aug, 3)] * 5


def test_the_kitti_sync_preset_is_its_expansion():
    from vio_bench.perturb import PRESETS, preset_name

    spec = parse("kitti-sync")
    assert spec == parse(PRESETS["kitti-sync"])
    u = spec.unsync
    assert (u.offset_lo_ns, u.offset_hi_ns) == (5_000_000, 20_000_000)
    assert (u.drift_lo_ppm, u.drift_hi_ppm, u.jitter_ns) == (0.0, 0.0, 1_000_000)
    assert preset_name("kitti-sync") == "kitti-sync" == preset_name(spec.canonical())
    assert preset_name("unsync") is None and preset_name("none") is None
    assert parse("KITTI-Sync, rot=5deg").canonical() == "rot=5deg," + spec.canonical()
    assert expand_sweep("kitti-sync") == [spec.canonical()]
    for bad in ("kitti-sync:jitter=2ms", "kitti-sync=1"):
        with pytest.raises(PerturbSpecError, match="preset 'kitti-sync' takes no value"):
            parse(bad)
    with pytest.raises(PerturbSpecError, match="appears twice"):
        parse("kitti-sync,unsync")
    assert "kitti-sync" in ACCEPTED_HELP
