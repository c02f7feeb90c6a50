"""Running one job in a child process of its own: time-out, peak memory, crash capture.

Each job gets a fresh Python interpreter (spawn semantics: nothing is forked from a parent
that may hold threads, torch or GTSAM state) started with :mod:`subprocess` rather than
:mod:`multiprocessing`, because Dask worker processes are daemonic and may not start
``multiprocessing`` children. The child runs in a session of its own, so a time-out kills the
estimator together with any processes it started; it watches its parent and exits if the parent
dies, so a killed sweep leaves nothing running. Peak memory is the child's maximum resident
set size from ``wait4`` (reported even when the child was killed). While it waits, the parent
watches the resident memory of the job's processes and kills the job when it is over the
payload's ``max_memory_mb`` (:mod:`vio_bench.runner.memory`): the row fails with
``out of memory: ...`` instead of the kernel killing the sweep.
"""

from __future__ import annotations

import logging
import os
import pickle
import select
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from vio_bench.runner.child import RUN_STAGE, ChildResult, JobPayload
from vio_bench.runner.memory import POLL_S, RssWatch, default_max_memory_mb, format_mb
from vio_bench.runner.store import utc_now

log = logging.getLogger(__name__)

_CHILD_CODE = "import sys; from vio_bench.runner.child import main; sys.exit(main())"
_LOG_TAIL_BYTES = 64_000
_running: set[int] = set()
_running_lock = threading.Lock()


@dataclass(frozen=True)
class JobOutcome:
    """A job's result as seen from the parent.

    Attributes:
        result: what the child reported, or a synthesised failure (time-out, crash).
        wall_time_s: from starting the child to reaping it (process start and imports
            included), s.
        peak_rss_mb: the child's peak resident memory, MiB (``None`` if unknown).
        started_at, finished_at: ISO 8601 UTC.
        log: the tail of the child's stdout/stderr (what the estimator printed or logged).
        returncode: the child's exit status (negative: killed by that signal).
    """

    result: ChildResult
    wall_time_s: float
    peak_rss_mb: float | None
    started_at: str
    finished_at: str
    log: str
    returncode: int | None


def _child_env(extra: Mapping[str, str] | None) -> dict[str, str]:
    env = os.environ.copy()
    # the child must import what the parent imports (injected plugins pickle by reference)
    paths = [p for p in sys.path if p and os.path.isdir(p)]
    env["PYTHONPATH"] = os.pathsep.join(dict.fromkeys(paths))
    env.setdefault("PYTHONUNBUFFERED", "1")
    if extra:
        env.update(extra)
    return env


def _signal_name(num: int) -> str:
    try:
        return signal.Signals(num).name
    except ValueError:
        return f"signal {num}"


def _kill_group(pid: int) -> None:
    try:
        if os.name == "posix":
            os.killpg(pid, signal.SIGKILL)
        else:
            os.kill(pid, signal.SIGTERM)
    except (ProcessLookupError, PermissionError):
        pass


def _wait_exit(proc: subprocess.Popen[bytes], timeout_s: float) -> bool:
    """Wait until the child has exited, without reaping it (so its pid cannot be reused
    before a kill). Returns ``False`` on time-out."""
    if os.name != "posix":
        try:
            proc.wait(timeout_s)
            return True
        except subprocess.TimeoutExpired:
            return False
    if hasattr(os, "pidfd_open"):
        try:
            fd = os.pidfd_open(proc.pid)
        except OSError:
            fd = -1
        if fd >= 0:
            try:
                ready, _, _ = select.select([fd], [], [], timeout_s)
                return bool(ready)
            finally:
                os.close(fd)
    deadline = time.monotonic() + timeout_s
    delay = 0.002
    while True:
        if os.waitid(os.P_PID, proc.pid, os.WEXITED | os.WNOHANG | os.WNOWAIT) is not None:
            return True
        left = deadline - time.monotonic()
        if left <= 0:
            return False
        time.sleep(min(delay, left))
        delay = min(2 * delay, 0.05)


def _reap(proc: subprocess.Popen[bytes]) -> tuple[int, float | None]:
    """Reap the child; returns its exit code and peak RSS in MiB (``None`` if unknown)."""
    if os.name != "posix" or not hasattr(os, "wait4"):
        return proc.wait(), None
    _, status, usage = os.wait4(proc.pid, 0)
    code = os.waitstatus_to_exitcode(status)
    proc.returncode = code
    scale = 1.0 / 1024.0 if sys.platform != "darwin" else 1.0 / (1024.0 * 1024.0)
    return code, usage.ru_maxrss * scale


def _tail(path: Path) -> str:
    try:
        with open(path, "rb") as f:
            f.seek(0, os.SEEK_END)
            size = f.tell()
            f.seek(max(0, size - _LOG_TAIL_BYTES))
            return f.read().decode("utf-8", errors="replace")
    except OSError:
        return ""


def _last_line(text: str) -> str:
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    return lines[-1][:300] if lines else ""


