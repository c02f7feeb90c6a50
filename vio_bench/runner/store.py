"""The results store: one SQLite file, one row per job, keyed by the job's spec hash.

Rows go ``started`` -> ``done`` | ``failed``. Writes are single upserts in short transactions
on a WAL-mode database, so several processes may write at once and a sweep killed at any
moment leaves a consistent file: a ``done`` row is never reverted or duplicated, and a
``started`` row left behind by a killed sweep is simply run again. A ``done`` row is replaced
only by a new result of the same job (:meth:`ResultsStore.record` with ``replace_done``, for a
row made by another version of the estimator: :mod:`vio_bench.runner.fingerprint`).

Jobs that concurrent sweepers share are claimed through leases kept in the same file
(:mod:`vio_bench.runner.lease`); :meth:`ResultsStore.transaction` is the write transaction
they use. A write that fails because the disk is full or the file cannot be written raises
:class:`ResultsWriteError` and keeps nothing of that write. ``docs/store.md`` states what the
store guarantees.

Schema versions: 1 had no ``fingerprint``, ``data_fingerprint`` and ``failure_stage`` columns,
2 no ``harness_fingerprint``; an older file gains them (empty) when this version opens it; its
rows' estimator fingerprints read as their ``estimator_version``, their data and harness
fingerprints as unknown.
"""

from __future__ import annotations

import json
import sqlite3
import time
from collections.abc import Iterable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from vio_bench.core.errors import ConfigError
from vio_bench.runner.fingerprint import Fingerprint
from vio_bench.runner.grid import JobSpec, canonical_json

SCHEMA_VERSION = 3
STORE_FILENAME = "results.sqlite"
DONE, FAILED, STARTED = "done", "failed", "started"

#: Metrics copied from the metrics JSON into columns of their own (SQL-friendly).
METRIC_COLUMNS = (
    "ate_posyaw",
    "ate_se3",
    "ate_sim3",
    "ate_none",
    "are_posyaw_deg",
    "final_position_error",
    "path_length",
    "n_matched",
)

_SCHEMA = f"""
CREATE TABLE IF NOT EXISTS jobs (
    job_id TEXT PRIMARY KEY,
    run_id TEXT,
    spec_json TEXT NOT NULL,
    dataset TEXT NOT NULL,
    sequence TEXT NOT NULL,
    estimator TEXT NOT NULL,
    params_json TEXT NOT NULL,
    perturbation TEXT NOT NULL,
    seed INTEGER NOT NULL,
    status TEXT NOT NULL CHECK (status IN ('started', 'done', 'failed')),
    reason TEXT,
    metrics_json TEXT,
    {", ".join(f"{c} REAL" for c in METRIC_COLUMNS)},
    wall_time_s REAL,
    estimator_time_s REAL,
    realtime_factor REAL,
    sequence_duration_s REAL,
    peak_rss_mb REAL,
    estimator_version TEXT,
    fingerprint TEXT,
    data_fingerprint TEXT,
    harness_fingerprint TEXT,
    versions_json TEXT,
    git_rev TEXT,
    started_at TEXT,
    finished_at TEXT,
    trajectory_path TEXT,
    extras_json TEXT,
    timing_json TEXT,
    perturbation_json TEXT,
    attempts INTEGER NOT NULL DEFAULT 0,
    failure_stage TEXT
);
CREATE INDEX IF NOT EXISTS jobs_status ON jobs (status);
CREATE INDEX IF NOT EXISTS jobs_estimator ON jobs (estimator, perturbation);
CREATE TABLE IF NOT EXISTS runs (
    run_id TEXT PRIMARY KEY,
    started_at TEXT NOT NULL,
    finished_at TEXT,
    config_json TEXT NOT NULL,
    summary_json TEXT
);
"""


