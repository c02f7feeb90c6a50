"""The report folder: contents, links that resolve, placeholders, and cell traceability."""

from __future__ import annotations

import csv
import json
import platform
import re
import shutil
from html.parser import HTMLParser

import numpy
import pytest

from vio_bench.core.errors import ConfigError
from vio_bench.reports.report import report
from vio_bench.reports.tables import column_of
from vio_bench.runner.store import ResultsStore


class _Refs(HTMLParser):
    def __init__(self):
        super().__init__()
        self.refs, self.imgs, self.tables, self.placeholders, self._ph = [], [], 0, [], False

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "img":
            self.imgs.append(a["src"])
        for key in ("src", "href"):
            if key in a:
                self.refs.append(a[key])
        if tag == "table" and a.get("data-vb") == "table":
            self.tables += 1
        if a.get("class") == "placeholder":
            self._ph = True
            self.placeholders.append("")

    def handle_endtag(self, tag):
        if tag == "div":
            self._ph = False

    def handle_data(self, data):
        if self._ph:
            self.placeholders[-1] += data


@pytest.fixture(scope="module")
def made(tiny_results, tmp_path_factory):
    import runner_doubles as doubles

    logs = tmp_path_factory.mktemp("logs")
    (logs / "f2f.csv").write_text("epoch,train_loss,val_ate\n0,1.0,0.5\n1,0.6,0.4\n")
    (logs / "joint.csv").write_text("epoch,train_loss,val_ate\n0,1.2,0.6\n1,0.5,0.3\n")
    out = tmp_path_factory.mktemp("report") / "rep"
    index = report(tiny_results, out, training_logs=logs, datasets=doubles.datasets())
    return index, out


def test_folder_contents(made):
    index, out = made
    assert index == out / "index.html"
    for rel in ("README.md", "provenance.csv", "provenance.json"):
        assert (out / rel).is_file(), rel
    for kind in ("calibration", "sync"):
        for ext in ("md", "tex", "html", "csv"):
            assert (out / "tables" / f"{kind}.{ext}").stat().st_size > 0
        for ext in ("md", "tex", "csv"):
            assert (out / "tables" / f"{kind}_robustness.{ext}").is_file()
    assert not (out / "tables" / "translation.md").exists()  # no trans runs
    names = sorted(p.name for p in (out / "figures").iterdir())
    assert names == ["ate_posyaw_vs_calibration.png", "ate_posyaw_vs_sync.png",
                     "training_curves.png", "trajectories_calibration.png"]
    head = (out / "tables" / "calibration.csv").read_text().splitlines()[0]
    assert head.startswith("estimator,0deg_mean,0deg_std,0deg_n,0deg_n_failed,5deg_mean")


def test_index_html_is_self_contained_and_its_references_exist(made):
    index, out = made
    text = index.read_text()
    p = _Refs()
    p.feed(text)
    assert len(p.imgs) == 4 and p.tables == 2
    assert 'content="images=4 tables=2"' in text
    for ref in p.refs:
        assert not re.match(r"^[a-z]+:", ref), ref  # relative only: no http, file, data URLs
        if not ref.startswith("#"):
            assert (out / ref).is_file(), ref
    assert "<link" not in text and "@import" not in text and "url(" not in text
    assert "FAILS (1/1 failed)" in text  # raiser: FAILS with its share
    # placeholders name what is missing instead of leaving the section out
    joined = " ".join(p.placeholders)
    assert "KITTI-like" in joined and "translation" in joined
    assert "no estimator in the store reports pose covariances" in joined
    assert "no finished run on a KITTI-like sequence" in joined  # the KITTI table
    # translation table, its curve, KITTI segments figure and table, consistency (no pose
    # covariances)
    assert len(p.placeholders) == 5


def test_readme_links_exist_and_mirror_the_page(made):
    _, out = made
    md = (out / "README.md").read_text()
    links = re.findall(r"\]\(([^)]+)\)", md)
    assert any(link.startswith("figures/") for link in links)
    for link in links:
        assert not re.match(r"^[a-z]+:", link) and (out / link).is_file(), link
    assert md.count("![") == 4
    assert md.count("> **Not available:**") == 5  # as the page: consistency and KITTI too
    assert "| raiser | FAILS (1/1 failed) |" in md
    # the libraries behind the numbers, as the rows recorded them
    assert f"numpy {numpy.__version__}" in md and f"python {platform.python_version()}" in md


