"""ASL camera folders: the frame list (``cam0/data.csv``) and lazily loaded grey images."""

from __future__ import annotations

import functools
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vio_bench.core.errors import DataFormatError
from vio_bench.core.types import CameraStream
from vio_bench.datasets.asl_sensors import RectifySpec
from vio_bench.datasets.textio import Column, read_table, require_dir, require_file

log = logging.getLogger(__name__)

CAMERA_COLUMNS = (Column("timestamp", "int"), Column("filename", "text"))
CAMERA_HEADER = "#timestamp [ns],filename"


@functools.lru_cache(maxsize=8)
def _rectify_maps(spec: RectifySpec) -> tuple[np.ndarray, np.ndarray]:
    import cv2

    K, R, P = (np.array(m, dtype=np.float64).reshape(3, 3) for m in (spec.K, spec.R, spec.P))
    D = np.array(spec.D, dtype=np.float64)
    if spec.model == "equidistant":
        return cv2.fisheye.initUndistortRectifyMap(K, D, R, P, spec.size_out, cv2.CV_16SC2)
    return cv2.initUndistortRectifyMap(K, D, R, P, spec.size_out, cv2.CV_16SC2)


def read_camera_csv(path: Path) -> tuple[np.ndarray, list[str]]:
    """Frame stamps ``(M,)`` int64 ns and file names from an ASL ``cam0/data.csv``."""
    t = read_table(path, CAMERA_COLUMNS, increasing="timestamp")
    return t["timestamp"], [str(f) for f in t["filename"]]


@dataclass(frozen=True)
class ImageLoader:
    """Loads frame ``k`` from an image file as ``(H, W) uint8`` grey (picklable).

    Attributes:
        paths: one file per frame.
        width, height: expected size of the delivered images.
        rectify: undistortion applied after reading (raw images must be ``rectify.size_in``).
    """

    paths: tuple[str, ...]
    width: int
    height: int
    rectify: RectifySpec | None = None

    def __call__(self, k: int) -> np.ndarray:
        import cv2  # heavy import confined to image loading

        path = self.paths[k]
        img = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
        if img is None:
            if not Path(path).is_file():
                raise DataFormatError(path, "image file is gone (it was there when the "
                                      "sequence was loaded)")
            raise DataFormatError(path, "cannot decode image (not an image file, or a "
                                  "truncated or corrupt one)")
        w, h = self.rectify.size_in if self.rectify else (self.width, self.height)
        if img.shape != (h, w):
            raise DataFormatError(
                path, f"image is {img.shape[1]}x{img.shape[0]}, expected {w}x{h} from the "
                "camera calibration")
        if self.rectify is not None:
            m1, m2 = _rectify_maps(self.rectify)
            img = cv2.remap(img, m1, m2, cv2.INTER_LINEAR)
        return img


def read_camera_stream(
    cam_dir: Path, width: int, height: int, rectify: RectifySpec | None = None
) -> tuple[CameraStream, list[str]]:
    """Frames of an ASL camera folder; frames listed without a file are skipped and returned.

    Returns:
        ``(stream, missing)``: the stream of existing frames and the listed names not found.
    """
    t_ns, names = read_camera_csv(require_file(cam_dir / "data.csv", "camera frame list"))
    data = require_dir(cam_dir / "data", "camera image folder")
    keep, paths, missing = [], [], []
    for k, name in enumerate(names):
        p = data / name
        if p.is_file():
            keep.append(k)
            paths.append(str(p))
        else:
            missing.append(name)
    if missing:
        log.warning("%s: %d of %d listed frames have no image file (first: %s); skipped",
                    cam_dir / "data.csv", len(missing), len(names), missing[0])
    if not keep:
        raise DataFormatError(data, f"none of the {len(names)} listed images exist")
    loader = ImageLoader(tuple(paths), width, height, rectify)
    stream = CameraStream(t_ns[np.asarray(keep)], loader, width, height)
    return stream, missing
