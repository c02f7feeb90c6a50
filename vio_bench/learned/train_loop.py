"""The training loop of VINet / VNet: stateful truncated BPTT, validation, curves, checkpoints.

Each iteration takes one window per lane from :class:`~vio_bench.learned.batcher.LaneBatcher`,
resets the state of lanes that start a new sequence pass, runs the model from the carried
(detached) state, computes both losses (:mod:`vio_bench.learned.losses`) and updates the
weights (``f2f``, ``se3`` = full SE(3) pose, or ``joint`` = Algorithm 1). Training stops after
``epochs`` epochs, ``steps`` iterations or ``minutes`` of wall time of the loop (data loading
and frame rendering come before it and are not counted), whichever comes first; the λ2/λ1
schedule follows the progress through that budget.

After every epoch (and every ``val_every_steps`` steps, when set) the model is validated (ATE
without alignment, started from the ground-truth first pose) on the validation sequences
(:class:`Validator`), a row goes to the curves (:class:`CurveLog`) and the checkpoints are
written (:class:`CheckpointWriter`): the best as ``OUT/NAME.pt`` + ``OUT/NAME.json``, the
latest as ``OUT/NAME-last.pt`` and, with ``keep_checkpoints``, each one as
``OUT/NAME-stepN.pt``. With ``ema_decay`` the weights validated and written are an
exponential moving average of the trained ones (:mod:`vio_bench.learned.weight_average`).
"""

from __future__ import annotations

import contextlib
import csv
import logging
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vio_bench.core.errors import ConfigError
from vio_bench.learned.losses import (
    JointSchedule,
    LossWeights,
    Updater,
    f2f_loss,
    pose_loss,
    predicted_poses,
    window_targets,
)
from vio_bench.learned.train_data import (
    DataSpec,
    FrameCache,
    PassMaker,
    load_split,
    preload_frames,
    validation_arrays,
)
from vio_bench.learned.train_options import TrainOptions
from vio_bench.learned.weight_average import WeightAverage
from vio_bench.learned.weight_init import initialise_weights, start_record

log = logging.getLogger(__name__)

#: Columns of ``NAME-curves.csv``, one row per validation.
CURVE_FIELDS = ("epoch", "step", "windows", "elapsed_s", "progress", "lr_pose", "lr_f2f",
                "train_f2f", "train_pose", "val_ate_m", "val_rot_deg")


@dataclass(frozen=True)
class TrainResult:
    """Where training wrote its outputs and how it ended."""

    checkpoint: Path
    last_checkpoint: Path
    curves: Path
    best_val_ate_m: float
    epochs: int
    steps: int
    elapsed_s: float


def budget_progress(step: int, elapsed_s: float, total_steps: int | None,
                    minutes: float | None) -> float:
    """How far training is through its budget, ``0`` at the start and ``>= 1`` at the end:
    the larger of the iteration share and the wall-time share (``elapsed_s`` in s)."""
    p = 0.0
    if total_steps:
        p = max(p, step / total_steps)
    if minutes:
        p = max(p, elapsed_s / (60.0 * minutes))
    return p


def train_step(model, batch, state, updater: Updater, weights: LossWeights, origin: str,
               progress: float):
    """One stateful-TBPTT iteration on a :class:`~vio_bench.learned.data.WindowBatch`.

    The carried ``state`` is cut from the graph (the truncation), lanes flagged in
    ``batch.reset`` start from zero, the model runs the window, both losses are computed and
    the updater applies them.

    Returns:
        ``(state to carry into the next window, (f2f loss, pose loss))``.
    """
    import torch

    from vio_bench.learned.inference import batch_inputs

    state = state.detach().reset(batch.reset, batch.v_origin, batch.g_origin)
    pred, new_state = model(**batch_inputs(batch), state=state)
    xi_gt, T_gt = window_targets(batch.T_W_I, batch.T_W_origin, origin)
    T_pred = predicted_poses(pred.poses, state.pose, origin)
    l_f2f = f2f_loss(pred.xi, xi_gt, weights)
    l_pose = pose_loss(T_pred, T_gt, weights)
    if not (torch.isfinite(l_f2f) and torch.isfinite(l_pose)):
        raise FloatingPointError("non-finite training loss")
    updater.step(l_pose, l_f2f, progress)
    return new_state, (float(l_f2f.detach()), float(l_pose.detach()))


