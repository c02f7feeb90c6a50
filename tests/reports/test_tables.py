"""Calibration and sync tables built from a results store written row by row in the test."""

from __future__ import annotations

import csv
import io
import math

import pytest

from vio_bench.core.errors import ConfigError
from vio_bench.reports.tables import Cell, build_table, column_of, render, tex_escape
from vio_bench.runner.grid import JobSpec
from vio_bench.runner.store import ResultRow, ResultsStore


def _add(store, est, pert, seed, ate=None, seq="s0", dataset="synthetic", status="done"):
    spec = JobSpec(dataset, seq, est, {}, pert, seed)
    store.record(ResultRow(spec, status, reason="" if status == "done" else "lost tracking",
                           metrics={} if ate is None else {"ate_posyaw": ate,
                                                           "are_posyaw_deg": 10 * ate}))


@pytest.fixture
def store(tmp_path):
    s = ResultsStore(tmp_path)
    for seed, (a, b) in enumerate([(0.10, 0.20), (0.14, 0.24), (0.12, 0.22)]):
        _add(s, "good", "none", seed, a)                    # 0 deg: 0.12 ± 0.02
        _add(s, "good", "rot=5deg", seed, b)               # 5 deg: 0.22 ± 0.02
        _add(s, "flaky", "rot=5deg", seed, b + 1)
        _add(s, "broken", "rot=10deg", seed, status="failed")
    _add(s, "flaky", "rot=5deg", 3, status="failed")       # 1 of 4 failed
    _add(s, "flaky", "rot=5deg", 0, 0.5, seq="s1")         # another sequence pools in
    _add(s, "good", "rot=10deg,dt=5ms", 0, 9.0)            # mixed: in neither table
    _add(s, "good", "dt=5ms", 0, 0.3)
    _add(s, "good", "dt=-5ms", 0, 0.4)
    _add(s, "good", "unsync", 0, 0.9)
    _add(s, "good", "unsync", 1, status="failed")
    _add(s, "good", "unsync", 2, status="failed")
    s.mark_started(JobSpec("synthetic", "s0", "good", {}, "rot=15deg", 0), "r")  # in flight
    return s


def test_calibration_table_cells(store):
    t = build_table(store.path, "calibration")
    assert [c.label() for c in t.columns] == ["0°", "5°", "10°"]
    assert t.estimators == ("broken", "flaky", "good")
    good0 = t.cell("good", "rot=0")
    assert good0.mean == pytest.approx(0.12) and good0.std == pytest.approx(0.02)
    assert good0.text() == "0.12 ± 0.02"
    flaky = t.cell("flaky", "rot=5")
    assert flaky.n_runs == 5 and flaky.n_failed == 1
    assert flaky.text() == f"{flaky.mean:.2f} ± {flaky.std:.2f} (1/5 failed)"
    assert t.cell("broken", "rot=10").text() == "FAILS"
    assert t.cell("good", "rot=10").text() == "—"  # the mixed job does not count
    assert t.n_rows_used == 3 * 3 + 2 + 3  # good 0/5, flaky, broken


def test_sync_table_columns_and_fails_share(store):
    t = build_table(store.path, "sync")
    assert [c.label() for c in t.columns] == ["-5 ms", "0 ms", "5 ms", "unsync"]
    assert t.cell("good", "unsync").text() == "FAILS"  # 2 of 3 failed
    assert t.cell("good", "dt=5").text() == "0.30"     # one run: no ±
    assert t.cell("good", "dt=0").text() == "0.12 ± 0.02"


def test_other_metric_and_dataset_filter(store, tmp_path):
    t = build_table(store.path, "calibration", metric="are_posyaw_deg")
    assert t.unit == "deg" and t.cell("good", "rot=0").text(1) == "1.2 ± 0.2"
    with pytest.raises(ConfigError, match="unknown metric 'nope'.*ate_posyaw"):
        build_table(store.path, "calibration", metric="nope")
    with pytest.raises(ConfigError, match="no finished jobs for dataset 'other'"):
        build_table(store.path, "calibration", dataset="other")
    with pytest.raises(ConfigError, match="unknown table"):
        build_table(store.path, "speed")
    with pytest.raises(ConfigError, match="no results store"):
        build_table(tmp_path / "empty", "calibration")


