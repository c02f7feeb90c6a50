"""The consistency table: NEES per estimator and perturbation, chi-square bounds, marks."""

from __future__ import annotations

import csv
import io

import pytest
from scipy.stats import chi2
from typer.testing import CliRunner

from vio_bench import cli
from vio_bench.core.errors import ConfigError
from vio_bench.reports import tables
from vio_bench.reports.report import report
from vio_bench.reports.tables.consistency import ABOVE, BELOW
from vio_bench.runner.grid import JobSpec
from vio_bench.runner.store import ResultRow, ResultsStore


@pytest.mark.parametrize("n", [1, 2, 3, 10, 40])
def test_bounds_are_scipys_chi_square_quantiles(n):
    lo, hi = tables.nees_bounds(n)
    assert lo == pytest.approx(chi2.ppf(0.025, 3 * n) / n, rel=1e-12)
    assert hi == pytest.approx(chi2.ppf(0.975, 3 * n) / n, rel=1e-12)
    assert lo < 3.0 < hi


def test_bounds_of_known_values():
    # chi2(3): 2.5 % and 97.5 % quantiles 0.2158 and 9.3484
    assert tables.nees_bounds(1) == pytest.approx((0.2158, 9.3484), abs=1e-4)
    lo, hi = tables.nees_bounds(3)
    assert (lo, hi) == pytest.approx((2.7004 / 3, 19.0228 / 3), abs=1e-4)


def _add(store, est, pert, seed, pos=None, rot=None, status="done", dataset="synthetic"):
    metrics = {"ate_posyaw": 0.1, "nees_pos": pos, "nees_rot": rot}
    store.record(ResultRow(JobSpec(dataset, "s0", est, {}, pert, seed), status,
                           reason="" if status == "done" else "lost tracking",
                           metrics={} if status != "done" else metrics))


@pytest.fixture()
def store(tmp_path):
    s = ResultsStore(tmp_path)
    for seed, (p, r) in enumerate([(3.1, 9.0), (2.9, 10.0), (3.0, 11.0)]):
        _add(s, "filter", "none" if seed else "rot=0deg", seed, p, r)  # 0°: unperturbed
        _add(s, "filter", "rot=5deg", seed, 0.2, 3.0)
        _add(s, "plain", "none", seed)  # no covariance: null NEES
    _add(s, "filter", "rot=5deg", 3, status="failed")
    _add(s, "filter", "dt=5ms", 0, 3.0, None)  # one value unusable
    return s


def test_rows_means_counts_and_marks(store):
    t = tables.build_consistency_table(store.path)
    keys = [(r.estimator, r.perturbation) for r in t.rows]
    assert keys == [("filter", "none"), ("filter", "dt=5ms"), ("filter", "rot=5deg")]
    none, dt, rot5 = t.rows
    assert none.n == 3 and none.mean_pos == pytest.approx(3.0) and none.mean_rot == 10.0
    assert none.mark(none.mean_pos) == "" and none.mark(none.mean_rot) == ABOVE
    assert rot5.n == 3 and rot5.n_failed == 1 and rot5.mark(rot5.mean_pos) == BELOW
    assert dt.n == 0 and dt.n_missing == 1
    assert t.without_covariance == ("plain",)
    assert "without pose covariances, not listed: plain" in t.note
    assert "1 failed run(s) not counted" in t.note


def test_every_format_renders_and_marks_values_outside(store):
    t = tables.build_consistency_table(store.path)
    md = tables.render_consistency(t, "md")
    lo, hi = tables.nees_bounds(3)
    assert f"| filter | none | 3 | 3.00 | 10.00 ↑ | [{lo:.2f}, {hi:.2f}] |" in md
    assert "| filter | rot=5deg | 3 | 0.20 ↓ | 3.00 |" in md
    assert "| filter | dt=5ms | 0 | n/a | n/a | — |" in md
    tex = tables.render_consistency(t, "tex")
    assert r"10.00 $\uparrow$" in tex and r"\label{tab:consistency}" in tex
    assert '<td class="outside">10.00 ↑</td>' in tables.render_consistency(t, "html")
    rows = list(csv.DictReader(io.StringIO(tables.render_consistency(t, "csv-num"))))
    assert rows[0]["nees_rot"] == "10" and rows[0]["rot_outside"] == "1"
    assert rows[0]["pos_outside"] == "0" and rows[2]["pos_outside"] == "-1"
    assert float(rows[0]["upper"]) == pytest.approx(hi)
    assert tables.render_consistency(t, "csv").splitlines()[0] == (
        "estimator,perturbation,n,NEES pos,NEES rot,95 % bounds")
    with pytest.raises(ConfigError, match="unknown table format"):
        tables.render_consistency(t, "xls")


def test_a_store_without_nees_and_several_datasets(tmp_path, store):
    empty = ResultsStore(tmp_path / "empty")
    _add(empty, "plain", "none", 0)
    with pytest.raises(ConfigError, match="no estimator in it reports pose covariances"):
        tables.build_consistency_table(empty.path)
    _add(store, "filter", "none", 0, 3.0, 3.0, dataset="other")
    with pytest.raises(ConfigError, match="choose one"):
        tables.build_consistency_table(store.path)
    assert tables.build_consistency_table(store.path, "other").rows[0].n == 1
    with pytest.raises(ConfigError, match="not a robustness table"):
        tables.table_kind("consistency")


def test_the_command_line_prints_it(store):
    result = CliRunner().invoke(cli.app, ["table", "consistency", "--results",
                                          str(store.path), "-f", "csv-num"])
    assert result.exit_code == 0, result.output
    assert result.output.startswith("estimator,perturbation,n,n_failed,nees_pos")


def test_the_report_has_the_section(store, tmp_path):
    out = tmp_path / "rep"
    index = report(store.path, out)
    text = index.read_text()
    assert '<section id="table-consistency">' in text
    assert '<table data-vb="table" class="vio-bench-consistency">' in text
    for ext in ("md", "tex", "html", "csv"):
        assert (out / "tables" / f"consistency.{ext}").stat().st_size > 0
    assert "10.00 ↑" in (out / "README.md").read_text()
    # every consistency row traces back to its store rows
    prov = list(csv.DictReader(io.StringIO((out / "provenance.csv").read_text())))
    lines = [p for p in prov if p["table"] == "consistency"]
    none_rows = [p for p in lines if p["column"] == "none" and p["metric"] == "nees_rot"]
    assert sorted(float(p["value"]) for p in none_rows) == [9.0, 10.0, 11.0]
    assert "10.00 ↑" in text.split("Job ids per cell")[1]
