"""Job leases: a job that one sweeper runs is not started by another on the same store.

A sweeper claims each job just before it starts it. In one write transaction
(:meth:`Leases.claim`) it reads the job's row and its lease, and then either

- skips the job, because another sweeper finished it since this one planned (``FINISHED``);
- skips the job, because another live sweeper holds its lease (``HELD``);
- or writes its own lease (owner run id, host, pid, heartbeat) and marks the row ``started``
  (``CLAIMED``), taking over a lease whose owner is gone.

While it runs, a :class:`Heartbeat` thread renews the heartbeat of every lease the sweeper
holds. A lease is released when the job's row is written, and every lease of a sweeper when
it stops (also on Ctrl-C or an error). A lease is taken over

- at once when its owner ran on this machine (same host, boot and process namespace) and its
  process is gone (a SIGKILLed sweeper blocks nothing);
- when its heartbeat is older than :attr:`LeasePolicy.expiry_s`, whoever the owner is (a
  sweeper killed in another container, stopped, or cut off). Heartbeats are wall-clock times,
  so sweepers in different containers or machines assume clocks that agree to well within
  the expiry.

The leases live in their own table of the results store, ``leases``, created by the first
sweeper that uses them; readers of the rows never need it. A sweeper deletes the leases of
gone owners when it starts.
"""

from __future__ import annotations

import logging
import os
import socket
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from vio_bench.runner.grid import JobSpec
from vio_bench.runner.store import DONE, FAILED, ResultsStore, mark_started_in, utc_now

log = logging.getLogger(__name__)

CLAIMED, HELD, FINISHED = "claimed", "held", "finished"

_SCHEMA = """
CREATE TABLE IF NOT EXISTS leases (
    job_id TEXT PRIMARY KEY,
    owner TEXT NOT NULL,
    host TEXT NOT NULL,
    machine TEXT NOT NULL,
    pid INTEGER NOT NULL,
    pid_started REAL,
    acquired_at TEXT NOT NULL,
    heartbeat REAL NOT NULL
)
"""

_UPSERT = """
INSERT INTO leases (job_id, owner, host, machine, pid, pid_started, acquired_at, heartbeat)
VALUES (?, ?, ?, ?, ?, ?, ?, ?)
ON CONFLICT (job_id) DO UPDATE SET
    owner = excluded.owner, host = excluded.host, machine = excluded.machine,
    pid = excluded.pid, pid_started = excluded.pid_started,
    acquired_at = excluded.acquired_at, heartbeat = excluded.heartbeat
"""


@dataclass(frozen=True)
class LeasePolicy:
    """How often a sweeper renews its leases and when another may take them over.

    Attributes:
        heartbeat_s: seconds between two renewals of a sweeper's leases.
        expiry_s: a lease not renewed for this long is taken over, whoever holds it.
        poll_s: with ``wait``, seconds between two looks at the jobs other sweepers hold.
    """

    heartbeat_s: float = 10.0
    expiry_s: float = 120.0
    poll_s: float = 5.0

    def __post_init__(self) -> None:
        if not 0 < self.heartbeat_s < self.expiry_s:
            raise ValueError(f"a lease needs 0 < heartbeat_s ({self.heartbeat_s}) < "
                             f"expiry_s ({self.expiry_s})")
        if not self.poll_s > 0:
            raise ValueError(f"poll_s must be positive, got {self.poll_s}")


def machine_id() -> str:
    """What makes two processes able to check each other's pids: the host name, the boot and
    the process namespace (containers on one host have namespaces of their own)."""
    parts = [socket.gethostname()]
    try:
        parts.append(Path("/proc/sys/kernel/random/boot_id").read_text().strip())
    except OSError:
        pass
    try:
        parts.append(f"pidns:{os.stat('/proc/self/ns/pid').st_ino}")
    except OSError:
        pass
    return "/".join(parts)


def process_started(pid: int) -> float | None:
    """Creation time of process ``pid`` (unix s), ``None`` if it does not exist or has exited
    (a zombie), ``-1.0`` if it exists but may not be looked at."""
    import psutil

    try:
        proc = psutil.Process(pid)
        if proc.status() == psutil.STATUS_ZOMBIE:
            return None
        return float(proc.create_time())
    except (psutil.NoSuchProcess, psutil.ZombieProcess):
        return None
    except psutil.Error:  # it exists, but we may not look at it
        return -1.0


@dataclass(frozen=True)
class Owner:
    """A sweeper as its leases name it.

    Attributes:
        run_id: the sweep's run id (unique per ``vio-bench run``).
        host: the host name, for messages.
        machine: :func:`machine_id`.
        pid: the sweeper's process id.
        pid_started: its creation time (unix s), so a reused pid is not taken for it.
    """

    run_id: str
    host: str
    machine: str
    pid: int
    pid_started: float | None

    @classmethod
    def this_process(cls, run_id: str) -> Owner:
        pid = os.getpid()
        return cls(run_id, socket.gethostname(), machine_id(), pid, process_started(pid))

    def describe(self) -> str:
        return f"run {self.run_id} on host {self.host}, pid {self.pid}"


def lease_owner(row: Any) -> Owner:
    """The owner that a row of the ``leases`` table names."""
    return Owner(row["owner"], row["host"], row["machine"], int(row["pid"]),
                 row["pid_started"])


def owner_gone(owner: Owner, heartbeat: float, me: Owner, now: float,
               expiry_s: float) -> str | None:
    """Why the lease of ``owner`` (last renewed at ``heartbeat``) may be taken over by ``me``
    at ``now``, or ``None`` while it holds."""
    silent = now - heartbeat
    if silent > expiry_s:
        return f"no heartbeat for {silent:.0f} s (expiry {expiry_s:g} s)"
    if owner.machine == me.machine:
        started = process_started(owner.pid)
        if started is None:
            return f"its process {owner.pid} is gone"
        if (owner.pid_started is not None and started >= 0
                and abs(started - owner.pid_started) > 1.0):
            return f"its process {owner.pid} is gone (the pid belongs to another process now)"
    return None


