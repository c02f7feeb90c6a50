"""Frames that fail to load while an estimator runs are input failures naming the file:
a corrupt PNG in a EuRoC folder, a truncated one, a file that vanishes mid-run, and an
estimator that carries on without the frame. ``vio-bench run`` exits with status 1, and the
job runs again once the file is repaired.

The folder is a tiny circle sequence written in the ASL layout by ``write_euroc``.
"""

from __future__ import annotations

import subprocess
import sys

import fault_log
import pytest
import runner_doubles as doubles

from vio_bench.datasets.euroc import write_euroc
from vio_bench.reports.tables import build_table
from vio_bench.runner import ResultsStore, run_sweep


@pytest.fixture
def euroc_folder(tmp_path):
    """A EuRoC-layout folder of the tiny ``walk-0`` (41 frames of 32 x 24 pixels)."""
    return write_euroc(doubles.tiny_sequence("walk-0"), tmp_path / "walk-0")


def _frames(folder):
    return sorted((folder / "mav0" / "cam0" / "data").glob("*.png"), key=lambda p: int(p.stem))


def _sweep(folder, res, estimators, params=()):
    return run_sweep(dataset=f"euroc:{folder}", estimators=estimators, results=res, jobs=2,
                     params=list(params), timeout_s=120,
                     estimator_registry=doubles.fault_estimators(*estimators))


def test_a_corrupt_png_is_an_input_failure_exit_1_naming_the_file(tmp_path, euroc_folder):
    frame = _frames(euroc_folder)[5]
    good = frame.read_bytes()
    frame.write_bytes(b"this is not a PNG file\n" * 20)  # present, listed, not an image
    res = tmp_path / "res"
    env = doubles.plugin_env(tmp_path / "site", {"pixel-sum": "runner_doubles:PixelSum"})
    args = [sys.executable, "-m", "vio_bench.cli", "run", "--dataset", f"euroc:{euroc_folder}",
            "--estimators", "pixel-sum,zero-motion", "--jobs", "2", "--timeout", "120",
            "--results", str(res)]
    broken = subprocess.run(args, env=env, capture_output=True, text=True, timeout=300)
    assert broken.returncode == 1, broken.stderr
    assert "2 job(s): 1 done, 1 failed, 0 already in the store" in broken.stdout
    assert "1 job(s) did not run: their input failed" in broken.stderr
    # the progress line names the file (wrapped to the terminal's width)
    assert "".join(f"{frame}: cannot decode".split()) in "".join(broken.stderr.split())
    rows = {r["estimator"]: r for r in ResultsStore(res).rows()}
    row = rows["pixel-sum"]
    assert (row["status"], row["failure_stage"]) == ("failed", "input")
    assert row["reason"] == (f"reading frame 5 of euroc/walk-0: {frame}: cannot decode image "
                             "(not an image file, or a truncated or corrupt one)")
    assert rows["zero-motion"]["status"] == "done"  # it reads no frames
    table = build_table(res, "calibration")
    assert table.estimators == ("zero-motion",) and table.n_input_failed == 1
    fault_log.record("undecodable frame", "input failure, exit status 1, file named")

    frame.write_bytes(good)  # repaired: the job runs again without --rerun-failed
    fixed = subprocess.run(args, env=env, capture_output=True, text=True, timeout=300)
    assert fixed.returncode == 0, fixed.stderr
    assert "2 job(s): 1 done, 0 failed, 1 already in the store" in fixed.stdout


def test_a_truncated_png_is_an_input_failure(tmp_path, euroc_folder):
    frame = _frames(euroc_folder)[0]
    frame.write_bytes(frame.read_bytes()[:60])  # a valid header, then nothing
    summary = _sweep(euroc_folder, tmp_path / "res", ["pixel-sum"])
    assert (summary.n_failed, summary.n_input_failed) == (1, 1)
    [row] = ResultsStore(tmp_path / "res").rows()
    assert row["reason"].startswith(f"reading frame 0 of euroc/walk-0: {frame}: cannot decode")
    fault_log.record("undecodable frame", "input failure, file named")


def test_a_frame_file_that_vanishes_mid_run_is_an_input_failure(tmp_path, euroc_folder):
    frame = _frames(euroc_folder)[7]
    summary = _sweep(euroc_folder, tmp_path / "res", ["frame-vanisher"],
                     [f"delete={frame}"])
    assert (summary.n_failed, summary.n_input_failed) == (1, 1)
    [row] = ResultsStore(tmp_path / "res").rows()
    assert row["failure_stage"] == "input"
    assert row["reason"] == (f"reading frame 7 of euroc/walk-0: {frame}: image file is gone "
                             "(it was there when the sequence was loaded)")
    fault_log.record("frame file vanished mid-run", "input failure, file named")


def test_an_estimator_that_skips_an_unreadable_frame_still_has_an_input_failure(
        tmp_path, euroc_folder):
    """Its result is on other data than every other estimator's: not comparable."""
    frame = _frames(euroc_folder)[3]
    frame.write_bytes(b"\x89PNG\r\n\x1a\n garbage")
    summary = _sweep(euroc_folder, tmp_path / "res", ["frame-skipper", "zero-motion"])
    assert (summary.n_done, summary.n_failed, summary.n_input_failed) == (1, 1, 1)
    rows = {r["estimator"]: r for r in ResultsStore(tmp_path / "res").rows()}
    assert rows["frame-skipper"]["failure_stage"] == "input"
    assert str(frame) in rows["frame-skipper"]["reason"]
    fault_log.record("undecodable frame", "input failure although the estimator carried on")
