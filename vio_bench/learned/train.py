"""Training VINet / VNet: stateful truncated BPTT (RMSProp or Adam), CSV curves, checkpoints.

Library entry point of ``vio-bench train vinet|vnet``::

    from vio_bench.learned.train import train_main
    result = train_main("vinet", preset="small", dataset="synthetic:euroc-like",
                        out="runs/vinet", loss="joint", augment="rot=0:20deg", minutes=40)

Each iteration takes one window per lane from :class:`~vio_bench.learned.batcher.LaneBatcher`,
resets the state of lanes that start a new sequence pass, runs the model from the carried
(detached) state, computes both losses (:mod:`vio_bench.learned.losses`) and updates the
weights (``f2f``, ``se3`` = full SE(3) pose, or ``joint`` = Algorithm 1). Training stops after
``epochs`` epochs, ``steps`` iterations or ``minutes`` of wall time of the training loop (data
loading and frame rendering come before it and are not counted), whichever comes first; the
λ2/λ1 schedule follows the progress through that budget. After every epoch (and every
``val_every_steps`` steps, when set) the model is validated (ATE without alignment, started
from the ground-truth first pose) on the validation sequences; the best one is written as
``OUT/NAME.pt`` + ``OUT/NAME.json`` and the latest as ``OUT/NAME-last.pt`` (with
``keep_checkpoints`` each one also as ``OUT/NAME-stepN.pt``); the curves go to
``OUT/NAME-curves.csv``. With ``ema_decay`` the weights validated and written are an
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
from vio_bench.learned.data import check_imu_bias_mode
from vio_bench.learned.losses import (
    JOINT_MODES,
    LOSS_MODES,
    OPTIMIZERS,
    ORIGINS,
    JointSchedule,
    LossWeights,
    Updater,
    f2f_loss,
    pose_loss,
    predicted_poses,
    window_targets,
)
from vio_bench.learned.train_data import (
    AUGMENT_EVERY,
    DataSpec,
    FrameCache,
    PassMaker,
    load_split,
    preload_frames,
    synthetic_spec,
    validation_arrays,
)
from vio_bench.learned.weight_average import WeightAverage, check_decay

log = logging.getLogger(__name__)

# model fields that only add a zero-initialised head: ``--init-weights`` may start from a
# model without it (the head then starts at zero and the rest is loaded)
ADDED_HEAD_FIELDS = ("gyro_align", "align_gain")
# model fields that only add zero-initialised input weights (the far frame's channel)
ADDED_INPUT_FIELDS = ("far_frame_gap", "far_gain")

CURVE_FIELDS = ("epoch", "step", "windows", "elapsed_s", "progress", "lr_pose", "lr_f2f",
                "train_f2f", "train_pose", "val_ate_m", "val_rot_deg")


@dataclass(frozen=True)
class TrainOptions:
    """Optimisation settings (defaults: the ``small`` preset on two CPU cores).

    Attributes:
        loss: ``f2f``, ``se3`` (full SE(3) pose) or ``joint``.
        joint_mode: ``two-step`` or ``weighted-sum`` (see :mod:`vio_bench.learned.losses`).
        origin: SE(3) loss origin, ``window`` or ``sequence``.
        augment: augmentation range spec (``"none"``: none).
        augment_every: draw a perturbation per ``sequence`` pass or per ``window``.
        epochs, minutes, steps: budget (``None``: unbounded; at least one must be set;
            training stops at whichever ends first). A budget in iterations (``steps``)
            reproduces on any machine; one in minutes does not.
        batch_size, window: lanes and pairs per window.
        lr, ratio_start, ratio_end: ``λ1 + λ2`` and the ``λ2/λ1`` schedule. The paper gives
            no rate; 1e-3 does not even over-fit one 30 s sequence with the ``small`` preset
            (the f2f loss swings 0.02-0.06 from pass to pass for 45 passes), 1e-4 brings it
            from 0.05 to 0.005 in 75 passes.
        alpha, beta: loss weights of rotation and translation.
        rms_alpha, rms_eps, clip_grad_norm: RMSProp smoothing/epsilon, gradient clipping.
        optimizer: ``rmsprop`` (the paper's) or ``adam`` (a departure, see
            :func:`~vio_bench.learned.losses.make_optimizer`).
        seed: seeds torch and every random draw of training.
        threads: torch CPU threads.
        init_encoder: encoder weights to start from (a flow-pretraining checkpoint or a
            FlowNetS checkpoint), or ``None``.
        init_weights: a whole VINet/VNet checkpoint of the same architecture to start from
            (continue a training run or fine-tune a shipped model on other data), or
            ``None``. The optimiser state and the λ2/λ1 schedule start afresh (for a plain
            continuation set ``ratio_start`` to the run's ``ratio_end``).
        val_chunk: pairs per forward call in validation.
        val_every_steps: also validate (and checkpoint) every this many steps within an epoch
            (``None``: at the end of each epoch only).
        imu_bias: what comes off the IMU samples of training and validation: ``none`` (the
            raw samples; the shipped ``vinet-aug`` and ``vnet``), ``gyro`` or ``imu`` (the
            ground-truth initial biases, as the learned estimators' ``imu_bias`` parameter
            takes them off; ``vinet``'s last stage).
        ema_decay: validate and checkpoint an exponential moving average of the weights
            with this decay per step (:mod:`vio_bench.learned.weight_average`), or ``None``
            for the raw weights (the shipped ``vinet-aug`` and ``vnet``; ``vinet``'s last
            stages used ``0.998``).
        keep_checkpoints: also write every validated checkpoint as ``OUT/NAME-stepN.pt`` (+
            its card), so that a checkpoint chosen later by another measure than the
            training validation stays on disk.
        load_workers: processes that render the training frames before training starts
            (1: this process); the frames, and so the run, do not depend on it.
    """

    loss: str = "joint"
    joint_mode: str = "two-step"
    origin: str = "window"
    augment: str = "none"
    augment_every: str = "sequence"
    epochs: int | None = None
    minutes: float | None = 40.0
    steps: int | None = None
    batch_size: int = 8
    window: int = 16
    lr: float = 1e-4
    ratio_start: float = 100.0
    ratio_end: float = 0.1
    alpha: float = 1.0
    beta: float = 1.0
    rms_alpha: float = 0.99
    rms_eps: float = 1e-6
    clip_grad_norm: float = 5.0
    optimizer: str = "rmsprop"
    seed: int = 0
    threads: int = 2
    init_encoder: str | None = None
    init_weights: str | None = None
    val_chunk: int = 64
    val_every_steps: int | None = None
    imu_bias: str = "none"
    ema_decay: float | None = None
    keep_checkpoints: bool = False
    load_workers: int = 1

    def __post_init__(self) -> None:
        checks = ((self.loss, LOSS_MODES, "loss"), (self.joint_mode, JOINT_MODES, "joint_mode"),
                  (self.origin, ORIGINS, "origin"), (self.optimizer, OPTIMIZERS, "optimizer"),
                  (self.augment_every, AUGMENT_EVERY, "augment_every"))
        for value, allowed, what in checks:
            if value not in allowed:
                raise ConfigError(f"{what} '{value}': expected one of {', '.join(allowed)}")
        if self.epochs is None and self.minutes is None and self.steps is None:
            raise ConfigError("give epochs, minutes or steps as the training budget")
        if self.steps is not None and self.steps < 1:
            raise ConfigError(f"steps must be >= 1, got {self.steps}")
        if self.epochs is not None and self.epochs < 1:
            raise ConfigError(f"epochs must be >= 1, got {self.epochs}")
        check_imu_bias_mode(self.imu_bias, "training option")
        check_decay(self.ema_decay)
        if not isinstance(self.keep_checkpoints, bool):
            raise ConfigError(f"keep_checkpoints: expected true or false, got "
                              f"{self.keep_checkpoints!r}")
        if (not isinstance(self.load_workers, int) or isinstance(self.load_workers, bool)
                or self.load_workers < 1):
            raise ConfigError(f"load_workers must be an integer >= 1, got {self.load_workers!r}")
        if self.val_every_steps is not None and self.val_every_steps < 1:
            raise ConfigError(f"val_every_steps must be >= 1, got {self.val_every_steps}")
        if self.minutes is not None and not self.minutes > 0:
            raise ConfigError(f"minutes must be > 0, got {self.minutes}")
        if self.init_encoder and self.init_weights:
            raise ConfigError("give init_encoder or init_weights, not both (the whole "
                              "checkpoint already holds an encoder)")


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


def _progress(step: int, elapsed: float, total_steps: int | None, minutes: float | None) -> float:
    p = 0.0
    if total_steps:
        p = max(p, step / total_steps)
    if minutes:
        p = max(p, elapsed / (60.0 * minutes))
    return p


def start_record(opts: TrainOptions) -> dict[str, str | None]:
    """How a model card names the weights a run started from: each file's name and SHA-256,
    not its path (a card travels with the weights; a path means something on one machine)."""
    from vio_bench.learned.checkpoint import file_sha256

    rec: dict[str, str | None] = {}
    for key in ("init_encoder", "init_weights"):
        path = getattr(opts, key)
        rec[key] = Path(path).name if path else None
        rec[f"{key}_sha256"] = file_sha256(Path(path)) if path else None
    return rec


def _init_weights(model, path: str) -> str:
    from vio_bench.learned.checkpoint import load_checkpoint
    from vio_bench.learned.model import with_far_channel

    source, _ = load_checkpoint(path)
    diff = sorted(k for k, v in model.cfg.to_dict().items() if source.cfg.to_dict().get(k) != v)
    if set(diff) - set(ADDED_HEAD_FIELDS) - set(ADDED_INPUT_FIELDS):
        raise ConfigError(f"init_weights {path}: a different model (fields differ: "
                          f"{', '.join(diff)}); start it with the same preset, kind and "
                          f"--model options")
    far_diff = [k for k in diff if k in ADDED_INPUT_FIELDS]
    if far_diff:  # from a model without the far frame: its channel starts at zero
        if source.cfg.far_frame_gap != 0:
            raise ConfigError(f"init_weights {path}: a far-frame model whose "
                              f"{', '.join(far_diff)} differ from this model's; start from "
                              f"the same far-frame settings or from a model without them")
        diff = [k for k in diff if k not in ADDED_INPUT_FIELDS]
        state = with_far_channel(source.state_dict(), model.encoder, "encoder.")
        log.info("init_weights %s: the far-frame input channel starts at zero", path)
    else:
        state = source.state_dict()
    if diff:  # a model without the gyro alignment: every weight but the new head's
        if source.cfg.gyro_align != "none":
            raise ConfigError(f"init_weights {path}: its gyro_align '{source.cfg.gyro_align}' "
                              f"differs from this model's '{model.cfg.gyro_align}'")
        missing, unexpected = model.load_state_dict(state, strict=False)
        if unexpected or any(not k.startswith("align_head.") for k in missing):
            raise ConfigError(f"init_weights {path}: weights do not match "
                              f"(missing {missing}, unexpected {unexpected})")
        log.info("init_weights %s: every weight but the new gyro alignment head", path)
        return "checkpoint"
    model.load_state_dict(state)
    return "checkpoint"


def _init_encoder(model, path: str) -> str:
    from vio_bench.learned.checkpoint import card_path, read_card

    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"init_encoder: file not found: {p}")
    if card_path(p).is_file() and read_card(p).get("kind") == "flow":
        from vio_bench.learned.flow_pretrain import load_pretrained_encoder

        load_pretrained_encoder(model.encoder, p)
        return "flow-pretrain"
    from vio_bench.learned.flownet_import import import_flownet

    import_flownet(model.encoder, p, model.cfg)
    return "flownets"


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

    state = state.detach().reset(batch.reset)
    pred, new_state = model(**batch_inputs(batch), state=state)
    xi_gt, T_gt = window_targets(batch.T_W_I, batch.T_W_origin, origin)
    T_pred = predicted_poses(pred.poses, state.pose, origin)
    l_f2f = f2f_loss(pred.xi, xi_gt, weights)
    l_pose = pose_loss(T_pred, T_gt, weights)
    if not (torch.isfinite(l_f2f) and torch.isfinite(l_pose)):
        raise FloatingPointError("non-finite training loss")
    updater.step(l_pose, l_f2f, progress)
    return new_state, (float(l_f2f.detach()), float(l_pose.detach()))


def train_model(model, spec: DataSpec, opts: TrainOptions, out: Path | str, name: str,
                extra_card: dict[str, Any] | None = None) -> TrainResult:
    """Train ``model`` in place on ``spec`` (see the module docstring).

    Args:
        model: a fresh :class:`~vio_bench.learned.model.VINet`.
        spec: training and validation data.
        opts: optimisation settings.
        out: output folder.
        name: checkpoint name (``OUT/NAME.pt``).
        extra_card: more model-card fields (e.g. the preset).

    Returns:
        the outputs and the best validation ATE.
    """
    import torch

    from vio_bench import perturb
    from vio_bench.learned.batcher import LaneBatcher
    from vio_bench.learned.checkpoint import git_revision, save_checkpoint
    from vio_bench.learned.inference import evaluate_arrays

    # the code that trains is the code of the start: the tree may change while a run goes on
    commit, dirty = git_revision()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(opts.seed)
    torch.set_num_threads(max(1, opts.threads))
    rng = np.random.default_rng(opts.seed)
    hw = model.cfg.input_hw
    init_source = "random"
    if opts.init_encoder:
        init_source = _init_encoder(model, opts.init_encoder)
    elif opts.init_weights:
        init_source = _init_weights(model, opts.init_weights)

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
    best_path, last_path = out / f"{name}.pt", out / f"{name}-last.pt"
    first = train_seqs[0]
    card_base = {
        "name": name, "git_commit": commit, "git_dirty": dirty,
        "data": {**spec.to_dict(), "input_hw": list(hw),
                 "camera_rate_hz": float(first.calib.camera_rate_hz),
                 "imu_rate_hz": float(first.calib.imu_rate_hz),
                 "augment": augment.canonical(), "augment_every": opts.augment_every},
        "training": {**asdict(opts), **start_record(opts),
                     "init_encoder_source": init_source, "steps_per_epoch": steps_per_epoch},
        "seed": opts.seed,
        **(extra_card or {}),
    }

    average = WeightAverage(model, opts.ema_decay) if opts.ema_decay else None

    def evaluated():  # the weights validated and written: the average when there is one
        return average.applied(model) if average else contextlib.nullcontext()

    def validate() -> dict:
        with evaluated():
            v = evaluate_arrays(model, val_arrays, opts.val_chunk)
        model.train()
        return v

    def write_row(f, row: dict) -> None:
        csv.DictWriter(f, CURVE_FIELDS).writerow({k: row.get(k, "") for k in CURVE_FIELDS})
        f.flush()

    start = time.perf_counter()
    best = math.inf
    step = epoch = 0
    state = model.initial_state(opts.batch_size)
    with open(curves, "w", newline="") as f:
        csv.DictWriter(f, CURVE_FIELDS).writeheader()
        v0 = validate()
        write_row(f, {"epoch": 0, "step": 0, "windows": 0, "elapsed_s": 0.0, "progress": 0.0,
                      "val_ate_m": v0["ate_m"], "val_rot_deg": v0["rot_deg"]})
        log.info("epoch 0: validation ATE %.3f m", v0["ate_m"])
        done = False
        sums, n = np.zeros(2), 0
        last_eval_step = 0

        def evaluate_and_save() -> None:
            nonlocal best, sums, n, last_eval_step
            last_eval_step = step
            elapsed = time.perf_counter() - start
            v = validate()
            prog = _progress(step, elapsed, total_steps, opts.minutes)
            lam1, lam2 = updater.rates(prog)
            row = {"epoch": epoch, "step": step, "windows": step * opts.batch_size,
                   "elapsed_s": round(elapsed, 2), "progress": round(prog, 4),
                   "lr_pose": lam1, "lr_f2f": lam2, "train_f2f": sums[0] / n,
                   "train_pose": sums[1] / n, "val_ate_m": v["ate_m"], "val_rot_deg": v["rot_deg"]}
            write_row(f, row)
            log.info("epoch %d step %d: f2f %.4f pose %.4f val ATE %.3f m (%.0f s)", epoch, step,
                     row["train_f2f"], row["train_pose"], v["ate_m"], elapsed)
            card = {**card_base, "validation": v,
                    "progress": {"epoch": epoch, "step": step, "elapsed_s": elapsed},
                    "curves": curves.name}
            with evaluated():
                save_checkpoint(model, last_path, card)
                if opts.keep_checkpoints:
                    save_checkpoint(model, out / f"{name}-step{step}.pt", card)
                if v["ate_m"] < best or not best_path.exists():
                    best = min(best, v["ate_m"])
                    save_checkpoint(model, best_path, card)
            sums, n = np.zeros(2), 0

        while not done:
            model.train()
            ran = 0
            for _ in range(steps_per_epoch):
                progress = _progress(step, time.perf_counter() - start, total_steps, opts.minutes)
                if progress >= 1.0:
                    done = True
                    break
                batch = batcher.next_batch()
                state, (lf, lp) = train_step(model, batch, state, updater, weights,
                                             opts.origin, progress)
                if average:
                    average.update(model)
                sums += (lf, lp)
                n += 1
                ran += 1
                step += 1
                if opts.val_every_steps and step % opts.val_every_steps == 0 \
                        and ran < steps_per_epoch:
                    evaluate_and_save()
                    model.train()
            if ran == 0:
                break
            epoch += 1
            if step != last_eval_step:  # not just validated within the epoch
                evaluate_and_save()
            if opts.epochs is not None and epoch >= opts.epochs:
                done = True
    return TrainResult(best_path, last_path, curves, best, epoch, step,
                       time.perf_counter() - start)


def train_main(
    kind: str,
    preset: str = "small",
    dataset: str = "synthetic:euroc-like",
    out: Path | str = "vio-bench-train",
    loss: str = "joint",
    augment: str = "none",
    epochs: int | None = None,
    minutes: float | None = 40.0,
    seed: int = 0,
    *,
    name: str | None = None,
    n_train: int = 48,
    n_val: int = 4,
    train_sequences: list[str] | None = None,
    val_sequences: list[str] | None = None,
    train_duration_s: float | None = 30.0,
    val_duration_s: float | None = 30.0,
    model_options: dict[str, Any] | None = None,
    **options: Any,
) -> TrainResult:
    """Train ``vinet`` or ``vnet`` (the CLI's ``vio-bench train vinet|vnet``).

    Args:
        kind: ``"vinet"`` or ``"vnet"``.
        preset: model preset (``paper``, ``small``, ``tiny``).
        dataset: dataset spec without a split (``synthetic:euroc-like``); other datasets need
            ``train_sequences`` and ``val_sequences``.
        out: output folder.
        loss: ``f2f``, ``se3`` (full SE(3) pose) or ``joint``.
        augment: augmentation range spec, e.g. ``"rot=0:20deg,dt=0:50ms"``.
        epochs, minutes: training budget (whichever ends first).
        seed: training seed.
        name: checkpoint name; default ``kind`` plus ``-aug`` when augmenting.
        n_train, n_val: synthetic split sizes (sequences ``train-0..``, ``val-0..``).
        train_sequences, val_sequences: explicit sequence names (override ``n_train``/``n_val``).
        train_duration_s, val_duration_s: synthetic sequence lengths (``None``: 60 s).
        model_options: overrides of the preset's :class:`~vio_bench.learned.config.ModelConfig`.
        options: further :class:`TrainOptions` fields (``batch_size``, ``window``, ``lr``...).

    Returns:
        :class:`TrainResult`.
    """
    from vio_bench import perturb
    from vio_bench.learned.config import preset_config
    from vio_bench.learned.model import VINet

    unknown = set(options) - set(TrainOptions.__dataclass_fields__)
    if unknown:
        raise ConfigError(f"unknown training option(s): {', '.join(sorted(unknown))}")
    opts = TrainOptions(loss=loss, augment=augment, epochs=epochs, minutes=minutes, seed=seed,
                        **options)
    cfg = preset_config(preset, kind, **(model_options or {}))
    if dataset.partition(":")[0] == "synthetic":
        spec = synthetic_spec(dataset, n_train, n_val, train_duration_s, val_duration_s)
        if train_sequences or val_sequences:
            spec = DataSpec(dataset, tuple(train_sequences or spec.train),
                            tuple(val_sequences or spec.val), train_duration_s, val_duration_s)
    else:
        spec = DataSpec(dataset, tuple(train_sequences or ()), tuple(val_sequences or ()),
                        None, None)
    if name is None:
        name = kind + ("" if perturb.parse_augment(augment).is_empty else "-aug")
    import torch

    torch.manual_seed(seed)
    model = VINet(cfg)
    return train_model(model, spec, opts, out, name, {"preset": preset})
