"""The ``vio-bench`` command line: start-up cost, error handling, and smoke runs.

End-to-end runs use test doubles (``tests/runner/runner_doubles.py``: a tiny in-code dataset
and simple estimators), installed for the subprocess through a throw-away ``.dist-info``
folder declaring them as entry points, exactly as a third-party plugin would be.
"""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from vio_bench import cli

RUNNER_TESTS = Path(__file__).resolve().parent / "runner"
sys.path.insert(0, str(RUNNER_TESTS))
import runner_doubles as doubles  # noqa: E402

runner = CliRunner()


def invoke(*args: str):
    return runner.invoke(cli.app, list(args))


def test_importing_the_cli_loads_nothing_heavy():
    heavy = ("numpy", "torch", "gtsam", "cv2", "matplotlib", "dask", "vio_bench.runner")
    code = (f"import sys, vio_bench.cli; "
            f"print([m for m in {heavy!r} if m in sys.modules])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "[]"


def test_help_lists_the_commands():
    result = invoke("--help")
    assert result.exit_code == 0
    for name in ("run", "table", "estimators", "eval", "data"):
        assert name in result.output
    assert invoke("data", "--help").exit_code == 0


def test_cli_defaults_match_the_library():
    from vio_bench.runner import DEFAULT_DATASET, DEFAULT_RESULTS, DEFAULT_TIMEOUT_S

    assert (cli.DEFAULT_DATASET, cli.DEFAULT_RESULTS, cli.DEFAULT_TIMEOUT_S) == (
        DEFAULT_DATASET, DEFAULT_RESULTS, DEFAULT_TIMEOUT_S)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["run", "--estimators", "zero-motion", "--sequences", "x", "--perturb", "rot=10"],
         "error: "),
        (["run", "--estimators", "zero-motion", "--sequences", "x", "--seed-list", "1,a"],
         "error: seed list '1,a'"),
        (["run", "--estimators", "no-such-estimator", "--sequences", "x"],
         "error: unknown estimator 'no-such-estimator'"),
        (["run", "--estimators", "zero-motion", "--sequences", "x", "--param",
          "zero-motion.nope=1"], "error: --param 'zero-motion.nope=1'"),
        (["table", "calibration", "--results", "{tmp}"], "error: no results store"),
        (["eval", "--ref", "{tmp}/a.txt", "--est", "{tmp}/b.txt"], "error: "),
        (["eval", "{tmp}/a.txt", "{tmp}/b.txt"], "error: "),
        (["data", "info", "{tmp}/nowhere"], "error: "),
        (["data", "make", "synthetic", "--out", "{tmp}/x", "--traffic"],
         "error: traffic is an option of a car's preset (kitti-like), not of euroc-like"),
        (["data", "make", "synthetic", "--out", "{tmp}/x", "--imu", "tactical"],
         "error: imu grade 'tactical': expected one of preset, mems"),
        (["estimators", "--name", "no-such-estimator"],
         "error: unknown estimator 'no-such-estimator'; known: "),
    ],
)
def test_bad_input_is_one_error_line_and_exit_2(tmp_path, args, message):
    result = invoke(*[a.replace("{tmp}", str(tmp_path)) for a in args])
    assert result.exit_code == 2, result.output
    lines = [ln for ln in result.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith(message), result.output
    assert "Traceback" not in result.output


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["table", "speed", "--results", "{tmp}"], "'speed' is not one of 'calibration'"),
        (["table", "sync", "--format", "docx"], "'docx' is not one of 'md'"),
        (["eval", "a.txt", "b.txt", "--align", "affine"], "'affine' is not one of 'posyaw'"),
        (["eval", "a.txt", "b.txt", "--delta-unit", "s", "--delta", "1"],
         "'s' is not one of 'frames', 'm'"),
        (["eval", "a.txt", "b.txt", "--delta-unit", "m"], "--delta-unit needs --delta"),
        (["eval", "a.txt", "--ref", "a.txt", "b.txt"], "too many files with --ref a.txt"),
        (["eval", "a.txt"], "missing the estimate"),
        (["eval"], "missing the reference and the estimate"),
        (["estimators", "--format", "yaml"], "'yaml' is not one of 'text', 'json'"),
        (["data", "make", "kitti", "--out", "{tmp}/x"], "'kitti' is not one of 'synthetic'"),
        (["data", "make", "synthetic", "--out", "{tmp}/x", "--preset", "tum-like"],
         "'tum-like' is not one of 'euroc-like', 'kitti-like'"),
        (["data", "info", "x", "--format", "csv"], "'csv' is not one of 'text', 'json'"),
        (["data", "export", "x", "--out", "{tmp}/x", "--format", "kitti"],
         "'kitti' is not one of 'euroc', 'tum'"),
        (["run", "--jobs", "0"], "Invalid value for '--jobs'"),
        (["nosuchcommand"], "No such command"),
    ],
)
def test_bad_usage_exits_2_with_clicks_message(tmp_path, args, message):
    result = invoke(*[a.replace("{tmp}", str(tmp_path)) for a in args])
    assert result.exit_code == 2, result.output
    flat = " ".join(result.output.replace("│", " ").split())
    assert message in flat, result.output
    assert "Traceback" not in result.output


