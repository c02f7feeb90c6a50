"""Camera streams rendered on demand: along a simulated trajectory or any given ``T_W_I``."""

from __future__ import annotations

import functools
from collections import OrderedDict
from pathlib import Path
from typing import Any

import numpy as np

from vio_bench.core.errors import ConfigError
from vio_bench.core.trajectory import Trajectory
from vio_bench.core.types import Calibration, CameraStream, PinholeCamera, Sequence
from vio_bench.datasets.synthetic import frame_cache
from vio_bench.datasets.synthetic.presets import get_preset
from vio_bench.datasets.synthetic.randomise import Appearance, Textures
from vio_bench.datasets.synthetic.render import Renderer
from vio_bench.datasets.synthetic.room import build_room
from vio_bench.datasets.synthetic.seeding import rng_for
from vio_bench.datasets.synthetic.street import build_street
from vio_bench.datasets.synthetic.world import World


@functools.lru_cache(maxsize=8)
def preset_world(preset: str, seed: int, textures: bool = False) -> World:
    """The world of ``preset`` for ``seed`` (memoised per process; textures are built lazily);
    with ``textures``, its surfaces drawn for the seed (:class:`~.randomise.Textures`, rooms
    only)."""
    p = get_preset(preset)
    if p.world != "room":
        if textures:
            raise ConfigError(f"texture=1 draws a room's surfaces: not an option of {preset}")
        return build_street(seed, p.grid)
    world = build_room(seed)
    if textures:
        world = Textures.of(p.name, seed).retexture(world, (p.name, seed, "texture-family"))
    return world


class RenderedFrames:
    """Frame loader that renders frame ``k`` when asked (``CameraStream.loader``).

    Picklable: a world given as ``(preset, seed)`` is rebuilt in the receiving process, and
    the renderer, the small frame memo and the mapped frame cache are not pickled.

    Args:
        world: a :class:`World`, or ``(preset, seed[, textures])`` naming a preset's world
            (:func:`preset_world`).
        camera: output camera.
        T_W_C: ``(M, 4, 4)`` camera pose of each frame at its exposure time.
        image_noise_std: std of additive Gaussian pixel noise, grey levels (0: none).
        noise_words: seed words of the pixel noise (frame ``k`` uses ``(*noise_words, k)``).
        cache_path: where :meth:`prepare_cache` keeps every frame rendered once
            (:mod:`.frame_cache`); frames are read from there when the file exists. ``None``:
            always render.
        appearance: the camera's photometry (:class:`~.randomise.Appearance`; frame ``k``
            draws its flicker and noise from ``(*noise_words, "appearance", k)``), or ``None``.
    """

    def __init__(
        self,
        world: World | tuple,
        camera: PinholeCamera,
        T_W_C: np.ndarray,
        image_noise_std: float = 0.0,
        noise_words: tuple = (),
        cache_path: Path | None = None,
        appearance: Appearance | None = None,
    ) -> None:
        self._world = world
        self.camera = camera
        self.T_W_C = np.asarray(T_W_C, dtype=float).reshape(-1, 4, 4)
        self.T_W_C.setflags(write=False)
        self.image_noise_std = float(image_noise_std)
        self.noise_words = tuple(noise_words)
        self.cache_path = cache_path
        self.appearance = appearance
        self._renderer: Renderer | None = None
        self._memo: OrderedDict[int, np.ndarray] = OrderedDict()
        self._cached: np.ndarray | None = None
        self._cache_checked = False

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_renderer"] = None
        state["_memo"] = OrderedDict()
        state["_cached"] = None
        state["_cache_checked"] = False
        return state

    def __len__(self) -> int:
        return int(self.T_W_C.shape[0])

    @property
    def world(self) -> World:
        w = self._world
        return w if isinstance(w, World) else preset_world(*w)

    @property
    def renderer(self) -> Renderer:
        if self._renderer is None:
            self._renderer = Renderer(self.world, self.camera)
        return self._renderer

    def _shape(self) -> tuple[int, int, int]:
        return (len(self), int(self.camera.height), int(self.camera.width))

    def _cache(self) -> np.ndarray | None:
        """The mapped frame cache, if there is one (looked for once per process)."""
        if not self._cache_checked and self.cache_path is not None:
            self._cache_checked = True
            self._cached = frame_cache.open_frames(Path(self.cache_path), self._shape())
        return self._cached

    def _render(self, k: int) -> np.ndarray:
        img = self.renderer.render(self.T_W_C[k])
        if self.appearance is not None:
            img = self.appearance.apply(img, rng_for(*self.noise_words, "appearance", k))
        if self.image_noise_std > 0:
            rng = rng_for("image-noise", *self.noise_words, k)
            noisy = img + rng.normal(0.0, self.image_noise_std, img.shape)
            img = np.clip(np.rint(noisy), 0, 255).astype(np.uint8)
        return img

    def prepare_cache(self) -> bool:
        """Render every frame once into :attr:`cache_path` (unless it is there already), so
        that every later reader of this sequence, in any process, maps it instead of
        rendering; False when there is no cache path or it cannot be written."""
        if self.cache_path is None:
            return False
        self._cache_checked = False
        if self._cache() is not None:
            return True
        frames = np.empty(self._shape(), dtype=np.uint8)
        for k in range(len(self)):
            frames[k] = self._render(k)
        if frame_cache.write(Path(self.cache_path), frames) is None:
            return False
        self._cache_checked = False
        return self._cache() is not None

    def __call__(self, k: int) -> np.ndarray:
        """``(H, W) uint8`` image of frame ``k`` (read-only; the last few are memoised)."""
        k = int(k)
        cached = self._cache()
        if cached is not None:
            return np.asarray(cached[k])
        if k in self._memo:
            self._memo.move_to_end(k)
            return self._memo[k]
        img = self._render(k)
        img.setflags(write=False)
        self._memo[k] = img
        if len(self._memo) > 4:
            self._memo.popitem(last=False)
        return img

    def depth(self, k: int) -> np.ndarray:
        """``(H, W) float32`` depth (camera z, metres; ``inf`` where nothing is hit) of frame k."""
        return self.renderer.render(self.T_W_C[int(k)], with_depth=True)[1]


