"""Model configurations of VINet and its ablations: the presets ``paper``, ``small``, ``tiny``.

The paper (Clark et al., AAAI 2017) fixes the structure: a FlowNetS encoder up to conv6 on two
stacked frames, an IMU LSTM at IMU rate over the samples between the frames, a 2-layer core
LSTM fed the flattened conv map, the IMU LSTM's last hidden output and the previous pose, an
se(3) output, an SE(3) exponential and a parameter-free composition layer. Every setting the
paper does not give, and every departure from it, is a field here with its reason below.

Input size of ``paper``: with FlowNetS's padding ``(k - 1) // 2`` each stride-2 layer maps ``n``
to ``ceil(n / 2)``, so conv6 (total stride 64) is ``ceil(H / 64) x ceil(W / 64)``. The paper's
``1024 x 6 x 20`` conv6 map therefore means an input of ``H`` in 321..384 and ``W`` in
1217..1280: KITTI's 376 x 1241 gives it as is, and ``paper`` uses 384 x 1280. The paper gives
one size for its "LSTMs" (2 layers of 1000 units); ``paper`` uses it for the IMU LSTM too,
which stays "small" next to the core LSTM with its 122,880-wide input. Those sizes make the
first core-LSTM layer alone ~0.5 G parameters, so the paper's "55M" cannot include it (see
``benchmarks/bench_vinet.py``).

Settings the paper does not give: the input normalisation (``imu_scale``, ``pose_scale_m``,
``pixel_mean``/``pixel_std``) and the loss weights (:mod:`vio_bench.learned.losses`).
Departures, each configurable; ``paper`` has only the first:

- ``in_channels = 2``: the project's cameras are grey, so the two frames stack to 2 channels
  (FlowNetS: 6 RGB channels; an imported first layer is summed over colour, see
  :mod:`vio_bench.learned.flownet_import`).
- ``encoder`` depth and widths (``small``/``tiny``): at 96 x 128 conv6 would be a 2 x 2 map of
  mostly padding, so ``small`` stops at conv5_1 (stride 32, a 3 x 4 map) with quarter widths.
- ``gyro_residual``: the rotation part of the se(3) output is a learned correction added to the
  gyro integrated over the frame pair (``data.integrate_gyro``). The raw gyro is far less noisy
  than a learned rotation rate; the prior is computed from the IMU samples as given, so it is
  exactly as wrong as the IMU under a calibration perturbation.
- ``feature_dropout``: dropout on the flattened conv features against over-fitting of the big
  first core-LSTM layer.
- ``head_scale``: the se(3) head's outputs are multiplied by (rad, m) scales so that its raw
  outputs are O(1) for frame-to-frame motions of a few cm / a few degrees.
- ``imu_scale``, ``pose_scale_m``, ``pixel_mean``/``pixel_std``: fixed input normalisation
  (gyro / 1 rad/s, accel / 9.81 m/s^2, feedback translation / ``pose_scale_m``, pixels as
  FlowNetS expects them: ``[0, 1] - 0.45``).
- ``gyro_align = "gravity"`` (``vinet-aug``): the gyro prior is rotated into the body frame by
  a learned alignment ``R_a = exp(align_gain * W u)``, where ``u`` is the unit direction of
  the accelerometer's mean since the sequence start (carried in the state, causal) and ``W``
  a linear map (with bias) that starts at zero. With the prior taken from the IMU as given, a
  network trained with rotation augmentation cannot undo a rotated gyro: the prior bypasses
  it. The running mean of the specific force points "up" in the sensor frame, so where the
  training vehicles are level on average (rooms, roads) ``W`` can learn the tilt part of the
  sensor's rotation; a rotation about gravity is not observable this way (and changes the
  prior least). ``align_gain`` lets the optimiser's per-step change (about the learning rate)
  move the alignment ``align_gain`` times as fast.
- ``imu_translation`` (the translation counterpart of ``gyro_residual``): the model carries
  a velocity in its state (started from the initial state's, as the classical estimators
  are) and the gravity of the start frame; at each pair it predicts the IMU's translation
  ``v dt + g dt^2 / 2 + dp`` from the accelerometer integrals (``data.integrate_accel``) with
  gravity turned into the body frame by the composed rotation, blends it with the network's
  translation by a learned gain ``s`` per axis, and corrects the velocity towards the
  blended translation by a second learned gain ``c``: ``t = s p_imu + (1 - s) t_net``,
  ``v <- v + g dt + dv + c (t - p_imu) / dt``. Both gains are sigmoids of a linear head on
  the core LSTM's output that starts at zero (``s = c = 1/2``), times ``imu_gain_scale``
  (as ``align_gain``: the gains' logits move that many times as fast). Without it, translation comes
  from images alone, which at 96 x 128 show about a pixel of parallax per pair.
- ``far_gap`` (the longer visual baseline): the frame ``far_gap`` frames back, with the
  gyro-predicted rotation since then removed by the homography ``K R K^-1`` of the nominal
  calibration (:mod:`vio_bench.learned.far_frame`), is paired with the current frame and
  goes through the same encoder as the frame pair, so it starts from the pair's trained
  weights. A head (``far_hidden`` units, its last layer zero at the start) sees the far
  pair's features and the model's own displacement since the far frame, and corrects the
  pair's end position; a checkpoint without it starts unchanged. The correction enters the
  pair's translation, so the frame-to-frame loss reaches the far pair directly.
- ``imu_carry_state``: the IMU LSTM runs continuously at IMU rate and its state is carried
  from one frame pair to the next ("multi-rate LSTM"); ``False`` restarts it at every pair.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from typing import Any

from vio_bench.core.errors import ConfigError

KINDS = ("vinet", "vnet")
#: Fields that model cards may still list, at the neutral value that every shipped model
#: has: the far-frame input channel (``far_frame_gap``, ``far_gain``), which none uses.
RETIRED_FIELDS: dict[str, Any] = {"far_frame_gap": 0, "far_gain": 1.0}
POSE_FEEDBACK = ("pose", "none")
GYRO_ALIGN = ("none", "gravity")


@dataclass(frozen=True)
class ConvSpec:
    """One encoder layer: ``Conv2d(k, stride, padding=(k - 1) // 2) + LeakyReLU(0.1)``."""

    name: str
    out_channels: int
    kernel: int
    stride: int


def flownet_layers(scale: float = 1.0, last: str = "conv6") -> tuple[ConvSpec, ...]:
    """FlowNetS's encoder (conv1 ... conv6_1) with widths times ``scale``, up to layer ``last``.

    FlowNetS: conv1 7x7/2 64, conv2 5x5/2 128, conv3 5x5/2 256, conv3_1 3x3 256, conv4 3x3/2
    512, conv4_1 512, conv5 3x3/2 512, conv5_1 512, conv6 3x3/2 1024, conv6_1 1024.
    """
    full = [
        ("conv1", 64, 7, 2), ("conv2", 128, 5, 2), ("conv3", 256, 5, 2), ("conv3_1", 256, 3, 1),
        ("conv4", 512, 3, 2), ("conv4_1", 512, 3, 1), ("conv5", 512, 3, 2),
        ("conv5_1", 512, 3, 1), ("conv6", 1024, 3, 2), ("conv6_1", 1024, 3, 1),
    ]
    names = [f[0] for f in full]
    if last not in names:
        raise ConfigError(f"unknown FlowNetS layer '{last}'; known: {', '.join(names)}")
    out = []
    for name, ch, k, s in full[: names.index(last) + 1]:
        out.append(ConvSpec(name, max(1, int(round(ch * scale))), k, s))
    return tuple(out)


@dataclass(frozen=True)
class ModelConfig:
    """Architecture of a VINet-family model (see the module docstring for each departure).

    Attributes:
        kind: ``"vinet"`` (vision + IMU) or ``"vnet"`` (vision only, the paper's Method A).
        input_hw: ``(height, width)`` of the network input, pixels.
        in_channels: channels of the stacked frame pair (2 grey frames).
        encoder: conv layers, FlowNetS names.
        pixel_mean, pixel_std: ``x = (pixel / 255 - mean) / std``.
        feature_dropout: dropout probability on the flattened conv map (training only).
        imu_hidden, imu_layers: IMU LSTM size.
        imu_carry_state: carry the IMU LSTM state across frame pairs.
        imu_scale: ``(gyro [rad/s], accel [m/s^2])`` divisors of the IMU channels.
        core_hidden, core_layers: core LSTM size.
        pose_feedback: ``"pose"`` (paper: the composed pose, translation / ``pose_scale_m``
            and ``q_xyzw``, is an input of the next step) or ``"none"``.
        pose_scale_m: divisor of the fed-back translation, m.
        head_scale: ``(rotation [rad], translation [m])`` scales of the se(3) head outputs.
        gyro_residual: add the integrated gyro rotation to the predicted rotation.
        gyro_align: ``"none"`` or ``"gravity"`` (rotate that prior by an alignment learned
            from the accelerometer's running mean; needs ``gyro_residual``).
        align_gain: factor of the alignment head's output, rad.
        imu_translation: blend the translation integrated from the accelerometer with the
            network's (``vinet`` only).
        imu_gain_scale: factor of the gain head's output (its logits).
        far_gap: pair the current frame with the derotated frame this many frames back
            (``0``: off; ``vinet`` with ``gyro_residual`` only).
        far_hidden: hidden units of the far pair's correction head.
    """

    kind: str = "vinet"
    input_hw: tuple[int, int] = (96, 128)
    in_channels: int = 2
    encoder: tuple[ConvSpec, ...] = field(default_factory=lambda: flownet_layers(0.25, "conv5_1"))
    pixel_mean: float = 0.45
    pixel_std: float = 1.0
    feature_dropout: float = 0.0
    imu_hidden: int = 64
    imu_layers: int = 2
    imu_carry_state: bool = True
    imu_scale: tuple[float, float] = (1.0, 9.81)
    core_hidden: int = 256
    core_layers: int = 2
    pose_feedback: str = "pose"
    pose_scale_m: float = 1.0
    head_scale: tuple[float, float] = (0.1, 0.1)
    gyro_residual: bool = False
    gyro_align: str = "none"
    align_gain: float = 20.0
    imu_translation: bool = False
    imu_gain_scale: float = 1.0
    far_gap: int = 0
    far_hidden: int = 128

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ConfigError(f"model kind '{self.kind}': expected one of {', '.join(KINDS)}")
        if self.pose_feedback not in POSE_FEEDBACK:
            raise ConfigError(
                f"pose_feedback '{self.pose_feedback}': expected one of {', '.join(POSE_FEEDBACK)}"
            )
        if self.gyro_residual and not self.use_imu:
            raise ConfigError("gyro_residual needs the IMU branch (kind 'vinet')")
        if self.gyro_align not in GYRO_ALIGN:
            raise ConfigError(
                f"gyro_align '{self.gyro_align}': expected one of {', '.join(GYRO_ALIGN)}"
            )
        if self.gyro_align != "none" and not self.gyro_residual:
            raise ConfigError("gyro_align needs gyro_residual (it rotates the gyro prior)")
        if self.imu_translation and not self.use_imu:
            raise ConfigError("imu_translation needs the IMU branch (kind 'vinet')")
        if not self.imu_gain_scale > 0:
            raise ConfigError(f"imu_gain_scale must be > 0, got {self.imu_gain_scale}")
        if isinstance(self.far_gap, bool) or not isinstance(self.far_gap, int) or \
                self.far_gap < 0 or self.far_gap == 1:
            raise ConfigError(f"far_gap must be 0 (off) or an integer >= 2, got "
                              f"{self.far_gap!r}")
        if self.far_gap and self.imu_translation:
            raise ConfigError("far_gap and imu_translation together: the carried velocity would "
                              "not see the far frame's correction; use one of them")
        if self.far_gap and not self.gyro_residual:
            raise ConfigError("far_gap needs gyro_residual (the far frame is derotated by "
                              "the gyro; kind 'vinet')")
        if isinstance(self.far_hidden, bool) or not isinstance(self.far_hidden, int) or \
                self.far_hidden < 1:
            raise ConfigError(f"far_hidden must be an integer >= 1, got {self.far_hidden!r}")
        if not self.align_gain > 0:
            raise ConfigError(f"align_gain must be > 0, got {self.align_gain}")
        if len(self.input_hw) != 2 or min(self.input_hw) < 8:
            raise ConfigError(f"input_hw must be (height, width) >= 8, got {self.input_hw}")
        if not self.encoder:
            raise ConfigError("encoder must have at least one layer")
        if not 0.0 <= self.feature_dropout < 1.0:
            raise ConfigError(f"feature_dropout must be in [0, 1), got {self.feature_dropout}")
        object.__setattr__(self, "input_hw", tuple(int(x) for x in self.input_hw))
        for key in ("imu_scale", "head_scale", "encoder"):  # lists (JSON, KEY=VALUE) too
            object.__setattr__(self, key, tuple(getattr(self, key)))

    @property
    def use_imu(self) -> bool:
        return self.kind == "vinet"

    def feature_shape(self) -> tuple[int, int, int]:
        """``(channels, height, width)`` of the last encoder map."""
        h, w = self.input_hw
        for layer in self.encoder:
            pad = (layer.kernel - 1) // 2
            h = (h + 2 * pad - layer.kernel) // layer.stride + 1
            w = (w + 2 * pad - layer.kernel) // layer.stride + 1
        return self.encoder[-1].out_channels, h, w

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable form (the model card's ``"model"``)."""
        d = asdict(self)
        d["encoder"] = [asdict(c) for c in self.encoder]
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ModelConfig:
        """Inverse of :meth:`to_dict`; unknown keys are an error.

        A key of :data:`RETIRED_FIELDS` is accepted at its neutral value (older cards list
        it) and dropped; any other value of it is an error.
        """
        kw = dict(d)
        for key, neutral in RETIRED_FIELDS.items():
            if key in kw:
                value = kw.pop(key)
                if value != neutral or isinstance(value, bool):
                    raise ConfigError(
                        f"model config: {key}={value!r}: this option was removed; a card "
                        f"may list it only at its neutral value {neutral!r}")
        extra = set(kw) - set(cls.__dataclass_fields__)
        if extra:
            raise ConfigError(f"model config has unknown keys: {', '.join(sorted(extra))}")
        if "encoder" in kw:
            kw["encoder"] = tuple(ConvSpec(**c) for c in kw["encoder"])
        return cls(**kw)

    def with_(self, **changes: Any) -> ModelConfig:
        return replace(self, **changes)


def _paper(kind: str) -> ModelConfig:
    return ModelConfig(
        kind=kind, input_hw=(384, 1280), encoder=flownet_layers(1.0, "conv6"),
        imu_hidden=1000, imu_layers=2, core_hidden=1000, core_layers=2,
        head_scale=(1.0, 1.0), gyro_residual=False, feature_dropout=0.0,
    )


def _small(kind: str) -> ModelConfig:
    return ModelConfig(
        kind=kind, input_hw=(96, 128), encoder=flownet_layers(0.25, "conv5_1"),
        imu_hidden=64, imu_layers=2, core_hidden=256, core_layers=2,
        feature_dropout=0.2, gyro_residual=kind == "vinet",
    )


def _tiny(kind: str) -> ModelConfig:
    return ModelConfig(
        kind=kind, input_hw=(32, 40),
        encoder=(ConvSpec("conv1", 4, 7, 2), ConvSpec("conv2", 8, 5, 2),
                 ConvSpec("conv3", 8, 5, 2)),
        imu_hidden=8, imu_layers=1, core_hidden=16, core_layers=2,
        gyro_residual=kind == "vinet",
    )


PRESETS = {"paper": _paper, "small": _small, "tiny": _tiny}


def preset_config(preset: str, kind: str = "vinet", **overrides: Any) -> ModelConfig:
    """The configuration of ``preset`` (``paper``, ``small``, ``tiny``) for ``kind``.

    Args:
        preset: preset name.
        kind: ``"vinet"`` or ``"vnet"``.
        overrides: fields to change (e.g. ``gyro_residual=False``).

    Raises:
        ConfigError: unknown preset, kind or field.
    """
    if preset not in PRESETS:
        raise ConfigError(f"unknown model preset '{preset}'; known: {', '.join(PRESETS)}")
    if kind not in KINDS:
        raise ConfigError(f"unknown model kind '{kind}'; known: {', '.join(KINDS)}")
    cfg = PRESETS[preset](kind)
    bad = set(overrides) - set(ModelConfig.__dataclass_fields__)
    if bad:
        raise ConfigError(f"unknown model option(s): {', '.join(sorted(bad))}")
    return cfg.with_(**overrides) if overrides else cfg
