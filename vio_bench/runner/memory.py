"""The per-job memory limit (``--max-memory``): its default, its grammar, its measurement.

The limit is on the resident memory (RSS) of the job's processes: the job's own and those it
started. The parent of the job watches it (:class:`RssWatch`, every :data:`POLL_S`) and kills
the job when it is over the limit; the row then fails with ``out of memory: ...``, and the
sweep goes on. A resident-memory watch was chosen over an address-space limit
(``RLIMIT_AS``/``RLIMIT_DATA``) because the numeric libraries reserve far more address space
than they use: a job of the floors reserves about 660 MiB for 100 MiB resident, a VINet job
1.2 GiB for 430 MiB, and OpenBLAS adds a buffer per thread (per core), so an address-space
limit would fail normal jobs on a large machine while the kernel sees no pressure at all.

A job may overshoot the limit by what it allocates between two looks (:data:`POLL_S`).
"""

from __future__ import annotations

import os
import re

#: Seconds between two looks at a job's resident memory.
POLL_S = 0.1
#: The whole process tree is measured once in this many looks (the job's own process every
#: time): finding a process's children means scanning every process on the machine.
TREE_EVERY = 10
#: The default limit is this share of the machine's memory, divided by the jobs at once.
DEFAULT_SHARE = 0.9

_UNITS = {"": 1.0, "k": 1.0 / 1024.0, "m": 1.0, "g": 1024.0, "t": 1024.0 * 1024.0}
_MEMORY = re.compile(r"^\s*(\d+(?:\.\d*)?|\.\d+)\s*([kmgt]?)(?:i?b)?\s*$", re.IGNORECASE)
_NO_LIMIT = ("none", "off", "0")


def total_memory_mb() -> float:
    """This machine's physical memory, MiB."""
    import psutil

    return float(psutil.virtual_memory().total) / (1024.0 * 1024.0)


def default_max_memory_mb(jobs_at_once: int | None = None) -> float:
    """The default ``--max-memory``: :data:`DEFAULT_SHARE` of this machine's memory divided by
    the jobs that run at once (default: one per CPU core), MiB."""
    if jobs_at_once is None:
        try:
            jobs_at_once = len(os.sched_getaffinity(0))
        except (AttributeError, OSError):
            jobs_at_once = os.cpu_count() or 1
    return DEFAULT_SHARE * total_memory_mb() / max(1, int(jobs_at_once))


def parse_memory(text: str) -> float:
    """A ``--max-memory`` value in MiB; ``0`` means no limit.

    Accepts a number with an optional binary unit, ``K``, ``M`` (the default), ``G`` or
    ``T`` (``KiB``/``KB`` and so on mean the same), and ``none``/``off``/``0`` for no limit.

    Raises:
        ConfigError: for any other text, or a limit under 16 MiB (no job runs in that).
    """
    from vio_bench.core.errors import ConfigError

    if text.strip().lower() in _NO_LIMIT:
        return 0.0
    m = _MEMORY.match(text)
    if m is None:
        raise ConfigError(f"--max-memory '{text}': expected a size such as 512M, 4G or 2.5GiB "
                          "(binary units), or none")
    mb = float(m.group(1)) * _UNITS[m.group(2).lower()]
    if mb == 0:
        return 0.0
    if mb < 16:
        raise ConfigError(f"--max-memory '{text}' is {mb:.3g} MiB: no job runs in less than "
                          "16 MiB (give a unit: 512M, 4G), or none for no limit")
    return mb


def format_mb(mb: float) -> str:
    """``812 MiB``, ``3.2 GiB``."""
    return f"{mb / 1024.0:.1f} GiB" if mb >= 1024.0 else f"{mb:.0f} MiB"


_PAGE_MB = (os.sysconf("SC_PAGE_SIZE") if hasattr(os, "sysconf") else 4096) / (1024.0 * 1024.0)


def process_rss_mb(pid: int) -> float:
    """Resident memory of process ``pid``, MiB (0 when it is gone)."""
    try:
        with open(f"/proc/{pid}/statm", "rb") as f:
            return int(f.read().split()[1]) * _PAGE_MB
    except (OSError, IndexError, ValueError):
        pass
    import psutil

    try:
        return psutil.Process(pid).memory_info().rss / (1024.0 * 1024.0)
    except psutil.Error:
        return 0.0


def descendants(pid: int) -> list[int]:
    """Pids of every process below ``pid``."""
    import psutil

    try:
        return [p.pid for p in psutil.Process(pid).children(recursive=True)]
    except psutil.Error:
        return []


class RssWatch:
    """Measures a job's resident memory across its process tree, cheaply enough to call every
    :data:`POLL_S`.

    Args:
        pid: the job's process.
        limit_mb: the limit, MiB (``0``: none; :meth:`over` is then always ``None``).
    """

    def __init__(self, pid: int, limit_mb: float) -> None:
        self.pid = pid
        self.limit_mb = float(limit_mb)
        self.peak_mb = 0.0
        self._looks = 0
        self._tree: list[int] = []

    def over(self) -> float | None:
        """The job's resident memory in MiB if it is over the limit, else ``None``."""
        if self.limit_mb <= 0:
            return None
        if self._looks % TREE_EVERY == 0:
            self._tree = descendants(self.pid)
        self._looks += 1
        rss = process_rss_mb(self.pid) + sum(process_rss_mb(p) for p in self._tree)
        self.peak_mb = max(self.peak_mb, rss)
        return rss if rss > self.limit_mb else None
