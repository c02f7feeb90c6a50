"""``msckf`` and ``msckf-calib``: a multi-state constraint Kalman filter (monocular).

After Mourikis & Roumeliotis (ICRA 2007), with First-Estimates Jacobians (Huang et al., 2010)
and OpenVINS's documented defaults where they apply. Per frame:

1. propagate the IMU state and covariance to the image time
   (:mod:`~vio_bench.baselines.msckf.propagation`);
2. clone the IMU pose into the sliding window (``max_clones``);
3. track features with the shared front-end (seeded with the gyro-predicted rotation);
4. update with the tracks that ended and with those seen in the oldest clone, once the window
   is full (:mod:`~vio_bench.baselines.msckf.updater`): features never enter the state;
5. marginalise the oldest clone when the window is over-full.

When the images show no motion over ``zupt_window_frames`` frames, a zero-velocity update
comes before the feature update (standing still, no track has parallax).

``msckf-calib`` also has the camera-IMU rotation, translation and time offset in the state,
starting from the nominal calibration, as OpenVINS does. Its image time is the frame stamp
minus the estimated offset; a frame whose image time is after its stamp is processed when
the IMU data reaches that time.

Reported poses: one per frame, at the frame stamp (IMU clock), using data up to that stamp
only: the posterior of the frame's update when the image time is at or before the stamp
(propagated to the stamp), else the prediction. They are of the nominal body frame, the one
the ground truth describes: ``T_W_C @ inv(T_I_C_nominal)``, which for ``msckf`` is the IMU
pose. Each pose carries its covariance (world-frame attitude and position errors).
"""

from __future__ import annotations

import heapq
import logging
import time
from collections import deque
from collections.abc import Mapping
from typing import Any

import numpy as np

from vio_bench.baselines.frontend import (
    FeatureTracker,
    TrackedFrame,
    median_parallax_px,
    tracked_camera,
)
from vio_bench.baselines.msckf.alignment import Alignment, RotationAligner
from vio_bench.baselines.msckf.filter import Extrinsic, MsckfFilter
from vio_bench.baselines.msckf.params import (
    FilterParams,
    default_params,
    param_docs,
    split_params,
)
from vio_bench.baselines.msckf.propagation import N_IMU, TH, ImuState, NoiseDensities
from vio_bench.baselines.msckf.propagation import P as POS
from vio_bench.baselines.msckf.tracks import TrackBook
from vio_bench.baselines.msckf.updater import Updater
from vio_bench.core import so3
from vio_bench.core.errors import EstimatorFailure
from vio_bench.core.events import FrameEvent, ImuEvent, event_stream
from vio_bench.core.timeutil import ns_to_sec, sec_to_ns
from vio_bench.core.types import Estimate, Sequence
from vio_bench.estimator.initial import check_init_mode, initialise
from vio_bench.estimator.output import PoseCollector, check_divergence
from vio_bench.estimator.params import merge_params

log = logging.getLogger(__name__)

#: Gate of the zero-velocity update: the 99.9 % chi-square quantile, 3 degrees of freedom.
_ZUPT_GATE_CHI2 = 16.27


