"""Stale rows: a stored job made by another version of its estimator (or other weights), on
other simulated data or by other metric or perturbation code is run again, unless
``keep_stale``; fingerprints, and stores written before they existed."""

from __future__ import annotations

import sqlite3

import pytest
import runner_doubles as doubles

import vio_bench.metrics
from vio_bench.runner import ResultsStore, run_sweep
from vio_bench.runner.fingerprint import Fingerprint, current_fingerprints, stale_jobs
from vio_bench.runner.grid import JobSpec


def _registry():
    reg = doubles.estimators("unseeded")
    reg.register("weighted", doubles.Weighted, "tests")
    return reg


def _sweep(res, weights, marks, **kw):
    return run_sweep(dataset="tiny", estimators=["weighted", "unseeded"], results=res,
                     params=[f"weighted.weights={weights}", f"marker_dir={marks}"],
                     jobs=2, timeout_s=120, estimator_registry=_registry(),
                     dataset_registry=doubles.datasets(), **kw)


@pytest.fixture()
def swept(tmp_path):
    """``(weights file, marker folder, results folder)`` after a first sweep with weights 0.5."""
    weights, marks, res = tmp_path / "w.txt", tmp_path / "marks", tmp_path / "res"
    marks.mkdir()
    weights.write_text("0.5")
    first = _sweep(res, weights, marks)
    assert (first.n_done, first.n_stale) == (4, 0)
    return weights, marks, res


def _weighted_rows(res):
    return [r for r in ResultsStore(res).rows() if r["estimator"] == "weighted"]


def test_rows_made_with_other_weights_are_run_again_and_replaced(swept):
    weights, marks, res = swept
    rows = _weighted_rows(res)
    assert {r["fingerprint"] for r in rows} == {"0.1+0.5"}
    assert all(r["ate_none"] == pytest.approx(0.5 * 3**0.5) for r in rows)

    again = _sweep(res, weights, marks)  # nothing changed: nothing runs
    assert (again.n_skipped, again.n_done, again.n_stale) == (4, 0, 0)

    weights.write_text("0.0")
    events = []
    retrained = _sweep(res, weights, marks, progress=events.append)
    assert (retrained.n_skipped, retrained.n_done, retrained.n_stale) == (2, 2, 2)
    assert events[0].kind == "plan" and (events[0].total, events[0].stale) == (2, 2)
    rows = _weighted_rows(res)
    assert len(rows) == 2 and {r["fingerprint"] for r in rows} == {"0.1+0.0"}
    assert all(r["ate_none"] == pytest.approx(0.0, abs=1e-9) for r in rows)
    assert all(r["run_id"] == retrained.run_id for r in rows)
    assert len([m for m in doubles.markers(marks) if m.startswith("weighted")]) == 4
    assert len([m for m in doubles.markers(marks) if m.startswith("unseeded")]) == 2


def test_keep_stale_keeps_the_old_rows(swept):
    weights, marks, res = swept
    weights.write_text("0.0")
    kept = _sweep(res, weights, marks, keep_stale=True)
    assert (kept.n_skipped, kept.n_done, kept.n_stale) == (4, 0, 0)
    assert {r["fingerprint"] for r in _weighted_rows(res)} == {"0.1+0.5"}


def test_a_stale_done_row_is_replaced_by_a_failure(swept):
    # the installed estimator fails on this job now: its old success no longer describes it
    weights, marks, res = swept
    weights.write_text("broken")
    summary = _sweep(res, weights, marks)
    assert (summary.n_failed, summary.n_stale) == (2, 2)
    rows = _weighted_rows(res)
    assert {r["status"] for r in rows} == {"failed"}
    assert {r["reason"] for r in rows} == {"weights are broken"}
    assert {r["fingerprint"] for r in rows} == {"0.1+broken"}
    # a failed row of the current fingerprint is kept, as any failed row
    assert _sweep(res, weights, marks).n_skipped == 4