def evaluated_weights(model, average: WeightAverage | None):
    """A context in which ``model`` holds the weights that are validated and written: the
    average when there is one, else its own."""
    return average.applied(model) if average else contextlib.nullcontext()


class Validator:
    """The validation ATE of the weights that are validated and written.

    Args:
        arrays: the validation sequences as arrays
            (:func:`~vio_bench.learned.train_data.validation_arrays`).
        chunk: pairs per forward call.
        average: the weight average, or ``None``.
    """

    def __init__(self, arrays: list, chunk: int, average: WeightAverage | None) -> None:
        self.arrays = arrays
        self.chunk = chunk
        self.average = average

    def __call__(self, model) -> dict:
        """``{"ate_m", "rot_deg", "per_sequence"}``; leaves ``model`` in training mode."""
        from vio_bench.learned.inference import evaluate_arrays

        with evaluated_weights(model, self.average):
            v = evaluate_arrays(model, self.arrays, self.chunk)
        model.train()
        return v


class CurveLog:
    """``NAME-curves.csv``: the header, then one row per validation, flushed at once.

    Args:
        f: the open text file.
        kept: rows already in ``f`` after its header (a continued run; the header is not
            written again), or ``None`` for a new file.
    """

    def __init__(self, f, kept: int | None = None) -> None:
        self.f = f
        self.rows = kept or 0
        if kept is None:
            csv.DictWriter(f, CURVE_FIELDS).writeheader()

    def write(self, row: dict[str, Any]) -> None:
        """One row; columns missing from ``row`` stay empty."""
        csv.DictWriter(self.f, CURVE_FIELDS).writerow(
            {k: row.get(k, "") for k in CURVE_FIELDS})
        self.f.flush()
        self.rows += 1


def _reopen_curves(path: Path, rows: int):
    """``path`` cut back to its header and first ``rows`` rows (what a saved state had
    written), open for appending."""
    # bytes, so that the csv writer's line endings stay as written
    lines = path.read_bytes().splitlines(keepends=True) if path.is_file() else []
    if len(lines) < rows + 1:
        raise ConfigError(f"{path}: {max(len(lines) - 1, 0)} curve rows, the saved state "
                          f"wrote {rows}")
    path.write_bytes(b"".join(lines[: rows + 1]))
    return open(path, "a", newline="")


def _carried_values(state) -> dict[str, Any]:
    """The recurrent state carried between windows, as tensors (``VINetState``'s fields)."""
    return {"core": list(state.core), "imu": None if state.imu is None else list(state.imu),
            "pose": state.pose, "accel_sum": state.accel_sum, "velocity": state.velocity,
            "gravity": state.gravity,
            "far": None if state.far is None else {
                "frames": state.far.frames, "rotvec": state.far.rotvec,
                "poses": state.far.poses, "valid": state.far.valid}}


def _carried_state(values: dict[str, Any]):
    from vio_bench.learned.far_frame import FarState
    from vio_bench.learned.model import VINetState

    imu, far = values["imu"], values.get("far")
    return VINetState(tuple(values["core"]), None if imu is None else tuple(imu),
                      values["pose"], values["accel_sum"], values.get("velocity"),
                      values.get("gravity"), None if far is None else FarState(**far))


def _remove_later_steps(out: Path, name: str, step: int) -> None:
    """Delete ``OUT/NAME-stepN.pt`` (and cards) for ``N > step``: files the state a run
    continues from did not know (it writes them again when it gets there)."""
    for path in out.glob(f"{name}-step*.*"):
        n = path.stem.removeprefix(f"{name}-step")
        if path.suffix in (".pt", ".json") and n.isdigit() and int(n) > step:
            path.unlink(missing_ok=True)