def test_unperturbed_runs_of_another_dataset_stay_out_of_the_zero_column(store):
    _add(store, "good", "none", 0, 25.0, dataset="synthetic:kitti-like")  # figure-only runs
    t = build_table(store.path, "calibration")
    assert t.datasets == ("synthetic",)
    assert t.cell("good", "rot=0").mean == pytest.approx(0.12)
    kitti = build_table(store.path, "calibration", dataset="synthetic:kitti-like")
    assert kitti.cell("good", "rot=0").text() == "25.00" and not kitti.has_perturbed_runs


def test_two_swept_datasets_are_not_pooled(store):
    _add(store, "good", "rot=5deg", 0, 3.0, dataset="synthetic:kitti-like")
    with pytest.raises(ConfigError, match="pool rows of 2 datasets.*--dataset"):
        build_table(store.path, "calibration")
    t = build_table(store.path, "calibration", dataset="synthetic:kitti-like")
    assert t.cell("good", "rot=5").text() == "3.00"


def test_render_all_formats(store):
    t = build_table(store.path, "calibration")
    md = render(t, "md")
    assert "| estimator | 0° | 5° | 10° |" in md
    assert "| broken | — | — | FAILS |" in md
    assert "(1/5 failed)" in md
    rows = list(csv.reader(io.StringIO(render(t, "csv"))))
    assert rows[0] == ["estimator", "0°", "5°", "10°"]
    assert rows[3] == ["good", "0.12 ± 0.02", "0.22 ± 0.02", "—"]
    tex = render(t, "tex")
    for piece in (r"\toprule", r"\midrule", r"\bottomrule", r"\begin{tabular}{lrrr}",
                  r"$5^\circ$", r"0.12 $\pm$ 0.02", r"\textsc{fails}", r"ate\_posyaw"):
        assert piece in tex, piece
    assert tex.count(r" \\") == 4  # header + three estimators
    html = render(t, "html")
    assert '<td class="fails">FAILS</td>' in html and "<th>10°</th>" in html
    assert html.count("<tr>") == 5  # header, three rows, footer
    with pytest.raises(ConfigError, match="format"):
        render(t, "xlsx")


def test_cell_rules():
    assert Cell().text() == "—"
    assert Cell((1.0,), n_failed=1).text() == "1.00 (1/2 failed)"  # half is not most
    assert Cell((1.0,), n_failed=2).text() == "FAILS"
    assert Cell((), n_missing=1).text() == "n/a"
    assert math.isnan(Cell((1.0,)).std)


def test_column_of():
    assert column_of("calibration", "none").value == 0.0
    assert column_of("calibration", "rot=15deg").value == 15.0
    assert column_of("calibration", "trans=1cm") is None
    assert column_of("sync", "dt=-2.5ms").label() == "-2.5 ms"
    assert column_of("sync", "dt=5ms,unsync") is None
    assert column_of("sync", "unsync").label() == "unsync"
    assert column_of("sync", "kitti-sync").label() == "kitti-sync"  # a preset keeps its name
    assert column_of("sync", "unsync:jitter=1ms").label() == "unsync"


def test_tex_escape():
    assert tex_escape("a_b & 5% #1") == r"a\_b \& 5\% \#1"


# extensions: translation table, counts, numeric CSV, paper layout, traceability -------------
def test_translation_table(tmp_path):
    s = ResultsStore(tmp_path)
    _add(s, "a", "none", 0, 0.1)
    _add(s, "a", "trans=2cm", 0, 0.2)
    _add(s, "a", "trans=0.1m", 0, 0.5)
    _add(s, "a", "rot=5deg", 0, 9.0)  # not a translation job
    t = build_table(s.path, "translation")
    assert [c.label() for c in t.columns] == ["0 cm", "2 cm", "10 cm"]
    assert [c.label("tex") for c in t.columns][1] == r"2\,cm"
    assert t.cell("a", "trans=10").mean == pytest.approx(0.5)
    assert "translation error" in t.title and t.has_perturbed_runs
    assert column_of("translation", "trans=5mm").value == pytest.approx(0.5)
    assert column_of("translation", "trans=5mm,dt=1ms") is None


