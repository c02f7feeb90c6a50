"""``benchmarks/learned_shape.py``: the paper-shape checks, on stores written row by row."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

from vio_bench.runner.grid import JobSpec
from vio_bench.runner.store import ResultRow, ResultsStore

SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "learned_shape.py"
DATASET = "synthetic:euroc-like"
PERTS = {0: "none", 5: "rot=5deg", 10: "rot=10deg", 15: "rot=15deg"}

# ATE per rotation error (deg); the final position error is twice the ATE
SHAPE = {
    "vinet": {0: 0.5, 5: 0.8, 10: 1.2, 15: 2.0},
    "vinet-aug": {0: 0.6, 5: 0.6, 10: 0.65, 15: 0.7},
    "vnet": {0: 2.0, 5: 2.0, 10: 2.0, 15: 2.0},
    "imu-only": {0: 10.0, 5: 300.0, 10: 600.0, 15: 900.0},
    "zero-motion": {0: 2.4, 5: 2.4, 10: 2.4, 15: 2.4},
    "ekf-weiss": {0: 0.3, 5: 0.6, 10: 0.9, 15: 1.0},
    "ekf-weiss-calib": {0: 0.3, 5: 0.3, 10: 0.3, 15: 0.3},  # online calibration: not compared
}


@pytest.fixture(scope="module")
def shape():
    spec = importlib.util.spec_from_file_location("learned_shape", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _store(path: Path, table: dict, failed: set = frozenset()) -> Path:
    store = ResultsStore(path)
    for est, row in table.items():
        for deg, ate in row.items():
            for seq in ("test-0", "test-1"):
                for seed in range(3):
                    spec = JobSpec(DATASET, seq, est, {}, PERTS[deg], seed)
                    if (est, deg) in failed:
                        store.record(ResultRow(spec, "failed", reason="diverged"))
                        continue
                    store.record(ResultRow(spec, "done", metrics={
                        "ate_posyaw": ate, "final_position_error": 2 * ate}))
    return path


def test_the_paper_shape_passes(shape, tmp_path, capsys):
    assert shape.main(["--results", str(_store(tmp_path, SHAPE))]) == 0
    out = capsys.readouterr().out
    assert "FAIL" not in out and "vinet-aug 0.70 < ekf-weiss 1.00" in out
    assert "ekf-weiss-calib" not in out.split("PASS", 1)[1]


def test_each_broken_property_fails(shape, tmp_path, capsys):
    cases = {
        "aug-degrades": {"vinet-aug": {0: 0.6, 5: 0.7, 10: 0.8, 15: 0.95}},
        "vinet-robust": {"vinet": {0: 0.5, 5: 0.5, 10: 0.6, 15: 0.7}},
        "vnet-better": {"vnet": {0: 0.4, 5: 2.0, 10: 2.0, 15: 2.0}},
        "classical-better": {"ekf-weiss": {0: 0.3, 5: 0.4, 10: 0.5, 15: 0.6}},
    }
    for name, change in cases.items():
        rc = shape.main(["--results", str(_store(tmp_path / name, {**SHAPE, **change}))])
        assert rc == 1, name
    capsys.readouterr()


def test_a_failing_classical_cell_counts_as_beaten(shape, tmp_path, capsys):
    table = {**SHAPE, "ekf-weiss": {0: 0.3, 5: 0.4, 10: 0.5, 15: 0.6}}
    path = _store(tmp_path, table, failed={("ekf-weiss", 10), ("ekf-weiss", 15)})
    assert shape.main(["--results", str(path)]) == 0
    assert "< ekf-weiss FAILS" in capsys.readouterr().out


def test_a_store_without_the_learned_sweep_is_reported(shape, tmp_path, capsys):
    table = {k: v for k, v in SHAPE.items() if k != "vnet"}
    assert shape.main(["--results", str(_store(tmp_path, table))]) == 2
    assert "lacks" in capsys.readouterr().out
