"""What ``vio-bench run`` prints about jobs another sweeper holds (``cli.output``)."""

from __future__ import annotations

from types import SimpleNamespace

from vio_bench.cli.output import ProgressPrinter, elsewhere_note, run_summary_line
from vio_bench.runner import SweepEvent


def test_the_wait_for_another_sweeper_is_said_once_per_count(capsys):
    printer = ProgressPrinter()
    for held in (2, 2, 2, 1, 1):
        printer(SweepEvent("waiting", 4, 2, held=held, reason="run r on host h, pid 7"))
    printer.close()
    lines = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert lines == ["waiting for 2 job(s) that another sweeper runs (run r on host h, pid 7)",
                     "waiting for 1 job(s) that another sweeper runs (run r on host h, pid 7)"]


def test_the_summary_counts_the_jobs_left_to_another_sweeper():
    s = SimpleNamespace(n_jobs=8, n_done=3, n_failed=1, n_skipped=0, n_elsewhere=4,
                        n_elsewhere_running=1, elsewhere_holders=["run r on host h, pid 7"],
                        store_path="res/results.sqlite")
    assert run_summary_line(s) == ("8 job(s): 3 done, 1 failed, 0 already in the store, 4 left "
                                   "to another sweeper; results in res/results.sqlite")
    assert elsewhere_note(s).startswith("1 of them still running there (run r on host h, "
                                        "pid 7): their rows are written when it finishes them")
    assert "left to another" not in run_summary_line(SimpleNamespace(**{**vars(s),
                                                                        "n_elsewhere": 0}))
