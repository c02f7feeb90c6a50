"""``external``: trajectories computed outside vio-bench, imported as an estimator's results.

The workflow: ``vio-bench data export SOURCE --perturb SPEC --seed N`` writes exactly the data
a sweep job with that spec and seed sees (see :mod:`vio_bench.datasets.export`); an external
system (OpenVINS, VINS-Fusion, ORB-SLAM3, ...) runs on it; its trajectory is put under
``params["dir"]`` where this plugin finds it for the job; the sweep then evaluates and tables
it like any other estimator (``--estimators external --param external.dir=DIR``).

Where a job's file is looked for, in order (``SEQ`` is the sequence id, e.g.
``synthetic/euroc-like/test-0``, or its last component ``test-0``; ``PERT`` the canonical
perturbation, ``none`` when unperturbed; every part made path-safe by
:func:`~vio_bench.datasets.export_meta.path_safe`, so ``/`` and ``:`` become ``_``; ``EXT`` each
of ``tum``, ``txt``, ``csv``)::

    DIR/SEQ/PERT/seed-N.EXT      one result per job (what the export sidecar names)
    DIR/SEQ.EXT                  only for unperturbed jobs: one result per sequence

A perturbed job never falls back to a per-sequence file: that file holds a run on other data.

Formats, recognised from the content (or forced with ``params["format"]``):

- TUM: ``t x y z qx qy qz qw`` separated by spaces; stamps in seconds, or integer
  nanoseconds when they are too large to be seconds (ORB-SLAM3 writes those);
- EuRoC csv: ``t_ns, p xyz, q wxyz[, ...]`` separated by commas (ground-truth layout; VINS-
  Fusion's output); position-only files are rejected;
- KITTI poses: 12 numbers per line (a row-major 3x4 ``T``), one per camera frame of the
  sequence, stamped with the frame times; by their definition they are camera poses
  relative to the first camera.

Frames and clocks: ``frame`` says whose poses the file holds (``imu``, ``camera``, or
``auto``: camera for KITTI, IMU otherwise); camera poses become IMU poses with the NOMINAL
calibration (``T_W_I = T_W_C @ T_C_I``), as the external system was told it. ``clock`` says
which clock TUM/EuRoC stamps are in (``imu``, or ``camera``: the camera stamps as exported,
converted with ``t_imu = t_cam - calib.t_offset_ns``). ``anchor`` moves the whole trajectory
rigidly so its first pose is the ground-truth pose at that time (``first-pose``), as our own
estimators start; ``none`` keeps the file's world frame (it must then be gravity-aligned, z
up, for the default ``posyaw`` alignment); ``auto`` anchors KITTI files (whose world is the
first camera) and keeps the others.

Not causal: the poses were computed elsewhere, possibly by batch optimisation, loop closure
or a smoother that used data after each pose's time; ``causal = False`` says so, and the
causality contract cannot be checked for this plugin.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from vio_bench.core import se3
from vio_bench.core.errors import ConfigError, DataFormatError, EstimatorFailure
from vio_bench.core.trajectory import Trajectory
from vio_bench.core.types import Estimate, Sequence
from vio_bench.datasets.export_meta import NO_PERTURBATION, path_safe, perturbation_of
from vio_bench.estimator.params import merge_params

log = logging.getLogger(__name__)

EXTENSIONS = ("tum", "txt", "csv")
FORMATS = ("auto", "tum", "euroc", "kitti")
FRAMES = ("auto", "imu", "camera")
CLOCKS = ("imu", "camera")
ANCHORS = ("auto", "first-pose", "none")
# a TUM stamp at least this large cannot be seconds (year 5138): it is integer nanoseconds
NS_STAMP_MIN = 10**11


def candidate_paths(
    root: Path, seq_id: str, perturbation: str, seed: int, key: str = ""
) -> list[Path]:
    """The files looked for, in order, for one job (see the module docstring).

    Args:
        root: ``params["dir"]``.
        seq_id: the sequence id.
        perturbation: canonical spec, ``"none"`` when unperturbed.
        seed: the job's seed.
        key: a name to use instead of the sequence id (``params["sequence_key"]``).
    """
    names = [key] if key else list(dict.fromkeys([seq_id, seq_id.rstrip("/").split("/")[-1]]))
    seqs = [path_safe(n) for n in names]
    pert = path_safe(perturbation)
    out = [root / s / pert / f"seed-{int(seed)}.{ext}" for s in seqs for ext in EXTENSIONS]
    if perturbation == NO_PERTURBATION:
        out += [root / f"{s}.{ext}" for s in seqs for ext in EXTENSIONS]
    return out


def detect_format(path: Path, text: str) -> str:
    """``"tum"``, ``"tum-ns"``, ``"euroc"`` or ``"kitti"`` from the first data line."""
    for raw in text.splitlines():
        s = raw.strip()
        if not s or s.startswith("#"):
            continue
        if "," in s:
            return "euroc"
        fields = s.split()
        if len(fields) == 8:
            first = fields[0]
            if first.isdigit() and int(first) >= NS_STAMP_MIN:
                return "tum-ns"
            return "tum"
        if len(fields) == 12:
            return "kitti"
        raise DataFormatError(path, f"{len(fields)} fields separated by spaces: expected 8 "
                              "(TUM: t x y z qx qy qz qw) or 12 (KITTI: row-major 3x4 pose), "
                              "or a comma-separated EuRoC csv")
    raise DataFormatError(path, "no data lines")


def read_result(path: Path, fmt: str, seq: Sequence) -> tuple[Trajectory, str]:
    """Read an external result file.

    Args:
        path: the file.
        fmt: one of :data:`FORMATS`; ``"auto"`` detects it (:func:`detect_format`).
        seq: the job's sequence (KITTI poses take its frame stamps, IMU clock).

    Returns:
        ``(trajectory, format)``: the poses as stored (file frame, file clock; KITTI: frame
        times in the IMU clock) and the format read.
    """
    from vio_bench.datasets import tum
    from vio_bench.datasets.textio import Column, read_table, read_text

    text = read_text(path)
    found = detect_format(path, text)
    if fmt != "auto" and found.partition("-")[0] != fmt:
        raise DataFormatError(path, f"format '{fmt}' was asked for, the content looks like "
                              f"'{found.partition('-')[0]}'")
    if found == "tum":
        return tum.read_tum(path, text=text), "tum"
    if found == "tum-ns":
        cols = (Column("timestamp", "int"),) + tum.COLUMNS[1:]
        t = read_table(path, cols, delimiter=None, increasing="timestamp", text=text)
        q = t.stack(["qx", "qy", "qz", "qw"])
        tum.check_quaternions(path, q, t.line_no, "qx..qw")
        return Trajectory(t["timestamp"], t.stack(["tx", "ty", "tz"]), q), "tum"
    if found == "euroc":
        from vio_bench.datasets.asl_groundtruth import read_groundtruth_table

        gt, position_only = read_groundtruth_table(path)
        if position_only:
            raise DataFormatError(path, "positions only (4 columns); an estimate needs "
                                  "orientations: t_ns, p xyz, q wxyz")
        return gt.trajectory, "euroc"
    from vio_bench.datasets.kitti_files import read_kitti_poses

    poses = read_kitti_poses(path)
    frames = seq.camera_t_imu_ns()
    if len(poses) != frames.size:
        raise DataFormatError(path, f"{len(poses)} KITTI poses, expected one per camera frame "
                              f"({frames.size}); KITTI files carry no stamps")
    return Trajectory(frames, poses.p, poses.q_xyzw), "kitti"


class External:
    """Reads the job's trajectory from ``params["dir"]`` (module docstring); not causal."""

    name = "external"
    version = "1.0.0"
    causal = False
    #: Needs ``dir``: a run that names no estimators leaves it out.
    run_by_default = False

    def default_params(self) -> dict[str, Any]:
        """Parameters and their defaults (:meth:`describe_params` says what each means; the
        module docstring how files are found and read)."""
        return {"dir": "", "format": "auto", "frame": "auto", "clock": "imu",
                "anchor": "auto", "sequence_key": "", "seed": 0}

    def describe_params(self) -> dict[str, str]:
        """``key -> meaning`` for every key of :meth:`default_params`."""
        return {
            "dir": "folder of external results; must be set",
            "format": "file format: auto (from the content), tum, euroc or kitti",
            "frame": "whose poses the file holds: imu, camera, or auto (camera for KITTI "
                     "files, IMU otherwise)",
            "clock": "clock of TUM and EuRoC stamps: imu or camera",
            "anchor": "first-pose (move the trajectory onto the ground truth's first pose), "
                      "none, or auto (first-pose for KITTI files)",
            "sequence_key": "folder or file name to look for instead of the sequence id",
            "seed": "the job's seed, set by the runner; picks the seed-N file",
        }

    def check_params(self, params: Mapping[str, Any]) -> dict[str, Any]:
        """The defaults merged with ``params``, checked. The ``dir`` folder is not looked at:
        the jobs may run where the path means something else (a remote cluster).

        Raises:
            ConfigError: an unknown key or an invalid value.
        """
        p = merge_params(self.default_params(), params, self.name)
        for key, allowed in (("format", FORMATS), ("frame", FRAMES), ("clock", CLOCKS),
                             ("anchor", ANCHORS)):
            if p[key] not in allowed:
                raise ConfigError(f"{self.name}: parameter '{key}' = {p[key]!r}; expected one "
                                  f"of {', '.join(allowed)}")
        return p

    def fingerprint(self, params: Mapping[str, Any]) -> str:
        """``version`` plus a hash of the result folder's listing (every file's relative
        path, size and modification time): a results store reruns the imported jobs when the
        external results were replaced. Without ``dir``, the version alone.

        Raises:
            ConfigError: ``dir`` is not a folder.
        """
        import hashlib

        folder = str(params.get("dir") or "")
        if not folder:
            return str(self.version)
        root = Path(folder)
        if not root.is_dir():
            raise ConfigError(f"external: 'dir' {folder} is not a folder")
        h = hashlib.sha256()
        for path in sorted(p for p in root.rglob("*") if p.is_file()):
            st = path.stat()
            h.update(f"{path.relative_to(root)}\0{st.st_size}\0{st.st_mtime_ns}\n".encode())
        return f"{self.version}+files.{h.hexdigest()[:16]}"

    def run(self, seq: Sequence, params: Mapping[str, Any]) -> Estimate:
        """Import the external trajectory of this job.

        Args:
            seq: the (perturbed) sequence of the job; ``seq.meta["perturbation"]`` names the
                perturbation (absent: none).
            params: overrides of :meth:`default_params`.

        Returns:
            ``T_W_I`` at the file's stamps (IMU clock) that fall inside the sequence's time
            span; extras: ``source_file``, ``format``, ``frame``, ``clock``, ``anchor``,
            ``perturbation``, ``seed``, ``n_poses``, ``n_outside_sequence`` and
            ``initial_state``.

        Raises:
            EstimatorFailure: no ``dir``, no file for this job (the message lists the paths
                looked for), a malformed file, stamps that miss the sequence.
            ConfigError: invalid parameter values.
        """
        p = self.check_params(params)
        pert = perturbation_of(seq)
        seed = int(p["seed"])
        what = f"{seq.id} (perturbation {pert}, seed {seed})"
        if not p["dir"]:
            raise EstimatorFailure(f"no external result for {what}: parameter 'dir' is not set "
                                   f"(--param external.dir=FOLDER)")
        root = Path(str(p["dir"])).expanduser()
        looked = candidate_paths(root, seq.id, pert, seed, str(p["sequence_key"]))
        path = next((c for c in looked if c.is_file()), None)
        if path is None:
            raise EstimatorFailure(f"no external result for {what}; looked for: "
                                   + ", ".join(str(c) for c in looked))
        try:
            traj, fmt = read_result(path, str(p["format"]), seq)
        except DataFormatError as exc:
            raise EstimatorFailure(f"external result unreadable: {exc}") from exc
        frame = p["frame"] if p["frame"] != "auto" else ("camera" if fmt == "kitti" else "imu")
        anchor = p["anchor"] if p["anchor"] != "auto" else (
            "first-pose" if fmt == "kitti" else "none")
        if fmt != "kitti" and p["clock"] == "camera":
            traj = traj.shift_time(-int(seq.calib.t_offset_ns))
        if frame == "camera":
            traj = traj.transform_right(seq.calib.T_C_I)
        traj, n_outside = _inside_sequence(traj, seq, path)
        initial: dict[str, Any] = {"source": f"external result ({path.name})",
                                   "t_ns": int(traj.t_ns[0])}
        if anchor == "first-pose":
            traj, initial = _anchor_first_pose(traj, seq, path)
        log.info("%s: %d poses from %s (%s, %s frame, anchor %s)", what, len(traj), path, fmt,
                 frame, anchor)
        extras = {
            "source_file": str(path), "format": fmt, "frame": frame, "clock": p["clock"],
            "anchor": anchor, "perturbation": pert, "seed": seed, "n_poses": len(traj),
            "n_outside_sequence": n_outside, "initial_state": initial,
        }
        return Estimate(traj, extras=extras)