@dataclass(frozen=True)
class Claim:
    """The outcome of :meth:`Leases.claim`.

    Attributes:
        state: ``CLAIMED``, ``HELD`` (another live sweeper runs it) or ``FINISHED`` (another
            sweeper finished it since this one planned).
        holder: the sweeper that holds the job (``HELD``), or whose lease was taken over.
        why: why a lease was taken over ("" otherwise).
    """

    state: str
    holder: Owner | None = None
    why: str = ""


class Leases:
    """The leases of one sweeper on one results store.

    Args:
        store: the results store.
        owner: this sweeper.
        policy: heartbeat and expiry.
    """

    def __init__(self, store: ResultsStore, owner: Owner,
                 policy: LeasePolicy | None = None) -> None:
        self.store = store
        self.owner = owner
        self.policy = policy or LeasePolicy()
        self._held: set[str] = set()
        self._lock = threading.Lock()
        with store.transaction() as con:
            con.execute(_SCHEMA)
            self._prune(con)

    def _prune(self, con: Any) -> None:
        """Delete the leases whose owners are gone (a sweeper killed after it wrote a row and
        before it released the lease leaves one that nobody would claim again)."""
        now = time.time()
        gone = [lease["job_id"] for lease in con.execute("SELECT * FROM leases")
                if owner_gone(lease_owner(lease), float(lease["heartbeat"]), self.owner, now,
                              self.policy.expiry_s) is not None]
        con.executemany("DELETE FROM leases WHERE job_id = ?", [(j,) for j in gone])

    @property
    def held(self) -> set[str]:
        """Ids of the jobs this sweeper holds now."""
        with self._lock:
            return set(self._held)

    def claim(self, spec: JobSpec, seen_finished_at: str | None) -> Claim:
        """Claim ``spec`` if no other sweeper has it (see the module docstring).

        Args:
            spec: the job.
            seen_finished_at: the row's ``finished_at`` when this sweeper planned (``None``:
                no finished row); a finished row with another value was finished since.
        """
        job_id = spec.job_id
        me = self.owner
        with self.store.transaction() as con:
            row = con.execute("SELECT status, finished_at FROM jobs WHERE job_id = ?",
                              (job_id,)).fetchone()
            if (row is not None and row["status"] in (DONE, FAILED)
                    and row["finished_at"] != seen_finished_at):
                return Claim(FINISHED)
            lease = con.execute("SELECT * FROM leases WHERE job_id = ?", (job_id,)).fetchone()
            holder, why = None, ""
            now = time.time()
            if lease is not None and lease["owner"] != me.run_id:
                holder = lease_owner(lease)
                gone = owner_gone(holder, float(lease["heartbeat"]), me, now,
                                  self.policy.expiry_s)
                if gone is None:
                    return Claim(HELD, holder)
                why = gone
            con.execute(_UPSERT, (job_id, me.run_id, me.host, me.machine, me.pid,
                                  me.pid_started, utc_now(), now))
            mark_started_in(con, spec, me.run_id, utc_now())
        with self._lock:
            self._held.add(job_id)
        if holder is not None:
            log.warning("%s: took over from %s: %s", spec.label(), holder.describe(), why)
        return Claim(CLAIMED, holder, why)

    def holder(self, job_id: str) -> Owner | None:
        """The sweeper that holds ``job_id`` now, if any."""
        with self.store.transaction() as con:
            lease = con.execute("SELECT * FROM leases WHERE job_id = ?", (job_id,)).fetchone()
        return None if lease is None else lease_owner(lease)

    def renew(self) -> int:
        """Renew the heartbeat of every lease this sweeper holds; returns how many it still
        holds (fewer than it thinks: another sweeper took some over, after a long silence)."""
        held = self.held
        if not held:
            return 0
        with self.store.transaction() as con:
            n = con.execute("UPDATE leases SET heartbeat = ? WHERE owner = ?",
                            (time.time(), self.owner.run_id)).rowcount
        if n < len(held):
            log.warning("%d of this sweep's %d job lease(s) were taken over by another sweeper "
                        "(this one was silent past the expiry); they may run twice",
                        len(held) - n, len(held))
        return n

    def release(self, job_id: str) -> None:
        """Give up the lease of ``job_id`` (its row is written, or it will not run)."""
        with self._lock:
            self._held.discard(job_id)
        with self.store.transaction() as con:
            con.execute("DELETE FROM leases WHERE job_id = ? AND owner = ?",
                        (job_id, self.owner.run_id))

    def release_all(self) -> None:
        """Give up every lease of this sweeper (it stops)."""
        with self._lock:
            self._held.clear()
        with self.store.transaction() as con:
            con.execute("DELETE FROM leases WHERE owner = ?", (self.owner.run_id,))


class Heartbeat:
    """A daemon thread that renews a sweeper's leases every ``policy.heartbeat_s``.

    A failed renewal (the store is busy past its time-out, the disk is full) is logged and
    tried again at the next beat; the lease expires only if every beat fails for the expiry.
    """

    def __init__(self, leases: Leases) -> None:
        self.leases = leases
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._beat, name="vio-lease-heartbeat",
                                        daemon=True)

    def __enter__(self) -> Heartbeat:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=30.0)

    def _beat(self) -> None:
        while not self._stop.wait(self.leases.policy.heartbeat_s):
            try:
                self.leases.renew()
            except Exception as exc:  # noqa: BLE001 - the next beat tries again
                log.warning("could not renew job leases: %s", exc)
