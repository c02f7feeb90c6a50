"""Every built-in estimator checks its parameter values before a sweep starts
(``check_params``), with the same checks its ``run`` applies."""

from __future__ import annotations

import pytest

from vio_bench import registry
from vio_bench.core.errors import ConfigError

BUILT_IN = ["zero-motion", "imu-only", "vo-mono", "ekf-weiss", "ekf-weiss-calib", "gtsam-vio",
            "gtsam-vio-calib", "vinet", "vinet-aug", "vnet", "external"]

BAD = [
    ("zero-motion", {"init": "bogus"}, "unknown mode 'bogus'"),
    ("imu-only", {"init": "bogus"}, "unknown mode 'bogus'"),
    ("imu-only", {"max_position_m": 0.0}, "'max_position_m' must be > 0"),
    ("vo-mono", {"init": "bogus"}, "unknown mode 'bogus'"),
    ("vo-mono", {"frontend_max_features": 3}, "max_features must be >= 8"),
    ("ekf-weiss", {"gate_chi2": -1.0}, "'gate_chi2' must be > 0"),
    ("ekf-weiss", {"vo_sigma_pos_rel": -0.1}, "'vo_sigma_pos_rel' must be >= 0"),
    ("ekf-weiss-calib", {"frontend_klt_window_px": 3}, "klt_window_px must be >= 5"),
    ("gtsam-vio", {"window_keyframes": 1}, "window_keyframes must be >= 2"),
    ("gtsam-vio-calib", {"init": "bogus"}, "unknown mode 'bogus'"),
    ("vinet", {"threads": 0}, "'threads' must be >= 1"),
    ("vnet", {"init": "bogus"}, "unknown mode 'bogus'"),
    ("external", {"frame": "sideways"}, "'frame' = 'sideways'; expected one of"),
    ("external", {"nope": 1}, "unknown parameter 'nope'"),
]


@pytest.fixture(scope="module")
def reg():
    return registry.default_estimators()


@pytest.mark.parametrize("name", BUILT_IN)
def test_the_defaults_pass_and_come_back_merged(reg, name):
    est = reg.create(name)
    assert est.check_params({}) == est.default_params()


@pytest.mark.parametrize(("name", "params", "message"), BAD)
def test_bad_values_are_refused(reg, name, params, message):
    with pytest.raises(ConfigError, match=message):
        reg.create(name).check_params(params)


def test_files_are_left_to_the_jobs(reg):
    # a remote cluster's workers may have the file where this machine has none
    assert reg.create("vinet").check_params({"checkpoint": "elsewhere.pt"})["checkpoint"] == (
        "elsewhere.pt")
    assert reg.create("external").check_params({"dir": "elsewhere"})["dir"] == "elsewhere"


def test_a_sweep_refuses_them_before_any_job_runs(tmp_path):
    from vio_bench.runner import ResultsStore, run_sweep

    with pytest.raises(ConfigError, match="^ekf-weiss: parameter 'init': unknown mode"):
        run_sweep(estimators=["zero-motion", "ekf-weiss"], params=["ekf-weiss.init=bogus"],
                  sequences=["test-0"], results=tmp_path / "res")
    assert ResultsStore(tmp_path / "res").count() == 0