class Msckf:
    """Monocular MSCKF with the nominal camera-IMU calibration (``msckf``)."""

    name = "msckf"
    version = "1.0.1"
    calibrates = False

    def default_params(self) -> dict[str, Any]:
        """Parameters and their defaults: the filter's
        (:class:`~vio_bench.baselines.msckf.params.FilterParams`), for ``msckf-calib`` the
        calibration's (:class:`~vio_bench.baselines.msckf.params.CalibParams`), then the
        front-end's ``frontend_*``. :meth:`describe_params` says what each means."""
        return default_params(self.calibrates)

    def describe_params(self) -> dict[str, str]:
        """``key -> meaning [unit]`` for every key of :meth:`default_params`."""
        return param_docs(self.calibrates)

    def check_params(self, params: Mapping[str, Any]) -> dict[str, Any]:
        """The defaults merged with ``params``, checked.

        Raises:
            ConfigError: an unknown key or an invalid value.
        """
        merged = merge_params(self.default_params(), params, self.name)
        check_init_mode(merged["init"])
        split_params(merged, self.calibrates)
        return merged

    def run(self, seq: Sequence, params: Mapping[str, Any]) -> Estimate:
        """Estimate ``T_W_I`` at every frame of ``seq`` from its start frame on.

        Returns:
            The estimate with a covariance per pose. Extras: ``initial_state``,
            ``n_updates``, ``n_features_used``, ``n_features_rejected_chi2``,
            ``n_features_rejected_geometry``, ``n_zupt``, ``mean_features``, ``final_bias_gyro``,
            ``final_bias_accel``; for ``msckf-calib`` also ``calib_rot_change_deg``,
            ``calib_trans_change_m``, ``t_offset_est_ms`` (camera minus IMU clock, the
            calibration's convention), ``calib_rot_est_q_xyzw``, ``calib_trans_est_m``.
            Timing (s): ``frontend``, ``filter``.

        Raises:
            EstimatorFailure: lost tracking, a covariance that stops being positive definite,
                or implausible states, with the reason.
            ConfigError: invalid parameters.
        """
        merged = self.check_params(params)
        return _Run(self, seq, merged).execute()


class MsckfCalib(Msckf):
    """``msckf`` that also estimates the camera-IMU extrinsic and time offset online."""

    name = "msckf-calib"
    version = "1.1.2"  # 1.1.2: a filter failing before the alignment gives way to the aligned one
    calibrates = True


def _initial_covariance(p: FilterParams, ground_truth_init: bool) -> np.ndarray:
    s_v, s_bg, s_ba = p.init_sigma_vel_mps, p.init_sigma_gyro_bias, p.init_sigma_accel_bias
    if not ground_truth_init:  # velocity and biases were not given
        s_v, s_bg, s_ba = max(s_v, 1.0), max(s_bg, 0.01), max(s_ba, 0.2)
    sig = np.concatenate([
        np.full(3, np.radians(p.init_sigma_att_deg)), np.full(3, p.init_sigma_pos_m),
        np.full(3, s_v), np.full(3, s_bg), np.full(3, s_ba),
    ])
    return np.diag(sig**2)