def render_along(
    world: World,
    trajectory: Trajectory,
    calib: Calibration,
    t_ns: np.ndarray | None = None,
    *,
    image_noise_std: float = 0.0,
    noise_seed: int = 0,
) -> CameraStream:
    """Camera frames along any trajectory ``T_W_I`` with any calibration, rendered on demand.

    Poses between the trajectory's samples are interpolated (linear position, slerp); the
    camera is ``T_W_C = T_W_I @ calib.T_I_C`` with ``calib.camera`` intrinsics, distortion and
    resolution. Exposures are instantaneous (no motion blur or rolling shutter).

    Args:
        world: the world to render (e.g. :func:`~.room.room_around` of the trajectory).
        trajectory: ``T_W_I`` stamped in the IMU clock.
        calib: camera calibration (``t_offset_ns`` turns exposure times into camera stamps).
        t_ns: ``(M,)`` exposure times (IMU clock) inside the trajectory's span; default: every
            ``1 / calib.camera_rate_hz`` from the trajectory's first stamp.
        image_noise_std: additive Gaussian pixel noise, grey levels.
        noise_seed: seed of the pixel noise.

    Returns:
        a :class:`CameraStream` stamped ``t_ns + calib.t_offset_ns`` (camera clock).
    """
    if t_ns is None:
        period = int(round(1e9 / calib.camera_rate_hz))
        t_ns = np.arange(int(trajectory.t_ns[0]), int(trajectory.t_ns[-1]) + 1, period)
    t = np.asarray(t_ns, dtype=np.int64)
    if not np.all(trajectory.covers(t)):
        raise ConfigError("render_along: exposure times outside the trajectory's time span")
    T_W_C = trajectory.interpolate(t).as_matrices() @ calib.T_I_C
    frames = RenderedFrames(world, calib.camera, T_W_C, image_noise_std,
                            ("render_along", int(noise_seed)))
    return CameraStream(t + np.int64(calib.t_offset_ns), frames, calib.camera.width,
                        calib.camera.height)


def frames_of(seq: Sequence) -> RenderedFrames:
    """The renderer behind ``seq``'s camera stream (for depth, flow and true camera poses).

    Raises:
        ConfigError: when the stream is not a rendered one (e.g. real data, or frames
            re-indexed by a perturbation).
    """
    loader = seq.camera.loader
    if not isinstance(loader, RenderedFrames) or len(loader) != len(seq.camera):
        raise ConfigError(
            f"sequence {seq.id}: depth, flow and exposure poses need the simulator's own "
            "camera stream (not a re-indexed or foreign one)"
        )
    return loader
