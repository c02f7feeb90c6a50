"""One flat metric row per (estimate, reference): what the results store keeps.

``evaluate`` associates the estimate with the reference (interpolating the reference at the
estimate stamps by default), aligns it and computes every metric below. All keys are always
present; a metric that cannot be computed for this trajectory is NaN (e.g. KITTI errors on a
path shorter than the shortest segment, or an alignment that is degenerate for a straight-line
path, unless it is the chosen one).

| key | unit | meaning |
|---|---|---|
| `ate_posyaw` | m | translation RMSE after posyaw (4-DoF) alignment |
| `ate_se3` | m | translation RMSE after SE(3) Umeyama alignment (= `evo_ape -a`) |
| `ate_sim3` | m | translation RMSE after Sim(3) Umeyama alignment (= `evo_ape -as`) |
| `ate_none` | m | translation RMSE without alignment |
| `are_posyaw_deg` | deg | rotation-angle RMSE after posyaw alignment |
| `ate_rmse` | m | translation RMSE after the chosen `alignment` |
| `ate_mean` | m | mean translation error, chosen alignment |
| `ate_median` | m | median translation error, chosen alignment |
| `ate_std` | m | standard deviation (ddof=0) of the translation error, chosen alignment |
| `ate_max` | m | largest translation error, chosen alignment |
| `are_rmse_deg` | deg | rotation-angle RMSE, chosen alignment |
| `are_mean_deg` | deg | mean rotation-angle error, chosen alignment |
| `are_max_deg` | deg | largest rotation-angle error, chosen alignment |
| `sim3_scale` | 1 | scale `s` of the Sim(3) alignment (1 for a metric estimate) |
| `rpe_trans` | m | rpg-style RPE translation, mean over window lengths of the mean (1) |
| `rpe_trans_pct` | % | the same with each error divided by its window length |
| `rpe_rot` | deg | rpg-style RPE rotation, averaged as `rpe_trans` |
| `kitti_t_pct` | % | KITTI devkit translation error (2) |
| `kitti_r_deg_per_100m` | deg/100 m | KITTI devkit rotation error (2) |
| `kitti_n_segments` | count | number of KITTI segments evaluated |
| `final_position_error` | m | drift at the end, first pose aligned (3) |
| `final_position_error_pct` | % | `final_position_error` as a percentage of `path_length` |
| `path_length` | m | path length of the reference over the matched poses |
| `n_matched` | count | estimate poses matched with the reference |
| `n_dropped` | count | estimate poses without reference (outside its span, or in a gap) |
| `duration_s` | s | time from the first to the last matched estimate pose |
| `nees_pos` | 1 | position NEES, mean over the matched poses (4) |
| `nees_rot` | 1 | orientation NEES, mean over the matched poses (4) |

(1) For each window length (10, 20, 30, 40, 50 % of ``path_length`` by default, or
``rpe_lengths_m``) the mean error over all windows of that length; then the mean over lengths
(lengths without a complete window are left out; NaN when none has one).
(2) 100…800 m segments (``kitti_lengths_m``), a start every 10 matched poses; NaN when no
segment fits in the path.
(3) The distance between the last estimated and the last reference position after the SE(3)
transform that maps the first estimated pose exactly onto the first reference pose (evo's
``--align_origin``).
(4) Only with a pose covariance (``Estimate.pose_covariance`` or ``pose_covariance``), else
NaN; against the reference at the matched stamps without any alignment
(:mod:`vio_bench.metrics.nees`); 3 for a consistent estimator.

RPE and KITTI errors are computed on the estimate aligned with the chosen alignment: rigid
alignments (posyaw, se3) do not change them, sim3 removes the scale error first.

Non-finite input: an estimate or reference with any NaN/inf pose raises
:class:`~vio_bench.metrics.common.MetricError` (a ``ValueError``), which the harness records as
a failed result; there is no flag to skip such poses silently.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence

import numpy as np

from vio_bench.core.trajectory import Trajectory
from vio_bench.core.types import Estimate, GroundTruth
from vio_bench.metrics.alignment import Alignment, align
from vio_bench.metrics.association import DEFAULT_MAX_DIFF_NS, AssociationMethod, associate
from vio_bench.metrics.ate import AteResult, ate
from vio_bench.metrics.common import MetricError, as_trajectory, check_finite
from vio_bench.metrics.kitti import KITTI_LENGTHS_M, KITTI_STEP, kitti_segment_errors
from vio_bench.metrics.nees import NEES_KEYS, nees
from vio_bench.metrics.rpe import RPG_FRACTIONS, rpe_by_distance

log = logging.getLogger(__name__)

METRIC_KEYS: tuple[str, ...] = (
    "ate_posyaw",
    "ate_se3",
    "ate_sim3",
    "ate_none",
    "are_posyaw_deg",
    "ate_rmse",
    "ate_mean",
    "ate_median",
    "ate_std",
    "ate_max",
    "are_rmse_deg",
    "are_mean_deg",
    "are_max_deg",
    "sim3_scale",
    "rpe_trans",
    "rpe_trans_pct",
    "rpe_rot",
    "kitti_t_pct",
    "kitti_r_deg_per_100m",
    "kitti_n_segments",
    "final_position_error",
    "final_position_error_pct",
    "path_length",
    "n_matched",
    "n_dropped",
    "duration_s",
    *NEES_KEYS,
)
"""Every key of :func:`evaluate`'s row, in a stable order."""

