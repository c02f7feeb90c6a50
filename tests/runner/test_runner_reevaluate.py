"""Rows stale only because the metric code changed are evaluated again from their stored
trajectories, without running the estimator; anything else stale is run again."""

from __future__ import annotations

import pytest
import runner_doubles as doubles

import vio_bench.metrics
from vio_bench.runner import ResultsStore, run_sweep
from vio_bench.runner.fingerprint import Fingerprint
from vio_bench.runner.reevaluate import metrics_only_change

_EVALUATE = vio_bench.metrics.evaluate  # the real one, before any test patches it
NOW = vio_bench.metrics.METRICS_VERSION
NEXT = NOW + 1  # the version a test pretends the metric code changed to

def _registry():
    reg = doubles.estimators("unseeded")
    reg.register("weighted", doubles.Weighted, "tests")
    return reg


@pytest.fixture()
def swept(tmp_path):
    marks, res, weights = tmp_path / "marks", tmp_path / "res", tmp_path / "w.txt"
    marks.mkdir()
    weights.write_text("broken")  # every weighted job fails, for a reason no metric decides

    def sweep(**kw):
        return run_sweep(dataset="tiny", estimators=["unseeded", "weighted"], results=res,
                         params=[f"marker_dir={marks}", f"weighted.weights={weights}"],
                         jobs=2, timeout_s=120, estimator_registry=_registry(),
                         dataset_registry=doubles.datasets(), **kw)

    first = sweep()
    assert (first.n_done, first.n_failed) == (2, 2)
    return sweep, marks, res


def _offset_metrics(monkeypatch, version, offset):
    """Pretend the metric code changed: version ``version``, ``ate_posyaw`` + ``offset``."""
    def changed(*args, **kwargs):
        row = _EVALUATE(*args, **kwargs)
        return {**row, "ate_posyaw": row["ate_posyaw"] + offset}

    monkeypatch.setattr(vio_bench.metrics, "METRICS_VERSION", version)
    monkeypatch.setattr(vio_bench.metrics, "evaluate", changed)


def _by_estimator(res, name):
    return [r for r in ResultsStore(res).rows() if r["estimator"] == name]


def test_a_metric_change_re_evaluates_without_running(swept, monkeypatch):
    sweep, marks, res = swept
    before = {r["job_id"]: r for r in ResultsStore(res).rows()}
    _offset_metrics(monkeypatch, NEXT, 0.25)
    again = sweep()
    assert (again.n_reevaluated, again.n_done, again.n_failed, again.n_stale) == (4, 0, 0, 0)
    assert len(doubles.markers(marks)) == 4  # no estimator ran again
    for r in _by_estimator(res, "unseeded"):
        old = before[r["job_id"]]
        assert r["ate_posyaw"] == pytest.approx(old["ate_posyaw"] + 0.25, abs=1e-12)
        assert r["metrics"]["ate_posyaw"] == pytest.approx(r["ate_posyaw"])
        assert r["harness_fingerprint"] == f"metrics.{NEXT}"
        assert (r["run_id"], r["finished_at"], r["trajectory_path"]) == (
            old["run_id"], old["finished_at"], old["trajectory_path"])
    for r in _by_estimator(res, "weighted"):  # failed before any metric: outcome kept
        assert (r["status"], r["reason"]) == ("failed", "weights are broken")
        assert r["harness_fingerprint"] == f"metrics.{NEXT}"
    assert sweep().n_reevaluated == 0  # up to date now


def test_re_evaluation_recomputes_the_outcome_the_metrics_decide(swept, monkeypatch):
    sweep, marks, res = swept
    _offset_metrics(monkeypatch, NEXT, 1e6)  # beyond the divergence limit
    assert sweep().n_reevaluated == 4
    rows = _by_estimator(res, "unseeded")
    assert {r["status"] for r in rows} == {"failed"}
    assert all(r["reason"].startswith("diverged: ate_posyaw") for r in rows)
    assert {r["failure_stage"] for r in rows} == {"run"}
    _offset_metrics(monkeypatch, NEXT + 1, 0.0)  # the next version is fine again
    assert sweep().n_reevaluated == 4
    assert {r["status"] for r in _by_estimator(res, "unseeded")} == {"done"}
    assert len(doubles.markers(marks)) == 4


