"""The one KEY=VALUE grammar (``vio_bench.core.keyvalue``): text and typed values."""

from __future__ import annotations

import pytest

from vio_bench.core.errors import ConfigError
from vio_bench.core.keyvalue import coerce_value, split_key_value


def test_split_key_value():
    assert split_key_value("a=b=c") == ("a", "b=c")
    assert split_key_value(" k =") == ("k", "")
    for bad in ("k", "=1", " =1"):
        with pytest.raises(ConfigError, match=f"--option '{bad}': expected KEY=VALUE"):
            split_key_value(bad, "--option")


@pytest.mark.parametrize(("value", "default", "expected"), [
    (True, False, True),
    (3, 1.0, 3.0),
    (float("inf"), 1.0, float("inf")),
    (4.0, 1, 4),
    ((1, 2), [0], [1, 2]),
    ({"k": 1}, {}, {"k": 1}),
    ("anything", None, "anything"),
    ([1, "x"], None, [1, "x"]),
])
def test_typed_values_keep_or_widen_their_type(value, default, expected):
    got = coerce_value(value, default, "k")
    assert got == expected and type(got) is type(expected)


@pytest.mark.parametrize(("value", "default"), [
    (1, False),        # an int is not a bool
    (True, 1.0),       # a bool is not a number
    (True, 3),
    (4.5, 3),          # not integral
    (float("nan"), 1.0),
    (3, "x"),          # a number is not text
    ("1.5", 3),
    ([1], {"k": 0}),
])
def test_typed_and_text_values_of_the_wrong_type_name_the_key(value, default):
    with pytest.raises(ConfigError, match="parameter 'e.k'"):
        coerce_value(value, default, "e.k")
