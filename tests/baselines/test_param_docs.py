"""Every baseline estimator describes each of its parameters, and nothing else; the ekf-weiss
parameters keep their keys, defaults and checks."""

from __future__ import annotations

from dataclasses import dataclass, field

import pytest

from vio_bench import registry
from vio_bench.baselines.ekf_weiss import EkfWeiss, EkfWeissCalib
from vio_bench.baselines.ekf_weiss.params import CalibParams, FilterParams, split_params
from vio_bench.core.errors import ConfigError
from vio_bench.estimator.param_docs import describe, field_docs, param

BASELINES = ["ekf-weiss", "ekf-weiss-calib", "external", "gtsam-vio", "gtsam-vio-calib",
             "imu-only", "msckf", "msckf-calib", "vo-mono", "zero-motion"]

# a key ending like this has a value with that unit, which its description must name
UNIT_SUFFIXES = {"_m": "m", "_deg": "deg", "_s": "s", "_px": "px", "_mps": "m/s", "_ms": "ms"}


def _registered_baselines() -> list[str]:
    reg = registry.default_estimators()
    return [n for n in reg.names() if reg.source(n).startswith("vio_bench.baselines")]


def test_every_baseline_is_covered():
    assert sorted(_registered_baselines()) == BASELINES


@pytest.mark.parametrize("name", BASELINES)
def test_every_default_is_described_and_nothing_else(name):
    est = registry.default_estimators().create(name)
    defaults = est.default_params()
    docs = est.describe_params()
    assert list(docs) == list(defaults)
    assert all(isinstance(v, str) and v.strip() for v in docs.values())


@pytest.mark.parametrize("name", BASELINES)
def test_a_key_with_a_unit_names_it(name):
    est = registry.default_estimators().create(name)
    for key, text in est.describe_params().items():
        for suffix, unit in UNIT_SUFFIXES.items():
            if key.endswith(suffix):
                assert f"[{unit}" in text, (key, text)


def test_field_docs_need_a_doc_on_every_field():
    @dataclass(frozen=True)
    class Good:
        a: float = param(1.0, "length", "m")
        b: int = param(2, "count")

    @dataclass(frozen=True)
    class Bad:
        a: float = param(1.0, "length", "m")
        b: int = field(default=2)

    assert field_docs(Good, "x_") == {"x_a": "length [m]", "x_b": "count"}
    assert describe("length", "m") == "length [m]"
    with pytest.raises(TypeError, match="Bad.b has no doc"):
        field_docs(Bad)


# ------------------------------------------------------------------------ ekf-weiss params
FILTER_DEFAULTS = {
    "init": "groundtruth", "imu_noise_scale": 1.0, "vo_sigma_pos_m": 0.03,
    "vo_sigma_rot_deg": 0.5, "vo_sigma_pos_rel": 0.05, "gate_chi2": 40.0,
    "max_consecutive_rejects": 10, "scale_rw_rel": 0.01, "kf_scale_drift_rel": 0.1,
    "kf_rot_drift_deg": 0.1, "kf_pos_drift_m": 0.01, "vw_rot_rw_deg": 0.1, "vw_pos_rw_m": 0.01,
    "init_sigma_pos_m": 0.01, "init_sigma_vel_mps": 0.05, "init_sigma_att_deg": 0.5,
    "init_sigma_gyro_bias": 0.0001, "init_sigma_accel_bias": 0.05, "reanchor_interval_s": 1.0,
    "anchor_sigma_scale_rel": 0.2, "anchor_min_baseline_m": 0.05, "max_pos_sigma_m": 100.0,
    "max_vel_sigma_mps": 20.0, "max_att_sigma_deg": 45.0, "min_scale_ratio": 0.05,
    "vo_gyro_aided": False, "motion_constraint": "auto", "vehicle_forward_axis": "auto",
    "nhc_sigma_mps": 0.1, "ground_height": "auto", "ground_sigma_rel": 0.2,
    "ground_height_rw_m": 0.001, "ground_gate_chi2": 9.0, "ground_min_points": 5,
    "ground_inlier_rel": 0.03,
}
CALIB_DEFAULTS = {
    "calib_sigma_rot_deg": 10.0, "calib_sigma_trans_m": 0.05, "calib_sigma_td_ms": 50.0,
    "calib_rot_rw_deg": 0.0, "calib_trans_rw_m": 0.0, "calib_td_rw_ms": 0.0,
}


def test_ekf_weiss_defaults_keys_and_order():
    p = EkfWeiss().default_params()
    n = len(FILTER_DEFAULTS)
    assert list(p.items())[:n] == list(FILTER_DEFAULTS.items())
    assert all(k.startswith(("vo_", "frontend_")) for k in list(p)[n:])
    c = EkfWeissCalib().default_params()
    calib_filter = {**FILTER_DEFAULTS, "init_sigma_gyro_bias": 0.0003, "nhc_sigma_mps": 0.4}
    assert list(c.items())[: n + len(CALIB_DEFAULTS)] == (
        list(calib_filter.items()) + list(CALIB_DEFAULTS.items()))
    assert list(c)[n + len(CALIB_DEFAULTS):] == list(p)[n:]


def test_ekf_weiss_typed_views_from_text():
    merged = EkfWeissCalib().check_params({"gate_chi2": "12", "ground_min_points": "7",
                                           "calib_td_rw_ms": "0.5", "vo_gyro_aided": "yes"})
    filt, calib = split_params(merged, calibrates=True)
    assert isinstance(filt, FilterParams) and isinstance(calib, CalibParams)
    assert (filt.gate_chi2, filt.ground_min_points, filt.vo_gyro_aided) == (12.0, 7, True)
    assert calib.calib_td_rw_ms == 0.5
    assert split_params(EkfWeiss().default_params(), calibrates=False)[1] is None


@pytest.mark.parametrize(("cls", "params", "message"), [
    (EkfWeiss, {"gate_chi2": 0}, "ekf-weiss: parameter 'gate_chi2' must be > 0, got 0.0"),
    (EkfWeissCalib, {"ground_min_points": 2},
     "ekf-weiss-calib: parameter 'ground_min_points' must be an integer >= 3, got 2"),
    (EkfWeiss, {"vehicle_forward_axis": "w"},
     "ekf-weiss: parameter 'vehicle_forward_axis' must be 'auto' or an IMU axis "
     "(x, -x, y, -y, z, -z), got 'w'"),
    (EkfWeiss, {"ground_height": "q"},
     "ekf-weiss: parameter 'ground_height' must be one of auto, none, estimated, got 'q'"),
    (EkfWeiss, {"init": "nope"}, "parameter 'init': unknown mode 'nope'"),
])
def test_ekf_weiss_checks_name_the_estimator_and_the_parameter(cls, params, message):
    with pytest.raises(ConfigError) as err:
        cls().check_params(params)
    assert str(err.value).startswith(message)
