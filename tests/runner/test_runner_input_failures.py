"""Jobs whose input fails (a sequence that does not load) are not results: they are marked,
kept out of the tables, retried by the next sweep; unknown sequence names are refused first."""

from __future__ import annotations

import pytest
import runner_doubles as doubles

from vio_bench.core.errors import ConfigError
from vio_bench.reports.tables import build_table
from vio_bench.runner import ResultsStore, run_sweep
from vio_bench.runner.api import plan_sweep


def _sweep(res, state, marks, **kw):
    return run_sweep(dataset=f"fragile-tiny:{state}", estimators=["unseeded", "raiser"],
                     results=res, params=[f"marker_dir={marks}"], sweeps=["rot=0,5deg"],
                     jobs=2, timeout_s=120, estimator_registry=doubles.estimators(),
                     dataset_registry=doubles.datasets(), **kw)


def test_a_repaired_input_is_retried_without_rerun_failed(tmp_path):
    state, marks, res = tmp_path / "state", tmp_path / "marks", tmp_path / "res"
    marks.mkdir()
    state.write_text("corrupt")
    broken = _sweep(res, state, marks)
    assert (broken.n_failed, broken.n_input_failed) == (8, 8)
    rows = ResultsStore(res).rows()
    assert {r["failure_stage"] for r in rows} == {"input"}
    assert all("line 3, field 'gyro_x': expected a number" in r["reason"] for r in rows)
    assert doubles.markers(marks) == []  # no estimator ran
    with pytest.raises(ConfigError, match="8 job.s. whose input failed to load .first: loading"):
        build_table(res, "calibration")  # nothing to tabulate: no result exists

    state.write_text("ok")
    repaired = _sweep(res, state, marks)
    assert (repaired.n_skipped, repaired.n_done, repaired.n_failed) == (0, 4, 4)
    assert repaired.n_input_failed == 0
    rows = {r["estimator"]: r for r in ResultsStore(res).rows()}
    assert rows["raiser"]["failure_stage"] == "run"  # the estimator's own failure
    assert rows["unseeded"]["failure_stage"] is None
    table = build_table(res, "calibration")
    assert table.cell("raiser", "rot=5").text() == "FAILS"
    assert table.n_input_failed == 0

    again = _sweep(res, state, marks)  # estimator failures stay as they are
    assert (again.n_skipped, again.n_done, again.n_failed) == (8, 0, 0)


def test_tables_leave_input_failures_out_and_say_so(tmp_path):
    state, marks, res = tmp_path / "state", tmp_path / "marks", tmp_path / "res"
    marks.mkdir()
    state.write_text("ok")
    run_sweep(dataset=f"fragile-tiny:{state}", estimators=["unseeded"], results=res,
              sweeps=["rot=0,5deg"], params=[f"marker_dir={marks}"], jobs=2, timeout_s=120,
              estimator_registry=doubles.estimators(), dataset_registry=doubles.datasets())
    state.write_text("corrupt")  # the files broke before the raiser's jobs ran
    _sweep(res, state, marks)
    t = build_table(res, "calibration")
    assert t.estimators == ("unseeded",) and t.cell("unseeded", "rot=5").n_runs == 2
    assert t.n_input_failed == 4 and "4 job(s) whose input failed to load" in t.note


def test_unknown_sequence_names_are_refused_before_anything_runs(tmp_path):
    with pytest.raises(ConfigError, match="bad synthetic sequence name 'nosuch'"):
        plan_sweep(dataset="synthetic:euroc-like", sequences=["test-0", "nosuch"],
                   estimators=["zero-motion"])
    assert plan_sweep(dataset="synthetic:euroc-like", sequences=["seed-7"],
                      estimators=["zero-motion"])[0].sequence == "seed-7"
    with pytest.raises(ConfigError, match="unknown euroc sequence 'V9'"):
        plan_sweep(dataset=f"euroc:{_asl_folder(tmp_path)}", sequences=["V9"],
                   estimators=["zero-motion"])


def _asl_folder(tmp_path):
    from vio_bench.datasets.euroc import write_euroc

    return write_euroc(doubles.tiny_sequence("walk-0"), tmp_path / "walk-0")


def test_a_parameter_the_estimator_refuses_is_an_input_failure(tmp_path):
    reg = doubles.estimators("unseeded")
    reg.register("picky", doubles.Picky, "tests")

    def sweep(mode):
        return run_sweep(dataset="tiny", estimators=["picky"], results=tmp_path / "res",
                         sequences=["walk-0"], params=[f"picky.mode={mode}"], jobs=1,
                         timeout_s=120, estimator_registry=reg,
                         dataset_registry=doubles.datasets())

    bad = sweep("c")
    assert (bad.n_failed, bad.n_input_failed) == (1, 1)
    (row,) = ResultsStore(tmp_path / "res").rows()
    assert row["failure_stage"] == "input" and "must be 'a' or 'b', got 'c'" in row["reason"]
    assert sweep("c").n_input_failed == 1  # retried: still refused


def test_an_estimator_that_checks_its_parameters_refuses_them_before_the_sweep(tmp_path):
    reg = doubles.estimators("unseeded")
    reg.register("checked", doubles.Checked, "tests")
    doubles.Checked.checked.clear()

    def sweep(mode):
        return run_sweep(dataset="tiny", estimators=["checked", "unseeded"],
                         results=tmp_path / "res", sequences=["walk-0"],
                         params=[f"checked.mode={mode}"], jobs=1, timeout_s=120,
                         estimator_registry=reg, dataset_registry=doubles.datasets())

    with pytest.raises(ConfigError, match="^checked: parameter 'mode' must be 'a' or 'b', "
                                          "got 'c'$"):
        sweep("c")
    assert ResultsStore(tmp_path / "res").count() == 0  # nothing ran, nothing recorded
    assert doubles.Checked.checked[-1]["mode"] == "c"  # it saw the effective parameters
    assert sweep("b").n_done == 2
    # a hook that fails by itself does not stop the sweep: the jobs run and say what is wrong
    boom = sweep("boom")
    assert (boom.n_input_failed, boom.n_skipped) == (1, 1)
