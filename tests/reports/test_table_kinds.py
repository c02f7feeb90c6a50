"""Table kinds as declarations: the declared kinds, and a new kind made by one declaration."""

from __future__ import annotations

import csv
import io

import pytest

from vio_bench import perturb
from vio_bench.core.errors import ConfigError
from vio_bench.reports import tables
from vio_bench.reports.tables import kinds
from vio_bench.reports.tables.kinds import Column, TableKind, table_kind
from vio_bench.runner.grid import JobSpec
from vio_bench.runner.store import ResultRow, ResultsStore

FOCAL = TableKind("focal", "focal", "%", "focal length error", "Intrinsics robustness",
                  standard=("none", "focal=1%", "focal=2%"))


def _add(store, est, pert, seed, ate=None, status="done"):
    store.record(ResultRow(JobSpec("synthetic", "s0", est, {}, pert, seed), status,
                           reason="" if status == "done" else "lost tracking",
                           metrics={} if ate is None else {"ate_posyaw": ate}))


def test_the_declared_kinds_and_formats_are_the_constants():
    assert tables.TABLE_KINDS == tables.KINDS == ("calibration", "sync", "translation",
                                                  "consistency", "kitti")
    assert tables.FORMATS == ("md", "csv", "tex", "html", "csv-num")
    assert [k.name for k in kinds.DECLARED_KINDS] == list(tables.ROBUSTNESS_KINDS)
    assert tables.TABLE_KINDS == (*tables.ROBUSTNESS_KINDS, tables.CONSISTENCY, tables.KITTI)
    assert tables.PERTURBATION_NAMES["sync"] == "camera-IMU time offset"
    assert tables.STANDARD_COLUMNS["translation"] == ()


@pytest.mark.parametrize("kind", kinds.DECLARED_KINDS, ids=lambda k: k.name)
def test_each_declaration_is_consistent(kind):
    assert kind.field in perturb.KINDS
    assert all(u in perturb.KINDS for u in kind.unsized)
    cols = [kind.column_of(s) for s in kind.standard]
    assert all(c is not None for c in cols)  # the paper layout lies in the kind's columns
    if cols:
        assert cols[0].value == 0.0 and cols == sorted(cols, key=lambda c: c.sort_key)
    assert kind.column_of("none") == Column(f"{kind.field}=0", 0.0, kind.unit)


def test_unknown_kind():
    with pytest.raises(ConfigError, match="unknown table 'speed'; expected one of: calibration"):
        table_kind("speed")
    with pytest.raises(ConfigError, match="unknown table"):
        tables.column_of("speed", "none")


def test_columns_scale_and_unsized_columns():
    trans = table_kind("translation")
    assert trans.column_of("trans=5mm") == Column("trans=0.5", 0.5, "cm")
    sync = table_kind("sync")
    unsync = sync.column_of("unsync")
    assert unsync == Column("unsync", None, "") and unsync.label("tex") == unsync.token
    assert sync.column_of("unsync,dt=5ms") is None
    assert sync.needs == "dt=..., unsync or none"
    assert table_kind("calibration").needs == "rot=... or none"
    assert sorted([unsync, sync.column_of("dt=5ms"), sync.column_of("dt=-5ms")],
                  key=lambda c: c.sort_key)[::2] == [sync.column_of("dt=-5ms"), unsync]


def test_a_new_kind_is_one_declaration(tmp_path, monkeypatch):
    monkeypatch.setitem(kinds.BY_NAME, FOCAL.name, FOCAL)
    s = ResultsStore(tmp_path)
    for seed in range(2):
        _add(s, "a", "none", seed, 0.1 + seed / 10)
        _add(s, "a", "focal=2%", seed, 0.3)
        _add(s, "b", "focal=2%", seed, status="failed")
    _add(s, "a", "rot=5deg", 0, 9.0)  # another kind's job
    assert tables.table_datasets(s.path, "focal") == (["synthetic"], [])
    t = tables.build_table(s.path, "focal", standard_columns=True)
    assert [c.label() for c in t.columns] == ["0 %", "1 %", "2 %"]
    assert t.title == "ate_posyaw [m] vs. focal length error"
    assert t.cell("a", "focal=0").text() == "0.15 ± 0.07"
    md = tables.render(t, "md", counts=True)
    assert "| b | — | — | FAILS (2/2 failed) |" in md
    assert r"\label{tab:focal}" in tables.render(t, "tex")
    assert '<table class="vio-bench-focal">' in tables.render(t, "html")
    head = next(csv.reader(io.StringIO(tables.render(t, "csv-num"))))
    assert head[1:5] == ["0%_mean", "0%_std", "0%_n", "0%_n_failed"]
    with pytest.raises(ConfigError, match=r"focal table \(it needs perturbations "
                                          r"focal=\.\.\. or none\)"):
        tables.build_table(s.path, "focal", dataset="other")
