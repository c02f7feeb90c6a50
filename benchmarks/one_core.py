"""What the estimator benchmarks share: one pinned core, and frames rendered before timing.

Import it before numpy: :func:`pin_one_core` must run in a fresh process before numpy, OpenCV
or torch load, so that their thread pools start with one thread.
"""

from __future__ import annotations

import os
from typing import Any

ONE_THREAD = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def pin_one_core() -> None:
    """Single-threaded BLAS and OpenCV, and this process on the first core it may use."""
    os.environ.update(ONE_THREAD)
    try:
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    except (AttributeError, OSError):
        pass
    import cv2

    cv2.setNumThreads(1)


def with_prerendered_frames(seq: Any) -> Any:
    """``seq`` with every frame rendered (or decoded) now, so only the estimator is timed."""
    import numpy as np

    from vio_bench.core.types import CameraStream

    frames = np.stack([seq.camera.frame(k) for k in range(len(seq.camera))])
    return seq.with_(camera=CameraStream(seq.camera.t_ns, frames.__getitem__,
                                         seq.camera.width, seq.camera.height))
