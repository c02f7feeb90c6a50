"""The estimator contract, checked for EVERY estimator registered through the entry points.

Each registered estimator runs on one tiny sequence (3 s) with its default parameters and
must: return an :class:`Estimate` with status ``"ok"``; give one pose per camera frame, stamped
at the frame time in the IMU clock (so inside the sequence's span and increasing); give finite
poses; start at the initial state (ground truth at the first frame) and record it in
``extras["initial_state"]``; keep its extras JSON-serialisable; and be causal: run on the
sequence truncated at a time t (IMU, frames and ground truth up to t), it gives the same poses
for every frame at or before t (to 1e-9).

The sequence comes from the project simulator (``euroc-like``, 3 s, 160x120, IMU noise on),
with its camera clock relabelled 2 ms ahead of the IMU clock (camera stamps and
``calib.t_offset_ns`` shifted together: the same data), so an estimator must report frame times
in the IMU clock. A plugin that declares ``causal = False`` (``external``: poses computed
outside) is exempt from the causality check; one that reads its input from outside gets it
prepared by ``INPUT_SETUP``. Keep the sequence short: every registered estimator, heavy ones
included, runs on it twice.
"""

from __future__ import annotations

import importlib.util
import json
from collections.abc import Callable
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from vio_bench.core import Estimate, Sequence, so3
from vio_bench.datasets.export import NO_PERTURBATION, external_result_relpath
from vio_bench.datasets.synthetic import simulate
from vio_bench.datasets.tum import write_tum
from vio_bench.estimator import Estimator
from vio_bench.registry import ESTIMATOR_GROUP, default_estimators

REGISTRY = default_estimators()
NAMES = REGISTRY.names()
DURATION_S = 3.0


T_OFFSET_NS = 2_000_000


def _tiny_sequence() -> Sequence:
    seq = simulate("euroc-like", seed=0, duration_s=DURATION_S, resolution=(160, 120))
    camera = seq.camera.with_stamps(seq.camera.t_ns + np.int64(T_OFFSET_NS))
    calib = seq.calib.with_(t_offset_ns=seq.calib.t_offset_ns + T_OFFSET_NS)
    return seq.with_(camera=camera, calib=calib)


def truncate(seq: Sequence, t_end_ns: int) -> Sequence:
    """``seq`` with every IMU sample, frame (IMU clock) and ground-truth pose after ``t_end_ns``
    removed."""
    keep = seq.camera_t_imu_ns() <= t_end_ns
    gt = seq.groundtruth
    if gt is not None:
        gt = gt.select(gt.trajectory.t_ns <= t_end_ns)
    return seq.with_(
        imu=seq.imu.slice_time(None, t_end_ns), camera=seq.camera.select(keep), groundtruth=gt
    )


def _external_input(seq: Sequence, folder: Path) -> dict[str, Any]:
    """Results for ``external`` as an outside system would leave them: the ground truth at
    the frame times (IMU clock), a TUM file where the plugin looks for an unperturbed job."""
    path = folder / external_result_relpath(seq.id, NO_PERTURBATION, 0, "tum")
    path.parent.mkdir(parents=True, exist_ok=True)
    write_tum(path, seq.groundtruth.trajectory.interpolate(seq.camera_t_imu_ns()))
    return {"dir": str(folder)}


# Plugins that read their input from outside need it prepared; every other plugin runs with
# its default parameters.
INPUT_SETUP: dict[str, Callable[[Sequence, Path], dict[str, Any]]] = {"external": _external_input}


def _params(name: str, est: Estimator, seq: Sequence, folder: Path) -> dict[str, Any]:
    params = est.default_params()
    if name in INPUT_SETUP:
        params.update(INPUT_SETUP[name](seq, folder))
    return params


@pytest.fixture(scope="module")
def tiny() -> Sequence:
    return _tiny_sequence()


@pytest.fixture(scope="module", params=NAMES, ids=NAMES)
def result(request, tiny, tmp_path_factory) -> tuple[str, Estimate]:
    """``(name, estimate)`` of one registered estimator on the tiny sequence."""
    name = request.param
    est = REGISTRY.create(name)
    folder = tmp_path_factory.mktemp(f"input-{name}")
    return name, est.run(tiny, _params(name, est, tiny, folder))


