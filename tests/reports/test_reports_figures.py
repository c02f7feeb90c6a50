"""Figures from a small store made with the runner's test doubles, and their missing-data path."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.image import imread

from vio_bench.reports import figures as figs
from vio_bench.runner.grid import JobSpec
from vio_bench.runner.store import ResultRow, ResultsStore


def _png(path) -> np.ndarray:
    assert path.is_file() and path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    img = imread(path)
    assert img.ndim == 3 and img.shape[0] > 200 and img.shape[1] > 300
    assert img[..., :3].std() > 0.02  # something is drawn, not a blank canvas
    return img


def test_trajectory_overlays(tiny_results, tiny_datasets, tmp_path):
    gt = figs.GroundTruthLoader(tiny_datasets)
    out = figs.trajectory_overlays(tiny_results, tmp_path / "f" / "traj.png", groundtruth=gt,
                                   svg=True)
    assert out == tmp_path / "f" / "traj.png"
    two_panels = _png(out)
    assert (tmp_path / "f" / "traj.svg").read_text().lstrip().startswith("<?xml")
    store = ResultsStore(tiny_results)
    only_zero = [r for r in store.rows() if r["perturbation"] == "none"]
    one_panel = _png(figs.trajectory_overlays(tiny_results, tmp_path / "one.png",
                                              rows=only_zero, groundtruth=gt))
    assert one_panel.shape[1] < two_panels.shape[1]  # one panel per rotation error


def test_error_vs_perturbation(tiny_results, tmp_path):
    _png(figs.error_vs_perturbation(tiny_results, tmp_path / "cal.png"))
    _png(figs.error_vs_perturbation(tiny_results, tmp_path / "sync.png", kind="sync",
                                    metric="are_posyaw_deg"))
    with pytest.raises(figs.MissingData, match="translation"):
        figs.error_vs_perturbation(tiny_results, tmp_path / "trans.png", kind="translation")
    assert not (tmp_path / "trans.png").exists()


def test_error_vs_perturbation_needs_perturbed_runs(tmp_path):
    s = ResultsStore(tmp_path / "res")
    s.record(ResultRow(JobSpec("d", "s", "e", {}, "none", 0), "done",
                       metrics={"ate_posyaw": 0.1}))
    with pytest.raises(figs.MissingData, match="no calibration run at a non-zero"):
        figs.error_vs_perturbation(s.path, tmp_path / "x.png")


def test_kitti_segments(tiny_results, tiny_datasets, tmp_path):
    gt = figs.GroundTruthLoader(tiny_datasets)
    with pytest.raises(figs.MissingData, match="KITTI-like"):  # the tiny walks are not
        figs.kitti_segment_figure(tiny_results, tmp_path / "k.png", groundtruth=gt)
    rows = [r for r in ResultsStore(tiny_results).rows() if r["perturbation"] == "none"]
    _png(figs.kitti_segment_figure(tiny_results, tmp_path / "k.png", rows=rows,
                                   groundtruth=gt))
    with pytest.raises(figs.MissingData, match="no segment"):
        figs.kitti_segment_figure(tiny_results, tmp_path / "k2.png", rows=rows,
                                  groundtruth=gt, lengths_m=[500.0])


def test_segment_lengths():
    assert figs.segment_lengths(3000.0) == tuple(100.0 * k for k in range(1, 9))
    assert figs.segment_lengths(900.0) == tuple(50.0 * k for k in range(1, 9))   # 8u <= 720
    assert figs.segment_lengths(1.8) == pytest.approx([0.1 * k for k in range(1, 9)])
    assert figs.segment_lengths(250.0) == tuple(25.0 * k for k in range(1, 9))
    for length in (0.5, 7.0, 130.0, 999.0):
        steps = figs.segment_lengths(length)
        assert len(steps) == 8 and steps[-1] <= 0.8 * length
    with pytest.raises(figs.MissingData):
        figs.segment_lengths(0.005)


def _write_logs(folder):
    folder.mkdir()
    (folder / "f2f.csv").write_text("epoch,train_loss,val_loss,val_ate\n"
                                    "0,1.0,1.2,0.5\n1,0.5,0.8,0.4\n2,0.3,0.7,0.35\n")
    (folder / "vinet_se3.csv").write_text("# se(3) loss\nStep, Loss ,val_ate_m\n"
                                          "10,2.0,\n20,1.5,0.9\n30,1.1,0.7\n")
    (folder / "joint.csv").write_text("epoch,step,train_loss\n0,5,3\n0,10,2\n1,15,1\n")
    (folder / "notes.csv").write_text("what,ever\na,b\n")
    # the layout vio_bench.learned.train writes (NAME-curves.csv)
    (folder / "vinet-se3-curves.csv").write_text(
        "epoch,step,windows,elapsed_s,progress,lr_pose,lr_f2f,train_f2f,train_pose,val_ate_m,"
        "val_rot_deg\n0,0,0,0.0,0.0,,,,,2.5,9.0\n1,40,160,12.0,0.5,1e-4,1e-4,0.8,0.4,1.9,7.0\n"
        "2,80,320,24.0,1.0,1e-4,1e-4,0.6,0.3,1.2,5.0\n")


def test_training_logs_are_read_tolerantly(tmp_path):
    _write_logs(tmp_path / "logs")
    logs = figs.read_training_logs(tmp_path / "logs")
    assert [r.label for r in logs] == ["f2f", "se3", "se3", "joint"]  # notes.csv: no loss
    by_file = {r.path.name: r for r in logs}
    f2f, se3, joint = by_file["f2f.csv"], by_file["vinet_se3.csv"], by_file["joint.csv"]
    curves = by_file["vinet-se3-curves.csv"]
    assert curves.path.name == "vinet-se3-curves.csv" and curves.x_label == "epoch"
    assert list(curves.train) == ["train_f2f", "train_pose"] and list(curves.val) == ["val_ate_m"]
    assert np.isnan(curves.train["train_pose"][0]) and curves.val["val_ate_m"][0] == 2.5
    assert f2f.x_label == "epoch" and list(f2f.val) == ["val_ate"]  # ATE before val_loss
    assert se3.x_label == "step" and list(se3.train) == ["loss"]
    assert np.isnan(se3.val["val_ate_m"][0]) and se3.val["val_ate_m"][2] == 0.7
    assert joint.x_label == "step"  # epochs repeat: the step is the x axis
    _png(figs.training_curves(tmp_path / "logs", tmp_path / "train.png"))
    _png(figs.training_curves({"mine": tmp_path / "logs" / "joint.csv"}, tmp_path / "one.png"))
    (tmp_path / "v.csv").write_text("step,train_loss,val_loss\n1,2,3\n2,1,2\n")
    only_loss = figs.read_training_log(tmp_path / "v.csv", "mine")
    assert list(only_loss.val) == ["val_loss"] and only_loss.label == "mine"


def test_training_logs_missing(tmp_path):
    with pytest.raises(figs.MissingData, match="no training logs"):
        figs.training_curves(tmp_path / "nowhere", tmp_path / "t.png")
    (tmp_path / "empty").mkdir()
    with pytest.raises(figs.MissingData, match="no readable training log"):
        figs.training_curves(tmp_path / "empty", tmp_path / "t.png")
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "f2f.csv").write_text("epoch,lr\n0,0.1\n")
    with pytest.raises(figs.MissingData, match="no training-loss or validation column"):
        figs.training_curves(tmp_path / "bad", tmp_path / "t.png")
    assert not (tmp_path / "t.png").exists()


def test_the_trajectory_figure_draws_the_ground_truth_the_estimates_cover():
    import numpy as np

    from vio_bench.core import Trajectory, so3
    from vio_bench.reports.figures import _covering

    def traj(t0_s, t1_s):
        t = np.arange(t0_s, t1_s, 0.05)
        return Trajectory((t * 1e9).astype(np.int64), np.stack([t, 0 * t, 0 * t], 1),
                          so3.rotvec_to_quat(np.zeros((len(t), 3))))

    gt = traj(0.0, 145.0)  # a whole flight
    part = _covering(gt, [traj(10.0, 14.7), traj(10.0, 12.0)])  # 4.7 s of estimates
    assert part.t_ns[0] >= int(10e9) and part.t_ns[-1] <= int(14.7e9) and len(part) > 90
    assert len(_covering(gt, [])) == len(gt)
    assert len(_covering(gt, [traj(200.0, 201.0)])) == len(gt)  # no overlap: all of it
