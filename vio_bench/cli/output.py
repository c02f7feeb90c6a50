"""What the command line prints: the sweep's progress, estimator listings, strict JSON."""

from __future__ import annotations

import json
import logging
from collections.abc import Mapping
from typing import Any


class ProgressPrinter:
    """A rich progress bar with one line per finished job."""

    def __init__(self) -> None:
        from rich.console import Console

        self.console = Console(stderr=True)
        self._progress: Any = None
        self._task: Any = None
        self._waiting_for = 0

    def __call__(self, event: Any) -> None:
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
        )

        if event.kind == "plan":
            skipped = f", {event.skipped} already done" if event.skipped else ""
            stale = (f" ({event.stale} of them again: their stored rows are from another "
                     "version of the estimator, the data or the harness)") if event.stale else ""
            where = f" on {event.executor}" if event.executor else ""
            self.console.print(f"{event.total} job(s) to run{stale}{skipped}{where}")
            if event.total:
                self._progress = Progress(
                    TextColumn("[progress.description]{task.description}"), BarColumn(),
                    MofNCompleteColumn(), TimeElapsedColumn(), console=self.console,
                    transient=False,
                )
                self._progress.start()
                self._task = self._progress.add_task("jobs", total=event.total)
            return
        if event.kind == "waiting":  # once, and again when the count changes
            if event.held != self._waiting_for:
                self._waiting_for = event.held
                target = self._progress.console if self._progress else self.console
                target.print(f"waiting for {event.held} job(s) that another sweeper runs "
                             f"({event.reason})", markup=False, highlight=False)
            return
        if event.kind == "elsewhere":
            if self._progress is not None:
                self._progress.update(self._task, completed=event.finished)
            return
        if event.kind == "finished" and event.spec is not None:
            wall = f" {event.wall_time_s:.1f} s" if event.wall_time_s is not None else ""
            if event.status == "done":
                line = f"[green]done[/]   {event.spec.label()}{wall}"
            else:
                line = f"[red]failed[/] {event.spec.label()}{wall}: {event.reason}"
            target = self._progress.console if self._progress else self.console
            target.print(line, markup=True, highlight=False)
            if self._progress is not None:
                self._progress.update(self._task, completed=event.finished)

    def close(self) -> None:
        if self._progress is not None:
            self._progress.stop()
            self._progress = None


def run_summary_line(summary: Any) -> str:
    """The last line of ``vio-bench run``: what happened to the grid's jobs."""
    elsewhere = (f", {summary.n_elsewhere} left to another sweeper"
                 if summary.n_elsewhere else "")
    return (f"{summary.n_jobs} job(s): {summary.n_done} done, {summary.n_failed} failed, "
            f"{summary.n_skipped} already in the store{elsewhere}; results in "
            f"{summary.store_path}")


def elsewhere_note(summary: Any) -> str:
    """What to do about the jobs another sweeper still runs."""
    holders = "; ".join(summary.elsewhere_holders)
    return (f"{summary.n_elsewhere_running} of them still running there ({holders}): their "
            "rows are written when it finishes them. Run the same command again later, or "
            "with --wait, to have them all")


def estimator_info(reg: Any, name: str, run_by_default: bool) -> dict[str, Any]:
    """What ``vio-bench estimators`` shows of one registered estimator."""
    try:
        est = reg.create(name)
        params = dict(est.default_params())
    except Exception as exc:  # one broken plugin must not hide the others
        return {"name": name, "error": f"{type(exc).__name__}: {exc}",
                "source": reg.source(name), "run_by_default": run_by_default}
    return {"name": name, "version": str(est.version), "source": reg.source(name),
            "run_by_default": run_by_default, "params": params,
            "descriptions": param_descriptions(est, params)}


def param_descriptions(est: Any, params: Mapping[str, Any]) -> dict[str, str]:
    """The optional ``describe_params()`` hook's meanings of ``params`` (empty without it)."""
    describe = getattr(est, "describe_params", None)
    if describe is None:
        return {}
    try:
        described = describe()
    except Exception as exc:  # a broken hook must not hide the parameters
        logging.getLogger(__name__).warning("%s: describe_params() raised %s: %s",
                                            est.name, type(exc).__name__, exc)
        return {}
    if not isinstance(described, Mapping):
        return {}
    return {str(k): str(v) for k, v in described.items() if k in params}


def json_text(obj: Any) -> str:
    """``obj`` as strict JSON text: numpy values as Python ones, non-finite numbers as
    ``null`` at any depth (:func:`vio_bench.core.jsonutil.jsonable`)."""
    from vio_bench.core.jsonutil import jsonable

    return json.dumps(jsonable(obj), indent=2, allow_nan=False)