_MARK_STARTED = """
INSERT INTO jobs (job_id, run_id, spec_json, dataset, sequence, estimator, params_json,
                  perturbation, seed, status, started_at, attempts)
VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, 'started', ?, 1)
ON CONFLICT (job_id) DO UPDATE SET
    run_id = excluded.run_id, spec_json = excluded.spec_json, status = 'started',
    reason = NULL, started_at = excluded.started_at, finished_at = NULL,
    attempts = jobs.attempts + 1
WHERE jobs.status != 'done'
"""


class ResultsWriteError(ConfigError):
    """The results folder could not be written (the disk is full, an I/O error): nothing of
    the failed write was kept, and the sweep stops; run it again once the cause is fixed."""


# SQLite result codes (primary) of a write the file system refused
_SQLITE_FULL, _SQLITE_IOERR, _SQLITE_CANTOPEN, _SQLITE_NOTADB = 13, 10, 14, 26


def _store_error(path: Path, exc: sqlite3.Error) -> ConfigError:
    """The error to raise for a failed SQLite call on the store at ``path``."""
    code = (getattr(exc, "sqlite_errorcode", 0) or 0) & 0xFF
    if code == _SQLITE_FULL:
        return ResultsWriteError(
            f"{path}: the disk holding the results store is full ({exc}); nothing of this "
            "write was kept. Free space and run the same command again: finished jobs are kept")
    if code == _SQLITE_IOERR:
        return ResultsWriteError(f"{path}: cannot write the results store ({exc}); nothing of "
                                 "this write was kept")
    if code == _SQLITE_NOTADB:
        return ConfigError(f"{path}: not an SQLite results store ({exc}); was the file "
                           "replaced or damaged? Restore it, or use another --results folder")
    return ConfigError(f"{path}: results store error: {exc}")


def utc_now() -> str:
    """Current UTC time, ISO 8601 with microseconds."""
    return datetime.now(UTC).isoformat(timespec="microseconds")


def _dumps(obj: Any) -> str | None:
    """JSON text of ``obj`` with NaN/inf written as null (SQLite JSON has no NaN)."""
    if obj is None:
        return None
    return json.dumps(_finite_or_none(obj), sort_keys=True)