_NAN = math.nan


def evaluate(
    estimate: Trajectory | Estimate,
    reference: Trajectory | GroundTruth,
    *,
    alignment: Alignment | str = Alignment.POSYAW,
    n_to_align: int | None = None,
    association: AssociationMethod | str = AssociationMethod.INTERPOLATE,
    max_diff_ns: int = DEFAULT_MAX_DIFF_NS,
    max_gap_ns: int | None = None,
    rpe_lengths_m: Sequence[float] | None = None,
    rpe_fractions: Sequence[float] = RPG_FRACTIONS,
    kitti_lengths_m: Sequence[float] = KITTI_LENGTHS_M,
    kitti_step: int = KITTI_STEP,
    pose_covariance: np.ndarray | None = None,
) -> dict[str, float | int]:
    """Every metric of an estimate against its reference, as one flat row.

    Args:
        estimate: the estimated trajectory ``T_W_I`` (or an ``Estimate``).
        reference: the ground truth ``T_W_I`` (or a ``GroundTruth``), any rate.
        alignment: the alignment behind ``ate_rmse``/``ate_mean``/…, RPE and KITTI.
        n_to_align: fit every alignment on the first ``n`` matched poses (``None``: all).
        association: ``"interpolate"`` (default) or ``"nearest"``.
        max_diff_ns: largest stamp difference for ``"nearest"``, ns.
        max_gap_ns: ``"interpolate"``: drop stamps inside reference gaps longer than this.
        rpe_lengths_m: explicit RPE window lengths, metres (overrides ``rpe_fractions``).
        rpe_fractions: RPE window lengths as fractions of ``path_length``.
        kitti_lengths_m: KITTI segment lengths, metres.
        kitti_step: a KITTI segment starts every ``kitti_step`` matched poses.
        pose_covariance: ``(N, 6, 6)`` covariance of each estimate pose
            (:mod:`vio_bench.core.covariance`) for ``nees_pos``/``nees_rot``; default: the
            ``Estimate``'s own, if any.

    Returns:
        ``{key: value}`` with exactly the keys of :data:`METRIC_KEYS` (see the module table);
        counts are ``int``, everything else ``float``.

    Raises:
        MetricError: non-finite poses, no overlap, too few matched poses, or a degenerate
            chosen alignment.
    """
    est_traj = as_trajectory(estimate, "estimate")
    if pose_covariance is None and isinstance(estimate, Estimate):
        pose_covariance = estimate.pose_covariance
    if pose_covariance is not None and len(pose_covariance) != len(est_traj):
        raise MetricError(f"pose covariance has {len(pose_covariance)} matrices for "
                          f"{len(est_traj)} estimate poses")
    ref_traj = as_trajectory(reference, "reference")
    check_finite(est_traj, "estimate")
    check_finite(ref_traj, "reference")
    chosen = Alignment.parse(alignment)
    pair = associate(
        est_traj, ref_traj, method=association, max_diff_ns=max_diff_ns, max_gap_ns=max_gap_ns
    )
    est, ref = pair.estimate, pair.reference
    if len(pair) < 2:
        raise MetricError(f"only {len(pair)} estimate pose matched the reference; need >= 2")

    row: dict[str, float | int] = {}
    results: dict[Alignment, AteResult | None] = {}
    for m in Alignment:
        try:
            results[m] = ate(est, ref, alignment=m, n_to_align=n_to_align)
        except MetricError as e:
            if m is chosen:
                raise
            log.warning("ATE with %s alignment not computed: %s", m.value, e)
            results[m] = None
        res = results[m]
        row[f"ate_{m.value}"] = res.trans.rmse if res is not None else _NAN
    posyaw = results[Alignment.POSYAW]
    row["are_posyaw_deg"] = posyaw.rot.rmse if posyaw is not None else _NAN

    main = results[chosen]
    assert main is not None  # a failure of the chosen alignment was re-raised
    ts, rs = main.trans, main.rot
    row.update(
        ate_rmse=ts.rmse, ate_mean=ts.mean, ate_median=ts.median, ate_std=ts.std, ate_max=ts.max,
        are_rmse_deg=rs.rmse, are_mean_deg=rs.mean, are_max_deg=rs.max,
    )
    sim3 = results[Alignment.SIM3]
    row["sim3_scale"] = sim3.alignment.scale if sim3 is not None else _NAN

    aligned = main.alignment.trajectory
    path_length = ref.path_length()
    row.update(_rpe_keys(aligned, ref, path_length, rpe_lengths_m, rpe_fractions))
    kitti = kitti_segment_errors(aligned, ref, lengths_m=kitti_lengths_m, step=kitti_step)
    row["kitti_t_pct"] = kitti.t_pct
    row["kitti_r_deg_per_100m"] = kitti.r_deg_per_100m
    row["kitti_n_segments"] = kitti.n_segments

    origin = align(est, ref, Alignment.SE3, n_to_align=1).trajectory
    fpe = float(np.linalg.norm(origin.p[-1] - ref.p[-1]))
    row["final_position_error"] = fpe
    row["final_position_error_pct"] = 100.0 * fpe / path_length if path_length > 0 else _NAN
    row["path_length"] = path_length
    row["n_matched"] = len(pair)
    row["n_dropped"] = pair.n_dropped
    row["duration_s"] = est.duration_ns / 1e9
    row["nees_pos"] = row["nees_rot"] = _NAN
    if pose_covariance is not None:
        per_pose = nees(est, ref, np.asarray(pose_covariance)[pair.est_index])
        row["nees_pos"], row["nees_rot"] = per_pose.mean_pos, per_pose.mean_rot
    return {k: (row[k] if isinstance(row[k], int) else float(row[k])) for k in METRIC_KEYS}


def _rpe_keys(
    aligned: Trajectory,
    ref: Trajectory,
    path_length: float,
    lengths_m: Sequence[float] | None,
    fractions: Sequence[float],
) -> dict[str, float]:
    if lengths_m is None and not path_length > 0:
        return {"rpe_trans": _NAN, "rpe_trans_pct": _NAN, "rpe_rot": _NAN}
    rpe = rpe_by_distance(aligned, ref, lengths_m, fractions=fractions)
    return {
        "rpe_trans": rpe.trans_mean_m,
        "rpe_trans_pct": rpe.trans_pct_mean,
        "rpe_rot": rpe.rot_mean_deg,
    }
