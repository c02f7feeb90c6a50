"""On-disk cache of rendered frames, so that a sweep renders each sequence once.

A sweep runs many jobs on the same simulated sequence (every estimator, perturbation and
seed), and each job would otherwise render all of its frames again (about a third of an
``ekf-weiss`` job's time). :meth:`~.frames.RenderedFrames.prepare_cache` renders every frame
of a stream once and :func:`write` stores them in ``<cache root>/frames/<key>.npy`` (an
``(M, H, W) uint8`` array, written to a temporary name and renamed into place, like the
sequence cache); :func:`open_frames` memory-maps it read-only.
The key covers the sequence's own cache key (preset, seed, duration, resolution, distortion,
pixel noise) and the source of every module that shapes the pixels, so a changed renderer
never reads stale frames. The files are a pure cache: deleting ``frames/`` is always safe.
"""

from __future__ import annotations

import functools
import hashlib
import logging
from pathlib import Path

import numpy as np

from vio_bench.datasets.synthetic.cache import atomic_write, cache_root, code_fingerprint

log = logging.getLogger(__name__)

# modules whose code determines the pixels (besides the sequence cache's generator modules)
_RENDER_MODULES = ("camera_model", "frames", "render", "textures", "visibility")


@functools.lru_cache(maxsize=1)
def render_fingerprint() -> str:
    """Hash of the rendering modules' source and of the sequence generator's."""
    h = hashlib.sha256(code_fingerprint().encode())
    here = Path(__file__).resolve().parent
    for name in _RENDER_MODULES:
        h.update(name.encode())
        h.update((here / f"{name}.py").read_bytes())
    return h.hexdigest()[:16]


def path_for(sequence_key: str) -> Path:
    """Where the frames of the sequence with cache key ``sequence_key`` are kept."""
    return cache_root() / "frames" / f"{sequence_key}-{render_fingerprint()}.npy"


def open_frames(path: Path, shape: tuple[int, int, int]) -> np.ndarray | None:
    """The cached ``(M, H, W) uint8`` frames at ``path``, memory-mapped read-only, or ``None``
    when absent or not of ``shape`` (a torn or foreign file is ignored)."""
    if not path.is_file():
        return None
    try:
        frames = np.load(path, mmap_mode="r", allow_pickle=False)
    except (OSError, ValueError) as exc:
        log.warning("ignoring unreadable frame cache %s: %s", path, exc)
        return None
    if frames.dtype != np.uint8 or frames.shape != tuple(shape):
        log.warning("ignoring frame cache %s: %s %s, expected uint8 %s",
                    path, frames.dtype, frames.shape, tuple(shape))
        return None
    return frames


def write(path: Path, frames: np.ndarray) -> Path | None:
    """Store ``(M, H, W) uint8`` frames at ``path`` atomically; ``None`` if not writable."""
    data = np.ascontiguousarray(frames, dtype=np.uint8)
    return atomic_write(path, lambda f: np.save(f, data, allow_pickle=False), "frame cache")