def test_eval_text_and_json(tmp_path):
    from vio_bench.core.trajectory import Trajectory
    from vio_bench.datasets.kitti import write_kitti_poses
    from vio_bench.datasets.tum import write_tum

    truth = doubles.tiny_sequence("walk-0").groundtruth.trajectory.select(slice(0, None, 20))
    write_tum(tmp_path / "ref.tum", truth)
    moved = Trajectory(truth.t_ns, truth.p + [0.0, 0.2, 0.0], truth.q_xyzw)
    write_kitti_poses(tmp_path / "est.kitti", moved.shift_time(-int(truth.t_ns[0])))
    write_tum(tmp_path / "est.tum", moved)
    text = invoke("eval", "--ref", str(tmp_path / "ref.tum"), "--est", str(tmp_path / "est.tum"),
                  "--align", "none")
    assert text.exit_code == 0, text.output
    assert "ate_none" in text.output and "(tum, 41 poses)" in text.output
    js = invoke("eval", "--ref", str(tmp_path / "ref.tum"), "--est", str(tmp_path / "est.tum"),
                "--align", "none", "--format", "json")
    out = json.loads(js.output)
    assert out["metrics"]["ate_none"] == pytest.approx(0.2)
    kitti = invoke("eval", "--ref", str(tmp_path / "ref.tum"), "--est",
                   str(tmp_path / "est.kitti"), "--format", "json")
    assert kitti.exit_code == 0, kitti.output
    assert json.loads(kitti.output)["estimate"]["format"] == "kitti"


def test_data_info_on_an_euroc_folder(tmp_path):
    from vio_bench.datasets.euroc import write_euroc

    folder = write_euroc(doubles.tiny_sequence("walk-1"), tmp_path / "walk-1")
    result = invoke("data", "info", str(folder))
    assert result.exit_code == 0, result.output
    assert "euroc/walk-1" in result.output and "41 frames" in result.output
    js = invoke("data", "info", str(folder), "--format", "json")
    assert json.loads(js.output)["camera"]["frames"] == 41


@pytest.fixture
def plugin_env(tmp_path) -> dict[str, str]:
    """Environment where the doubles are installed as entry-point plugins."""
    site = tmp_path / "site"
    dist = site / "vio_bench_test_doubles-0.0.dist-info"
    dist.mkdir(parents=True)
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: vio-bench-test-doubles\n"
                                   "Version: 0.0\n")
    (dist / "entry_points.txt").write_text(
        "[vio_bench.estimators]\n"
        "noisy-truth = runner_doubles:NoisyTruth\n"
        "raiser = runner_doubles:Raiser\n"
        "[vio_bench.datasets]\n"
        "tiny = runner_doubles:open_tiny\n"
        "fragile-tiny = runner_doubles:open_fragile_tiny\n"
    )
    env = os.environ.copy()
    env["PYTHONPATH"] = os.pathsep.join(
        [str(site), str(RUNNER_TESTS)] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    return env


def _cli(env, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "vio_bench.cli", *args], env=env,
                          capture_output=True, text=True, timeout=300)


