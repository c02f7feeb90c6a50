"""The paper's two losses and its joint-training update (Algorithm 1) with the λ2/λ1 schedule.

- Frame-to-frame (F-2-F) se(3) loss: ``L_se3 = mean_k α |ω_k - ω̂_k| + β |v_k - v̂_k|`` on the
  network's se(3) outputs against ``log(T_I(k-1)_I(k))`` of the ground truth.
- Full-pose SE(3) loss: ``L_SE3 = mean_k α |q_k - q̂_k| + β |p_k - p̂_k|`` on the composed poses
  (quaternion distance up to sign, since ``q`` and ``-q`` are one rotation). The poses are
  relative to the window's first frame (``origin="window"``, default: the BPTT unroll is the
  "sequence" whose start the paper composes from) or to the start of the lane's pass
  (``origin="sequence"``; earlier windows then enter only through the carried, detached pose).

The norms are Euclidean, not squared, as in the paper (smoothed by ``eps`` so the gradient
exists at 0); α, β are not published: defaults 1, 1 (per-frame rotations in rad and motions in
m are of similar size at 20 Hz).

Joint training (Algorithm 1): each iteration updates ``w^{1:n}`` (all weights) with
``λ1 ∂L_SE3/∂w`` and ``w^{1:j}`` (the weights of the layers up to the se(3) output) with
``λ2 ∂L_se3/∂w``. The composition layer is parameter-free and last, so both sets hold every
weight; what differs is the loss, the rate and, here, the optimiser state: ``mode="two-step"``
(default) keeps two RMSProp optimisers (each with its own running mean square, so each loss's
step size is set by its own rate) and applies the two updates one after the other; both
gradients come from the same forward pass (Algorithm 1 read literally would evaluate the
second at the once-updated weights, a second forward pass for an O(λ1) difference).
``mode="weighted-sum"`` is the cheaper approximation: one optimiser on
``(λ1 L_SE3 + λ2 L_se3) / (λ1 + λ2)`` at rate ``λ1 + λ2``. The ratio ``r = λ2/λ1`` falls
log-linearly from ``ratio_start`` (≈100) to ``ratio_end`` (≈0.1) over training, with
``λ1 + λ2 = lr`` throughout.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from vio_bench.core.errors import ConfigError
from vio_bench.learned import geometry as lie

LOSS_MODES = ("f2f", "se3", "joint")
JOINT_MODES = ("two-step", "weighted-sum")
ORIGINS = ("window", "sequence")


@dataclass(frozen=True)
class LossWeights:
    """``alpha`` (rotation), ``beta`` (translation) and the norm's smoothing ``eps``."""

    alpha: float = 1.0
    beta: float = 1.0
    eps: float = 1e-6


def _norm(x: torch.Tensor, eps: float) -> torch.Tensor:
    return torch.sqrt((x * x).sum(-1) + eps * eps)


def f2f_loss(xi_pred: torch.Tensor, xi_gt: torch.Tensor, w: LossWeights) -> torch.Tensor:
    """F-2-F se(3) loss.

    Args:
        xi_pred, xi_gt: ``(B, T, 6)`` ``(omega, v)``.
        w: weights.

    Returns:
        scalar: mean over ``B, T`` of ``alpha |omega - omega_gt| + beta |v - v_gt|``.
    """
    d = xi_pred - xi_gt.to(xi_pred.dtype)
    return (w.alpha * _norm(d[..., :3], w.eps) + w.beta * _norm(d[..., 3:], w.eps)).mean()


def pose_loss(T_pred: torch.Tensor, T_gt: torch.Tensor, w: LossWeights) -> torch.Tensor:
    """Full SE(3) pose loss on quaternion and translation.

    Args:
        T_pred, T_gt: ``(B, T, 4, 4)`` poses relative to the same origin.

    Returns:
        scalar: mean of ``alpha |q - q_gt| (up to sign) + beta |p - p_gt|``.
    """
    T_gt = T_gt.to(T_pred.dtype)
    q_p = lie.matrix_to_quat(T_pred[..., :3, :3])
    q_g = lie.matrix_to_quat(T_gt[..., :3, :3])
    dq = torch.sqrt(lie.quat_distance(q_p, q_g) ** 2 + w.eps * w.eps)
    dp = _norm(T_pred[..., :3, 3] - T_gt[..., :3, 3], w.eps)
    return (w.alpha * dq + w.beta * dp).mean()


