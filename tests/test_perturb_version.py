"""``PERTURBATION_VERSION`` guards the perturbed data: stored rows of perturbed jobs record it
and are run again when it changes, so any change of what a perturbation does must bump it.

The recorded values are what version 1 makes of the analytic fixture sequence of
``test_perturb_apply.py`` (weighted sums of the IMU samples, camera stamps and three frames).
When this test fails after an intended change, bump ``vio_bench.perturb.PERTURBATION_VERSION``
and record the new values under it; when it fails after an unintended one, that is a bug.
"""

from __future__ import annotations

import numpy as np
import pytest
from test_perturb_apply import make_sequence

from vio_bench.core.types import Sequence
from vio_bench.perturb import KINDS, PERTURBATION_VERSION, apply, parse

SEED = 3
RECORDED = {
    1: {
        "none": [1201.0, -138981826336.1965, 17.60231765994332, -124.00558057236705, 117.0,
                 21319099476.180332, -664.8281305258024, 9363.820917915951, 2240.6195130787946],
        "rot=10deg": [1201.0, -138981826336.1965, 15.999964394528046, -163.34824098303002,
                      117.0, 21319099476.180332, -664.8281305258024, 9363.820917915951,
                      2240.6195130787946],
        "trans=5cm": [1201.0, -138981826336.1965, 17.60231765994332, -126.16956313731046,
                      117.0, 21319099476.180332, -664.8281305258024, 9363.820917915951,
                      2240.6195130787946],
        "dt=20ms": [1201.0, -138981826336.1965, 17.60231765994332, -124.00558057236705,
                    117.0, 21459320838.37574, -664.8281305258024, 9363.820917915951,
                    2240.6195130787946],
        "unsync": [1201.0, -138981826336.1965, 17.60231765994332, -124.00558057236705, 117.0,
                   12102721315.291548, -664.8281305258024, 9363.820917915951,
                   2240.6195130787946],
        "imu-noise=3": [1201.0, -138981826336.1965, 17.323523861032644, -124.39792971095886,
                        117.0, 21319099476.180332, -664.8281305258024, 9363.820917915951,
                        2240.6195130787946],
        "frame-drop=0.2": [1201.0, -138981826336.1965, 17.60231765994332, -124.00558057236705,
                           94.0, 47262018799.30703, -664.8281305258024, 3719.28618198381,
                           2240.6195130787946],
        "focal=5%": [1201.0, -138981826336.1965, 17.60231765994332, -124.00558057236705,
                     117.0, 21319099476.180332, -3336.628962437575, -149.02127464792466,
                     -4612.5444750820425],
        "pp=3px": [1201.0, -138981826336.1965, 17.60231765994332, -124.00558057236705, 117.0,
                   21319099476.180332, -1483.2131328402247, 152.15346676326044,
                   -139.652448407036],
        "image-noise=4": [1201.0, -138981826336.1965, 17.60231765994332, -124.00558057236705,
                          117.0, 21319099476.180332, -917.7866946127069, 10238.747644756972,
                          1892.6278344472757],
    },
}


def _weighted(x: np.ndarray) -> float:
    """A sum of ``x`` with fixed pseudo-random weights (sensitive to every element)."""
    x = np.asarray(x, dtype=float)
    w = np.random.default_rng(0).standard_normal(x.size).reshape(x.shape)
    return float((x * w).sum())


def summary(seq: Sequence) -> list[float]:
    cam = seq.camera
    n = len(cam)
    out = [float(len(seq.imu.t_ns)), _weighted(seq.imu.t_ns), _weighted(seq.imu.gyro),
           _weighted(seq.imu.accel), float(n), _weighted(cam.t_ns)]
    return out + [_weighted(cam.frame(k)) for k in (0, n // 2, n - 1)]


@pytest.fixture(scope="module")
def base() -> Sequence:
    return make_sequence()


def test_the_current_version_has_recorded_values():
    assert PERTURBATION_VERSION in RECORDED, (
        f"record the values of PERTURBATION_VERSION {PERTURBATION_VERSION} here")
    kinds = {spec.split("=")[0] for spec in RECORDED[PERTURBATION_VERSION]} - {"none"}
    assert kinds == set(KINDS), "every perturbation kind needs a recorded case"


@pytest.mark.parametrize("spec", sorted(RECORDED[max(RECORDED)]))
def test_perturbed_data_is_what_this_version_recorded(base, spec):
    got = summary(apply(base, parse(spec), seed=SEED))
    want = RECORDED[PERTURBATION_VERSION][spec]
    np.testing.assert_allclose(
        got, want, rtol=1e-9, atol=1e-9,
        err_msg=f"'{spec}' perturbs the data differently from PERTURBATION_VERSION "
                f"{PERTURBATION_VERSION}: bump it (stored perturbed rows are then rerun)")


def test_the_summary_sees_every_kind(base):
    # a kind whose effect the summary misses would not be guarded
    plain = summary(base)
    changed = {spec for spec in RECORDED[max(RECORDED)] if spec != "none"
               and summary(apply(base, parse(spec), seed=SEED)) != plain}
    assert changed == set(RECORDED[max(RECORDED)]) - {"none"}
