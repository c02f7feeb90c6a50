"""``vio-bench eval``: REF EST as evo takes them, strict JSON, and evo's delta RPE."""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from vio_bench import cli
from vio_bench.cli.output import json_text
from vio_bench.core import so3
from vio_bench.core.trajectory import Trajectory
from vio_bench.datasets.tum import write_tum
from vio_bench.testing.analytic import SinusoidMotion

runner = CliRunner()


def strict_json(text: str):
    """``json.loads`` that refuses NaN and Infinity, as strict JSON parsers do."""

    def refuse(name: str):
        raise ValueError(f"non-standard JSON constant {name}")

    return json.loads(text, parse_constant=refuse)


def eval_json(*args: str) -> dict:
    result = runner.invoke(cli.app, ["eval", *args, "--format", "json"])
    assert result.exit_code == 0, result.output
    return strict_json(result.output)


def analytic_pair(seconds: float, rate_hz: float = 20.0, seed: int = 3,
                  scale: float = 1.04) -> tuple[Trajectory, Trajectory]:
    """A closed-form reference and an estimate of it with drift, noise, scale and an offset."""
    t_ns = (1_000_000_000 + np.arange(int(seconds * rate_hz)) * (1e9 / rate_hz)).astype(np.int64)
    ref = SinusoidMotion.random(seed).trajectory(t_ns, t_origin_ns=int(t_ns[0]))
    rng = np.random.default_rng(seed)
    n = len(ref)
    p = ref.p + np.cumsum(rng.normal(0.0, 0.003, (n, 3)), axis=0) + rng.normal(0, 0.01, (n, 3))
    q = so3.quat_multiply(ref.q_xyzw, so3.rotvec_to_quat(rng.normal(0.0, 0.01, (n, 3))))
    R0 = so3.exp(np.array([0.1, -0.2, 0.7]))
    p = scale * p @ R0.T + np.array([2.0, -1.0, 0.5])
    q = so3.quat_multiply(so3.matrix_to_quat(R0)[None, :], q)
    return ref, Trajectory(ref.t_ns, p, q)


@pytest.fixture
def short_pair(tmp_path) -> tuple[Path, Path]:
    """Ten seconds of room-scale motion: far too short for the 100 m KITTI segments."""
    ref, est = analytic_pair(10.0)
    return write_tum(tmp_path / "ref.tum", ref), write_tum(tmp_path / "est.tum", est)


def test_positional_files_equal_the_options(short_pair):
    ref, est = map(str, short_pair)
    positional = eval_json(ref, est)
    assert eval_json("--ref", ref, "--est", est) == positional
    assert eval_json("--ref", ref, est) == positional
    assert eval_json("--est", est, ref) == positional
    assert positional["reference"]["path"] == ref and positional["estimate"]["path"] == est


def test_json_is_strict_and_an_undefined_metric_is_null(short_pair):
    out = eval_json(*map(str, short_pair))
    m = out["metrics"]
    assert m["kitti_n_segments"] == 0
    assert m["kitti_t_pct"] is None and m["kitti_r_deg_per_100m"] is None
    assert isinstance(m["ate_posyaw"], float) and m["ate_posyaw"] > 0
    assert isinstance(m["n_matched"], int)


def test_json_nulls_the_distance_rpe_of_a_standing_reference(tmp_path):
    t_ns = 1_000_000_000 + np.arange(50, dtype=np.int64) * 50_000_000
    still = Trajectory(t_ns, np.zeros((50, 3)), np.tile([0.0, 0.0, 0.0, 1.0], (50, 1)))
    moved = Trajectory(t_ns, np.full((50, 3), 0.1), still.q_xyzw)
    ref = write_tum(tmp_path / "ref.tum", still)
    est = write_tum(tmp_path / "est.tum", moved)
    m = eval_json(str(ref), str(est), "--align", "none")["metrics"]
    assert m["path_length"] == 0.0
    for key in ("rpe_trans", "rpe_trans_pct", "rpe_rot", "final_position_error_pct",
                "kitti_t_pct"):
        assert m[key] is None, key
    assert m["ate_none"] == pytest.approx(math.sqrt(3) * 0.1)