def test_run_table_and_rerun_through_installed_plugins(tmp_path, plugin_env):
    res = str(tmp_path / "res")
    args = ["run", "--dataset", "tiny", "--sequences", "walk-0", "--estimators",
            "noisy-truth,raiser", "--sweep", "rot=0,5deg", "--seeds", "2", "--jobs", "2",
            "--results", res]
    first = _cli(plugin_env, *args)
    assert first.returncode == 0, first.stderr
    assert "8 job(s): 4 done, 4 failed, 0 already in the store" in first.stdout
    assert "failed noisy-truth" not in first.stderr and "lost tracking" in first.stderr
    table = _cli(plugin_env, "table", "calibration", "--results", res, "--format", "md")
    assert table.returncode == 0, table.stderr
    assert "| estimator | 0° | 5° |" in table.stdout
    assert "| raiser | FAILS | FAILS |" in table.stdout
    again = _cli(plugin_env, *args)
    assert "8 job(s): 0 done, 0 failed, 8 already in the store" in again.stdout
    listing = _cli(plugin_env, "estimators", "--format", "json")
    names = {e["name"]: e for e in json.loads(listing.stdout)}
    assert names["noisy-truth"]["params"]["noise_m"] == 0.02
    info = _cli(plugin_env, "data", "info", "tiny/walk-0")
    assert info.returncode == 0, info.stderr
    assert "tiny/walk-0" in info.stdout


def test_run_exits_1_when_inputs_fail_and_0_once_they_load(tmp_path, plugin_env):
    state = tmp_path / "state"
    state.write_text("corrupt")
    args = ["run", "--dataset", f"fragile-tiny:{state}", "--sequences", "walk-0",
            "--estimators", "noisy-truth,raiser", "--jobs", "2", "--results",
            str(tmp_path / "res")]
    broken = _cli(plugin_env, *args)
    assert broken.returncode == 1, broken.stderr
    assert "2 job(s) did not run: their input failed" in broken.stderr
    assert "'gyro_x'" in broken.stderr  # the reason, as the progress lines print it
    state.write_text("ok")
    fixed = _cli(plugin_env, *args)  # retried without --rerun-failed
    assert fixed.returncode == 0, fixed.stderr  # the raiser's own failure is a result
    assert "2 job(s): 1 done, 1 failed, 0 already in the store" in fixed.stdout
    unknown = _cli(plugin_env, "run", "--sequences", "nosuch", "--estimators", "zero-motion",
                   "--results", str(tmp_path / "res2"))
    assert unknown.returncode != 0 and "bad synthetic sequence name 'nosuch'" in unknown.stderr


def test_eval_and_info_on_real_euroc_files(euroc_v101):
    gt = euroc_v101 / "groundtruth"
    result = invoke("eval", "--ref", str(gt / "vicon2gt_20hz.csv"), "--est",
                    str(gt / "official_200hz.tum"), "--align", "se3", "--format", "json")
    assert result.exit_code == 0, result.output
    out = json.loads(result.output)
    assert (out["reference"]["format"], out["estimate"]["format"]) == ("euroc", "tum")
    # two ground-truth versions of the same flight agree to a few centimetres
    assert 0.0 < out["metrics"]["ate_se3"] < 0.1
    info = invoke("data", "info", str(euroc_v101))
    assert info.exit_code == 0, info.output
    assert "euroc/V1_01_easy" in info.output and "29120 samples" in info.output


def test_data_check_reports_the_real_quirks_of_v101(euroc_v101):
    result = invoke("data", "check", str(euroc_v101))
    assert result.exit_code == 0, result.output
    assert "groundtruth-start" in result.output and "21 of 95 frames" in result.output


def test_data_check_fails_on_a_broken_folder(tmp_path):
    (tmp_path / "mav0").mkdir()
    result = invoke("data", "check", str(tmp_path))
    assert result.exit_code == 1 and "error" in result.output


def test_export_then_check_a_perturbed_synthetic_sequence(tmp_path):
    out = tmp_path / "exp"
    result = invoke("data", "export", "synthetic:euroc-like/test,duration=2/test-0", "--out",
                    str(out), "--perturb", "rot=5deg", "--seed", "1")
    assert result.exit_code == 0, result.output
    assert "rot=5deg/seed-1.tum" in result.output
    meta = json.loads((out / "vio_bench_meta.json").read_text())
    assert meta["perturbation"] == "rot=5deg"
    check = invoke("data", "check", str(out))
    assert check.exit_code == 0, check.output


def test_report_writes_an_index_from_a_store(tmp_path, plugin_env):
    res = str(tmp_path / "res")
    done = _cli(plugin_env, "run", "--dataset", "tiny", "--sequences", "walk-0", "--estimators",
                "noisy-truth", "--sweep", "rot=0,5deg", "--jobs", "1", "--results", res)
    assert done.returncode == 0, done.stderr
    out = tmp_path / "rep"
    made = _cli(plugin_env, "report", "--results", res, "--out", str(out))
    assert made.returncode == 0, made.stderr
    html = (out / "index.html").read_text()
    assert "noisy-truth" in html and (out / "README.md").is_file()


