"""The KITTI table: segment errors of stored trajectories, pooled per estimator and length.

The store is made by hand: a 1.2 km drive (a fixture standing in for a KITTI sequence, not
real data) and two estimates of it with known errors, a 2 % scale error and a yaw drift, so
that the table's figures can be checked against the metric computed directly.
"""

from __future__ import annotations

import numpy as np
import pytest

from vio_bench.core import se3, so3
from vio_bench.core.errors import ConfigError
from vio_bench.core.trajectory import Trajectory
from vio_bench.datasets.tum import write_tum
from vio_bench.metrics import kitti_segment_errors
from vio_bench.reports.tables import build_kitti_table, render_kitti
from vio_bench.runner.grid import JobSpec
from vio_bench.runner.store import ResultRow, ResultsStore

DATASET = "kitti:/drives"


def _drive(n: int = 1300) -> Trajectory:
    """A car-like path: 1 m per pose along a slowly turning heading."""
    yaw = 0.002 * np.arange(n) + 0.3 * np.sin(np.arange(n) / 150.0)
    step = np.column_stack([np.cos(yaw), np.sin(yaw), np.zeros(n)])
    T = np.stack([se3.make(so3.exp(np.array([0.0, 0.0, y])), p)
                  for y, p in zip(yaw, np.cumsum(step, axis=0), strict=True)])
    return Trajectory.from_matrices(np.arange(n, dtype=np.int64) * 100_000_000, T)


def _scaled(gt: Trajectory, s: float) -> Trajectory:
    T = gt.as_matrices().copy()
    T[:, :3, 3] *= s
    return Trajectory.from_matrices(gt.t_ns, T)


def _drifting(gt: Trajectory, rate: float) -> Trajectory:
    T = gt.as_matrices().copy()
    R = so3.exp(np.column_stack([np.zeros((len(T), 2)), rate * np.arange(len(T))]))
    T[:, :3, :3] = R @ T[:, :3, :3]
    T[:, :3, 3] = np.einsum("nij,nj->ni", R, T[:, :3, 3])
    return Trajectory.from_matrices(gt.t_ns, T)


@pytest.fixture
def kitti_store(tmp_path):
    gt = {"00": _drive(), "01": _drive(1200)}
    store = ResultsStore(tmp_path / "res")
    estimates = {"scaled": lambda g: _scaled(g, 1.02), "drift": lambda g: _drifting(g, 2e-5)}
    for est, make in estimates.items():
        for seq, g in gt.items():
            rel = f"trajectories/{est}-{seq}.tum"
            write_tum(tmp_path / "res" / rel, make(g))
            store.record(ResultRow(JobSpec(DATASET, seq, est, {}, "none", 0), "done",
                                   metrics={"ate_posyaw": 0.0}, trajectory_path=rel))
    store.record(ResultRow(JobSpec(DATASET, "00", "broken", {}, "none", 0), "failed",
                           reason="diverged", failure_stage="run"))
    # a run on a room is not a KITTI run
    store.record(ResultRow(JobSpec("synthetic:euroc-like", "test-0", "scaled", {}, "none", 0),
                           "done", metrics={"ate_posyaw": 0.1}))
    return store.path, (lambda dataset, sequence: gt[sequence]), gt


def test_the_table_pools_the_devkit_segment_errors(kitti_store):
    path, gt_fn, gt = kitti_store
    t = build_kitti_table(path, groundtruth=gt_fn)
    assert t.lengths_m == tuple(100.0 * k for k in range(1, 9)) and not t.scaled
    rows = {r.estimator: r for r in t.rows}
    assert set(rows) == {"broken", "drift", "scaled"}
    assert rows["broken"].fails and rows["broken"].n_failed == 1
    # a 2 % scale error is 2 % of each segment's chord (a little under its path length on
    # this curving drive), and no rotation error
    assert 1.9 < rows["scaled"].t_avg < 2.0
    assert rows["scaled"].r_avg == pytest.approx(0.0, abs=1e-6)
    # the pooled figure is the devkit's over both runs' segments
    res = [kitti_segment_errors(_drifting(g, 2e-5), g) for g in gt.values()]
    seg_t = np.concatenate([r.segment_t_pct for r in res])
    seg_r = np.concatenate([r.segment_r_deg_per_100m for r in res])
    assert rows["drift"].t_avg == pytest.approx(seg_t.mean(), rel=1e-9)
    assert rows["drift"].r_avg == pytest.approx(seg_r.mean(), rel=1e-9)
    assert rows["drift"].n_runs == 2 and sum(rows["drift"].n_segments) == seg_t.size
    # longer segments see more of a constant yaw drift
    assert rows["drift"].t_pct[-1] > rows["drift"].t_pct[0]