def _remove_run_outputs(out: Path, name: str) -> None:
    """Delete ``OUT/NAME.pt``, ``NAME-*.pt`` and their cards: another run's outputs."""
    for pattern in (f"{name}.pt", f"{name}.json", f"{name}-*.pt", f"{name}-*.json"):
        for path in out.glob(pattern):
            path.unlink(missing_ok=True)


class CheckpointWriter:
    """The checkpoints of a run: the latest, the best so far and (optionally) each one.

    Args:
        out: output folder.
        name: file stem (``OUT/NAME.pt``, ``OUT/NAME-last.pt``, ``OUT/NAME-stepN.pt``).
        keep_each: also write ``OUT/NAME-stepN.pt`` at each validation.
        average: the weight average, or ``None``.
    """

    def __init__(self, out: Path, name: str, keep_each: bool,
                 average: WeightAverage | None) -> None:
        self.out = out
        self.name = name
        self.keep_each = keep_each
        self.average = average
        self.best_path = out / f"{name}.pt"
        self.last_path = out / f"{name}-last.pt"
        self.best = math.inf

    def write(self, model, card: dict[str, Any], val_ate_m: float, step: int) -> None:
        """Write the latest (and, with ``keep_each``, the step's) checkpoint, and the best
        one when ``val_ate_m`` beats every earlier validation (or none is on disk yet)."""
        from vio_bench.learned.checkpoint import save_checkpoint

        with evaluated_weights(model, self.average):
            save_checkpoint(model, self.last_path, card)
            if self.keep_each:
                save_checkpoint(model, self.out / f"{self.name}-step{step}.pt", card)
            if val_ate_m < self.best or not self.best_path.exists():
                self.best = min(self.best, val_ate_m)
                save_checkpoint(model, self.best_path, card)


class _Losses:
    """Training losses summed since the last validation."""

    def __init__(self) -> None:
        self.sums, self.n = np.zeros(2), 0

    def add(self, f2f: float, pose: float) -> None:
        self.sums += (f2f, pose)
        self.n += 1

    def means(self) -> tuple[float, float]:
        return self.sums[0] / self.n, self.sums[1] / self.n


#: How :func:`train_model` treats a saved state (``OUT/NAME-resume.pt``).
RESUME_MODES = ("no", "yes", "auto")