def test_a_row_without_its_trajectory_is_run_again(swept, monkeypatch):
    sweep, marks, res = swept
    victim, other = _by_estimator(res, "unseeded")
    (res / victim["trajectory_path"]).unlink()
    _offset_metrics(monkeypatch, NEXT, 0.0)
    again = sweep()
    assert (again.n_reevaluated, again.n_done, again.n_stale) == (3, 1, 1)
    assert len(doubles.markers(marks)) == 5
    # the stored trajectory is lossless: unchanged metric code gives the run's own numbers
    # (to the last bits of a renormalised quaternion)
    (now,) = [r for r in _by_estimator(res, "unseeded") if r["job_id"] == other["job_id"]]
    assert set(now["metrics"]) == set(other["metrics"])
    for key, value in other["metrics"].items():  # None: a NaN metric (stored as null)
        if value is None:
            assert now["metrics"][key] is None, key
        else:
            assert now["metrics"][key] == pytest.approx(value, rel=1e-12, abs=1e-12), key


def test_keep_stale_keeps_the_old_metrics(swept, monkeypatch):
    sweep, marks, res = swept
    _offset_metrics(monkeypatch, NEXT, 0.25)
    assert sweep(keep_stale=True).n_reevaluated == 0
    assert {r["harness_fingerprint"] for r in ResultsStore(res).rows()} == {f"metrics.{NOW}"}


@pytest.mark.parametrize(("current", "stored", "expected"), [
    (Fingerprint("1", "d", "metrics.2"), Fingerprint("1", "d", "metrics.1"), True),
    (Fingerprint("1", None, "metrics.2+perturb.1"), Fingerprint("1", "d", "metrics.1+perturb.1"),
     True),
    (Fingerprint("2", "d", "metrics.2"), Fingerprint("1", "d", "metrics.1"), False),
    (Fingerprint("1", "e", "metrics.2"), Fingerprint("1", "d", "metrics.1"), False),
    (Fingerprint("1", "d", "metrics.2+perturb.2"), Fingerprint("1", "d", "metrics.1+perturb.1"),
     False),
    (Fingerprint("1", "d", "metrics.1+perturb.2"), Fingerprint("1", "d", "metrics.1+perturb.1"),
     False),
    (Fingerprint("1", "d", "metrics.2"), Fingerprint("1", "d", None), False),
])
def test_metrics_only_change(current, stored, expected):
    assert metrics_only_change(current, stored) is expected


def test_stored_covariances_give_the_nees_and_re_evaluation_reads_them(tmp_path, monkeypatch):
    import numpy as np

    from vio_bench.runner.posecov import covariance_path, read_pose_covariance

    reg = doubles.estimators("unseeded")
    reg.register("covariant", doubles.Covariant, "tests")
    res = tmp_path / "res"

    def sweep():
        return run_sweep(dataset="tiny", estimators=["unseeded", "covariant"], results=res,
                         jobs=2, timeout_s=120, estimator_registry=reg,
                         dataset_registry=doubles.datasets())

    assert sweep().n_done == 4
    rows = {r["estimator"]: r for r in ResultsStore(res).rows()}  # one row each survives
    plain, cov_row = rows["unseeded"], rows["covariant"]
    assert plain["metrics"]["nees_pos"] is None and plain["metrics"]["nees_rot"] is None
    assert not covariance_path(res / plain["trajectory_path"]).exists()
    file = covariance_path(res / cov_row["trajectory_path"])
    assert file.name.endswith(".cov.npz")
    cov = read_pose_covariance(file)
    assert cov.shape[1:] == (6, 6) and cov[0, 5, 5] == pytest.approx(0.02**2)
    nees_pos = cov_row["metrics"]["nees_pos"]
    assert 1.5 < nees_pos < 4.5  # ~40 poses of exact chi2(3) draws
    assert cov_row["metrics"]["nees_rot"] == pytest.approx(0.0, abs=1e-9)  # exact rotations
    # re-evaluation with other metric code reads the stored covariances
    _offset_metrics(monkeypatch, NEXT, 0.0)
    assert sweep().n_reevaluated == 4
    again = {r["job_id"]: r for r in ResultsStore(res).rows()}[cov_row["job_id"]]
    assert again["metrics"]["nees_pos"] == pytest.approx(nees_pos, rel=1e-9)
    # a covariance file that no longer matches its trajectory: the row is run again
    np.savez_compressed(file, t_ns=np.arange(3), pose_covariance=np.zeros((3, 6, 6)))
    _offset_metrics(monkeypatch, NEXT + 1, 0.0)
    again = sweep()
    assert (again.n_reevaluated, again.n_done) == (3, 1)
