"""The ``synthetic`` dataset plugin: named splits of simulated sequences.

Spec (``--dataset synthetic[:ARG]``): ``ARG = [PRESET][/SPLIT][,KEY=VALUE...]``, e.g.
``euroc-like`` / ``kitti-like/train`` / ``euroc-like/test,duration=20,resolution=160x120``.
Defaults: preset ``euroc-like``, split ``test``. Options: ``duration`` (seconds; default the
split's, 60 s), ``resolution`` (``WxH``), ``image_noise`` (pixel noise std, grey levels),
``distortion`` (0/1), ``imu_noise`` (0/1), ``traffic`` (0/1; ``kitti-like`` only: the same
route driven with stops and slow stretches, see :func:`~.motion.traffic_rate`),
``appearance`` (0/1: the camera's photometry drawn per sequence), ``lens`` (0/1: its
intrinsics and distortion drawn per sequence), ``texture`` (0/1, rooms only: the surfaces'
texture families, scale and contrast drawn per sequence) and ``imu`` (``preset`` or ``mems``:
the IMU's noise and biases drawn per sequence), see :mod:`~.randomise`.

Sequence names: ``<split>-<k>`` (``train-0`` ... ``train-47``, ``val-0`` ... ``val-3``,
``test-0``, ``test-1``; any ``k`` loads, only the first ``count`` are listed) or ``seed-<N>``
for any seed; a ``<preset>/`` prefix selects another preset. Learned models train on
``train``, select on ``val``; the harness evaluates on ``test``, whose seeds never occur in
the other splits.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from vio_bench.core.errors import ConfigError
from vio_bench.core.types import Sequence
from vio_bench.datasets.synthetic.presets import PRESETS, SPLIT_SEED_BASE, get_preset, split_seed

DEFAULT_PRESET = "euroc-like"
DEFAULT_SPLIT = "test"
_NAME = re.compile(r"^(?:(?P<preset>[a-z0-9-]+-like)/)?(?P<kind>[a-z]+)-(?P<num>\d+)$")


@dataclass(frozen=True)
class SimOptions:
    """Options applied to every sequence a dataset loads (``None``: the default)."""

    duration_s: float | None = None
    imu_noise: bool = True
    resolution: tuple[int, int] | None = None
    image_noise_std: float = 0.0
    distortion: bool = False
    traffic: bool = False
    appearance: bool = False
    imu: str = "preset"
    lens: bool = False
    texture: bool = False


def _bool(key: str, value: str) -> bool:
    v = value.strip().lower()
    if v in ("1", "true", "yes", "on"):
        return True
    if v in ("0", "false", "no", "off"):
        return False
    raise ConfigError(f"synthetic dataset option '{key}': expected 0 or 1, got '{value}'")


def parse_arg(arg: str | None) -> tuple[str, str, SimOptions]:
    """``(preset, split, options)`` from a dataset argument (see module docstring)."""
    if not arg:
        return DEFAULT_PRESET, DEFAULT_SPLIT, SimOptions()
    head, *opts = [x.strip() for x in arg.split(",")]
    preset, split = DEFAULT_PRESET, DEFAULT_SPLIT
    if head:
        first, _, second = head.partition("/")
        if first in SPLIT_SEED_BASE and not second:
            split = first
        else:
            preset = get_preset(first).name
            if second:
                split = second
    if split not in SPLIT_SEED_BASE:
        known = ", ".join(SPLIT_SEED_BASE)
        raise ConfigError(f"unknown split '{split}' in '{arg}'; known: {known}")
    kw: dict = {}
    for opt in opts:
        key, eq, value = opt.partition("=")
        key = key.strip()
        if not eq:
            raise ConfigError(f"synthetic dataset option '{opt}' in '{arg}': expected KEY=VALUE")
        try:
            if key == "duration":
                kw["duration_s"] = float(value)
            elif key == "resolution":
                w, h = value.lower().split("x")
                kw["resolution"] = (int(w), int(h))
            elif key == "image_noise":
                kw["image_noise_std"] = float(value)
            elif key == "distortion":
                kw["distortion"] = _bool(key, value)
            elif key == "imu_noise":
                kw["imu_noise"] = _bool(key, value)
            elif key == "traffic":
                kw["traffic"] = _bool(key, value)
            elif key == "appearance":
                kw["appearance"] = _bool(key, value)
            elif key == "lens":
                kw["lens"] = _bool(key, value)
            elif key == "texture":
                kw["texture"] = _bool(key, value)
            elif key == "imu":
                from vio_bench.datasets.synthetic.randomise import check_grade

                kw["imu"] = check_grade(value.strip())
            else:
                raise ConfigError(
                    f"unknown synthetic dataset option '{key}' in '{arg}'; known: duration, "
                    "resolution, image_noise, distortion, imu_noise, traffic, appearance, lens, "
                    "texture, imu"
                )
        except ValueError:
            raise ConfigError(
                f"synthetic dataset option '{opt}' in '{arg}': bad value"
            ) from None
    return preset, split, SimOptions(**kw)


class SyntheticDataset:
    """A split of simulated sequences of one preset.

    Args:
        preset: ``"euroc-like"`` or ``"kitti-like"``.
        split: ``"train"``, ``"val"`` or ``"test"``.
        options: options for every sequence.
    """

    name = "synthetic"

    def __init__(
        self, preset: str = DEFAULT_PRESET, split: str = DEFAULT_SPLIT,
        options: SimOptions | None = None,
    ) -> None:
        self.preset = get_preset(preset)
        if split not in SPLIT_SEED_BASE:
            raise ConfigError(f"unknown split '{split}'; known: {', '.join(SPLIT_SEED_BASE)}")
        self.split = split
        self.options = options or SimOptions()

    def __repr__(self) -> str:
        return f"SyntheticDataset({self.preset.name!r}, {self.split!r}, {self.options!r})"

    def sequence_names(self) -> list[str]:
        """The split's sequences, e.g. ``["test-0", "test-1"]``."""
        return [f"{self.split}-{k}" for k in range(self.preset.splits[self.split].count)]

    def resolve(self, name: str) -> tuple[str, int, float]:
        """``(preset, seed, duration_s)`` of a sequence name (see module docstring)."""
        short = name
        prefix = "synthetic/"
        if short.startswith(prefix):
            short = short[len(prefix):]
        m = _NAME.match(short)
        if m is None:
            raise ConfigError(
                f"bad synthetic sequence name '{name}': expected [PRESET/]SPLIT-K "
                f"(e.g. test-0) or [PRESET/]seed-N"
            )
        preset = get_preset(m["preset"]).name if m["preset"] else self.preset.name
        kind, num = m["kind"], int(m["num"])
        if kind == "seed":
            seed, default = num, 60.0
        elif kind in SPLIT_SEED_BASE:
            seed = split_seed(kind, num)
            default = PRESETS[preset].splits[kind].duration_s
        else:
            raise ConfigError(f"bad synthetic sequence name '{name}': unknown split '{kind}'")
        return preset, seed, self.options.duration_s or default

    def load(self, name: str) -> Sequence:
        """Simulate (or load from the cache) sequence ``name``."""
        from vio_bench.datasets.synthetic.simulator import simulate

        preset, seed, duration = self.resolve(name)
        o = self.options
        return simulate(
            preset, seed, duration, imu_noise=o.imu_noise, resolution=o.resolution,
            image_noise_std=o.image_noise_std, distortion=o.distortion, traffic=o.traffic,
            appearance=o.appearance, imu=o.imu, lens=o.lens, texture=o.texture,
        )

    def check_name(self, name: str) -> None:
        """Raise ``ConfigError`` unless ``name`` is a sequence name this dataset can make."""
        self.resolve(name)

    def fingerprint(self, name: str) -> str:
        """The simulator's data version (:mod:`~.data_version`): a result stored for ``name``
        under another one was made on other data."""
        from vio_bench.datasets.synthetic.data_version import data_fingerprint

        self.resolve(name)  # a bad name raises here as in load
        return data_fingerprint()

    def prepare(self, name: str) -> bool:
        """Render sequence ``name``'s frames once into the on-disk frame cache, so that the
        jobs of a sweep map them instead of each rendering them again; False when the cache
        cannot be written."""
        from vio_bench.datasets.synthetic.frames import RenderedFrames

        loader = self.load(name).camera.loader
        return isinstance(loader, RenderedFrames) and loader.prepare_cache()


def open_dataset(arg: str | None = None) -> SyntheticDataset:
    """Dataset-plugin factory (entry point ``synthetic``): ``arg`` as in the module docstring."""
    preset, split, options = parse_arg(arg)
    return SyntheticDataset(preset, split, options)