def _crash_reason(code: int | None, log_text: str) -> str:
    last = _last_line(log_text)
    if code is not None and code < 0:
        name = _signal_name(-code)
        if -code == signal.SIGKILL:
            reason = "process killed by SIGKILL (out of memory?)"
        elif -code == signal.SIGSEGV:
            reason = "process crashed: SIGSEGV (segmentation fault)"
        else:
            reason = f"process killed by {name}"
    else:
        reason = f"process exited with status {code} before reporting a result"
    return f"{reason}; last output: {last}" if last else reason


def memory_limit_mb(payload: JobPayload) -> float:
    """The job's memory limit in MiB on this machine (``0``: none): the payload's, or for
    ``None`` the default for this machine (:func:`~vio_bench.runner.memory.default_max_memory_mb`
    with the payload's ``jobs_at_once``)."""
    if payload.max_memory_mb is None:
        return default_max_memory_mb(payload.jobs_at_once)
    return max(0.0, float(payload.max_memory_mb))


def _wait_watched(proc: subprocess.Popen[bytes], timeout_s: float,
                  watch: RssWatch) -> tuple[bool, float | None]:
    """Wait for the child to exit (without reaping it), at most ``timeout_s``, looking at its
    memory every ``POLL_S``. Returns ``(timed_out, rss_mb)``; ``rss_mb`` is set when the job
    went over its memory limit (the child is still running then)."""
    if watch.limit_mb <= 0:
        return not _wait_exit(proc, timeout_s), None
    deadline = time.monotonic() + timeout_s
    while True:
        left = deadline - time.monotonic()
        if left <= 0:
            return True, None
        if _wait_exit(proc, min(left, POLL_S)):
            return False, None
        rss = watch.over()
        if rss is not None:
            return False, rss


def execute_job(
    payload: JobPayload,
    *,
    env: Mapping[str, str] | None = None,
    python: str | None = None,
) -> JobOutcome:
    """Run one job in a fresh child process and wait for it (at most ``spec.timeout_s``).

    Args:
        payload: the job and its plugins (pickled to the child).
        env: extra environment variables for the child (e.g. thread limits).
        python: the interpreter to start (default: this one).

    Returns:
        The outcome; a time-out or a crashed child gives a failed result with the reason
        (``"timeout after N s"``, ``"process crashed: SIGSEGV ..."``), and a job over its
        memory limit ``"out of memory: ..."``.
    """
    spec = payload.spec
    limit_mb = memory_limit_mb(payload)
    work = Path(tempfile.mkdtemp(prefix="vio-bench-job-"))
    try:
        payload_path, result_path, log_path = (work / "payload.pkl", work / "result.pkl",
                                               work / "output.log")
        with open(payload_path, "wb") as f:
            pickle.dump(payload, f, protocol=pickle.HIGHEST_PROTOCOL)
        started_at = utc_now()
        t0 = time.perf_counter()
        with open(log_path, "wb") as log_file:
            proc = subprocess.Popen(
                [python or sys.executable, "-c", _CHILD_CODE, str(payload_path),
                 str(result_path)],
                stdin=subprocess.DEVNULL, stdout=log_file, stderr=subprocess.STDOUT,
                env=_child_env(env), start_new_session=(os.name == "posix"),
            )
        with _running_lock:
            _running.add(proc.pid)
        try:
            timed_out, over_mb = _wait_watched(proc, spec.timeout_s,
                                               RssWatch(proc.pid, limit_mb))
            if timed_out:
                log.info("job %s: timeout after %g s, killing", spec.label(), spec.timeout_s)
            if over_mb is not None:
                log.info("job %s: %s resident, over the limit of %s, killing", spec.label(),
                         format_mb(over_mb), format_mb(limit_mb))
            # before reaping, the group id cannot be reused: kill the child on time-out and
            # anything the estimator left running in its session either way
            _kill_group(proc.pid)
            code, rss = _reap(proc)
        finally:
            with _running_lock:
                _running.discard(proc.pid)
        wall = time.perf_counter() - t0
        log_text = _tail(log_path)
        result: ChildResult | None = None
        if over_mb is not None:
            result = ChildResult(
                status="failed", failure_stage=RUN_STAGE,
                reason=f"out of memory: the job's processes used {format_mb(over_mb)}, over "
                       f"the limit of {format_mb(limit_mb)} (--max-memory)")
        elif result_path.exists():
            try:
                with open(result_path, "rb") as f:
                    result = pickle.load(f)
            except Exception as exc:  # a truncated or unreadable result file
                log.warning("job %s: unreadable result: %s", spec.label(), exc)
        if result is None:
            if timed_out:
                reason = f"timeout after {spec.timeout_s:g} s"
            else:
                reason = _crash_reason(code, log_text)
            result = ChildResult(status="failed", reason=reason, failure_stage=RUN_STAGE)
        if rss is None:
            rss = result.peak_rss_mb
        return JobOutcome(result, wall, rss, started_at, utc_now(), log_text, code)
    finally:
        shutil.rmtree(work, ignore_errors=True)


def kill_running() -> int:
    """Kill every job process this process has started and not yet reaped.

    Returns:
        How many were signalled (used on Ctrl-C so no child outlives the sweep).
    """
    with _running_lock:
        pids = list(_running)
    for pid in pids:
        _kill_group(pid)
    return len(pids)