def test_traceability_lists_every_job_of_every_cell(made, tiny_results):
    _, out = made
    store = ResultsStore(tiny_results)
    rows = store.rows()
    with (out / "provenance.csv").open() as f:
        prov = list(csv.DictReader(f))
    for kind in ("calibration", "sync"):
        want = {r["job_id"] for r in rows if column_of(kind, r["perturbation"])}
        got = {p["job_id"] for p in prov if p["table"] == kind}
        assert got == want and len(next(iter(got))) == 64
    by_id = {r["job_id"]: r for r in rows}
    for p in prov:
        r = by_id[p["job_id"]]
        assert (p["run_id"], p["estimator"], p["status"]) == (r["run_id"], r["estimator"],
                                                              r["status"])
        assert p["fingerprint"] == (r["fingerprint"] or r["estimator_version"] or "")
        if r["status"] == "done":
            assert float(p["value"]) == pytest.approx(r["metrics"]["ate_posyaw"])
    doc = json.loads((out / "provenance.json").read_text())
    assert {r["run_id"] for r in doc["runs"]} == {by_id[j]["run_id"] for c in doc["cells"]
                                                  for j in c["job_ids"]}
    cell = next(c for c in doc["cells"] if c["table"] == "calibration"
                and c["estimator"] == "noisy-truth" and c["column"] == "10°")
    assert cell["n"] == 4 and len(cell["job_ids"]) == 4
    assert {by_id[j]["perturbation"] for j in cell["job_ids"]} == {"rot=10deg"}
    html = (out / "index.html").read_text()
    for run in store.runs():
        assert run["run_id"] in html
    assert cell["job_ids"][0][:12] in html


def test_missing_store_and_missing_training_logs(tiny_results, tmp_path):
    import runner_doubles as doubles

    with pytest.raises(ConfigError, match="no results store"):
        report(tmp_path / "nothing", tmp_path / "out")
    index = report(tiny_results, tmp_path / "out", datasets=doubles.datasets())
    text = index.read_text()
    assert "no training logs given" in text
    assert "no training logs given" in (tmp_path / "out" / "README.md").read_text()
    assert not (tmp_path / "out" / "figures" / "training_curves.png").exists()


def test_one_table_per_swept_dataset(tmp_path):
    from vio_bench.runner.grid import JobSpec
    from vio_bench.runner.store import ResultRow

    store = ResultsStore(tmp_path / "res")
    for ds, ate in (("synthetic:euroc-like", 0.1), ("synthetic:kitti-like", 5.0)):
        for pert, k in (("none", 1.0), ("rot=10deg", 2.0)):
            store.record(ResultRow(JobSpec(ds, "test-0", "est", {}, pert, 0), "done",
                                   metrics={"ate_posyaw": ate * k}))
    report(tmp_path / "res", tmp_path / "out")
    tables = tmp_path / "out" / "tables"
    euroc = (tables / "calibration-synthetic-euroc-like.md").read_text()
    kitti = (tables / "calibration-synthetic-kitti-like.md").read_text()
    assert "0.10" in euroc and "0.20" in euroc and "5.00" not in euroc
    assert "5.00" in kitti and "10.00" in kitti and "0.10" not in kitti
    readme = (tmp_path / "out" / "README.md").read_text()
    assert "Calibration robustness (Table 1 layout) — synthetic:kitti-like" in readme


def test_the_runs_list_folds_runs_that_found_nothing_to_do():
    from vio_bench.reports.report import _runs_grid

    runs = [
        {"run_id": "a", "config": {"n_jobs": 4, "git_rev": "f" * 40},
         "summary": {"n_done": 3, "n_failed": 1, "n_skipped": 0}},
        {"run_id": "b", "config": {"n_jobs": 4}, "summary": {"n_done": 0, "n_failed": 0,
                                                             "n_skipped": 4}},
        {"run_id": "c", "config": {"n_jobs": 4, "n_stale": 2},
         "summary": {"n_done": 2, "n_failed": 0, "n_skipped": 2}},
        {"run_id": "d", "config": {"n_jobs": 4}, "summary": None},  # killed
        {"run_id": "e", "config": {"n_jobs": 4}, "summary": {"n_done": 0, "n_failed": 0,
                                                             "n_skipped": 4}},
    ]
    grid = _runs_grid(runs)
    assert [row[0] for row in grid[1:]] == ["a", "c", "d", "2 more"]
    assert grid[1][-1] == "3 done, 1 failed, 0 skipped" and grid[1][3] == "f" * 12
    assert grid[2][-1] == "2 done, 0 failed, 2 skipped (2 stale rows run again)"
    assert grid[3][-1] == "unfinished"
    assert grid[4][-1] == "every job already in the store"


def test_provenance_lists_only_the_runs_that_wrote_its_rows(tiny_results, sweep, tmp_path):
    import runner_doubles as doubles

    res = tmp_path / "res"
    shutil.copytree(tiny_results, res)
    before = {r["run_id"] for r in ResultsStore(res).runs()}
    sweep(res, ["noisy-truth"])  # every job is done: these runs write no row
    store = ResultsStore(res)
    assert len(store.runs()) > len(before)
    report(res, tmp_path / "rep", datasets=doubles.datasets())
    doc = json.loads((tmp_path / "rep" / "provenance.json").read_text())
    assert {r["run_id"] for r in doc["runs"]} == before
