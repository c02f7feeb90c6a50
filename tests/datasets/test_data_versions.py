"""The data sources' output matches the reference recorded for their data versions.

A stored result is current while the data fingerprint it recorded equals its source's
(``simulator.<version>``, ``semireal.<version>.<simulator's>``, ...); this test keeps those
fingerprints honest. A failure means a source's output changed: if on purpose, give its
``DATA_VERSION`` a new value and record the reference again (``python
tests/datasets/data_reference.py --write``); otherwise the change broke the data that every
stored result was made on.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
import data_reference as ref  # noqa: E402

FLOAT_RTOL, FLOAT_ATOL = 1e-9, 1e-12  # last-bit differences of another numpy or libm
PIXEL_ATOL = 0.05  # grey levels of an 8x8 block mean
ALL = [(source, name) for source, cases in ref.CASES.items() for name in cases]


@pytest.fixture(scope="module")
def recorded():
    return json.loads(ref.REFERENCE.read_text(encoding="utf-8"))


@pytest.mark.parametrize("source", list(ref.CASES))
def test_the_reference_is_of_each_sources_data_version(recorded, source):
    assert recorded[source]["data_version"] == ref.version(source), (
        f"data_reference.json was recorded for another {source} data version: record it again")
    assert set(recorded[source]["cases"]) == set(ref.CASES[source])


@pytest.mark.parametrize(("source", "name"), ALL)
def test_each_source_makes_the_recorded_sequences(recorded, source, name):
    if not ref.available(source):
        pytest.skip(f"real data folder not found: {ref.shared_data()}")
    want = recorded[source]["cases"][name]
    got = ref.case_output(source, name)
    assert set(got) == set(want)
    for key, value in want.items():
        a, b = np.asarray(got[key]), np.asarray(value)
        assert a.shape == b.shape, f"{name}: {key} has shape {a.shape}, recorded {b.shape}"
        if key.endswith("_ns") or key.startswith("n_"):
            np.testing.assert_array_equal(a, b, err_msg=f"{name}: {key}")
        elif key.startswith("frame"):
            np.testing.assert_allclose(a, b, rtol=0, atol=PIXEL_ATOL, err_msg=f"{name}: {key}")
        else:
            np.testing.assert_allclose(a, b, rtol=FLOAT_RTOL, atol=FLOAT_ATOL,
                                       err_msg=f"{name}: {key}")