def window_targets(
    T_W_I: torch.Tensor, T_W_origin: torch.Tensor | None, origin: str = "window"
) -> tuple[torch.Tensor, torch.Tensor]:
    """Ground-truth se(3) increments and poses of a window.

    Args:
        T_W_I: ``(B, T + 1, 4, 4)`` ground truth at the window's frames.
        T_W_origin: ``(B, 4, 4)`` ground truth at each lane's pass origin (``"sequence"``).
        origin: ``"window"`` or ``"sequence"``.

    Returns:
        ``(xi_gt (B, T, 6), T_gt (B, T, 4, 4))``.
    """
    xi = lie.se3_log(lie.relative(T_W_I[:, :-1], T_W_I[:, 1:]))
    if origin == "window":
        ref = T_W_I[:, :1]
    elif origin == "sequence":
        if T_W_origin is None:
            raise ValueError("origin='sequence' needs T_W_origin")
        ref = T_W_origin[:, None]
    else:
        raise ConfigError(f"unknown pose-loss origin '{origin}'; known: {', '.join(ORIGINS)}")
    return xi, lie.relative(ref, T_W_I[:, 1:])


def predicted_poses(poses: torch.Tensor, pose_at_start: torch.Tensor, origin: str) -> torch.Tensor:
    """The model's composed poses expressed from the loss's origin.

    Args:
        poses: ``(B, T, 4, 4)`` ``T_I0_I(k)`` (from the pass origin ``I0``).
        pose_at_start: ``(B, 4, 4)`` the carried pose at the window start (detached).
        origin: ``"window"`` (re-expressed from the window's first frame) or ``"sequence"``.
    """
    if origin == "sequence":
        return poses
    return lie.relative(pose_at_start[:, None], poses)


@dataclass(frozen=True)
class JointSchedule:
    """Rates of the joint update: ``λ2/λ1`` from ``ratio_start`` to ``ratio_end``, log-linear.

    Attributes:
        lr: ``λ1 + λ2``.
        ratio_start, ratio_end: ``λ2/λ1`` at progress 0 and 1.
    """

    lr: float
    ratio_start: float = 100.0
    ratio_end: float = 0.1

    def ratio(self, progress: float) -> float:
        u = min(max(float(progress), 0.0), 1.0)
        return math.exp((1 - u) * math.log(self.ratio_start) + u * math.log(self.ratio_end))

    def rates(self, progress: float) -> tuple[float, float]:
        """``(λ1 for L_SE3, λ2 for L_se3)`` at ``progress`` in ``[0, 1]``."""
        r = self.ratio(progress)
        return self.lr / (1.0 + r), self.lr * r / (1.0 + r)


OPTIMIZERS = ("rmsprop", "adam")


def rmsprop(params: list[torch.nn.Parameter], lr: float, alpha: float = 0.99,
            eps: float = 1e-6) -> torch.optim.RMSprop:
    """The paper's optimiser: SGD with an RMSProp adaptive rate."""
    return torch.optim.RMSprop(params, lr=lr, alpha=alpha, eps=eps)


def make_optimizer(kind: str, params: list[torch.nn.Parameter], lr: float,
                   rms_alpha: float = 0.99, eps: float = 1e-6) -> torch.optim.Optimizer:
    """``rmsprop`` (the paper's) or ``adam`` (a departure: RMSProp's rate with momentum and bias
    correction; ``rms_alpha`` is its second-moment decay, its first-moment decay is 0.9)."""
    if kind == "rmsprop":
        return rmsprop(params, lr, rms_alpha, eps)
    if kind == "adam":
        return torch.optim.Adam(params, lr=lr, betas=(0.9, rms_alpha), eps=eps)
    raise ConfigError(f"unknown optimizer '{kind}'; known: {', '.join(OPTIMIZERS)}")