def _finite_or_none(obj: Any) -> Any:
    if isinstance(obj, float):
        return obj if obj == obj and obj not in (float("inf"), float("-inf")) else None
    if isinstance(obj, Mapping):
        return {str(k): _finite_or_none(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_finite_or_none(v) for v in obj]
    return obj


@dataclass(frozen=True)
class ResultRow:
    """A finished job as stored.

    Attributes:
        spec: the job.
        status: ``"done"`` or ``"failed"``.
        reason: why it failed (empty when done).
        metrics: metric name -> value (``metrics.evaluate`` keys); may be empty on failure.
        wall_time_s: job wall time in the child process (load, perturb, run, evaluate), s.
        estimator_time_s: wall time of ``Estimator.run`` alone, s.
        realtime_factor: sequence duration / estimator time (> 1: faster than real time).
        sequence_duration_s: duration of the sequence, s.
        peak_rss_mb: peak resident memory of the job's process, MiB.
        estimator_version: the estimator's ``version``.
        fingerprint: the estimator's fingerprint for the job's parameters (its version, plus
            e.g. the weights' hash: :func:`~vio_bench.runner.fingerprint.estimator_fingerprint`).
        data_fingerprint: the dataset's fingerprint of the sequence (the simulator's code
            version), or ``None`` when the dataset has none.
        harness_fingerprint: the metric (and, if perturbed, perturbation) code versions
            (:func:`~vio_bench.runner.fingerprint.harness_fingerprint`).
        versions: package name -> version (vio-bench, numpy, the estimator's package, ...).
        git_rev: ``git rev-parse HEAD`` of the project's source tree, or ``None``.
        run_id: the ``vio-bench run`` invocation that produced the row.
        started_at, finished_at: ISO 8601 UTC.
        trajectory_path: TUM file of the estimate, relative to the results folder, or ``None``.
        extras: the estimator's extras (e.g. estimated extrinsics), JSON-ready.
        timing: the estimator's own named timings, s.
        perturbation_draws: what the perturbation actually drew (``seq.meta["perturbation"]``).
        failure_stage: for a failed row, ``"input"`` when it failed before the estimator ran
            (the sequence did not load, the perturbation or the estimator could not be made:
            not a result of the estimator) or ``"run"``; ``None`` when done.
    """

    spec: JobSpec
    status: str
    reason: str = ""
    metrics: Mapping[str, Any] = field(default_factory=dict)
    wall_time_s: float | None = None
    estimator_time_s: float | None = None
    realtime_factor: float | None = None
    sequence_duration_s: float | None = None
    peak_rss_mb: float | None = None
    estimator_version: str | None = None
    fingerprint: str | None = None
    data_fingerprint: str | None = None
    harness_fingerprint: str | None = None
    versions: Mapping[str, str] = field(default_factory=dict)
    git_rev: str | None = None
    run_id: str | None = None
    started_at: str | None = None
    finished_at: str | None = None
    trajectory_path: str | None = None
    extras: Mapping[str, Any] = field(default_factory=dict)
    timing: Mapping[str, float] = field(default_factory=dict)
    perturbation_draws: Any = None
    failure_stage: str | None = None

    def __post_init__(self) -> None:
        if self.status not in (DONE, FAILED):
            raise ValueError(f"a result row is 'done' or 'failed', not '{self.status}'")


def _ensure_wal(con: sqlite3.Connection, timeout_s: float = 60.0) -> None:
    """Put the store in WAL mode unless it already is.

    Switching the journal mode needs the file to itself, and SQLite reports "database is
    locked" at once (no busy wait) while another process has it open, e.g. a second sweeper
    creating the same new store: then wait for that process to have switched it.
    """
    deadline = time.monotonic() + timeout_s
    while con.execute("PRAGMA journal_mode").fetchone()[0].lower() != "wal":
        try:
            con.execute("PRAGMA journal_mode=WAL")
        except sqlite3.OperationalError as exc:
            if "locked" not in str(exc) or time.monotonic() > deadline:
                raise
            time.sleep(0.05)


class ResultsStore:
    """A results store file (created on first use).

    Args:
        path: the SQLite file, or a results folder (then ``<folder>/results.sqlite``).
        create: create the file if it does not exist (otherwise raise ``ConfigError``).

    Each method opens its own short-lived connection, so an instance may be shared by
    threads and several processes may use the same file concurrently.
    """

    def __init__(self, path: str | Path, *, create: bool = True) -> None:
        p = Path(path)
        if not (p.is_file() or p.suffix in (".sqlite", ".db")):
            p = p / STORE_FILENAME
        self.path = p
        if not create and not p.is_file():
            raise ConfigError(f"no results store at {p} (run 'vio-bench run' first)")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with self._connect() as con:
            version = con.execute("PRAGMA user_version").fetchone()[0]
            if version not in (0, 1, 2, SCHEMA_VERSION):
                raise ConfigError(
                    f"{self.path}: results store has schema version {version}, "
                    f"this vio-bench reads versions 1 to {SCHEMA_VERSION}"
                )
            # nothing is written to a store that is up to date: it opens on a full disk
            _ensure_wal(con)
            con.executescript(_SCHEMA)
            columns = {r["name"] for r in con.execute("PRAGMA table_info(jobs)")}
            for column in ("fingerprint", "data_fingerprint", "failure_stage",  # version 1
                           "harness_fingerprint"):  # version 2
                if column not in columns:
                    try:
                        con.execute(f"ALTER TABLE jobs ADD COLUMN {column} TEXT")
                    except sqlite3.OperationalError as exc:  # another process was first
                        if "duplicate column" not in str(exc):
                            raise
            if version != SCHEMA_VERSION:
                con.execute(f"PRAGMA user_version={SCHEMA_VERSION}")

    @property
    def folder(self) -> Path:
        """The results folder (where trajectories and logs go)."""
        return self.path.parent

    @contextmanager
    def _connect(self) -> Iterator[sqlite3.Connection]:
        try:
            con = sqlite3.connect(self.path, timeout=60.0, isolation_level=None)
        except sqlite3.Error as exc:
            raise ConfigError(f"{self.path}: cannot open results store: {exc}") from exc
        try:
            con.execute("PRAGMA busy_timeout=60000")
            # WAL + NORMAL: a commit survives the process being killed (not a power cut)
            con.execute("PRAGMA synchronous=NORMAL")
            con.row_factory = sqlite3.Row
            yield con
        except sqlite3.DatabaseError as exc:
            raise _store_error(self.path, exc) from exc
        finally:
            con.close()

    @contextmanager
    def transaction(self) -> Iterator[sqlite3.Connection]:
        """A write transaction (``BEGIN IMMEDIATE``: no other process writes until it ends);
        committed when the block ends, rolled back if it raises."""
        with self._connect() as con:
            con.execute("BEGIN IMMEDIATE")
            try:
                yield con
                con.execute("COMMIT")
            except BaseException:
                if con.in_transaction:
                    con.execute("ROLLBACK")
                raise

    # runs ---------------------------------------------------------------------------------
    def begin_run(self, run_id: str, config: Mapping[str, Any]) -> None:
        """Record the start of a ``vio-bench run`` invocation and its configuration."""
        with self._connect() as con:
            con.execute(
                "INSERT OR REPLACE INTO runs (run_id, started_at, config_json) VALUES (?, ?, ?)",
                (run_id, utc_now(), _dumps(dict(config))),
            )

    def end_run(self, run_id: str, summary: Mapping[str, Any]) -> None:
        with self._connect() as con:
            con.execute(
                "UPDATE runs SET finished_at = ?, summary_json = ? WHERE run_id = ?",
                (utc_now(), _dumps(dict(summary)), run_id),
            )

    def runs(self) -> list[dict[str, Any]]:
        with self._connect() as con:
            rows = con.execute("SELECT * FROM runs ORDER BY started_at").fetchall()
        return [_decode(dict(r)) for r in rows]

    # jobs ---------------------------------------------------------------------------------
    def statuses(self, job_ids: Iterable[str] | None = None) -> dict[str, str]:
        """``{job_id: status}`` of the stored jobs (restricted to ``job_ids`` if given)."""
        with self._connect() as con:
            rows = con.execute("SELECT job_id, status FROM jobs").fetchall()
        out = {r["job_id"]: r["status"] for r in rows}
        if job_ids is not None:
            wanted = set(job_ids)
            out = {k: v for k, v in out.items() if k in wanted}
        return out

    def snapshot(self, job_ids: Iterable[str] | None = None) -> dict[str, tuple[str, str | None]]:
        """``{job_id: (status, finished_at)}`` of the stored jobs (restricted to ``job_ids`` if
        given), read at one instant: a sweeper compares a row's ``finished_at`` with it later
        to tell whether another sweeper has finished the job since."""
        with self._connect() as con:
            rows = con.execute("SELECT job_id, status, finished_at FROM jobs").fetchall()
        out = {r["job_id"]: (r["status"], r["finished_at"]) for r in rows}
        if job_ids is not None:
            wanted = set(job_ids)
            out = {k: v for k, v in out.items() if k in wanted}
        return out

    def fingerprints(self, job_ids: Iterable[str] | None = None) -> dict[str, Fingerprint]:
        """``{job_id: fingerprint}`` of the stored jobs (restricted to ``job_ids`` if given);
        a row without an estimator fingerprint (written by schema version 1) gives its
        ``estimator_version``."""
        with self._connect() as con:
            rows = con.execute(
                "SELECT job_id, COALESCE(fingerprint, estimator_version) AS fp, "
                "data_fingerprint, harness_fingerprint FROM jobs").fetchall()
        out = {r["job_id"]: Fingerprint(r["fp"], r["data_fingerprint"], r["harness_fingerprint"])
               for r in rows}
        if job_ids is not None:
            wanted = set(job_ids)
            out = {k: v for k, v in out.items() if k in wanted}
        return out

    def input_failures(self, job_ids: Iterable[str] | None = None) -> set[str]:
        """Ids of the failed rows whose job failed before the estimator ran (``failure_stage``
        ``"input"``), restricted to ``job_ids`` if given."""
        with self._connect() as con:
            rows = con.execute("SELECT job_id FROM jobs WHERE status = 'failed' "
                               "AND failure_stage = 'input'").fetchall()
        out = {r["job_id"] for r in rows}
        return out & set(job_ids) if job_ids is not None else out

    def mark_started(self, spec: JobSpec, run_id: str, started_at: str | None = None) -> bool:
        """Insert or reset the job's row to ``started``; a ``done`` row is left as it is.

        Returns:
            ``True`` if the row is now ``started`` (``False``: it was already done).
        """
        return self.mark_started_many([spec], run_id, started_at) == 1

    def mark_started_many(
        self, specs: Iterable[JobSpec], run_id: str, started_at: str | None = None
    ) -> int:
        """:meth:`mark_started` for many jobs in one transaction; returns how many are now
        ``started``."""
        when = started_at or utc_now()
        with self.transaction() as con:
            return sum(mark_started_in(con, spec, run_id, when) for spec in specs)

    def record(self, row: ResultRow, *, replace_done: bool = False) -> None:
        """Write a finished job (upsert by job id; never duplicates).

        A ``failed`` result does not replace a ``done`` row unless ``replace_done`` (the
        stored row is stale: made by another version of the estimator, so the new outcome,
        whatever it is, is the job's result now).
        """
        spec = row.spec
        metrics = dict(row.metrics)
        cols: dict[str, Any] = {
            "job_id": spec.job_id,
            "run_id": row.run_id,
            "spec_json": spec.to_json(),
            "dataset": spec.dataset,
            "sequence": spec.sequence,
            "estimator": spec.estimator,
            "params_json": canonical_json(spec.params_dict()),
            "perturbation": spec.perturbation,
            "seed": spec.seed,
            "status": row.status,
            "reason": row.reason or None,
            "metrics_json": _dumps(metrics),
            **{c: _number(metrics.get(c)) for c in METRIC_COLUMNS},
            "wall_time_s": row.wall_time_s,
            "estimator_time_s": row.estimator_time_s,
            "realtime_factor": _number(row.realtime_factor),
            "sequence_duration_s": row.sequence_duration_s,
            "peak_rss_mb": row.peak_rss_mb,
            "estimator_version": row.estimator_version,
            "fingerprint": row.fingerprint,
            "data_fingerprint": row.data_fingerprint,
            "harness_fingerprint": row.harness_fingerprint,
            "versions_json": _dumps(dict(row.versions)),
            "git_rev": row.git_rev,
            "started_at": row.started_at,
            "finished_at": row.finished_at or utc_now(),
            "trajectory_path": row.trajectory_path,
            "extras_json": _dumps(dict(row.extras)),
            "timing_json": _dumps(dict(row.timing)),
            "perturbation_json": _dumps(row.perturbation_draws),
            "failure_stage": (row.failure_stage or None) if row.status == FAILED else None,
        }
        names = ", ".join(cols)
        marks = ", ".join("?" for _ in cols)
        updates = ", ".join(f"{c} = excluded.{c}" for c in cols if c != "job_id")
        keep_done = "" if replace_done else (
            " WHERE jobs.status != 'done' OR excluded.status = 'done'")
        with self._connect() as con:
            con.execute(
                f"INSERT INTO jobs ({names}, attempts) VALUES ({marks}, 1) "
                f"ON CONFLICT (job_id) DO UPDATE SET {updates}, "
                "attempts = CASE WHEN jobs.status = 'started' THEN jobs.attempts "
                f"ELSE jobs.attempts + 1 END{keep_done}",
                list(cols.values()),
            )

    def update_evaluation(self, job_id: str, *, status: str, reason: str,
                          metrics: Mapping[str, Any], harness_fingerprint: str | None) -> None:
        """Replace a stored row's metrics and the outcome they decide (the row was evaluated
        again from its trajectory by other metric code); what the run recorded stays."""
        if status not in (DONE, FAILED):
            raise ValueError(f"a result row is 'done' or 'failed', not '{status}'")
        cols: dict[str, Any] = {
            "status": status, "reason": reason or None, "metrics_json": _dumps(dict(metrics)),
            **{c: _number(metrics.get(c)) for c in METRIC_COLUMNS},
            "failure_stage": "run" if status == FAILED else None,
            "harness_fingerprint": harness_fingerprint,
        }
        sets = ", ".join(f"{c} = ?" for c in cols)
        with self._connect() as con:
            con.execute(f"UPDATE jobs SET {sets} WHERE job_id = ?", [*cols.values(), job_id])

    def set_harness_fingerprints(self, values: Mapping[str, str]) -> None:
        """Record ``{job_id: harness fingerprint}`` for rows whose outcome does not depend on
        the code that changed (e.g. a failure before any metric was computed)."""
        with self._connect() as con:
            con.executemany("UPDATE jobs SET harness_fingerprint = ? WHERE job_id = ?",
                            [(v, j) for j, v in values.items()])

    def rows(
        self,
        status: str | None = None,
        estimator: str | None = None,
        dataset: str | None = None,
    ) -> list[dict[str, Any]]:
        """Stored rows as dicts, JSON columns decoded (``metrics``, ``spec``, ``versions``,
        ``extras``, ``timing``, ``params``, ``perturbation_draws``), in insertion order."""
        where, args = [], []
        for col, val in (("status", status), ("estimator", estimator), ("dataset", dataset)):
            if val is not None:
                where.append(f"{col} = ?")
                args.append(val)
        sql = "SELECT * FROM jobs" + (" WHERE " + " AND ".join(where) if where else "")
        with self._connect() as con:
            rows = con.execute(sql + " ORDER BY rowid", args).fetchall()
        return [_decode(dict(r)) for r in rows]

    def count(self, status: str | None = None) -> int:
        with self._connect() as con:
            if status is None:
                return int(con.execute("SELECT COUNT(*) FROM jobs").fetchone()[0])
            return int(
                con.execute("SELECT COUNT(*) FROM jobs WHERE status = ?", (status,)).fetchone()[0]
            )


def mark_started_in(con: sqlite3.Connection, spec: JobSpec, run_id: str, when: str) -> int:
    """Insert or reset the job's row to ``started`` inside the open transaction of ``con``
    (a ``done`` row is left as it is); returns 1 if the row is now ``started``, else 0."""
    cur = con.execute(_MARK_STARTED, (
        spec.job_id, run_id, spec.to_json(), spec.dataset, spec.sequence, spec.estimator,
        canonical_json(spec.params_dict()), spec.perturbation, spec.seed, when))
    return cur.rowcount


def _number(v: Any) -> float | None:
    if isinstance(v, bool) or not isinstance(v, int | float):
        return None
    f = float(v)
    return f if f == f and abs(f) != float("inf") else None


_JSON_COLUMNS = {
    "metrics_json": "metrics",
    "spec_json": "spec",
    "versions_json": "versions",
    "extras_json": "extras",
    "timing_json": "timing",
    "params_json": "params",
    "perturbation_json": "perturbation_draws",
    "config_json": "config",
    "summary_json": "summary",
}


def _decode(row: dict[str, Any]) -> dict[str, Any]:
    for col, name in _JSON_COLUMNS.items():
        if col in row:
            text = row.pop(col)
            row[name] = json.loads(text) if text else ({} if name != "perturbation_draws" else None)
    return row
