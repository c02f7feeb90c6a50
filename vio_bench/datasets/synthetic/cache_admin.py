"""What the simulator's on-disk cache holds, and removing what can no longer be read.

Both caches are content-addressed and keyed by the code that made them
(:func:`~.cache.code_fingerprint`, :func:`~.frame_cache.render_fingerprint`), so after an
update of vio-bench the old files are never read again but stay on disk: a 60 s ``euroc-like``
sequence's frames take about 90 MB. :func:`scan` sorts every file into *current* (this
version reads it) and *stale* (another version wrote it, it is unreadable, or it is a
temporary file a killed writer left behind); :func:`remove` deletes a selection.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vio_bench.datasets.synthetic import cache, frame_cache

#: A temporary file older than this is a killed writer's leftover (younger: maybe in flight).
TEMP_GRACE_S = 3600.0
FOLDERS = ("synthetic", "frames")


@dataclass(frozen=True)
class CacheFile:
    """One file of the cache.

    Attributes:
        path: the file.
        folder: ``"synthetic"`` (sequences) or ``"frames"`` (rendered frames).
        size: bytes.
        current: this version of vio-bench reads it.
        why: why it is stale (empty when current).
    """

    path: Path
    folder: str
    size: int
    current: bool
    why: str = ""


@dataclass
class CacheScan:
    """The files under a cache root."""

    root: Path
    files: list[CacheFile] = field(default_factory=list)

    def select(self, folder: str | None = None, current: bool | None = None) -> list[CacheFile]:
        return [f for f in self.files if (folder is None or f.folder == folder)
                and (current is None or f.current == current)]

    def size(self, folder: str | None = None, current: bool | None = None) -> int:
        return sum(f.size for f in self.select(folder, current))


def scan(root: Path | None = None, now: float | None = None) -> CacheScan:
    """Every file in the cache's ``synthetic/`` and ``frames/`` folders, sorted by folder and
    name (``root``: default :func:`~.cache.cache_root`)."""
    root = Path(root) if root is not None else cache.cache_root()
    now = time.time() if now is None else now
    out = CacheScan(root)
    for folder in FOLDERS:
        here = root / folder
        if not here.is_dir():
            continue
        for path in sorted(p for p in here.iterdir() if p.is_file()):
            st = path.stat()
            why = _stale_reason(path, folder, now - st.st_mtime)
            out.files.append(CacheFile(path, folder, st.st_size, why is None, why or ""))
    return out


def _stale_reason(path: Path, folder: str, age_s: float) -> str | None:
    """Why ``path`` is stale, or ``None`` when this version reads it (or it may be a
    temporary file still being written)."""
    if path.name.startswith(".") and path.suffix == ".tmp":
        return "left by an interrupted write" if age_s > TEMP_GRACE_S else None
    if folder == "frames":
        if path.suffix != ".npy" or "-" not in path.stem:
            return "not a frame-cache file"
        if path.stem.rsplit("-", 1)[1] != frame_cache.render_fingerprint():
            return "rendered by another version"
        return None
    if path.suffix != ".npz":
        return "not a sequence-cache file"
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["__meta__"]))
    except Exception:  # noqa: BLE001 - torn, foreign or unreadable: the loader ignores it too
        return "unreadable"
    if meta.get("format") != cache.FORMAT_VERSION or meta.get("code") != cache.code_fingerprint():
        return "simulated by another version"
    return None


def remove(files: list[CacheFile]) -> tuple[int, int]:
    """Delete ``files``; returns ``(files removed, bytes freed)`` (a file already gone counts
    as nothing)."""
    n = freed = 0
    for f in files:
        try:
            f.path.unlink()
        except FileNotFoundError:
            continue
        n += 1
        freed += f.size
    return n, freed


def format_scan(s: CacheScan) -> str:
    """A few lines for ``vio-bench data cache``: per folder, current and stale files."""
    lines = [f"cache root: {s.root}"]
    for folder in FOLDERS:
        cur, old = s.select(folder, True), s.select(folder, False)
        lines.append(f"  {folder + '/':11s} {len(cur):4d} current ({_mb(s.size(folder, True))}), "
                     f"{len(old):4d} stale ({_mb(s.size(folder, False))})")
    stale = s.select(current=False)
    if stale:
        reasons: dict[str, int] = {}
        for f in stale:
            reasons[f.why] = reasons.get(f.why, 0) + 1
        lines.append("  stale: " + ", ".join(f"{n} {why}" for why, n in sorted(reasons.items())))
    return "\n".join(lines)


def _mb(n: int) -> str:
    return f"{n / 1e6:.1f} MB"