class Updater:
    """One weight update per iteration for ``loss`` ``f2f``, ``se3`` (full pose) or ``joint``.

    Args:
        model: a :class:`~vio_bench.learned.model.VINet`.
        loss: one of :data:`LOSS_MODES`.
        schedule: rates (only ``lr`` is used outside ``joint``).
        joint_mode: one of :data:`JOINT_MODES`.
        clip_grad_norm: clip each gradient to this norm (``0``: no clipping).
        rms_alpha, rms_eps: RMSProp smoothing and epsilon (Adam: second-moment decay, epsilon).
        optimizer: one of :data:`OPTIMIZERS`.
    """

    def __init__(self, model: torch.nn.Module, loss: str, schedule: JointSchedule,
                 joint_mode: str = "two-step", clip_grad_norm: float = 5.0,
                 rms_alpha: float = 0.99, rms_eps: float = 1e-6,
                 optimizer: str = "rmsprop") -> None:
        if loss not in LOSS_MODES:
            raise ConfigError(f"unknown loss '{loss}'; known: {', '.join(LOSS_MODES)}")
        if joint_mode not in JOINT_MODES:
            raise ConfigError(f"unknown joint mode '{joint_mode}'; known: {', '.join(JOINT_MODES)}")
        self.loss, self.schedule, self.joint_mode = loss, schedule, joint_mode
        self.clip = float(clip_grad_norm)
        self.all_params = [p for p in model.parameters() if p.requires_grad]
        pre = {id(p) for p in model.pre_composition_parameters()}
        self.pre_params = [p for p in self.all_params if id(p) in pre]
        self.opt_pose = self.opt_f2f = None
        if loss == "se3" or (loss == "joint" and joint_mode == "two-step"):
            self.opt_pose = make_optimizer(optimizer, self.all_params, schedule.lr, rms_alpha,
                                           rms_eps)
        if loss in ("f2f", "joint"):
            self.opt_f2f = make_optimizer(optimizer, self.pre_params, schedule.lr, rms_alpha,
                                          rms_eps)

    def state_dict(self) -> dict:
        """The optimisers' states (to continue a run)."""
        return {"pose": None if self.opt_pose is None else self.opt_pose.state_dict(),
                "f2f": None if self.opt_f2f is None else self.opt_f2f.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        """Continue from :meth:`state_dict`'s values."""
        for key, opt in (("pose", self.opt_pose), ("f2f", self.opt_f2f)):
            if (opt is None) != (state.get(key) is None):
                raise ConfigError(f"the saved run has {'no ' if state.get(key) is None else ''}"
                                  f"'{key}' optimiser and this one "
                                  f"{'has' if opt is not None else 'has none'}")
            if opt is not None:
                opt.load_state_dict(state[key])

    def rates(self, progress: float) -> tuple[float, float]:
        """``(λ1, λ2)`` in use at ``progress`` (the unused one is 0)."""
        if self.loss == "f2f":
            return 0.0, self.schedule.lr
        if self.loss == "se3":
            return self.schedule.lr, 0.0
        return self.schedule.rates(progress)

    def _grads(self, params: list, loss: torch.Tensor, retain: bool) -> list[torch.Tensor]:
        grads = torch.autograd.grad(loss, params, retain_graph=retain, allow_unused=True)
        return [torch.zeros_like(p) if g is None else g for p, g in zip(params, grads, strict=True)]

    def _apply(self, opt: torch.optim.Optimizer, params: list, grads: list[torch.Tensor],
               lr: float) -> None:
        for p, g in zip(params, grads, strict=True):
            p.grad = g
        if self.clip > 0:
            torch.nn.utils.clip_grad_norm_(params, self.clip)
        for group in opt.param_groups:
            group["lr"] = lr
        opt.step()
        for p in params:
            p.grad = None

    def step(self, l_pose: torch.Tensor, l_f2f: torch.Tensor, progress: float) -> None:
        """Update the weights from the two losses of one forward pass.

        In ``joint``/``two-step`` both gradients are taken before either update is applied.
        """
        lam1, lam2 = self.rates(progress)
        if self.loss == "f2f":
            self._apply(self.opt_f2f, self.pre_params,
                        self._grads(self.pre_params, l_f2f, False), lam2)
        elif self.loss == "se3":
            self._apply(self.opt_pose, self.all_params,
                        self._grads(self.all_params, l_pose, False), lam1)
        elif self.joint_mode == "two-step":
            g_pose = self._grads(self.all_params, l_pose, True)
            g_f2f = self._grads(self.pre_params, l_f2f, False)
            self._apply(self.opt_pose, self.all_params, g_pose, lam1)
            self._apply(self.opt_f2f, self.pre_params, g_f2f, lam2)
        else:
            combined = (lam1 * l_pose + lam2 * l_f2f) / (lam1 + lam2)
            self._apply(self.opt_f2f, self.pre_params,
                        self._grads(self.pre_params, combined, False), lam1 + lam2)