def test_data_check_takes_the_dataset_spec_too(euroc_v101):
    result = invoke("data", "check", f"euroc:{euroc_v101}")
    assert result.exit_code == 0, result.output
    assert "groundtruth-start" in result.output and "21 of 95 frames" in result.output


def test_run_refuses_seeds_and_a_seed_list_together_and_hints_at_folder_specs(tmp_path):
    both = invoke("run", "--seeds", "2", "--seed-list", "3", "--results", str(tmp_path))
    assert both.exit_code != 0 and "either --seeds (2) or --seed-list (3)" in both.output
    bare = invoke("run", "--dataset", str(tmp_path), "--results", str(tmp_path / "r"))
    assert bare.exit_code != 0 and f"euroc:{tmp_path}" in bare.output


def test_train_takes_the_synthetic_split_sizes_and_durations(tmp_path):
    res = invoke("train", "vinet", "--preset", "tiny", "--steps", "3", "--out", str(tmp_path),
                 "--train-sequences", "1", "--val-sequences", "2", "--train-duration", "2",
                 "--val-duration", "2.5", "--option", "batch_size=1", "--option", "window=8",
                 "--option", "threads=1")
    assert res.exit_code == 0, res.output
    card = json.loads((tmp_path / "vinet.json").read_text())
    assert card["data"]["train"] == ["train-0"] and card["data"]["val"] == ["val-0", "val-1"]
    assert (card["data"]["train_duration_s"], card["data"]["val_duration_s"]) == (2.0, 2.5)
    assert len(card["validation"]["per_sequence"]) == 2
    assert card["progress"]["step"] == 3 and card["training"]["steps"] == 3
    assert card["training"]["minutes"] is None
    bad = invoke("train", "vinet", "--preset", "tiny", "--epochs", "1", "--out",
                 str(tmp_path / "b"), "--val-sequences", "0")
    assert bad.exit_code != 0 and "validation sequences: need at least 1" in bad.output


def test_train_mixes_in_the_same_sequences_of_another_dataset(tmp_path):
    res = invoke("train", "vinet", "--preset", "tiny", "--steps", "2", "--out", str(tmp_path),
                 "--dataset", "synthetic:kitti-like", "--mix", "synthetic:kitti-like,traffic=1",
                 "--train-sequences", "1", "--val-sequences", "1", "--train-duration", "1",
                 "--val-duration", "1", "--option", "batch_size=1", "--option", "window=4",
                 "--option", "threads=1")
    assert res.exit_code == 0, res.output
    card = json.loads((tmp_path / "vinet.json").read_text())
    assert card["data"]["mix"] == ["synthetic:kitti-like,traffic=1"]
    ids = list(card["validation"]["per_sequence"])
    assert len(ids) == 2 and ids[1] == ids[0] + ",traffic=1"
    again = invoke("train", "vinet", "--preset", "tiny", "--steps", "1", "--out",
                   str(tmp_path / "b"), "--mix", "synthetic:euroc-like")
    assert again.exit_code != 0 and "given more than once" in again.output


def test_train_fine_tunes_on_named_sequences_of_a_real_dataset(tmp_path, shared_data):
    spec = f"semireal:{shared_data / 'euroc'}?scale=0.1"
    tiny = ["--preset", "tiny", "--steps", "2", "--option", "batch_size=1", "--option",
            "window=4", "--option", "threads=1"]
    res = invoke("train", "vinet", *tiny, "--dataset", spec, "--train-names", "V1_01_easy",
                 "--val-names", "V1_01_easy", "--out", str(tmp_path / "a"))
    assert res.exit_code == 0, res.output
    card = json.loads((tmp_path / "a" / "vinet.json").read_text())
    assert card["data"]["train"] == ["V1_01_easy"] and card["data"]["dataset"] == spec
    assert card["data"]["imu_rate_hz"] == 200.0  # the real IMU's rate
    bare = invoke("train", "vinet", *tiny, "--dataset", spec, "--out", str(tmp_path / "b"))
    assert bare.exit_code != 0 and "--train-names" in bare.output