def _calib_prior(s_rot: float, s_tr: float, s_td: float, R_W_I: np.ndarray,
                 P_imu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Prior of the calibration (sigmas: rad, m, s) and its cross-covariance with the IMU.

    The initial state fixes the camera pose; how it splits into IMU pose and extrinsic is
    uncertain. With ``R_W_C = Exp(dtheta) R_W_I Exp(dphi) R_I_C`` the camera attitude stays
    put when ``dtheta = -R_W_I dphi``, and its position when ``dp = -R_W_I dp_I_C``.
    """
    P_calib = np.diag(np.r_[np.full(3, s_rot**2), np.full(3, s_tr**2), s_td**2])
    cross = np.zeros((N_IMU, 7))
    cross[TH, 0:3] = -(s_rot**2) * R_W_I
    cross[POS, 3:6] = -(s_tr**2) * R_W_I
    P_imu[TH, TH] += np.eye(3) * s_rot**2
    P_imu[POS, POS] += np.eye(3) * s_tr**2
    return P_calib, cross


class _Run:
    """One run over one sequence (keeps the loop's state together).

    With ``align`` (``msckf-calib``) the run keeps its events and tracked frames until the
    :class:`~vio_bench.baselines.msckf.alignment.RotationAligner` answers; then it restarts
    the filter from the aligned calibration and replays them. Poses already reported stay as
    they were, so every pose still uses data up to its stamp only. A filter that fails before
    the aligner answers (a large calibration error breaks it early) stops reporting; the
    frames are still tracked for the aligner, and the restart takes over. The failure stands
    when the aligner gives up.
    """

    def __init__(self, est: Msckf, seq: Sequence, merged: dict[str, Any]) -> None:
        self.est, self.seq = est, seq
        self.p, self.calib_p, fe = split_params(merged, est.calibrates)
        self.init = initialise(seq, self.p.init)
        camera = tracked_camera(seq)
        self.tracker = FeatureTracker(camera, fe)
        self.updater = Updater(self.p, self.tracker.undistorter.focal_px)
        self.T_I_C_nom = np.asarray(seq.calib.T_I_C, float)
        self.noise = NoiseDensities.from_imu_noise(seq.calib.imu_noise, self.p.imu_noise_scale)
        self.out = PoseCollector()
        self.last_report_ns = -(2**62)
        self.timing = {"frontend": 0.0, "filter": 0.0}
        c = self.calib_p
        self.aligner: RotationAligner | None = None
        if c is not None and c.align:
            self.aligner = RotationAligner(
                np.asarray(self.init.state.gyro_bias, float), self.tracker.undistorter.focal_px,
                span_frames=c.align_span_frames, max_td_s=c.align_max_td_ms * 1e-3,
                max_sigma_rot_rad=np.radians(c.align_max_sigma_rot_deg),
                max_sigma_td_s=c.align_max_sigma_td_ms * 1e-3)
        self.history: list[ImuEvent | FrameEvent] = []  # kept while the aligner listens
        self.cached: dict[int, TrackedFrame] = {}
        self.alignment: Alignment | None = None
        self.pending: Alignment | None = None
        self.broken: EstimatorFailure | None = None  # the first filter's failure, pre-alignment
        self._start_filter(None)

    def _start_filter(self, al: Alignment | None) -> None:
        """A fresh filter at the initial state; with ``al``, from the aligned calibration."""
        st = self.init.state
        T_W_I = np.asarray(st.T_W_I, float)
        ext = Extrinsic(self.T_I_C_nom[:3, :3].copy(), self.T_I_C_nom[:3, 3].copy())
        if al is not None:
            # the initial camera pose stays; the IMU pose follows the aligned extrinsic
            T_I_C = np.eye(4)
            T_I_C[:3, :3], T_I_C[:3, 3] = al.R_I_C, self.T_I_C_nom[:3, 3]
            T_W_I = T_W_I @ self.T_I_C_nom @ np.linalg.inv(T_I_C)
            ext = Extrinsic(al.R_I_C.copy(), self.T_I_C_nom[:3, 3].copy(), al.td_s)
        x = ImuState(int(st.t_ns), T_W_I[:3, :3].copy(), T_W_I[:3, 3].copy(),
                     np.asarray(st.v_W, float).copy(), np.asarray(st.gyro_bias, float).copy(),
                     np.asarray(st.accel_bias, float).copy())
        P_imu = _initial_covariance(self.p, self.init.mode == "groundtruth")
        P_calib = cross = None
        c = self.calib_p
        if c is not None:
            s_rot, s_td = np.radians(c.calib_sigma_rot_deg), c.calib_sigma_td_ms * 1e-3
            if al is not None:
                k = c.align_prior_scale
                s_rot, s_td = k * al.sigma_rot_rad, k * al.sigma_td_s
            P_calib, cross = _calib_prior(s_rot, c.calib_sigma_trans_m, s_td, x.R, P_imu)
        self.filt = MsckfFilter(x, P_imu, ext, self.noise, self.seq.calib.gravity_W,
                                fej=self.p.fej, P_calib=P_calib, P_cross=cross)
        self.origin = x.p.copy()
        self.tracks = TrackBook()
        self.n_lost = 0
        self.feature_counts: list[int] = []
        self.R_C_prev: np.ndarray | None = None
        # recent frames and their camera attitudes, for the zero-velocity test
        self.recent: deque[tuple[TrackedFrame, np.ndarray]] = deque(
            maxlen=self.p.zupt_window_frames + 1)
        self.agenda: list[tuple[int, int, int, FrameEvent]] = []
        self.known_ns = -(2**62)

    # the agenda: reports at frame stamps, frame processing at image times ----------------
    def execute(self) -> Estimate:
        k0 = self.init.frame_index
        for ev in event_stream(self.seq):
            if not (isinstance(ev, ImuEvent) or (isinstance(ev, FrameEvent) and ev.index >= k0)):
                continue
            if self.aligner is not None:
                self.history.append(ev)
                if isinstance(ev, ImuEvent):
                    self.aligner.add_imu(ev.t_ns, ev.gyro)
            if self.broken is None:
                try:
                    self._feed(ev)
                except EstimatorFailure as exc:
                    if self.aligner is None:
                        raise
                    self.broken = exc
                    log.debug("msckf-calib: the filter failed before the alignment: %s", exc)
            elif isinstance(ev, FrameEvent):
                self._track_for_aligner(ev)
            if self.pending is not None:
                self._restart()
        if self.broken is not None:
            raise self.broken
        return self.out.estimate(self._extras(), self.timing)

    def _track_for_aligner(self, ev: FrameEvent) -> None:
        """With the first filter broken: track the frame for the aligner only (no gyro hint);
        when the aligner gives up, the failure stands."""
        if ev.index in self.cached:
            return
        tic = time.perf_counter()
        frame = self.tracker.track(ev.image(), self._image_time(ev.t_ns, clamp=False),
                                   ev.index)
        self.timing["frontend"] += time.perf_counter() - tic
        self._listen(ev, frame)
        if self.aligner is None:
            assert self.broken is not None
            raise self.broken

    def _feed(self, ev: ImuEvent | FrameEvent) -> None:
        """Hand one event to the filter or the agenda, then work off what is due."""
        if isinstance(ev, ImuEvent):
            self.filt.add_imu(ev.t_ns, ev.gyro, ev.accel)
        else:
            # the start frame: the initial state is at its stamp; an image taken before
            # the stamp is cloned back from there
            first = ev.index == self.init.frame_index
            t_img = self._image_time(ev.t_ns, clamp=not first)
            heapq.heappush(self.agenda, (t_img, 0, ev.index, ev))
            heapq.heappush(self.agenda, (ev.t_ns, 1, ev.index, ev))
        self.known_ns = ev.t_ns
        while self.agenda and self.agenda[0][0] <= self.known_ns:
            t, kind, _, frame = heapq.heappop(self.agenda)
            if kind == 0:
                self._process(frame, t)
            else:
                self._report(frame.t_ns)

    def _restart(self) -> None:
        """Start again from the aligned calibration and replay the events so far."""
        tic = time.perf_counter()
        self.alignment, self.pending = self.pending, None
        self.aligner, self.broken = None, None
        events, self.history = self.history, []
        self._start_filter(self.alignment)
        for ev in events:
            self._feed(ev)
        log.debug("msckf-calib aligned after %d events: %s", len(events), self.alignment)
        self.timing["filter"] += time.perf_counter() - tic

    def _image_time(self, t_ns: int, clamp: bool = True) -> int:
        """The image time (IMU clock) of a frame stamped ``t_ns``; with ``clamp``, after the
        filter's time."""
        t = int(t_ns) - int(sec_to_ns(self.filt.calib.td))
        return max(t, self.filt.x.t_ns + 1) if clamp else t

    def _process(self, ev: FrameEvent, t_img: int) -> None:
        filt, p = self.filt, self.p
        tic = time.perf_counter()
        if t_img > filt.x.t_ns:
            filt.propagate_to(t_img)
        clone = filt.clone(back_s=float(ns_to_sec(max(0, filt.x.t_ns - t_img))))
        R_W_C = clone.R @ filt.calib.R_I_C
        hint = None
        if p.use_gyro_prediction and self.R_C_prev is not None:
            hint = R_W_C.T @ self.R_C_prev
        self.timing["filter"] += time.perf_counter() - tic
        frame = self.cached.pop(ev.index, None)
        if frame is None:
            tic = time.perf_counter()
            frame = self.tracker.track(ev.image(), t_img, ev.index, R_cur_prev=hint)
            self.timing["frontend"] += time.perf_counter() - tic
            self._listen(ev, frame)
        tic = time.perf_counter()
        self.feature_counts.append(len(frame))
        self._check_tracking(len(frame), ev.t_ns)
        self.recent.append((frame, R_W_C))
        if p.zupt and self._standing_still():
            filt.update_zero_velocity(p.zupt_vel_sigma_mps, _ZUPT_GATE_CHI2)
        ended = self.tracks.add_frame(clone.clone_id, frame.ids, frame.norm)
        todo = {t: o for t, o in ended.items() if len(o) >= p.min_track_length}
        if len(filt.clones) > p.max_clones:
            oldest = filt.clones[0].clone_id
            for t, o in self.tracks.seen_in(oldest).items():
                if len(o) >= p.min_track_length:
                    todo[t] = o
        chosen = sorted(todo, key=lambda t: -len(todo[t]))[: p.max_features_per_update]
        if chosen:
            self.updater.update(filt, [todo[t] for t in chosen])
            for t in chosen:
                self.tracks.consume(t)
        while len(filt.clones) > p.max_clones:
            gone = filt.marginalise_oldest()
            self.tracks.drop_clone(gone.clone_id)
        self._check_state()
        self.R_C_prev = filt.x.R @ filt.calib.R_I_C
        self.timing["filter"] += time.perf_counter() - tic

    def _listen(self, ev: FrameEvent, frame: TrackedFrame) -> None:
        """Give a newly tracked frame to the aligner; ask it every few pairs; stop at the
        deadline."""
        al, c = self.aligner, self.calib_p
        if al is None or c is None:
            return
        if ns_to_sec(ev.t_ns - self.init.state.t_ns) > c.align_max_s:
            self.aligner, self.history = None, []
            self.cached.clear()
            return
        self.cached[ev.index] = frame
        n_before = al.n_pairs
        al.add_frame(ev.t_ns, frame)
        if al.n_pairs > n_before and al.n_pairs % 5 == 0:
            self.pending = al.solve()

    def _standing_still(self) -> bool:
        """Whether the images show no translation over the last ``zupt_window_frames``."""
        if len(self.recent) < self.recent.maxlen:
            return False
        (ref, R_ref), (cur, R_cur) = self.recent[0], self.recent[-1]
        parallax, n = median_parallax_px(ref, cur, self.tracker.undistorter.focal_px,
                                         R_cur.T @ R_ref)
        return n >= self.p.min_tracked_features and parallax < self.p.zupt_max_parallax_px

    def _report(self, t_ns: int) -> None:
        """Record the nominal-body pose and its covariance at ``t_ns`` (once: a replay after
        the alignment does not report again)."""
        if t_ns <= self.last_report_ns:
            return
        self.last_report_ns = t_ns
        tic = time.perf_counter()
        filt = self.filt
        x, P = filt.predict(t_ns)
        ext = filt.calib
        # nominal body: T_W_B = T_W_I T_I_C inv(T_I_C_nom), i.e. T_W_I T_I_B
        R_I_B = ext.R_I_C @ self.T_I_C_nom[:3, :3].T
        p_I_B = ext.p_I_C - R_I_B @ self.T_I_C_nom[:3, 3]
        R_W_B = x.R @ R_I_B
        p_W_B = x.p + x.R @ p_I_B
        # first order, world-frame errors: dtheta_B = dtheta + R dphi,
        # dp_B = dp - [R p_I_B]x dtheta - R [R_I_C p_C_B]x dphi + R dp_I_C
        J = np.zeros((6, P.shape[0]))
        J[0:3, TH] = np.eye(3)
        J[3:6, POS] = np.eye(3)
        J[3:6, TH] = -so3.hat(x.R @ p_I_B)
        if P.shape[0] > N_IMU:
            p_C_B = -self.T_I_C_nom[:3, :3].T @ self.T_I_C_nom[:3, 3]
            J[0:3, N_IMU:N_IMU + 3] = x.R
            J[3:6, N_IMU:N_IMU + 3] = -x.R @ so3.hat(ext.R_I_C @ p_C_B)
            J[3:6, N_IMU + 3:N_IMU + 6] = x.R
        cov = J @ P @ J.T
        self.out.add(t_ns, R_W_B, p_W_B, cov=0.5 * (cov + cov.T))
        self.timing["filter"] += time.perf_counter() - tic

    # failure checks ---------------------------------------------------------------------
    def _check_tracking(self, n_features: int, t_ns: int) -> None:
        if n_features >= self.p.min_tracked_features:
            self.n_lost = 0
            return
        self.n_lost += 1
        if self.n_lost >= self.p.max_lost_frames:
            raise EstimatorFailure(
                f"lost tracking at t={t_ns} ns: {self.n_lost} consecutive frames with fewer "
                f"than {self.p.min_tracked_features} features")

    def _check_state(self) -> None:
        x, p = self.filt.x, self.p
        check_divergence(x.t_ns, x.p, {"v_W": x.v, "R_W_I": x.R, "bias": np.r_[x.bg, x.ba]},
                         self.origin, p.max_position_m)
        speed = float(np.linalg.norm(x.v))
        if speed > p.max_speed_mps:
            raise EstimatorFailure(
                f"diverged at t={x.t_ns} ns: speed {speed:.3g} m/s "
                f"(bound max_speed_mps={p.max_speed_mps:g})")
        c = self.calib_p
        if c is not None and abs(self.filt.calib.td) * 1e3 > c.max_td_ms:
            raise EstimatorFailure(
                f"diverged at t={x.t_ns} ns: time offset {self.filt.calib.td * 1e3:.1f} ms "
                f"from the nominal one (bound max_td_ms={c.max_td_ms:g})")

    def _extras(self) -> dict[str, Any]:
        filt, x, st = self.filt, self.filt.x, self.filt.stats
        counts = self.feature_counts
        extras: dict[str, Any] = {
            "initial_state": self.init.as_extras(),
            "fej": bool(self.p.fej),
            "n_updates": int(st.n_updates),
            "n_features_used": int(st.n_features_used),
            "n_features_rejected_chi2": int(st.n_features_rejected_chi2),
            "n_features_rejected_geometry": int(st.n_features_rejected_geometry),
            "n_zupt": int(st.n_zupt),
            "mean_features": float(np.mean(counts)) if counts else 0.0,
            "final_bias_gyro": [float(v) for v in x.bg],
            "final_bias_accel": [float(v) for v in x.ba],
        }
        if filt.estimate_calib:
            ext = filt.calib
            R_nom = self.T_I_C_nom[:3, :3]
            extras["calib_rot_change_deg"] = float(
                np.degrees(np.linalg.norm(so3.log(R_nom.T @ ext.R_I_C))))
            extras["calib_trans_change_m"] = float(
                np.linalg.norm(ext.p_I_C - self.T_I_C_nom[:3, 3]))
            extras["t_offset_est_ms"] = float(self.seq.calib.t_offset_ns * 1e-6
                                              + ext.td * 1e3)
            extras["calib_rot_est_q_xyzw"] = [float(v) for v in so3.matrix_to_quat(ext.R_I_C)]
            extras["calib_trans_est_m"] = [float(v) for v in ext.p_I_C]
            al = self.alignment
            extras["aligned"] = al is not None
            if al is not None:
                R_nom = self.T_I_C_nom[:3, :3]
                extras["align_rot_change_deg"] = float(
                    np.degrees(np.linalg.norm(so3.log(R_nom.T @ al.R_I_C))))
                extras["align_t_offset_ms"] = float(self.seq.calib.t_offset_ns * 1e-6
                                                    + al.td_s * 1e3)
                extras["align_sigma_rot_deg"] = float(np.degrees(al.sigma_rot_rad))
                extras["align_sigma_td_ms"] = float(al.sigma_td_s * 1e3)
                extras["align_pairs"] = int(al.n_pairs)
        return extras