def _inside_sequence(traj: Trajectory, seq: Sequence, path: Path) -> tuple[Trajectory, int]:
    """The poses within the sequence's span (IMU clock) and how many were outside it."""
    t_frames = seq.camera_t_imu_ns()
    lo = int(min(seq.imu.t_ns[0], t_frames[0]))
    hi = int(max(seq.imu.t_ns[-1], t_frames[-1]))
    inside = (traj.t_ns >= lo) & (traj.t_ns <= hi)
    if not inside.any():
        raise EstimatorFailure(
            f"external result {path}: its {len(traj)} stamps "
            f"[{traj.t_ns[0] / 1e9:.6f}, {traj.t_ns[-1] / 1e9:.6f}] s miss the sequence "
            f"[{lo / 1e9:.6f}, {hi / 1e9:.6f}] s (IMU clock); wrong clock or units?")
    n_out = int((~inside).sum())
    if n_out:
        log.warning("%s: %d of %d poses lie outside the sequence's time span; dropped", path,
                    n_out, len(traj))
    return traj.select(inside), n_out


def _anchor_first_pose(
    traj: Trajectory, seq: Sequence, path: Path
) -> tuple[Trajectory, dict[str, Any]]:
    """Move ``traj`` rigidly so that its first pose inside the ground truth's span equals the
    ground truth at that stamp."""
    if seq.groundtruth is None:
        raise EstimatorFailure(f"external result {path}: anchor 'first-pose' needs ground truth; "
                               f"sequence {seq.id} has none (use anchor=none)")
    covered = seq.groundtruth.trajectory.covers(traj.t_ns)
    if not covered.any():
        raise EstimatorFailure(f"external result {path}: no pose inside the ground truth's "
                               "span to anchor at")
    k = int(covered.argmax())
    state = seq.initial_state(int(traj.t_ns[k]))
    T_W_E = state.T_W_I @ se3.inverse(traj.as_matrices()[k])
    rec = {"source": "groundtruth (external trajectory anchored at its first pose)",
           "t_ns": int(state.t_ns), "pose_index": k, "p_W": state.T_W_I[:3, 3].tolist()}
    return traj.transform_left(T_W_E), rec
