"""``benchmarks/reference_run.py`` end to end, on the runner's test doubles (tiny sweeps)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

from vio_bench.runner import ResultsStore

SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "reference_run.py"


@pytest.fixture(scope="module")
def ref():
    spec = importlib.util.spec_from_file_location("reference_run", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up while it is executed
    try:
        spec.loader.exec_module(mod)
        yield mod
    finally:
        sys.modules.pop(spec.name, None)


def test_perturbation_groups(ref):
    assert ref.perturbation_groups() == [
        (None, []), (None, ["rot=5,10,15deg"]), (None, ["dt=5,10,20,50,100ms"]),
        ("unsync", [])]
    assert ref.perturbation_groups((), (2.5,), unsync=False) == [(None, []), (None, ["dt=2.5ms"])]


def test_reference_run_on_doubles(ref, tmp_path):
    import runner_doubles as doubles

    events = []
    run = ref.reference_run(
        tmp_path / "res", tmp_path / "reports", dataset="tiny:2", sequences=["walk-0"],
        seeds=2, rot_deg=(10,), dt_ms=(20,), kitti_dataset=None, jobs=2, timeout_s=60,
        estimator_registry=doubles.estimators("noisy-truth", "raiser", "external"),
        dataset_registry=doubles.datasets(), exclude=("external",), progress=events.append)
    assert [t.estimator for t in run.timings] == ["noisy-truth", "raiser"]
    noisy, raiser = run.timings
    assert (noisy.n_jobs, noisy.n_done, noisy.n_failed) == (8, 8, 0)  # 4 perturbations x 2
    assert (raiser.n_done, raiser.n_failed) == (0, 8)
    assert noisy.wall_s > 0 and noisy.estimator_s > 0 and noisy.job_s >= noisy.estimator_s
    rows = ResultsStore(tmp_path / "res").rows()
    assert {r["perturbation"] for r in rows} == {"none", "rot=10deg", "dt=20ms", "unsync"}
    assert run.index_html == tmp_path / "reports" / "index.html" and run.index_html.is_file()
    assert (tmp_path / "reports" / "tables" / "calibration.csv").is_file()
    md = run.markdown()
    assert md.splitlines()[0].startswith("| estimator | jobs | done | failed | wall s |")
    assert "| noisy-truth | 8 | 8 | 0 |" in md and "| raiser | 8 | 0 | 8 |" in md
    assert "| **total** | 16 | 8 | 8 |" in md
    assert sum(e.kind == "finished" for e in events) == 16

    again = ref.reference_run(  # resumable: nothing runs twice
        tmp_path / "res", tmp_path / "reports", dataset="tiny:2", sequences=["walk-0"],
        seeds=2, rot_deg=(10,), dt_ms=(20,), kitti_dataset=None, jobs=2, timeout_s=60,
        estimator_registry=doubles.estimators("noisy-truth", "raiser"),
        dataset_registry=doubles.datasets())
    assert [t.n_jobs for t in again.timings] == [8, 8]
    assert len(ResultsStore(tmp_path / "res").rows()) == 16


def test_the_kitti_runs_add_kitti_sync_and_the_street_models_run_there_only(ref, tmp_path):
    import runner_doubles as doubles

    from vio_bench.perturb import canonical

    run = ref.reference_run(
        tmp_path / "res", tmp_path / "reports", dataset="tiny:1", sequences=["walk-0"],
        seeds=1, rot_deg=(), dt_ms=(), unsync=False, kitti_dataset="tiny:2",
        kitti_sync_estimators=("noisy-truth",), street_estimators=("raiser",), jobs=2,
        timeout_s=60,
        estimator_registry=doubles.estimators("noisy-truth", "raiser"),
        dataset_registry=doubles.datasets())
    rows = ResultsStore(tmp_path / "res").rows()
    kitti = {(r["estimator"], r["perturbation"]) for r in rows if r["dataset"] == "tiny:2"}
    assert kitti == {("noisy-truth", "none"), ("noisy-truth", canonical("kitti-sync")),
                     ("raiser", "none")}
    noisy, raiser = run.timings  # one tiny:1 job, tiny:2's two sequences (twice: kitti-sync)
    assert (noisy.n_jobs, noisy.n_done, raiser.n_jobs, raiser.n_failed) == (5, 5, 2, 2)
    assert {r["dataset"] for r in rows if r["estimator"] == "raiser"} == {"tiny:2"}


def test_missing_figures_names_what_the_reference_report_lacks(ref, tmp_path):
    fig = tmp_path / "figures"
    fig.mkdir()
    for n in ("trajectories_calibration", "ate_posyaw_vs_calibration", "ate_posyaw_vs_sync"):
        (fig / f"{n}.png").write_bytes(b"png")
    assert ref.missing_figures(tmp_path) == ["training_curves", "kitti_segments"]
    assert ref.missing_figures(tmp_path, kitti=False) == ["training_curves"]
    (fig / "ate_posyaw_vs_sync.png").unlink()  # sync swept on two datasets: one figure each
    (fig / "ate_posyaw_vs_sync-synthetic-euroc-like.png").write_bytes(b"png")
    assert ref.missing_figures(tmp_path, kitti=False) == ["training_curves"]