def test_counts_and_fail_share_in_text(store):
    t = build_table(store.path, "sync")
    assert t.cell("good", "dt=0").text(counts=True) == "0.12 ± 0.02 (n=3)"
    assert t.cell("good", "dt=5").text(counts=True) == "0.30 (n=1)"
    unsync = t.cell("good", "unsync")
    assert unsync.text(counts=True) == "FAILS (2/3 failed)"
    assert unsync.fail_share == pytest.approx(2 / 3)
    flaky = build_table(store.path, "calibration").cell("flaky", "rot=5")
    assert flaky.text(counts=True).endswith("(n=5, 1/5 failed)")
    assert Cell((), n_missing=2).text(counts=True) == "n/a (n=2)"
    assert Cell().text(counts=True) == "—" and math.isnan(Cell().fail_share)
    md = render(t, "md", counts=True)
    assert "| FAILS (2/3 failed) |" in md
    tex = render(t, "tex", counts=True)
    assert r"\textsc{fails} (2/3 failed)" in tex
    html = render(t, "html", counts=True)
    assert '<td class="fails">FAILS (2/3 failed)</td>' in html


def test_numeric_csv(store):
    t = build_table(store.path, "calibration")
    rows = list(csv.DictReader(io.StringIO(render(t, "csv-num"))))
    assert list(rows[0])[:5] == ["estimator", "0deg_mean", "0deg_std", "0deg_n", "0deg_n_failed"]
    by = {r["estimator"]: r for r in rows}
    assert float(by["good"]["0deg_mean"]) == pytest.approx(0.12)
    assert float(by["good"]["0deg_std"]) == pytest.approx(0.02)
    assert by["good"]["0deg_n"] == "3" and by["good"]["10deg_n"] == "0"
    assert by["good"]["10deg_mean"] == ""  # not run: empty, not text
    assert by["broken"]["10deg_n_failed"] == "3" and by["broken"]["10deg_mean"] == ""
    assert (by["flaky"]["5deg_n"], by["flaky"]["5deg_n_failed"]) == ("5", "1")
    sync = list(csv.DictReader(io.StringIO(render(build_table(store.path, "sync"), "csv-num"))))
    assert "-5ms_mean" in sync[0] and "unsync_n_failed" in sync[0]


def test_standard_columns_give_the_paper_layout(store):
    t = build_table(store.path, "calibration", standard_columns=True)
    assert [c.label() for c in t.columns] == ["0°", "5°", "10°", "15°"]
    assert t.cell("good", "rot=15").text() == "—"
    s = build_table(store.path, "sync", standard_columns=True)
    assert [c.label() for c in s.columns] == ["-5 ms", "0 ms", "5 ms", "10 ms", "20 ms",
                                              "50 ms", "100 ms", "unsync"]


def test_cells_keep_job_and_run_ids(store):
    t = build_table(store.path, "calibration")
    rows = {r["job_id"]: r for r in store.rows()}
    cell = t.cell("flaky", "rot=5")
    assert len(cell.job_ids) == 5
    assert {(rows[j]["estimator"], rows[j]["perturbation"]) for j in cell.job_ids} == {
        ("flaky", "rot=5deg")}
    assert cell.run_ids == ()  # rows recorded without a run id
    assert len(t.job_ids) == t.n_rows_used
    for seed, run in ((7, "run-b"), (8, "run-a"), (9, "run-b")):
        spec = JobSpec("synthetic", "s0", "good", {}, "rot=15deg", seed)
        store.record(ResultRow(spec, "done", metrics={"ate_posyaw": 1.0}, run_id=run))
    cell = build_table(store.path, "calibration").cell("good", "rot=15")
    assert cell.run_ids == ("run-a", "run-b") and len(cell.job_ids) == 3


