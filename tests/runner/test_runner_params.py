"""``--param`` strings coerced against an estimator's default parameter types."""

from __future__ import annotations

import pytest

from vio_bench.core.errors import ConfigError
from vio_bench.core.keyvalue import coerce_value
from vio_bench.runner.params import effective_params, resolve_params, split_param


@pytest.mark.parametrize(
    ("text", "default", "expected"),
    [
        ("true", False, True),
        ("Off", True, False),
        ("0", True, False),
        ("12", 3, 12),
        ("1e3", 3, 1000),
        ("-2", 3, -2),
        ("0.25", 1.0, 0.25),
        ("3", 1.0, 3.0),
        ("hello world", "x", "hello world"),
        ("1,2,3", [0.5], [1.0, 2.0, 3.0]),
        ("[1, 2]", (0.5, 1.0), [1.0, 2.0]),
        ("a,b", ["x"], ["a", "b"]),
        ("", [1], []),
        ('{"k": 1}', {"k": 0}, {"k": 1}),
        ("null", None, None),
        ("2.5", None, 2.5),
        ("plain", None, "plain"),
    ],
)
def test_coercion_follows_the_default_type(text, default, expected):
    value = coerce_value(text, default, "e.k")
    assert value == expected
    assert type(value) is type(expected)


@pytest.mark.parametrize(
    ("text", "default"),
    [("maybe", False), ("1.5", 3), ("x", 3), ("nan", 1.0), ("inf", 1.0), ("1,x", [1]),
     ("[1,", [1]), ("[1]", {"k": 1})],
)
def test_bad_values_name_the_parameter(text, default):
    with pytest.raises(ConfigError, match="'e.k'"):
        coerce_value(text, default, "e.k")


def test_split_param():
    assert split_param("gtsam-vio.window=10") == ("gtsam-vio", "window", "10")
    assert split_param("window=a=b") == (None, "window", "a=b")
    for bad in ("window", "=3", ".k=1", "e.=1"):
        with pytest.raises(ConfigError):
            split_param(bad)


DEFAULTS = {"a": {"x": 1, "flag": False, "seed": 0}, "b": {"flag": False, "name": "n"}}


def test_resolve_params_targets_and_drops_defaults():
    out = resolve_params(["a.x=2", "flag=yes", "b.name=n"], DEFAULTS)
    assert out == {"a": {"x": 2, "flag": True}, "b": {"flag": True}}
    assert resolve_params(["a.x=1"], DEFAULTS) == {}
    # a later item restoring the default removes the override
    assert resolve_params(["a.x=5", "a.x=1"], DEFAULTS) == {}


@pytest.mark.parametrize(
    ("item", "message"),
    [("c.x=1", "not in this sweep"), ("a.nope=1", "no parameter 'nope'"),
     ("nope=1", "no selected estimator"), ("a.seed=3", "seed"), ("a.x=one", "integer")],
)
def test_resolve_params_errors(item, message):
    with pytest.raises(ConfigError, match=message):
        resolve_params([item], DEFAULTS)


def test_effective_params_sets_seed_only_when_declared():
    assert effective_params({"x": 1, "seed": 0}, {"x": 2}, 7) == {"x": 2, "seed": 7}
    assert effective_params({"x": 1}, {}, 7) == {"x": 1}
