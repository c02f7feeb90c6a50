"""Dataset linter: quirks and errors of an ASL (EuRoC/TUM-VI layout) sequence folder.

:func:`check_sequence_folder` never raises for bad data; every problem becomes a
:class:`Finding`. Severities: ``error`` (a reader will fail or the data is unusable),
``warning`` (likely to distort results), ``info`` (worth knowing, e.g. partial coverage of
an excerpt).
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vio_bench.core.errors import DataFormatError
from vio_bench.core.trajectory import Trajectory
from vio_bench.datasets import euroc
from vio_bench.datasets.info import find_gaps
from vio_bench.datasets.textio import load_yaml, read_table, yaml_matrix

log = logging.getLogger(__name__)

G = 9.81
SEVERITIES = ("error", "warning", "info")


@dataclass(frozen=True)
class Finding:
    """One result of the linter.

    Attributes:
        severity: ``"error"``, ``"warning"`` or ``"info"``.
        code: stable identifier, e.g. ``"imu-gap"``.
        message: what was found, with numbers.
        hint: what to do about it (may be empty).
    """

    severity: str
    code: str
    message: str
    hint: str = ""


@dataclass
class _Ctx:
    """Facts gathered while checking, shared between checks."""

    root: Path
    findings: list[Finding]
    imu_t: np.ndarray | None = None
    gyro: np.ndarray | None = None
    accel: np.ndarray | None = None
    imu_rate: float | None = None
    cam_t: np.ndarray | None = None
    imu_nominal_hz: float | None = None
    cam_nominal_hz: float | None = None
    raw_resolution: tuple[int, int] | None = None

    def add(self, severity: str, code: str, message: str, hint: str = "") -> None:
        self.findings.append(Finding(severity, code, message, hint))


def check_sequence_folder(
    path: str | Path, *, camera: str = "cam0", imu: str = "imu0", gap_factor: float = 3.0
) -> list[Finding]:
    """Lint one ASL sequence folder.

    Checks: IMU rate against its ``sensor.yaml`` and gaps; strictly increasing stamps in
    every csv; frames listed without files (and files not listed); camera/IMU overlap;
    coverage of the frames by every ground-truth file found (the ``mav0`` ground-truth
    sensors and ``groundtruth/*``); implausible units (accel norm far from g overall and at
    rest, gyro in deg/s judged against the ground-truth angular rate); a time offset
    between gyro and ground-truth angular rate; calibration sanity (rotations orthonormal,
    principal point inside the image, positive focal lengths and noise).

    Args:
        path: the sequence folder (containing ``mav0/``).
        camera, imu: sensor folder names.
        gap_factor: an IMU interval longer than this many median periods is a gap.

    Returns:
        Findings, errors first.
    """
    ctx = _Ctx(Path(path), [])
    try:
        mav = euroc.mav_dir(ctx.root)
    except DataFormatError as exc:
        ctx.add("error", "layout", str(exc), "point at the folder that contains mav0/")
        return ctx.findings
    _check_calibration(ctx, mav, camera, imu)
    _check_imu(ctx, mav / imu, gap_factor)
    _check_camera(ctx, mav / camera)
    _check_overlap(ctx)
    _check_groundtruth(ctx, mav)
    order = {s: i for i, s in enumerate(SEVERITIES)}
    return sorted(ctx.findings, key=lambda f: order[f.severity])


def format_findings(findings: list[Finding]) -> str:
    """One line per finding (``severity code: message (hint)``), or a clean bill."""
    if not findings:
        return "no findings"
    return "\n".join(f"{f.severity:7s} {f.code}: {f.message}" + (f" ({f.hint})" if f.hint else "")
                     for f in findings)


# ---------------------------------------------------------------------------------------------


def _guard(ctx: _Ctx, code: str, fn: Callable[[], Any]) -> Any:
    """Run a reader; a DataFormatError becomes an error finding and ``None``."""
    try:
        return fn()
    except DataFormatError as exc:
        ctx.add("error", code, str(exc))
        return None


def _stamps(ctx: _Ctx, path: Path, table: Any, what: str) -> np.ndarray:
    t = table["timestamp"]
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        i = int(bad[0]) + 1
        ctx.add("error", f"{what}-stamps", f"{path}: {bad.size} non-increasing stamps, first at "
                f"line {int(table.line_no[i])} ({int(t[i])} after {int(t[i - 1])})",
                "readers require strictly increasing stamps; remove or fix those rows")
    return t


def _check_imu(ctx: _Ctx, imu_dir: Path, gap_factor: float) -> None:
    path = imu_dir / "data.csv"
    if not path.is_file():
        ctx.add("error", "imu-missing", f"{path}: IMU samples not found")
        return
    table = _guard(ctx, "imu-format", lambda: read_table(path, euroc.IMU_COLUMNS))
    if table is None:
        return
    t = _stamps(ctx, path, table, "imu")
    gyro = table.stack(["w_RS_S_x", "w_RS_S_y", "w_RS_S_z"])
    accel = table.stack(["a_RS_S_x", "a_RS_S_y", "a_RS_S_z"])
    ctx.imu_t, ctx.gyro, ctx.accel = t, gyro, accel
    if len(t) < 3:
        return
    rate = 1e9 / float(np.median(np.diff(t)))
    ctx.imu_rate = rate
    nominal = ctx.imu_nominal_hz
    if nominal:
        if abs(rate - nominal) > 0.05 * nominal:
            ctx.add("warning", "imu-rate", f"{path}: measured rate {rate:.1f} Hz, sensor.yaml "
                    f"says {nominal:g} Hz", "fix rate_hz or check the stamps' unit")
    gaps = find_gaps(t[np.r_[True, np.diff(t) > 0]], gap_factor)
    if gaps:
        big = max(gaps, key=lambda g: g.duration_ns)
        ctx.add("warning", "imu-gap", f"{path}: {len(gaps)} gap(s) longer than {gap_factor:g} "
                f"periods; longest {big.duration_ns / 1e9:.3f} s after t={big.t_ns / 1e9:.3f} s",
                "estimators integrate across gaps; consider cutting the sequence there")
    _check_units(ctx, path, gyro, accel, t)


def _check_units(ctx: _Ctx, path: Path, gyro: np.ndarray, accel: np.ndarray,
                 t: np.ndarray) -> None:
    a = np.linalg.norm(accel, axis=1)
    med = float(np.median(a))
    if 0.8 < med < 1.2:
        ctx.add("error", "accel-units", f"{path}: median |accel| = {med:.3f}, looks like units "
                "of g", "multiply accelerations by 9.81 to get m/s^2")
    elif not 0.85 * G < med < 1.15 * G:
        ctx.add("warning", "accel-norm", f"{path}: median |accel| = {med:.2f} m/s^2, far from "
                f"g = {G}", "check units and scale of the accelerometer")
    rest = _rest_windows(gyro, accel, t)
    if rest.size:
        m = float(np.mean(a[rest]))
        if abs(m - G) > 0.3:
            ctx.add("warning", "accel-rest", f"{path}: |accel| = {m:.2f} m/s^2 while at rest "
                    f"({rest.size} samples), expected about {G}", "accelerometer scale error?")
    w99 = float(np.percentile(np.linalg.norm(gyro, axis=1), 99))
    if w99 > 20.0:
        ctx.add("warning", "gyro-units", f"{path}: 99th percentile |gyro| = {w99:.1f}, "
                "implausible in rad/s", "gyro may be in deg/s; multiply by pi/180")


def _rest_windows(gyro: np.ndarray, accel: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Indices of samples in 0.5 s windows with gyro std < 0.01 rad/s and accel std < 0.05."""
    if len(t) < 10:
        return np.zeros(0, dtype=np.int64)
    n = max(5, int(0.5e9 / float(np.median(np.diff(t)))))
    idx = []
    for i in range(0, len(t) - n + 1, n):
        if gyro[i:i + n].std(axis=0).max() < 0.01 and accel[i:i + n].std(axis=0).max() < 0.05:
            idx.extend(range(i, i + n))
    return np.asarray(idx, dtype=np.int64)


def _check_camera(ctx: _Ctx, cam_dir: Path) -> None:
    path = cam_dir / "data.csv"
    if not path.is_file():
        ctx.add("error", "camera-missing", f"{path}: camera frame list not found")
        return
    table = _guard(ctx, "camera-format", lambda: read_table(path, euroc.CAMERA_COLUMNS))
    if table is None:
        return
    ctx.cam_t = _stamps(ctx, path, table, "camera")
    data = cam_dir / "data"
    if not data.is_dir():
        ctx.add("error", "image-dir", f"{data}: camera image folder not found")
        return
    listed = [str(n) for n in table["filename"]]
    files = {p.name for p in data.iterdir() if p.is_file()}
    missing = [n for n in listed if n not in files]
    if missing:
        ctx.add("warning", "frames-missing", f"{path}: {len(missing)} of {len(listed)} listed "
                f"frames have no file (first: {missing[0]})", "readers skip them")
    extra = files - set(listed)
    if extra:
        ctx.add("info", "frames-unlisted", f"{data}: {len(extra)} files not listed in "
                "data.csv", "they are ignored")
    present = [n for n in listed if n in files]
    want = ctx.raw_resolution
    if present and want:
        import cv2

        img = cv2.imread(str(data / present[0]), cv2.IMREAD_UNCHANGED)
        if img is None:
            ctx.add("error", "image-read", f"{data / present[0]}: not a readable image")
        elif (img.shape[1], img.shape[0]) != want:
            ctx.add("error", "image-size", f"{data / present[0]}: {img.shape[1]}x"
                    f"{img.shape[0]}, sensor.yaml says {want[0]}x{want[1]}")
    nominal = ctx.cam_nominal_hz
    if nominal and len(ctx.cam_t) > 2:
        rate = 1e9 / float(np.median(np.diff(ctx.cam_t)))
        if abs(rate - nominal) > 0.05 * nominal:
            ctx.add("warning", "camera-rate", f"{path}: measured rate {rate:.2f} Hz, "
                    f"sensor.yaml says {nominal:g} Hz")


def _check_overlap(ctx: _Ctx) -> None:
    ti, tc = ctx.imu_t, ctx.cam_t
    if ti is None or tc is None or not len(ti) or not len(tc):
        return
    before = int(np.sum(tc < ti[0]))
    after = int(np.sum(tc > ti[-1]))
    if before or after:
        ctx.add("warning", "camera-imu-overlap", f"{before} frames before the first and "
                f"{after} after the last IMU sample", "estimators cannot use those frames")
    span_i = (ti[-1] - ti[0]) / 1e9
    span_c = (tc[-1] - tc[0]) / 1e9
    if span_i > 0 and span_c < 0.5 * span_i:
        ctx.add("info", "camera-span", f"the camera covers {span_c:.1f} s of the "
                f"{span_i:.1f} s IMU recording ({100 * span_c / span_i:.0f} %)",
                "IMU samples beyond the last frame are unused by VIO")


def _check_calibration(ctx: _Ctx, mav: Path, camera: str, imu: str) -> None:
    for sensor in (imu, camera):
        path = mav / sensor / "sensor.yaml"
        if not path.is_file():
            ctx.add("error", "calib-missing", f"{path}: sensor.yaml not found",
                    "TUM-VI exports keep calibration in dso/; other layouts need sensor.yaml")
            continue
        doc = _guard(ctx, "calib-format", lambda p=path: load_yaml(p))
        if doc is None:
            continue
        T = _guard(ctx, "calib-format", lambda p=path, d=doc: yaml_matrix(d, "T_BS", p, (4, 4)))
        if T is not None:
            _check_rotation(ctx, path, T)
        reader = euroc.read_imu_yaml if sensor == imu else euroc.read_camera_yaml
        info = _guard(ctx, "calib-format", lambda p=path, r=reader: r(p))
        if info is None:
            continue
        if sensor == imu:
            ctx.imu_nominal_hz = info.rate_hz
            bad = [k for k, v in dataclasses.asdict(info.noise).items() if not v > 0]
            if bad:
                ctx.add("warning", "imu-noise", f"{path}: non-positive {', '.join(bad)}")
        else:
            _check_intrinsics(ctx, path, info.camera)
            ctx.cam_nominal_hz = info.rate_hz
            cam = info.camera
            ctx.raw_resolution = info.rectify.size_in if info.rectify else (cam.width,
                                                                            cam.height)


def _check_rotation(ctx: _Ctx, path: Path, T: np.ndarray) -> None:
    R = T[:3, :3]
    err = float(np.abs(R.T @ R - np.eye(3)).max())
    det = float(np.linalg.det(R))
    if det < 0 or err > 1e-4:
        ctx.add("error", "calib-rotation", f"{path}: T_BS rotation is not a rotation "
                f"(|R^T R - I| = {err:.2g}, det = {det:.6f})", "re-export the calibration")
    elif err > 1e-6:
        ctx.add("warning", "calib-rotation", f"{path}: T_BS rotation off orthonormal by "
                f"{err:.2g}", "readers re-orthonormalise it; more digits would be better")
    if not np.allclose(T[3], [0, 0, 0, 1]):
        ctx.add("error", "calib-matrix", f"{path}: T_BS last row is {T[3].tolist()}")


def _check_intrinsics(ctx: _Ctx, path: Path, cam: Any) -> None:
    if cam.fx <= 0 or cam.fy <= 0 or not 0.8 < cam.fx / cam.fy < 1.25:
        ctx.add("warning", "intrinsics", f"{path}: focal lengths fx={cam.fx:g}, fy={cam.fy:g} "
                "implausible")
    if not (0 <= cam.cx < cam.width and 0 <= cam.cy < cam.height):
        ctx.add("warning", "intrinsics", f"{path}: principal point ({cam.cx:g}, {cam.cy:g}) "
                f"outside the {cam.width}x{cam.height} image")


def _check_groundtruth(ctx: _Ctx, mav: Path) -> None:
    seq_dir = mav.parent
    candidates: list[Path] = []
    for sensor in euroc.GT_SENSORS:
        d = mav / sensor
        if (d / "data.csv").is_file():
            candidates.append(d / "data.csv")
        elif d.is_dir():
            ctx.add("info", "groundtruth-folder-empty", f"{d}: ground-truth folder without "
                    "data.csv", "the readers fall back to the next ground-truth source")
    for pattern in euroc.GT_FALLBACK_GLOBS:
        candidates += sorted(seq_dir.glob(pattern))
    if not candidates:
        ctx.add("warning", "groundtruth-missing", f"no ground truth found in {seq_dir}",
                "metrics need one; give a file with ?gt=FILE")
        return
    default, _ = euroc.find_groundtruth(seq_dir)
    for path in candidates:
        res = _guard(ctx, "groundtruth-format", lambda p=path: euroc.read_groundtruth_table(p))
        if res is None:
            continue
        gt, position_only = res
        if position_only:
            ctx.add("info", "groundtruth-position-only", f"{path}: positions only")
        _check_coverage(ctx, path, gt.trajectory, seq_dir, default)
        if not position_only:
            _check_gyro_vs_groundtruth(ctx, path, gt.trajectory)


def _check_coverage(ctx: _Ctx, path: Path, traj: Trajectory, seq_dir: Path,
                    default: Path | None) -> None:
    tc = ctx.cam_t
    if tc is None or not len(tc):
        return
    covered = traj.covers(tc)
    if default is not None and path != default:  # say which file a run would use
        rel = path.relative_to(seq_dir) if path.is_relative_to(seq_dir) else path
        which = (f" (not the default ground truth, {default.name}: read only with "
                 f"?gt={rel})")
    else:
        which = " (the default ground truth)"
    n_before = int(np.sum(tc < traj.t_ns[0]))
    n_after = int(np.sum(tc > traj.t_ns[-1]))
    if n_before:
        ctx.add("warning", "groundtruth-start", f"{path.name}{which}: starts "
                f"{(traj.t_ns[0] - tc[0]) / 1e9:.3f} s after the first frame; the first "
                f"{n_before} of {len(tc)} frames have no ground truth",
                "estimators start at the first covered frame, or choose another file")
    if n_after:
        ctx.add("warning", "groundtruth-end", f"{path.name}{which}: ends "
                f"{(tc[-1] - traj.t_ns[-1]) / 1e9:.3f} s before the last frame; the last "
                f"{n_after} of {len(tc)} frames have no ground truth")
    if not covered.any():
        ctx.add("error", "groundtruth-overlap", f"{path.name}{which}: does not overlap the "
                "frames")


def _check_gyro_vs_groundtruth(ctx: _Ctx, path: Path, traj: Trajectory) -> None:
    """Compare |gyro| with the ground-truth angular rate: units and time offset."""
    if ctx.imu_t is None or ctx.gyro is None or len(traj) < 10:
        return
    t0 = max(ctx.imu_t[0], traj.t_ns[0])
    t1 = min(ctx.imu_t[-1], traj.t_ns[-1])
    if t1 - t0 < 5e9:
        return
    w_gt = np.linalg.norm(euroc.angular_rate(traj), axis=1)
    step = 5_000_000  # common 200 Hz grid
    grid = np.arange(t0, t1, step)
    g = np.interp(grid, ctx.imu_t, np.linalg.norm(ctx.gyro, axis=1))
    r = np.interp(grid, traj.t_ns, w_gt)
    moving = r > 0.1
    if moving.sum() < 100:
        return
    ratio = float(np.median(g[moving]) / np.median(r[moving]))
    if 40 < ratio < 80:
        ctx.add("error", "gyro-units", f"{path.name}: |gyro| is {ratio:.1f} times the "
                "ground-truth angular rate", "gyro looks like deg/s; multiply by pi/180")
        return
    if not 0.7 < ratio < 1.4:
        ctx.add("warning", "gyro-scale", f"{path.name}: |gyro| is {ratio:.2f} times the "
                "ground-truth angular rate", "check gyro units, or whether the file matches")
    lag, corr = _best_lag(g - g.mean(), r - r.mean(), max_lag=100)
    log.debug("%s: |gyro|/|w_gt| = %.3f, lag %.1f ms, corr %.3f", path, ratio, lag * step / 1e6,
              corr)
    if corr < 0.5:
        ctx.add("warning", "groundtruth-gyro-corr", f"{path.name}: |gyro| and ground-truth "
                f"angular rate correlate at only {corr:.2f}", "wrong file or sequence?")
    elif abs(lag * step) > 10_000_000:
        ctx.add("warning", "time-offset", f"{path.name}: ground truth lags the IMU by about "
                f"{lag * step / 1e6:+.0f} ms (|gyro| vs its angular rate)",
                "shift the ground-truth stamps or estimate the offset")


def _best_lag(a: np.ndarray, b: np.ndarray, max_lag: int) -> tuple[float, float]:
    """Lag (samples, sub-sample by parabola) maximising corr(a[t], b[t + lag]), and the corr."""
    n = len(a)
    lags = np.arange(-max_lag, max_lag + 1)
    c = np.empty(lags.size)
    for i, k in enumerate(lags):
        x, y = (a[: n - k], b[k:]) if k >= 0 else (a[-k:], b[: n + k])
        den = np.sqrt(np.dot(x, x) * np.dot(y, y))
        c[i] = np.dot(x, y) / den if den > 0 else 0.0
    i = int(np.argmax(c))
    frac = 0.0
    if 0 < i < lags.size - 1:
        d = c[i - 1] - 2 * c[i] + c[i + 1]
        frac = 0.5 * (c[i - 1] - c[i + 1]) / d if d != 0 else 0.0
    return float(lags[i] + frac), float(c[i])