def test_has_perturbed_runs(tmp_path):
    s = ResultsStore(tmp_path)
    _add(s, "a", "none", 0, 0.1)
    assert not build_table(s.path, "sync").has_perturbed_runs
    _add(s, "a", "unsync", 0, status="failed")
    assert build_table(s.path, "sync").has_perturbed_runs


def test_a_plain_run_and_a_zero_sweep_value_count_once(tmp_path):
    # "none" from a plain run and "rot=0deg" from a later sweep are the same experiment
    s = ResultsStore(tmp_path)
    for seed in range(3):
        _add(s, "a", "none", seed, 0.1)
        _add(s, "a", "none", seed, 0.1, seq="s1")
    for seed in range(3):
        _add(s, "a", "rot=0deg", seed, 0.2)  # finished later: the row kept for s0
        _add(s, "a", "dt=0ms", seed, 0.3)
    t = build_table(s.path, "calibration")
    cell = t.cell("a", "rot=0")
    assert cell.n_runs == 6  # 2 sequences x 3 seeds, not 9
    assert sorted(cell.values) == pytest.approx([0.1, 0.1, 0.1, 0.2, 0.2, 0.2])
    sync = build_table(s.path, "sync").cell("a", "dt=0")
    assert sync.n_runs == 6 and sorted(sync.values) == pytest.approx([0.1] * 3 + [0.3] * 3)


def test_rows_of_several_estimator_versions_are_named_in_the_note(tmp_path):
    # rows kept with --keep-stale after the weights changed pool two versions in one table
    s = ResultsStore(tmp_path)
    for seed, fp in enumerate(["1.0.0+weights.aaaa", "1.0.0+weights.aaaa", "1.0.0+weights.bbbb"]):
        for pert in ("none", "rot=5deg"):
            s.record(ResultRow(JobSpec("synthetic", "s0", "vinet", {}, pert, seed), "done",
                               metrics={"ate_posyaw": 1.0}, estimator_version="1.0.0",
                               fingerprint=fp))
        s.record(ResultRow(JobSpec("synthetic", "s0", "imu-only", {}, "none", seed), "done",
                           metrics={"ate_posyaw": 9.0}, estimator_version="1.0.0"))
    t = build_table(s.path, "calibration")
    assert t.mixed_fingerprints == {"vinet": ("1.0.0+weights.aaaa", "1.0.0+weights.bbbb")}
    assert "vinet pools rows of 2 versions (1.0.0+weights.aaaa, 1.0.0+weights.bbbb)" in t.note
    assert "imu-only pools" not in t.note
    assert "pools rows of 2 versions" in render(t, "md")


def test_rows_of_several_metric_code_versions_are_named_in_the_note(tmp_path):
    s = ResultsStore(tmp_path)
    for seed, harness in enumerate(["metrics.1", "metrics.2"]):
        s.record(ResultRow(JobSpec("synthetic", "s0", "a", {}, "none", seed), "done",
                           metrics={"ate_posyaw": 1.0}, harness_fingerprint=harness))
        s.record(ResultRow(JobSpec("synthetic", "s0", "a", {}, "rot=5deg", seed), "done",
                           metrics={"ate_posyaw": 1.0},
                           harness_fingerprint=harness + "+perturb.1"))
    t = build_table(s.path, "calibration")
    assert t.mixed_harness == ("metrics.1", "metrics.2")
    assert "several metric or perturbation code versions are pooled (metrics.1, metrics.2)" in (
        t.note)
    one = ResultsStore(tmp_path / "one")  # perturbed and plain rows of one version: no note
    for pert, harness in (("none", "metrics.1"), ("rot=5deg", "metrics.1+perturb.1")):
        one.record(ResultRow(JobSpec("synthetic", "s0", "a", {}, pert, 0), "done",
                             metrics={"ate_posyaw": 1.0}, harness_fingerprint=harness))
    assert build_table(one.path, "calibration").mixed_harness == ()