def test_the_floors_are_registered():
    assert {"imu-only", "zero-motion"} <= set(NAMES)


@pytest.mark.parametrize("ep", entry_points(group=ESTIMATOR_GROUP), ids=lambda ep: ep.name)
def test_every_declared_estimator_loads(ep):
    module = ep.value.partition(":")[0]
    if importlib.util.find_spec(module) is None:
        pytest.skip(f"{module} is declared but not present")
    try:
        ep.load()
    except Exception as exc:
        pytest.fail(f"entry point {ep.name} = {ep.value} does not load: {exc!r}")
    assert ep.name in NAMES


@pytest.mark.parametrize("name", NAMES)
def test_plugin_follows_the_protocol(name):
    est = REGISTRY.create(name)
    assert isinstance(est, Estimator)
    assert est.name == name
    assert isinstance(est.version, str) and est.version
    params = est.default_params()
    assert isinstance(params, dict)
    json.dumps(params)


def test_estimate_is_ok_with_one_finite_pose_per_frame(result, tiny):
    name, est = result
    assert isinstance(est, Estimate)
    assert est.status == "ok", f"{name} failed: {est.reason}"
    tr = est.trajectory
    frames = tiny.camera_t_imu_ns()
    # one pose per frame, at the frame times in the IMU clock
    np.testing.assert_array_equal(tr.t_ns, frames)
    t_lo = min(tiny.imu.t_ns[0], frames[0])
    t_hi = max(tiny.imu.t_ns[-1], frames[-1])
    assert t_lo <= tr.t_ns[0] and tr.t_ns[-1] <= t_hi
    assert np.all(np.diff(tr.t_ns) > 0)
    assert tr.is_finite()
    cov = est.pose_covariance  # optional; when given, usable at every pose (docs/metrics.md)
    if cov is not None:
        assert cov.shape == (len(tr), 6, 6)
        assert np.all(np.isfinite(cov)) and np.all(np.linalg.eigvalsh(cov) > 0), name


def test_estimate_starts_at_the_recorded_initial_state(result, tiny):
    name, est = result
    rec = est.extras.get("initial_state")
    assert isinstance(rec, dict) and rec.get("source"), f"{name} does not record its start"
    T0 = tiny.initial_state().T_W_I
    tr = est.trajectory
    assert np.linalg.norm(tr.p[0] - T0[:3, 3]) < 0.01
    assert so3.angle_between(tr.R[0], T0[:3, :3]) < 1e-3
    json.dumps(dict(est.extras))
    assert all(isinstance(v, float) and v >= 0 for v in est.timing.values())


def test_estimate_is_causal(result, tiny, tmp_path):
    name, full = result
    est = REGISTRY.create(name)
    if getattr(est, "causal", True) is False:
        pytest.skip(f"{name} declares causal = False (its poses are computed elsewhere)")
    frames = tiny.camera_t_imu_ns()
    # cut between two IMU samples, some way after a frame
    t_cut = int(frames[int(0.6 * len(frames))]) + 1_234_567
    cut = truncate(tiny, t_cut)
    part = est.run(cut, _params(name, est, cut, tmp_path))
    assert part.status == "ok", f"{name} failed on the truncated sequence: {part.reason}"
    ref = full.trajectory.slice_time(None, t_cut)
    got = part.trajectory.slice_time(None, t_cut)
    np.testing.assert_array_equal(got.t_ns, ref.t_ns)
    np.testing.assert_allclose(got.p, ref.p, atol=1e-9, rtol=0)
    np.testing.assert_allclose(got.R, ref.R, atol=1e-9, rtol=0)
    if full.pose_covariance is not None:  # a pose's covariance uses no later data either
        n = len(got)
        np.testing.assert_allclose(part.pose_covariance[:n], full.pose_covariance[:n],
                                   atol=1e-12, rtol=1e-9)