def test_train_resume_continues_the_run_in_a_folder(tmp_path):
    flags = ["--preset", "tiny", "--train-sequences", "1", "--val-sequences", "1",
             "--train-duration", "2", "--val-duration", "2", "--option", "batch_size=1",
             "--option", "window=8", "--option", "threads=1"]
    first = invoke("train", "vinet", "--steps", "2", "--out", str(tmp_path), *flags)
    assert first.exit_code == 0, first.output
    # the same run given a longer budget is another run: refused, with the field named
    other = invoke("train", "vinet", "--steps", "4", "--resume", str(tmp_path), *flags)
    assert other.exit_code != 0 and "training.steps: 2 then, 4 now" in other.output
    same = invoke("train", "vinet", "--steps", "2", "--resume", str(tmp_path), *flags)
    assert same.exit_code == 0, same.output
    # the finished run continued: nothing trained again, no curve row added
    rows = list(csv.DictReader(open(tmp_path / "vinet-curves.csv")))
    assert [int(r["step"]) for r in rows] == [0, 2]
    empty = invoke("train", "vinet", "--steps", "2", "--resume", str(tmp_path / "none"), *flags)
    assert empty.exit_code != 0 and "nothing to resume" in empty.output
    both = invoke("train", "vinet", "--resume", str(tmp_path), "--out", str(tmp_path / "x"),
                  *flags)
    assert both.exit_code != 0 and "drop --out" in both.output


def test_data_make_writes_a_sequence_in_traffic(tmp_path):
    from vio_bench.core.timeutil import ns_to_sec
    from vio_bench.datasets.euroc import read_euroc

    def min_speed(*flags):
        out = tmp_path / ("seq" + "".join(flags))
        result = invoke("data", "make", "synthetic", "--preset", "kitti-like", *flags,
                        "--duration", "20", "--out", str(out))
        assert result.exit_code == 0, result.output
        gt = read_euroc(out).groundtruth.trajectory
        return (np.linalg.norm(np.diff(gt.p, axis=0), axis=1) / ns_to_sec(np.diff(gt.t_ns))).min()

    plain = min_speed()
    assert plain > 5.0 and min_speed("--traffic") < 0.5 * plain  # the same car slows down


def test_data_make_writes_a_sequence_with_drawn_photometry_and_imu(tmp_path):
    from vio_bench.datasets.euroc import read_euroc

    def made(*flags):
        out = tmp_path / ("seq" + "".join(flags))
        result = invoke("data", "make", "synthetic", *flags, "--duration", "1", "--out",
                        str(out))
        assert result.exit_code == 0, result.output
        return read_euroc(out)

    plain, drawn = made(), made("--appearance", "--imu", "mems")
    assert not np.array_equal(drawn.camera.frame(0), plain.camera.frame(0))
    assert drawn.calib.imu_noise != plain.calib.imu_noise  # the drawn densities, written
    np.testing.assert_allclose(drawn.groundtruth.trajectory.p, plain.groundtruth.trajectory.p)


def test_data_make_writes_a_sequence_with_a_drawn_lens(tmp_path):
    from vio_bench.datasets.euroc import read_euroc
    from vio_bench.datasets.synthetic import simulate

    out = tmp_path / "lens"
    result = invoke("data", "make", "synthetic", "--lens", "--duration", "1", "--out", str(out))
    assert result.exit_code == 0, result.output
    written = read_euroc(out).calib.camera
    want = simulate("euroc-like", 0, 1.0, lens=True).calib.camera
    assert written.has_distortion
    np.testing.assert_allclose([written.fx, written.fy, written.cx, written.cy],
                               [want.fx, want.fy, want.cx, want.cy], rtol=1e-9)
    np.testing.assert_allclose(written.distortion, want.distortion, rtol=1e-9)


def test_data_make_texture_draws_the_room_surfaces(tmp_path):
    from vio_bench.datasets.euroc import read_euroc

    outs = []
    for flags in ((), ("--texture",)):
        out = tmp_path / ("seq" + "".join(flags))
        result = invoke("data", "make", "synthetic", *flags, "--duration", "1", "--out",
                        str(out))
        assert result.exit_code == 0, result.output
        outs.append(read_euroc(out))
    plain, drawn = outs
    assert not np.array_equal(drawn.camera.frame(0), plain.camera.frame(0))
    np.testing.assert_allclose(drawn.groundtruth.trajectory.p, plain.groundtruth.trajectory.p)
    result = invoke("data", "make", "synthetic", "--preset", "kitti-like", "--texture",
                    "--duration", "1", "--out", str(tmp_path / "street"))
    assert result.exit_code != 0 and "texture" in result.output
