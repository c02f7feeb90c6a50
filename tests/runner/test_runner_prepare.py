"""Sequences a sweep reads several times are prepared once (the simulator's frame cache)."""

from __future__ import annotations

import runner_doubles as doubles

from vio_bench.datasets.synthetic import open_dataset
from vio_bench.registry import DatasetRegistry
from vio_bench.runner import ResultsStore, run_sweep

SPEC = "synthetic:euroc-like,duration=1.5,resolution=64x48"


def _sweep(tmp_path, monkeypatch, name: str, estimators=("pixel-sum", "unseeded"), **kw):
    kw.setdefault("seeds", 2)  # two jobs per sequence read its frames
    cache = tmp_path / f"cache-{name}"
    monkeypatch.setenv("VIO_BENCH_CACHE_DIR", str(cache))
    est = doubles.estimators("unseeded")
    est.register("pixel-sum", doubles.PixelSum, "tests")
    ds = DatasetRegistry()
    ds.register("synthetic", open_dataset, "tests")
    summary = run_sweep(dataset=SPEC, sequences=["test-0", "test-1"],
                        estimators=list(estimators), results=tmp_path / name,
                        jobs=2, timeout_s=300, estimator_registry=est, dataset_registry=ds,
                        **kw)
    assert summary.n_done == summary.n_jobs, summary.failures
    rows = ResultsStore(tmp_path / name).rows()
    sums = {r["sequence"]: r["extras"]["pixel_sum"] for r in rows
            if r["estimator"] == "pixel-sum"}
    return sorted((cache / "frames").glob("*.npy")), sums


def test_sweep_renders_each_simulated_sequence_once_and_jobs_read_the_same_pixels(
    tmp_path, monkeypatch
):
    files, cached = _sweep(tmp_path, monkeypatch, "cached")
    assert len(files) == 2  # one per sequence
    none, rendered = _sweep(tmp_path, monkeypatch, "rendered", frame_cache=False)
    assert none == []
    assert cached == rendered and len(set(cached.values())) == 2


def test_no_frames_are_prepared_for_estimators_that_never_read_them(tmp_path, monkeypatch):
    files, _ = _sweep(tmp_path, monkeypatch, "blind", estimators=("unseeded",))
    assert files == []