def test_an_unknown_current_fingerprint_keeps_the_row(swept):
    weights, marks, res = swept
    weights.unlink()  # fingerprint() raises now; the job itself would say why
    summary = _sweep(res, weights, marks)
    assert (summary.n_skipped, summary.n_stale) == (4, 0)


def test_stale_jobs_compares_known_fingerprints_only():
    F = Fingerprint
    current = {"a": F("1", "x"), "b": F("2", "x"), "c": F(None, "x"), "d": F("1", None),
               "e": F("1", "y"), "f": F("1", "x")}
    stored = {"a": F("1", "x"), "b": F("1", "x"), "c": F("1", "x"), "d": F("1", "x"),
              "e": F("1", "x"), "f": F("1", None), "g": F("0", "x")}
    assert stale_jobs(current, stored) == {"b", "e"}


def test_current_fingerprints_default_to_the_version(tmp_path):
    weights = tmp_path / "w.txt"
    weights.write_text("7")
    specs = [JobSpec("tiny", "walk-0", "unseeded"),
             JobSpec("tiny", "walk-0", "weighted", {"weights": str(weights)}),
             JobSpec("tiny", "walk-0", "no-such-estimator")]
    got = current_fingerprints(specs, _registry(), doubles.datasets())
    m = f"metrics.{vio_bench.metrics.METRICS_VERSION}"
    assert [got[s.job_id] for s in specs] == [Fingerprint("0.1", None, m),
                                              Fingerprint("0.1+7", None, m),
                                              Fingerprint(None, None, m)]


def test_a_version_1_store_gains_the_column_and_reads_its_versions(tmp_path):
    marks, res = tmp_path / "marks", tmp_path / "res"
    marks.mkdir()
    run_sweep(dataset="tiny", estimators=["unseeded"], results=res, jobs=1, timeout_s=120,
              params=[f"marker_dir={marks}"], estimator_registry=_registry(),
              dataset_registry=doubles.datasets())
    path = res / "results.sqlite"
    with sqlite3.connect(path) as con:  # what a version-1 file looked like
        for column in ("fingerprint", "data_fingerprint", "harness_fingerprint"):
            con.execute(f"ALTER TABLE jobs DROP COLUMN {column}")
        con.execute("PRAGMA user_version=1")
    store = ResultsStore(res)
    assert set(store.fingerprints().values()) == {Fingerprint("0.1")}  # estimator_version
    with sqlite3.connect(path) as con:
        assert con.execute("PRAGMA user_version").fetchone()[0] == 3
    again = run_sweep(dataset="tiny", estimators=["unseeded"], results=res, jobs=1,
                      timeout_s=120, params=[f"marker_dir={marks}"],
                      estimator_registry=_registry(), dataset_registry=doubles.datasets())
    assert (again.n_skipped, again.n_stale) == (2, 0)


def test_rows_made_by_other_metric_or_perturbation_code_are_run_again(tmp_path, monkeypatch):
    import vio_bench.metrics
    import vio_bench.perturb

    marks, res = tmp_path / "marks", tmp_path / "res"
    marks.mkdir()

    def sweep(**kw):
        return run_sweep(dataset="tiny", estimators=["unseeded"], results=res,
                         params=[f"marker_dir={marks}"], jobs=2, timeout_s=120,
                         estimator_registry=_registry(), dataset_registry=doubles.datasets(),
                         **kw)

    m, p = vio_bench.metrics.METRICS_VERSION, vio_bench.perturb.PERTURBATION_VERSION
    assert sweep().n_done == 2 and sweep(perturb="rot=5deg").n_done == 2
    assert sorted(r["harness_fingerprint"] for r in ResultsStore(res).rows()) == [
        f"metrics.{m}", f"metrics.{m}", f"metrics.{m}+perturb.{p}", f"metrics.{m}+perturb.{p}"]
    monkeypatch.setattr(vio_bench.perturb, "PERTURBATION_VERSION", p + 1)
    assert sweep().n_skipped == 2  # unperturbed rows do not depend on the perturbation code
    again = sweep(perturb="rot=5deg")
    assert (again.n_done, again.n_stale) == (2, 2)
    monkeypatch.setattr(vio_bench.metrics, "METRICS_VERSION", m + 1)
    assert sweep(keep_stale=True).n_skipped == 2
    # the metric code alone changed: evaluated again from the trajectories, not run
    # (tests/runner/test_runner_reevaluate.py)
    again = sweep()
    assert (again.n_done, again.n_stale, again.n_reevaluated) == (0, 0, 2)
    assert sorted(r["harness_fingerprint"] for r in ResultsStore(res).rows()) == [
        f"metrics.{m}+perturb.{p + 1}", f"metrics.{m}+perturb.{p + 1}", f"metrics.{m + 1}",
        f"metrics.{m + 1}"]
    assert len(doubles.markers(marks)) == 6


