"""On-disk cache of simulated sequences: content-addressed ``.npz`` files, written atomically.

The cache root is ``$VIO_BENCH_CACHE_DIR`` when set, else ``platformdirs.user_cache_dir(
"vio-bench")``; simulated sequences live in its ``synthetic/`` folder, one file per key. A key
is the SHA-256 of the canonical JSON of every parameter that changes the output, of
:data:`FORMAT_VERSION` and of the source code of the modules that generate the cached arrays
(:func:`code_fingerprint`), so a changed generator never reads a stale file. Files are
written to a temporary name in the same folder and renamed into place, so concurrent writers
cannot leave a torn file and readers see either nothing or a whole file.
"""

from __future__ import annotations

import functools
import hashlib
import json
import logging
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

log = logging.getLogger(__name__)

FORMAT_VERSION = 1
_META = "__meta__"
# modules whose code determines the cached arrays (trajectory, IMU, ground truth, poses)
_GENERATOR_MODULES = ("imu", "motion", "presets", "room", "seeding", "simulator", "street",
                      "trajectory", "world")


@functools.lru_cache(maxsize=1)
def code_fingerprint() -> str:
    """Hash of the generator modules' source (changes whenever the generated data may)."""
    return source_fingerprint(*_GENERATOR_MODULES)


@functools.lru_cache(maxsize=8)
def source_fingerprint(*names: str) -> str:
    """Hash of the source of the named modules of this package."""
    h = hashlib.sha256()
    here = Path(__file__).resolve().parent
    for name in names:
        h.update(name.encode())
        h.update((here / f"{name}.py").read_bytes())
    return h.hexdigest()[:16]


def cache_root() -> Path:
    """The cache root (``$VIO_BENCH_CACHE_DIR`` or the user cache dir of ``vio-bench``)."""
    env = os.environ.get("VIO_BENCH_CACHE_DIR")
    if env:
        return Path(env)
    import platformdirs

    return Path(platformdirs.user_cache_dir("vio-bench"))


def cache_key(params: dict[str, Any]) -> str:
    """Hex key of ``params`` (JSON-serialisable) and the format version."""
    blob = json.dumps({"format": FORMAT_VERSION, "code": code_fingerprint(), **params},
                      sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()[:32]


def path_for(key: str) -> Path:
    return cache_root() / "synthetic" / f"{key}.npz"


def load(key: str, params: dict[str, Any]) -> dict[str, np.ndarray] | None:
    """The arrays stored under ``key``, or ``None`` when absent, unreadable or not matching
    ``params`` (a corrupt or foreign file is ignored and will be overwritten)."""
    path = path_for(key)
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z[_META]))
            want = json.loads(json.dumps(params, sort_keys=True))
            if (meta.get("format") != FORMAT_VERSION or meta.get("code") != code_fingerprint()
                    or meta.get("params") != want):
                log.warning("ignoring cache file %s: written for other parameters", path)
                return None
            return {k: z[k] for k in z.files if k != _META}
    except Exception as exc:  # a torn or foreign file must not break loading
        log.warning("ignoring unreadable cache file %s: %s", path, exc)
        return None


def atomic_write(path: Path, write: Callable[[BinaryIO], None], what: str) -> Path | None:
    """Write a file through ``write(f)`` under a temporary name beside ``path`` and rename it
    into place (readers see nothing or a whole file); ``None`` with a warning when the folder
    or the file cannot be written (``what`` names it in the warning)."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=".tmp")
    except OSError as exc:
        log.warning("cannot write the %s in %s: %s", what, path.parent, exc)
        return None
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
        os.replace(tmp, path)
    except OSError as exc:
        Path(tmp).unlink(missing_ok=True)
        log.warning("cannot write the %s %s: %s", what, path, exc)
        return None
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def store(key: str, params: dict[str, Any], arrays: dict[str, np.ndarray]) -> Path | None:
    """Write ``arrays`` under ``key`` atomically; returns the path, or ``None`` if the cache
    folder is not writable (the sequence is then simply not cached)."""
    meta = json.dumps(
        {"format": FORMAT_VERSION, "code": code_fingerprint(), "params": params},
        sort_keys=True,
    )
    return atomic_write(
        path_for(key), lambda f: np.savez(f, **arrays, **{_META: np.array(meta)}),
        "simulator cache",
    )