def test_by_sequence_and_the_formats(kitti_store):
    path, gt_fn, _ = kitti_store
    t = build_kitti_table(path, by_sequence=True, groundtruth=gt_fn)
    assert [(r.estimator, r.sequence) for r in t.rows] == [
        ("broken", "00"), ("drift", "00"), ("drift", "01"), ("scaled", "00"), ("scaled", "01")]
    md = render_kitti(t, "md")
    assert "| scaled | none | 00 | 2.01 / 0.00 | 1.99 / 0.00 |" in md and "FAILS" in md
    assert "800 m" in md and "avg" in md
    num = render_kitti(t, "csv-num").splitlines()
    assert num[0].startswith("estimator,perturbation,sequence,length_m,t_pct")
    assert sum(line.startswith("scaled,none,01,avg,1.9") for line in num) == 1
    for fmt in ("csv", "tex", "html"):
        assert "scaled" in render_kitti(t, fmt)
    with pytest.raises(ConfigError, match="unknown table format"):
        render_kitti(t, "pdf")


def test_kitti_sync_runs_are_rows_of_their_own_and_dashed_lines_of_the_figure(
        kitti_store, tmp_path, monkeypatch):
    from vio_bench import perturb
    from vio_bench.reports import figures as figs

    path, gt_fn, gt = kitti_store
    store = ResultsStore(path)
    sync = perturb.canonical("kitti-sync")
    for seq, g in gt.items():  # the same estimator, worse (5 % scale) under KITTI's timing
        rel = f"trajectories/scaled-sync-{seq}.tum"
        write_tum(tmp_path / "res" / rel, _scaled(g, 1.05))
        store.record(ResultRow(JobSpec(DATASET, seq, "scaled", {}, sync, 0), "done",
                               metrics={"ate_posyaw": 0.0}, trajectory_path=rel))
    store.record(ResultRow(JobSpec(DATASET, "00", "scaled", {}, "dt=5ms", 0), "done",
                           metrics={"ate_posyaw": 0.0}, trajectory_path=rel))
    t = build_kitti_table(path, groundtruth=gt_fn)
    rows = {(r.estimator, r.perturbation): r for r in t.rows}
    assert {("scaled", "none"), ("scaled", "kitti-sync"), ("scaled", "dt=5ms")} <= set(rows)
    assert 4.7 < rows["scaled", "kitti-sync"].t_avg < 5.0
    drawn = {}
    monkeypatch.setattr(figs, "_save", lambda fig, out, svg: drawn.setdefault("fig", fig))
    figs.kitti_segment_figure(path, tmp_path / "k.png", groundtruth=gt_fn)
    lines = {ln.get_label(): ln.get_linestyle() for ln in drawn["fig"].axes[0].get_lines()}
    assert lines == {"drift": "-", "scaled": "-", "scaled (kitti-sync)": "--"}  # no dt=5ms


def test_short_paths_scale_the_lengths_and_no_kitti_run_is_an_error(kitti_store, tmp_path):
    path, _, _ = kitti_store
    short = {"00": _drive(300), "01": _drive(400)}
    t = build_kitti_table(path, groundtruth=lambda d, s: short[s])
    assert t.scaled and t.lengths_m[-1] <= 0.8 * 299 and "scaled" in t.note
    store = ResultsStore(tmp_path / "rooms")
    store.record(ResultRow(JobSpec("synthetic:euroc-like", "test-0", "x", {}, "none", 0),
                           "done", metrics={"ate_posyaw": 0.1}))
    with pytest.raises(ConfigError, match="no finished run on a KITTI-like sequence"):
        build_kitti_table(store.path)


def test_the_cli_prints_it_and_says_what_is_missing(tmp_path):
    from typer.testing import CliRunner

    from vio_bench import cli

    store = ResultsStore(tmp_path / "rooms")
    store.record(ResultRow(JobSpec("synthetic:euroc-like", "test-0", "x", {}, "none", 0),
                           "done", metrics={"ate_posyaw": 0.1}))
    runner = CliRunner()
    res = runner.invoke(cli.app, ["table", "kitti", "--results", str(tmp_path / "rooms")])
    assert res.exit_code != 0 and "no finished run on a KITTI-like sequence" in res.output
    res = runner.invoke(cli.app, ["table", "calibration", "--by-sequence", "--results",
                                  str(tmp_path / "rooms")])
    assert res.exit_code != 0 and "--by-sequence is for the kitti table" in res.output
