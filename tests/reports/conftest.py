"""Results stores for the report tests, made with the runner's test doubles.

``tiny_results`` runs a small real sweep (one process per job) with the doubles of
``tests/runner/runner_doubles.py`` — a circle-walking in-code dataset and simple estimators —
once per test session, into pytest's temp folder.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

RUNNER_TESTS = Path(__file__).resolve().parents[1] / "runner"
if str(RUNNER_TESTS) not in sys.path:
    sys.path.insert(0, str(RUNNER_TESTS))

import runner_doubles as doubles  # noqa: E402

from vio_bench.runner import ResultsStore, run_sweep  # noqa: E402

TINY_DATASET = "tiny:3"
PERTURBATIONS = ((None, ()), (None, ("rot=10deg",)), (None, ("dt=20ms",)), ("unsync", ()))


def sweep_doubles(results: Path, estimators: list[str], *, sequences=None, seeds=2) -> None:
    """Run the calibration/sync perturbations of :data:`PERTURBATIONS` with the doubles."""
    for perturb, sweeps in PERTURBATIONS:
        run_sweep(dataset=TINY_DATASET, sequences=sequences, estimators=estimators,
                  perturb=perturb, sweeps=list(sweeps), seeds=seeds, results=results, jobs=2,
                  timeout_s=120, estimator_registry=doubles.estimators(),
                  dataset_registry=doubles.datasets())


@pytest.fixture(scope="session")
def tiny_results(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A results folder: noisy-truth and frame-reader on two sequences with two seeds, and
    raiser (always fails) on one, each unperturbed, at rot=10deg, dt=20ms and unsync."""
    res = tmp_path_factory.mktemp("tiny-results")
    sweep_doubles(res, ["noisy-truth", "frame-reader"])
    sweep_doubles(res, ["raiser"], sequences=["walk-0"], seeds=1)
    store = ResultsStore(res, create=False)
    assert store.count("done") == 32 and store.count("failed") == 4
    return res


@pytest.fixture
def sweep():
    """:func:`sweep_doubles`, for a test that adds runs to a copy of ``tiny_results``."""
    return sweep_doubles


@pytest.fixture
def tiny_datasets():
    """The dataset registry holding the doubles' ``tiny`` dataset (for ground truth)."""
    return doubles.datasets()
