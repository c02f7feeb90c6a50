"""The flat parameter set of the monocular odometry, shared by every estimator that runs it.

Keys are ``vo_<field>`` for :class:`~vio_bench.baselines.vo_mono.odometry.VoParams` and
``frontend_<field>`` for :class:`~vio_bench.baselines.frontend.FrontendParams`, so an
estimator's ``default_params()`` can include them and ``--param vo_pnp_min_inliers=20`` works.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict
from typing import Any

from vio_bench.baselines.frontend import FrontendParams, tracked_camera
from vio_bench.baselines.vo_mono.odometry import MonoVo, VoParams
from vio_bench.core.types import Sequence
from vio_bench.estimator.param_docs import field_docs

VO_PREFIX = "vo_"
FRONTEND_PREFIX = "frontend_"

# The odometry's defaults for the shared front-end: a larger feature budget than the
# front-end's own (PnP and triangulation need many tracks), keyframes on parallax only, and
# an 11-px KLT window (the front-end's 21 px costs ~2.5x the tracking time; on the simulated
# test and validation sequences tried, the smaller window gave ekf-weiss a lower error on 7 of
# 9 and vo-mono on 4 of 7, see BENCHMARKS.md).
FRONTEND_DEFAULTS = {
    "max_features": 200,
    "klt_window_px": 11,
    "keyframe_min_parallax_px": 12.0,
    "keyframe_max_interval_s": 1.0,
    "keyframe_min_track_ratio": 0.5,
}


def vo_default_params() -> dict[str, Any]:
    """Every odometry and front-end parameter with its default, under its prefixed key."""
    vo = {VO_PREFIX + k: v for k, v in asdict(VoParams()).items()}
    fe = FrontendParams().updated(FRONTEND_DEFAULTS)
    return {**vo, **{FRONTEND_PREFIX + k: v for k, v in asdict(fe).items()}}


def vo_param_docs() -> dict[str, str]:
    """``key -> meaning [unit]`` for every key of :func:`vo_default_params`, in its order."""
    return {**field_docs(VoParams, VO_PREFIX), **field_docs(FrontendParams, FRONTEND_PREFIX)}


def check_vo_params(params: Mapping[str, Any]) -> None:
    """Raise ``ConfigError`` for an odometry or front-end value out of range (as
    :func:`build_vo` would, without a sequence)."""
    VoParams().updated(dict(params), VO_PREFIX)
    FrontendParams.from_mapping(params, FRONTEND_PREFIX)


def build_vo(seq: Sequence, params: Mapping[str, Any]) -> MonoVo:
    """A :class:`MonoVo` for ``seq`` from a flat parameter mapping (see the module docstring)."""
    vo = VoParams().updated(dict(params), VO_PREFIX)
    fe = FrontendParams.from_mapping(params, FRONTEND_PREFIX)
    return MonoVo(tracked_camera(seq), vo, fe)