def test_a_version_2_store_gains_the_harness_column_and_keeps_its_rows(tmp_path):
    marks, res = tmp_path / "marks", tmp_path / "res"
    marks.mkdir()

    def sweep():
        return run_sweep(dataset="tiny", estimators=["unseeded"], results=res, jobs=1,
                         timeout_s=120, params=[f"marker_dir={marks}"],
                         estimator_registry=_registry(), dataset_registry=doubles.datasets())

    assert sweep().n_done == 2
    with sqlite3.connect(res / "results.sqlite") as con:  # what a version-2 file looked like
        con.execute("ALTER TABLE jobs DROP COLUMN harness_fingerprint")
        con.execute("PRAGMA user_version=2")
    again = sweep()  # an unknown harness fingerprint never makes a row stale
    assert (again.n_skipped, again.n_stale) == (2, 0)
    with sqlite3.connect(res / "results.sqlite") as con:
        assert con.execute("PRAGMA user_version").fetchone()[0] == 3


def test_rows_made_on_other_simulated_data_are_run_again(tmp_path):
    version, marks, res = tmp_path / "data-version", tmp_path / "marks", tmp_path / "res"
    marks.mkdir()
    version.write_text("sim.1")

    def sweep(**kw):
        return run_sweep(dataset=f"versioned-tiny:{version}", estimators=["unseeded"],
                         results=res, params=[f"marker_dir={marks}"], jobs=2, timeout_s=120,
                         estimator_registry=_registry(), dataset_registry=doubles.datasets(),
                         **kw)

    assert sweep().n_done == 2
    assert {r["data_fingerprint"] for r in ResultsStore(res).rows()} == {"sim.1"}
    assert sweep().n_skipped == 2
    version.write_text("sim.2")  # the simulator changed: the stored rows describe other data
    assert sweep(keep_stale=True).n_skipped == 2
    again = sweep()
    assert (again.n_done, again.n_stale) == (2, 2)
    assert {r["data_fingerprint"] for r in ResultsStore(res).rows()} == {"sim.2"}
    assert len(doubles.markers(marks)) == 4


def test_the_simulator_fingerprints_its_sequences_by_its_data_version():
    from vio_bench.datasets.synthetic.data_version import DATA_VERSION
    from vio_bench.datasets.synthetic.dataset import SyntheticDataset

    ds = SyntheticDataset()
    assert ds.fingerprint("test-0") == f"simulator.{DATA_VERSION}"
    with pytest.raises(Exception, match="bad synthetic sequence name"):
        ds.fingerprint("nope")


def test_semireal_sequences_are_fingerprinted_by_the_simulators_data_version(tmp_path):
    from vio_bench.core.errors import ConfigError
    from vio_bench.datasets.semireal import SemirealDataset
    from vio_bench.datasets.synthetic.data_version import DATA_VERSION

    ds = SemirealDataset({"V1_01_easy": tmp_path})
    assert ds.fingerprint("V1_01_easy").endswith(f".{DATA_VERSION}")
    with pytest.raises(ConfigError, match="unknown semireal sequence"):
        ds.fingerprint("V2")
