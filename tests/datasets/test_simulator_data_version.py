"""The simulator's output matches the reference recorded for its data version.

A stored result is current while the data fingerprint it recorded equals the simulator's
(:mod:`vio_bench.datasets.synthetic.data_version`); this test keeps that fingerprint honest.
A failure means the simulator's output changed: if on purpose, give ``DATA_VERSION`` a new
value and record the reference again (``python tests/datasets/simulator_reference.py
--write``); otherwise the change broke the data every stored result was made on.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
import simulator_reference as ref  # noqa: E402

FLOAT_RTOL, FLOAT_ATOL = 1e-9, 1e-12  # last-bit differences of another numpy or libm
PIXEL_ATOL = 0.05  # grey levels of an 8x8 block mean


@pytest.fixture(scope="module")
def recorded():
    return json.loads(ref.REFERENCE.read_text(encoding="utf-8"))


def test_the_reference_is_of_this_data_version(recorded):
    from vio_bench.datasets.synthetic.data_version import DATA_VERSION

    assert recorded["data_version"] == DATA_VERSION, (
        "simulator_reference.json was recorded for another data version: record it again")
    assert set(recorded["cases"]) == set(ref.CASES)


@pytest.mark.parametrize("name", list(ref.CASES))
def test_the_simulators_output_is_the_recorded_one(recorded, name):
    want = recorded["cases"][name]
    got = ref.case_output(ref.CASES[name])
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