def train_model(model, spec: DataSpec, opts: TrainOptions, out: Path | str, name: str,
                extra_card: dict[str, Any] | None = None, resume: str = "no") -> TrainResult:
    """Train ``model`` in place on ``spec`` (see the module docstring).

    Args:
        model: a fresh :class:`~vio_bench.learned.model.VINet`.
        spec: training and validation data.
        opts: optimisation settings.
        out: output folder.
        name: checkpoint name (``OUT/NAME.pt``).
        extra_card: more model-card fields (e.g. the preset).
        resume: ``"no"``: start afresh; ``"yes"``: continue the run saved in
            ``OUT/NAME-resume.pt`` (:mod:`~vio_bench.learned.resume`), which must be there
            and have this run's settings; ``"auto"``: continue it when it is there with these
            settings, else delete the folder's ``NAME`` outputs and start afresh.

    Returns:
        the outputs and the best validation ATE.

    Raises:
        ConfigError: ``resume="yes"`` without a matching saved state.
    """
    import torch

    from vio_bench import perturb
    from vio_bench.learned.batcher import LaneBatcher
    from vio_bench.learned.checkpoint import git_revision
    from vio_bench.learned.resume import load_resume, resume_path, save_resume, settings_of

    if resume not in RESUME_MODES:
        raise ConfigError(f"resume must be one of {', '.join(RESUME_MODES)}, got '{resume}'")
    # the code that trains is the code of the start: the tree may change while a run goes on
    commit, dirty = git_revision()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(opts.seed)
    torch.set_num_threads(max(1, opts.threads))
    rng = np.random.default_rng(opts.seed)
    hw = model.cfg.input_hw
    init_source = initialise_weights(model, opts.init_encoder, opts.init_weights)

    augment = perturb.parse_augment(opts.augment)
    t_load = time.perf_counter()
    train_seqs = load_split(spec, "train")
    val_seqs = load_split(spec, "val")
    cache = FrameCache(hw)
    preload_frames(cache, spec, "train", train_seqs, opts.load_workers)
    maker = PassMaker(train_seqs, cache, augment, opts.imu_bias)
    lengths = maker.lengths()
    val_arrays = validation_arrays(val_seqs, hw, augment, opts.imu_bias)
    log.info("data ready in %.1f s: %d training, %d validation sequences (%d with the "
             "augmented copies)", time.perf_counter() - t_load, len(train_seqs), len(val_seqs),
             len(val_arrays))

    batcher = LaneBatcher(maker, lengths, opts.batch_size, opts.window, rng,
                          redraw_each_window=opts.augment_every == "window")
    weights = LossWeights(opts.alpha, opts.beta)
    updater = Updater(model, opts.loss, JointSchedule(opts.lr, opts.ratio_start, opts.ratio_end),
                      opts.joint_mode, opts.clip_grad_norm, opts.rms_alpha, opts.rms_eps,
                      opts.optimizer)
    steps_per_epoch = len(batcher)
    budgets = [n for n in (opts.epochs and opts.epochs * steps_per_epoch, opts.steps) if n]
    total_steps = min(budgets) if budgets else None

    curves = out / f"{name}-curves.csv"
    first = train_seqs[0]
    card_base = {
        "name": name, "git_commit": commit, "git_dirty": dirty,
        "data": {**spec.to_dict(), "input_hw": list(hw),
                 "camera_rate_hz": float(first.calib.camera_rate_hz),
                 "imu_rate_hz": float(first.calib.imu_rate_hz),
                 "augment": augment.canonical(), "augment_every": opts.augment_every},
        "training": {**asdict(opts), **start_record(opts.init_encoder, opts.init_weights),
                     "init_encoder_source": init_source, "steps_per_epoch": steps_per_epoch},
        "seed": opts.seed,
        **(extra_card or {}),
    }

    settings = settings_of(card_base, asdict(model.cfg))
    saved_path = resume_path(out, name)
    saved = None
    if resume == "yes" and not saved_path.is_file():
        raise ConfigError(f"nothing to resume in {out}: no {saved_path.name}")
    if resume != "no" and saved_path.is_file():
        try:
            saved = load_resume(saved_path, settings)
        except ConfigError:
            if resume == "yes":
                raise
            log.info("%s is another run's: starting afresh", saved_path)
            _remove_run_outputs(out, name)

    average = WeightAverage(model, opts.ema_decay) if opts.ema_decay else None
    validate = Validator(val_arrays, opts.val_chunk, average)
    writer = CheckpointWriter(out, name, opts.keep_checkpoints, average)
    start = time.perf_counter()
    step = epoch = ran = 0
    # every lane resets on its first window (from its origin's velocity and gravity)
    zeros = torch.zeros(opts.batch_size, 3, dtype=torch.float64)
    state = model.initial_state(opts.batch_size, None, zeros, zeros)
    resumed_at: list[int] = []
    if saved is not None:
        model.load_state_dict(saved["model"])
        updater.load_state_dict(saved["optimizers"])
        if average is not None:
            average.load_state_dict(saved["average"])
        writer.best = float(saved["best"])
        state = _carried_state(saved["carried"])
        batcher.load_state_dict(saved["batcher"])
        torch.set_rng_state(saved["torch_rng"])
        step, epoch, ran = int(saved["step"]), int(saved["epoch"]), int(saved["ran"])
        start -= float(saved["elapsed_s"])
        resumed_at = [int(v) for v in saved["resumed_at_steps"]] + [step]
        card_base["resumed_at_steps"] = resumed_at
        _remove_later_steps(out, name, step)
        log.info("continuing %s from step %d (epoch %d)", saved_path, step, epoch)
    opened = (_reopen_curves(curves, int(saved["curve_rows"])) if saved is not None
              else open(curves, "w", newline=""))
    with opened as f:
        curve_log = CurveLog(f, None if saved is None else int(saved["curve_rows"]))
        if saved is None:
            v0 = validate(model)
            curve_log.write({"epoch": 0, "step": 0, "windows": 0, "elapsed_s": 0.0,
                             "progress": 0.0, "val_ate_m": v0["ate_m"],
                             "val_rot_deg": v0["rot_deg"]})
            log.info("epoch 0: validation ATE %.3f m", v0["ate_m"])
        done = False
        losses = _Losses()
        last_eval_step = step

        def save_state() -> None:
            """Everything the next iteration depends on, into ``OUT/NAME-resume.pt``."""
            save_resume(saved_path, {
                "settings": settings, "step": step, "epoch": epoch, "ran": ran,
                "elapsed_s": time.perf_counter() - start, "model": model.state_dict(),
                "optimizers": updater.state_dict(),
                "average": None if average is None else average.state_dict(),
                "best": writer.best, "carried": _carried_values(state.detach()),
                "batcher": batcher.state_dict(), "torch_rng": torch.get_rng_state(),
                "curve_rows": curve_log.rows, "resumed_at_steps": resumed_at})

        def checkpoint() -> None:
            """Validate, log a curve row, write the checkpoints and save the run's state at
            the current step."""
            nonlocal losses, last_eval_step
            last_eval_step = step
            elapsed = time.perf_counter() - start
            v = validate(model)
            prog = budget_progress(step, elapsed, total_steps, opts.minutes)
            lam1, lam2 = updater.rates(prog)
            train_f2f, train_pose = losses.means()
            row = {"epoch": epoch, "step": step, "windows": step * opts.batch_size,
                   "elapsed_s": round(elapsed, 2), "progress": round(prog, 4),
                   "lr_pose": lam1, "lr_f2f": lam2, "train_f2f": train_f2f,
                   "train_pose": train_pose, "val_ate_m": v["ate_m"],
                   "val_rot_deg": v["rot_deg"]}
            curve_log.write(row)
            log.info("epoch %d step %d: f2f %.4f pose %.4f val ATE %.3f m (%.0f s)", epoch, step,
                     train_f2f, train_pose, v["ate_m"], elapsed)
            card = {**card_base, "validation": v,
                    "progress": {"epoch": epoch, "step": step, "elapsed_s": elapsed},
                    "curves": curves.name}
            writer.write(model, card, v["ate_m"], step)
            losses = _Losses()
            save_state()

        if opts.epochs is not None and epoch >= opts.epochs:
            done = True  # a continued run that had finished
        while not done:
            model.train()
            ran_before = ran  # iterations of this epoch already done (a continued run)
            while ran < steps_per_epoch:
                progress = budget_progress(step, time.perf_counter() - start, total_steps,
                                           opts.minutes)
                if progress >= 1.0:
                    done = True
                    break
                batch = batcher.next_batch()
                state, (lf, lp) = train_step(model, batch, state, updater, weights,
                                             opts.origin, progress)
                if average:
                    average.update(model)
                losses.add(lf, lp)
                ran += 1
                step += 1
                if opts.val_every_steps and step % opts.val_every_steps == 0 \
                        and ran < steps_per_epoch:
                    checkpoint()
                    model.train()
            if ran == ran_before:
                break
            epoch += 1
            ran = 0
            if step != last_eval_step:  # not just validated within the epoch
                checkpoint()
            if opts.epochs is not None and epoch >= opts.epochs:
                done = True
    return TrainResult(writer.best_path, writer.last_path, curves, writer.best, epoch, step,
                       time.perf_counter() - start)