def test_the_json_helper_nulls_non_finite_numbers_at_any_depth():
    obj = {"a": math.nan, "b": [1.0, math.inf, {"c": -math.inf, "d": (np.float64("nan"), 2)}],
           "e": np.int64(41), "f": np.array([0.5, np.nan]), "g": Path("x"), "h": True}
    back = strict_json(json_text(obj))
    assert back == {"a": None, "b": [1.0, None, {"c": None, "d": [None, 2]}], "e": 41,
                    "f": [0.5, None], "g": "x", "h": True}


def test_delta_rpe_in_text_and_json(short_pair):
    ref, est = map(str, short_pair)
    out = eval_json(ref, est, "--delta", "10")
    rpe = out["rpe_delta"]
    assert (rpe["delta"], rpe["unit"]) == (10, "frames")
    assert rpe["pairs"] == 19  # 200 poses: 0, 10, ..., 190
    assert set(rpe["trans_m"]) == {"rmse", "mean", "median", "std", "min", "max"}
    text = runner.invoke(cli.app, ["eval", ref, est, "--delta", "0.5", "--delta-unit", "m"])
    assert text.exit_code == 0, text.output
    assert "RPE over delta = 0.5 meters (" in text.output
    assert "translation, m" in text.output and "rotation, deg" in text.output
    assert "rpe_delta" not in eval_json(ref, est)


def test_a_delta_without_pairs_is_one_error_line(short_pair):
    result = runner.invoke(cli.app, ["eval", *map(str, short_pair), "--delta", "1000"])
    assert result.exit_code == 2
    assert result.output.strip() == ("error: RPE delta = 1000 frames produced no pair among "
                                     "200 poses; use a smaller delta")


@pytest.mark.parametrize("delta", ["0", "-2"])
def test_a_delta_that_is_not_positive_is_a_usage_error(short_pair, delta):
    result = runner.invoke(cli.app, ["eval", *map(str, short_pair), "--delta", delta])
    assert result.exit_code == 2 and "expected a step > 0" in result.output


# evo as the reference ---------------------------------------------------------------------
def evo_rpe(ref_path: Path, est_path: Path, delta: float, unit: str, align: str) -> dict:
    """``evo_rpe tum REF EST --delta D --delta_unit f|m [-a | -as]`` statistics."""
    evo_metrics = pytest.importorskip("evo.core.metrics")
    evo_sync = pytest.importorskip("evo.core.sync")
    evo_file = pytest.importorskip("evo.tools.file_interface")
    traj_ref = evo_file.read_tum_trajectory_file(str(ref_path))
    traj_est = evo_file.read_tum_trajectory_file(str(est_path))
    traj_ref, traj_est = evo_sync.associate_trajectories(traj_ref, traj_est)
    traj_est = copy.deepcopy(traj_est)
    traj_est.align(traj_ref, correct_scale=align == "sim3")
    evo_unit = {"frames": evo_metrics.Unit.frames, "m": evo_metrics.Unit.meters}[unit]
    out = {}
    for key, relation in (("trans_m", evo_metrics.PoseRelation.translation_part),
                          ("rot_deg", evo_metrics.PoseRelation.rotation_angle_deg)):
        rpe = evo_metrics.RPE(relation, delta, evo_unit, all_pairs=False)
        rpe.process_data((traj_ref, traj_est))
        out[key] = rpe.get_all_statistics()
        out["pairs"] = len(rpe.error)
    return out


@pytest.mark.parametrize(("delta", "unit", "align"),
                         [("7", "frames", "sim3"), ("1.5", "m", "se3")])
def test_delta_rpe_equals_evo(tmp_path, delta, unit, align):
    ref_traj, est_traj = analytic_pair(60.0, seed=5)
    ref = write_tum(tmp_path / "ref.tum", ref_traj)
    est = write_tum(tmp_path / "est.tum", est_traj)
    ours = eval_json(str(ref), str(est), "--align", align, "--delta", delta,
                     "--delta-unit", unit)["rpe_delta"]
    theirs = evo_rpe(ref, est, float(delta), unit, align)
    assert ours["pairs"] == theirs["pairs"] > 10
    assert ours["trans_m"]["rmse"] > 1e-3 and ours["rot_deg"]["rmse"] > 0.1  # not vacuous
    for key, tol in (("trans_m", 1e-9), ("rot_deg", 1e-7)):
        for stat in ("rmse", "mean", "median", "std", "min", "max"):
            assert ours[key][stat] == pytest.approx(theirs[key][stat], rel=0, abs=tol), (key, stat)
