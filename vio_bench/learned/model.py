"""VINet: FlowNetS-style encoder, multi-rate IMU LSTM, core LSTM with pose feedback, se(3) head,
differentiable SE(3) exponential and a parameter-free SE(3) composition layer.

One forward call processes a window of ``T`` frame pairs of ``B`` independent sequences and
returns the state to carry into the next window (stateful truncated BPTT, the paper's Fig. 3);
a run frame by frame (``T = 1``) with the state carried gives the same outputs as one long
window (tested). The model is causal: the outputs for pair ``k`` depend only on frames
``<= k`` and on IMU samples up to frame ``k``.

Convention: the network predicts the IMU (body) frame's motion. Output ``xi[:, k]`` is the
se(3) log of ``T_I(k-1)_I(k)`` ordered ``(omega, v)``; ``poses[:, k] = T_I0_I(k)``, composed on
the right from the state's pose (``T_I0_I(k) = T_I0_I(k-1) @ exp(xi_k)``), where ``I0`` is the
body frame at the window's origin (identity at a reset). Ground truth being ``T_W_I``, the
world pose is ``T_W_I0 @ poses``.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn
from torch.nn.utils.rnn import pack_padded_sequence, pad_packed_sequence

from vio_bench.learned import far_frame
from vio_bench.learned import geometry as lie
from vio_bench.learned.config import ModelConfig
from vio_bench.learned.far_frame import FarState


@dataclass(frozen=True, eq=False)
class VINetState:
    """Recurrent state carried between windows.

    Attributes:
        core: ``(h, c)`` of the core LSTM, each ``(layers, B, hidden)``.
        imu: ``(h, c)`` of the IMU LSTM, or ``None`` without an IMU branch.
        pose: ``(B, 4, 4)`` float64 composed pose ``T_I0_I`` at the last frame.
        accel_sum: ``(B, 3)`` float64 sum of the accelerometer samples since the start
            (``gyro_align = "gravity"`` only, else ``None``).
        velocity: ``(B, 3)`` float64 velocity in the body frame at the last frame, m/s
            (``imu_translation`` only, else ``None``).
        gravity: ``(B, 3)`` float64 gravity in the start frame ``I0``, m/s^2
            (``imu_translation`` only).
        far: the far frame's history (``far_gap`` only; ``None`` before the first window).
    """

    core: tuple[torch.Tensor, torch.Tensor]
    imu: tuple[torch.Tensor, torch.Tensor] | None
    pose: torch.Tensor
    accel_sum: torch.Tensor | None = None
    velocity: torch.Tensor | None = None
    gravity: torch.Tensor | None = None
    far: FarState | None = None

    def detach(self) -> VINetState:
        """The same values cut from the autograd graph (the BPTT truncation point)."""
        imu = None if self.imu is None else (self.imu[0].detach(), self.imu[1].detach())

        def d(x: torch.Tensor | None) -> torch.Tensor | None:
            return None if x is None else x.detach()

        return VINetState((self.core[0].detach(), self.core[1].detach()), imu,
                          self.pose.detach(), d(self.accel_sum), d(self.velocity),
                          d(self.gravity), None if self.far is None else self.far.detach())

    def reset(self, mask: torch.Tensor, velocity: torch.Tensor | None = None,
              gravity: torch.Tensor | None = None) -> VINetState:
        """Zero LSTM states and identity pose for the lanes where ``mask`` ``(B,)`` is true;
        their far-frame history (``far_gap``) is marked unset.

        With ``imu_translation`` those lanes start from ``velocity`` and ``gravity``
        ``(B, 3)`` (body frame at the new start), which must then be given.
        """
        keep = (~mask.bool()).to(self.core[0].dtype)[None, :, None]

        def z(pair: tuple[torch.Tensor, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
            return pair[0] * keep, pair[1] * keep

        eye = lie.identity((mask.shape[0],), self.pose.dtype, self.pose.device)
        pose = torch.where(mask.bool()[:, None, None], eye, self.pose)
        acc = None
        if self.accel_sum is not None:
            acc = self.accel_sum * (~mask.bool()).to(self.accel_sum.dtype)[:, None]
        vel, grav = self.velocity, self.gravity
        if vel is not None and bool(mask.any()):
            if velocity is None or gravity is None:
                raise ValueError("imu_translation: a reset needs the start velocity and gravity")
            m = mask.bool()[:, None]
            vel = torch.where(m, velocity.to(vel), vel)
            grav = torch.where(m, gravity.to(grav), grav)
        far = None if self.far is None else self.far.reset(mask)
        return VINetState(z(self.core), None if self.imu is None else z(self.imu), pose, acc,
                          vel, grav, far)


@dataclass(frozen=True, eq=False)
class VINetOutput:
    """Outputs of one window.

    Attributes:
        xi: ``(B, T, 6)`` predicted se(3) ``log(T_I(k-1)_I(k))``, ``(omega [rad], v [m])``.
        poses: ``(B, T, 4, 4)`` float64 composed ``T_I0_I(k)``.
        align: ``(B, T, 3)`` the learned gyro alignment ``log(R_a)`` (rad) at each pair, or
            ``None`` without ``gyro_align``.
    """

    xi: torch.Tensor
    poses: torch.Tensor
    align: torch.Tensor | None = None


class FlowEncoder(nn.Module):
    """FlowNetS-style encoder: named ``Conv2d + LeakyReLU(0.1)`` blocks (``conv1.0.weight``...)."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        cin = cfg.in_channels
        for spec in cfg.encoder:
            conv = nn.Conv2d(cin, spec.out_channels, spec.kernel, spec.stride,
                             padding=(spec.kernel - 1) // 2, bias=True)
            self.add_module(spec.name, nn.Sequential(conv, nn.LeakyReLU(0.1)))
            cin = spec.out_channels
        self.names = [spec.name for spec in cfg.encoder]

    def forward(self, x: torch.Tensor, return_all: bool = False):
        """``(N, C, H, W) -> (N, C', H', W')``; with ``return_all`` every layer's map by name."""
        maps = {}
        for name in self.names:
            x = getattr(self, name)(x)
            maps[name] = x
        return maps if return_all else x


class SE3Composition(nn.Module):
    """Parameter-free layer: ``T_k = T_(k-1) @ exp(xi_k)`` in float64 (no drift in float32)."""

    def forward(self, pose: torch.Tensor, xi: torch.Tensor) -> torch.Tensor:
        return lie.compose(pose, lie.se3_exp(xi.to(pose.dtype)))


class VINet(nn.Module):
    """The VINet family (``cfg.kind``: ``vinet`` with the IMU branch, ``vnet`` without).

    Args:
        cfg: the architecture (:func:`vio_bench.learned.config.preset_config`).
    """

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.encoder = FlowEncoder(cfg)
        c, h, w = cfg.feature_shape()
        self.visual_dim = c * h * w
        self.dropout = nn.Dropout(cfg.feature_dropout)
        core_in = self.visual_dim
        if cfg.use_imu:
            self.imu_lstm = nn.LSTM(6, cfg.imu_hidden, cfg.imu_layers, batch_first=True)
            core_in += cfg.imu_hidden
        self.feedback_dim = 7 if cfg.pose_feedback == "pose" else 0
        core_in += self.feedback_dim
        self.core_lstm = nn.LSTM(core_in, cfg.core_hidden, cfg.core_layers, batch_first=True)
        self.head = nn.Linear(cfg.core_hidden, 6)
        if cfg.gyro_align == "gravity":
            self.align_head = nn.Linear(3, 3)
        if cfg.imu_translation:  # gains s (translation blend) and c (velocity correction)
            self.imu_gain_head = nn.Linear(cfg.core_hidden, 6)
        if cfg.far_gap:  # the far pair's correction of the model's own far-gap displacement
            self.far_head = nn.Sequential(nn.Linear(self.visual_dim + 3, cfg.far_hidden),
                                          nn.LeakyReLU(0.1), nn.Linear(cfg.far_hidden, 3))
            self.far_scale_m = cfg.far_gap * cfg.head_scale[1]
        self.composition = SE3Composition()
        scale = [cfg.head_scale[0]] * 3 + [cfg.head_scale[1]] * 3
        self.register_buffer("head_scale", torch.tensor(scale), persistent=False)
        imu_div = [cfg.imu_scale[0]] * 3 + [cfg.imu_scale[1]] * 3
        self.register_buffer("imu_div", torch.tensor(imu_div), persistent=False)
        self._init_weights()

    def _init_weights(self) -> None:
        for m in self.encoder.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, a=0.1)
                nn.init.zeros_(m.bias)
        nn.init.normal_(self.head.weight, std=1e-3)
        nn.init.zeros_(self.head.bias)
        if self.cfg.gyro_align == "gravity":  # starts as no alignment
            nn.init.zeros_(self.align_head.weight)
            nn.init.zeros_(self.align_head.bias)
        if self.cfg.imu_translation:  # starts at s = c = 1/2
            nn.init.zeros_(self.imu_gain_head.weight)
            nn.init.zeros_(self.imu_gain_head.bias)
        if self.cfg.far_gap:  # starts with no correction
            nn.init.zeros_(self.far_head[2].weight)
            nn.init.zeros_(self.far_head[2].bias)

    # state ----------------------------------------------------------------------------------
    def initial_state(self, batch: int, device: torch.device | str | None = None,
                      velocity: torch.Tensor | None = None,
                      gravity: torch.Tensor | None = None) -> VINetState:
        """Zero LSTM states and identity poses for ``batch`` lanes.

        Args:
            batch: lanes.
            device: where the tensors live.
            velocity, gravity: ``(batch, 3)`` velocity (m/s) and gravity (m/s^2) in the body
                frame at the start; required with ``imu_translation``, ignored without.

        Raises:
            ValueError: ``imu_translation`` without ``velocity`` or ``gravity``.
        """
        cfg = self.cfg
        dev = device or self.head.weight.device
        zc = torch.zeros(cfg.core_layers, batch, cfg.core_hidden, device=dev)
        imu = None
        if cfg.use_imu:
            zi = torch.zeros(cfg.imu_layers, batch, cfg.imu_hidden, device=dev)
            imu = (zi, zi.clone())
        acc = None
        if cfg.gyro_align == "gravity":
            acc = torch.zeros(batch, 3, dtype=torch.float64, device=dev)
        vel = grav = None
        if cfg.imu_translation:
            if velocity is None or gravity is None:
                raise ValueError("imu_translation: the initial state needs the start velocity "
                                 "and gravity in the body frame")
            vel = torch.as_tensor(velocity, dtype=torch.float64, device=dev).reshape(batch, 3)
            grav = torch.as_tensor(gravity, dtype=torch.float64, device=dev).reshape(batch, 3)
        return VINetState((zc, zc.clone()), imu, lie.identity((batch,), torch.float64, dev), acc,
                          vel, grav)

    # branches -------------------------------------------------------------------------------
    def visual_features(self, images: torch.Tensor) -> torch.Tensor:
        """Flattened encoder maps of every consecutive frame pair.

        Args:
            images: ``(B, T + 1, H, W)`` grey frames, uint8 (0..255) or float in the same range.

        Returns:
            ``(B, T, visual_dim)``.
        """
        return self.pair_features(images[:, :-1], images[:, 1:])

    def pair_features(self, first: torch.Tensor, second: torch.Tensor) -> torch.Tensor:
        """Flattened encoder maps of frame pairs ``(first, second)``, each ``(B, T, H, W)``:
        ``(B, T, visual_dim)``."""
        B, T, H, W = first.shape
        x = torch.stack([first, second], dim=2).to(self.head.weight.dtype) / 255.0
        x = (x - self.cfg.pixel_mean) / self.cfg.pixel_std
        f = self.encoder(x.reshape(B * T, 2, H, W)).flatten(1)
        return self.dropout(f).reshape(B, T, -1)

    def imu_features(
        self, imu: torch.Tensor, imu_len: torch.Tensor,
        state: tuple[torch.Tensor, torch.Tensor],
    ) -> tuple[torch.Tensor, tuple[torch.Tensor, torch.Tensor]]:
        """The IMU LSTM's top hidden output after the last sample of each frame pair.

        Every sample of every pair is consumed (``imu_len`` of them); with
        ``imu_carry_state`` the LSTM runs over the window's samples as one stream, starting
        from ``state``, otherwise it restarts from zero at each pair. A pair without samples
        repeats the previous output.

        Args:
            imu: ``(B, T, L, 6)`` samples ``(gyro [rad/s], accel [m/s^2])``, zero-padded.
            imu_len: ``(B, T)`` int number of valid samples of each pair.
            state: ``(h, c)`` at the window start, each ``(layers, B, hidden)``.

        Returns:
            ``((B, T, hidden), (h, c))`` with the state after the window's last sample.
        """
        B, T, L, _ = imu.shape
        x = imu.to(self.head.weight.dtype) / self.imu_div
        lengths = imu_len.to(torch.long)
        valid = torch.arange(L, device=x.device)[None, None, :] < lengths[..., None]
        if not self.cfg.imu_carry_state:
            flat_len = lengths.reshape(B * T)
            packed = pack_padded_sequence(x.reshape(B * T, L, 6), flat_len.clamp(min=1).cpu(),
                                          batch_first=True, enforce_sorted=False)
            _, (h, c) = self.imu_lstm(packed)
            top = h[-1] * (flat_len > 0).to(h.dtype)[:, None]
            return top.reshape(B, T, -1), state
        # one continuous stream per lane: the valid samples in time order, then padding
        total = lengths.sum(1)
        n = max(int(total.max().item()), 1)
        pos = torch.cumsum(valid.reshape(B, T * L).to(torch.long), dim=1) - 1
        b_idx, j_idx = torch.nonzero(valid.reshape(B, T * L), as_tuple=True)
        stream = x.new_zeros(B, n, 6)
        stream[b_idx, pos[b_idx, j_idx]] = x.reshape(B, T * L, 6)[b_idx, j_idx]
        packed = pack_padded_sequence(stream, total.clamp(min=1).cpu(), batch_first=True,
                                      enforce_sorted=False)
        out, (h, c) = self.imu_lstm(packed, state)
        out, _ = pad_packed_sequence(out, batch_first=True, total_length=n)
        empty = (total == 0)[None, :, None]
        h = torch.where(empty, state[0], h)
        c = torch.where(empty, state[1], c)
        # index 0 = the carried output (no sample yet in the window), i = after sample i - 1
        ext = torch.cat([state[0][-1][:, None, :], out], dim=1)
        idx = torch.cumsum(lengths, dim=1)  # (B, T)
        feats = torch.gather(ext, 1, idx[..., None].expand(B, T, ext.shape[-1]))
        return feats, (h, c)

    # the whole model ------------------------------------------------------------------------
    def forward(
        self,
        images: torch.Tensor,
        imu: torch.Tensor | None = None,
        imu_len: torch.Tensor | None = None,
        gyro_rotvec: torch.Tensor | None = None,
        state: VINetState | None = None,
        imu_delta: torch.Tensor | None = None,
        camera: torch.Tensor | None = None,
    ) -> tuple[VINetOutput, VINetState]:
        """Run a window of ``T`` frame pairs.

        Args:
            images: ``(B, T + 1, H, W)`` frames ``k0 .. k0 + T`` at the model's input size.
            imu: ``(B, T, L, 6)`` IMU samples of each pair (``vinet`` only).
            imu_len: ``(B, T)`` valid sample counts.
            gyro_rotvec: ``(B, T, 3)`` gyro rotation integrated over each pair (rad), needed
                when ``cfg.gyro_residual``.
            state: the state carried from the previous window (``None``: fresh start; with
                ``imu_translation`` start from :meth:`initial_state` with the velocity).
            imu_delta: ``(B, T, 7)`` accelerometer integrals ``(dv, dp, dt)`` of each pair
                (``data.integrate_accel``), needed when ``cfg.imu_translation``.
            camera: ``(B, 2, 3, 3)`` ``K`` at the model input size and ``R_I_C`` of each lane
                (:func:`~vio_bench.learned.far_frame.camera_matrices`), needed when
                ``cfg.far_gap``.

        Returns:
            ``(output, state)``; ``state`` is still attached to the graph (call
            :meth:`VINetState.detach` between windows).
        """
        cfg = self.cfg
        B, T1 = images.shape[:2]
        T = T1 - 1
        if T < 1:
            raise ValueError("images must hold at least two frames (one pair)")
        if state is None:
            state = self.initial_state(B, images.device)
        parts = [self.visual_features(images)]
        imu_state = state.imu
        if cfg.use_imu:
            if imu is None or imu_len is None:
                raise ValueError("vinet needs imu and imu_len")
            feats, imu_state = self.imu_features(imu, imu_len, state.imu)
            parts.append(feats)
        if cfg.gyro_residual and gyro_rotvec is None:
            raise ValueError("gyro_residual is on: gyro_rotvec is required")
        if cfg.imu_translation and imu_delta is None:
            raise ValueError("imu_translation is on: imu_delta is required")
        vel = state.velocity
        accel_sum, align = state.accel_sum, None
        if cfg.gyro_align == "gravity":
            gyro_rotvec, align, accel_sum = self._aligned_prior(imu, imu_len, gyro_rotvec,
                                                                accel_sum)
        far_feats = far_poses = new_far = None
        if cfg.far_gap:
            far_feats, far_poses, new_far = self._far_inputs(images, gyro_rotvec, camera, state)
        x = torch.cat(parts, dim=-1)  # (B, T, D)
        hc = state.core
        pose = state.pose
        xis, poses = [], []
        out_all = None
        if self.feedback_dim == 0:
            out_all, hc = self.core_lstm(x, hc)
            raw_all = self.head(out_all) * self.head_scale
        for t in range(T):
            if out_all is None:
                fb = lie.pose_vector(pose).to(x.dtype)
                fb = torch.cat([fb[:, :3] / cfg.pose_scale_m, fb[:, 3:]], dim=-1)
                out, hc = self.core_lstm(torch.cat([x[:, t], fb], dim=-1)[:, None], hc)
                out, raw = out[:, 0], self.head(out[:, 0]) * self.head_scale
            else:
                out, raw = out_all[:, t], raw_all[:, t]
            xi = self._with_prior(raw, gyro_rotvec, t)
            if cfg.imu_translation:
                xi, vel = self._imu_translation(xi, out, pose, vel, state.gravity,
                                                imu_delta[:, t])
            if cfg.far_gap:
                xi = self._far_correction(xi, far_feats[:, t], far_poses[t], pose)
            pose = self.composition(pose, xi)
            xis.append(xi)
            poses.append(pose)
            if cfg.far_gap:
                far_poses.append(pose)
        if cfg.far_gap:
            new_far = FarState(new_far[0], new_far[1],
                               torch.stack(far_poses[-cfg.far_gap:-1], 1), new_far[2])
        output = VINetOutput(torch.stack(xis, 1), torch.stack(poses, 1), align)
        return output, VINetState(hc, imu_state, pose, accel_sum, vel, state.gravity, new_far)

    def _far_inputs(self, images: torch.Tensor, gyro_rotvec: torch.Tensor | None,
                    camera: torch.Tensor | None, state: VINetState):
        """The far pairs' features, the poses the far frames were at, and the history to carry
        (:mod:`~vio_bench.learned.far_frame`).

        Returns:
            ``(features (B, T, visual_dim), poses [N x (B, 4, 4)] at frames k0-N+1 .. k0,
            (frames, rotvec, valid) of the next history)``.
        """
        gap = self.cfg.far_gap
        if gyro_rotvec is None or camera is None:
            raise ValueError("far_gap is on: gyro_rotvec and camera are required")
        T = images.shape[1] - 1
        frames, rv, hist_poses = far_frame.full_history(gap, images, gyro_rotvec, state.pose,
                                                        state.far)
        R = far_frame.far_rotations(gap, rv, T)
        warped = far_frame.derotate(frames[:, :T], R, camera.to(images.device))
        feats = self.pair_features(warped, images[:, 1:])
        valid = torch.ones(images.shape[0], dtype=torch.bool, device=images.device)
        carry = (frames[:, -gap:-1], rv[:, -(gap - 1):].detach(), valid)
        return feats, list(hist_poses.unbind(1)), carry

    def _far_correction(self, xi: torch.Tensor, feats: torch.Tensor, T_far: torch.Tensor,
                        pose: torch.Tensor) -> torch.Tensor:
        """``xi`` with the far pair's correction: the head sees the far pair and the model's
        own displacement since the far frame (with this pair's ``xi``) and moves the pair's
        end position (:func:`~vio_bench.learned.far_frame.translation_correction`)."""
        own = far_frame.own_displacement(T_far, self.composition(pose, xi))
        inp = torch.cat([feats, (own / self.far_scale_m).to(feats.dtype)], dim=-1)
        delta = self.far_head(inp) * self.far_scale_m
        return far_frame.translation_correction(xi, delta)

    def _aligned_prior(self, imu: torch.Tensor, imu_len: torch.Tensor, gyro_rotvec: torch.Tensor,
                       accel_sum: torch.Tensor | None):
        """The gyro prior rotated by the learned alignment (``gyro_align = "gravity"``).

        At pair ``k`` the alignment ``r_k = align_gain * W u_k`` uses the direction ``u_k`` of
        the accelerometer's sum over every sample up to frame ``k`` (the state's sum plus this
        window's), so it is causal; ``exp(R_a w) = R_a exp(w) R_a^T`` re-expresses the gyro
        rotation ``w`` in the body frame.

        Returns:
            ``(prior (B, T, 3), r (B, T, 3), accel sum after the window (B, 3))``.
        """
        B, T, L, _ = imu.shape
        if accel_sum is None:
            accel_sum = imu.new_zeros(B, 3, dtype=torch.float64)
        valid = (torch.arange(L, device=imu.device)[None, None, :] < imu_len[..., None])
        per_pair = (imu[..., 3:].to(torch.float64) * valid[..., None]).sum(2)  # (B, T, 3)
        running = accel_sum[:, None, :] + torch.cumsum(per_pair, dim=1)
        norm = running.norm(dim=-1, keepdim=True)
        u = torch.where(norm > 0, running / norm.clamp(min=1e-12), torch.zeros_like(running))
        r = self.align_head(u.to(self.head.weight.dtype)) * self.cfg.align_gain
        R_a = lie.so3_exp(r)
        prior = (R_a @ gyro_rotvec.to(r.dtype)[..., None])[..., 0]
        return prior, r, running[:, -1]

    def _imu_translation(self, xi: torch.Tensor, out: torch.Tensor, pose: torch.Tensor,
                         vel: torch.Tensor, gravity: torch.Tensor, delta: torch.Tensor):
        """Blend the network's translation with the IMU's (``imu_translation``, see
        :mod:`~vio_bench.learned.config`) and carry the velocity to the pair's end frame.

        Args:
            xi: ``(B, 6)`` the pair's se(3) output, rotation final.
            out: ``(B, core_hidden)`` the core LSTM's output of the pair (the gains' input).
            pose: ``(B, 4, 4)`` float64 ``T_I0_I(k-1)``.
            vel: ``(B, 3)`` float64 velocity in ``I(k-1)``.
            gravity: ``(B, 3)`` float64 gravity in ``I0``.
            delta: ``(B, 7)`` ``(dv, dp, dt)`` of the pair.

        Returns:
            ``(xi with the blended translation, velocity in I(k))``.
        """
        f64 = torch.float64
        g = (pose[:, :3, :3].transpose(-1, -2) @ gravity[..., None])[..., 0]
        delta = delta.to(f64)
        dv, dp, dt = delta[:, :3], delta[:, 3:6], delta[:, 6:7]
        p_imu = vel * dt + 0.5 * g * dt * dt + dp
        gains = torch.sigmoid(self.imu_gain_head(out) * self.cfg.imu_gain_scale).to(f64)
        s, c = gains[:, :3], gains[:, 3:]
        omega = xi[:, :3].to(f64)
        v_inv = lie.left_jacobian_inv(omega)
        rho_imu = (v_inv @ p_imu[..., None])[..., 0]
        rho = s * rho_imu + (1.0 - s) * xi[:, 3:].to(f64)
        moved = torch.linalg.solve(v_inv, (rho - rho_imu)[..., None])[..., 0]  # t - p_imu
        v_end = vel + g * dt + dv + c * moved / dt.clamp(min=1e-6)
        v_next = (lie.so3_exp(omega).transpose(-1, -2) @ v_end[..., None])[..., 0]
        return torch.cat([xi[:, :3], rho.to(xi.dtype)], dim=-1), v_next

    def _with_prior(self, xi: torch.Tensor, gyro_rotvec: torch.Tensor | None, t: int):
        if not self.cfg.gyro_residual:
            return xi
        prior = gyro_rotvec[:, t].to(xi.dtype)
        return torch.cat([xi[:, :3] + prior, xi[:, 3:]], dim=-1)

    def pre_composition_parameters(self) -> list[nn.Parameter]:
        """The trainable weights of the layers up to the se(3) output (``w^{1:j}`` of the
        paper's Algorithm 1). The composition layer has none, so this is every parameter."""
        assert not list(self.composition.parameters())
        return [p for name, p in self.named_parameters() if not name.startswith("composition.")]


def count_parameters(cfg: ModelConfig) -> int:
    """Trainable parameters of a configuration, counted without allocating its weights."""
    with torch.device("meta"):
        model = VINet(cfg)
    return sum(p.numel() for p in model.parameters())
