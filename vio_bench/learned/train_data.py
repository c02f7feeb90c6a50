"""Training and validation data: splits by sequence, cached frames, augmented sequence passes.

For the ``synthetic`` dataset the split is by sequence seed: training uses ``<preset>/train``
and validation ``<preset>/val``, whose seeds never meet each other or ``test`` (see
:mod:`vio_bench.datasets.synthetic.presets`). Another dataset needs its training and
validation sequence names given explicitly. A spec may mix in more datasets
(:attr:`DataSpec.mix`): the same sequence names of each join training and validation, e.g.
the plain ``kitti-like`` streets and the same routes in stop-and-go traffic.

Augmentation (``--augment rot=0:20deg,dt=0:50ms``) draws a perturbation with
:func:`vio_bench.perturb.sample` and applies it with :func:`vio_bench.perturb.apply` - the
sampler and code path of a benchmark job - once per sequence pass (default: the perturbation
is then constant along the pass, as in a test run, while the LSTM state is carried through the
pass) or before every window (``augment_every="window"``). With augmentation the validation
set holds each validation sequence twice: as it is and with one fixed draw of the augmentation
(:func:`validation_arrays`), so the checkpoint kept is the best on both.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field, replace

import numpy as np

from vio_bench.core.errors import ConfigError
from vio_bench.core.types import Sequence
from vio_bench.learned.data import SequenceArrays, load_images, prepare_sequence

log = logging.getLogger(__name__)

AUGMENT_EVERY = ("sequence", "window")


@dataclass(frozen=True)
class DataSpec:
    """What a model is trained and validated on (recorded in the model card).

    Attributes:
        dataset: dataset spec without a split, e.g. ``"synthetic:euroc-like"``.
        train: training sequence names.
        val: validation sequence names.
        train_duration_s, val_duration_s: sequence lengths for the synthetic dataset
            (``None``: the split's own).
        mix: more dataset specs without a split; the sequences of the same names of each
            are trained and validated on too (after those of ``dataset``, in this order).
    """

    dataset: str = "synthetic:euroc-like"
    train: tuple[str, ...] = ()
    val: tuple[str, ...] = ()
    train_duration_s: float | None = 30.0
    val_duration_s: float | None = 30.0
    mix: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        repeated = _repeated((self.dataset, *self.mix))
        if repeated:
            raise ConfigError(f"dataset mix: {', '.join(repeated)} given more than once "
                              "(--dataset, default synthetic:euroc-like, is one of the mix)")

    def parts(self) -> list[DataSpec]:
        """One spec per dataset of the mix (``[self]`` without one)."""
        return [replace(self, dataset=d, mix=()) for d in (self.dataset, *self.mix)]

    def to_dict(self) -> dict:
        d = {"dataset": self.dataset, "train": list(self.train), "val": list(self.val),
             "train_duration_s": self.train_duration_s, "val_duration_s": self.val_duration_s}
        if self.mix:  # absent without a mix: the records of earlier runs stay as they were
            d["mix"] = list(self.mix)
        return d


def _repeated(items: list[str] | tuple[str, ...]) -> list[str]:
    """The items that occur more than once, sorted."""
    return sorted({x for x in items if items.count(x) > 1})


def synthetic_spec(dataset: str, n_train: int, n_val: int, train_duration_s: float | None,
                   val_duration_s: float | None) -> DataSpec:
    """The split-by-seed spec of a ``synthetic[:PRESET[,options]]`` dataset."""
    for what, n in (("training", n_train), ("validation", n_val)):
        if n < 1:
            raise ConfigError(f"{what} sequences: need at least 1, got {n}")
    for what, d in (("training", train_duration_s), ("validation", val_duration_s)):
        if d is not None and not d > 0:
            raise ConfigError(f"{what} sequence duration must be > 0 s, got {d}")
    return DataSpec(dataset, tuple(f"train-{k}" for k in range(n_train)),
                    tuple(f"val-{k}" for k in range(n_val)), train_duration_s, val_duration_s)


def check_data(dataset: str, mix: tuple[str, ...] = (), named: bool = False) -> None:
    """Check a training run's datasets before any data is loaded: each synthetic spec parses
    (options, no split), another dataset has its sequences ``named``, and a mix is of one
    kind (the synthetic seed splits, or named sequences of other datasets).

    Raises:
        ConfigError: naming the spec and the problem.
    """
    DataSpec(dataset, mix=tuple(mix))  # a spec given twice
    kinds = set()
    for spec in (dataset, *mix):
        synthetic = spec.partition(":")[0] == "synthetic"
        kinds.add(synthetic)
        if synthetic:
            _synthetic(spec, "train", None)
        elif not named:
            raise ConfigError(f"dataset '{spec}': give the training and validation sequence "
                              "names (--train-names, --val-names, or train_names, val_names "
                              "in a recipe stage; only the synthetic dataset has seed splits)")
    if len(kinds) > 1:
        raise ConfigError(f"dataset mix {', '.join((dataset, *mix))}: mix synthetic datasets "
                          "with synthetic ones (the same seeds), other datasets with others "
                          "(the same sequence names)")


def _synthetic(dataset: str, split: str, duration_s: float | None):
    from vio_bench.datasets.synthetic.dataset import SyntheticDataset, parse_arg

    _, _, arg = dataset.partition(":")
    head = (arg or "").split(",")[0]
    if "/" in head or head in ("train", "val", "test"):
        raise ConfigError(
            f"dataset '{dataset}': give no split; training uses /train and validation /val"
        )
    preset, _, options = parse_arg(arg or None)
    if duration_s is not None:
        options = replace(options, duration_s=float(duration_s))
    return SyntheticDataset(preset, split, options)


def load_split(spec: DataSpec, which: str) -> list[Sequence]:
    """The training (``which="train"``) or validation sequences of ``spec`` (of each dataset
    of its mix in turn)."""
    if spec.mix:
        out = [s for part in spec.parts() for s in load_split(part, which)]
        repeated = _repeated([s.id for s in out])
        if repeated:
            raise ConfigError(f"dataset mix {', '.join((spec.dataset, *spec.mix))}: two of "
                              f"its datasets give the same sequence(s) {', '.join(repeated)}")
        return out
    names = spec.train if which == "train" else spec.val
    duration = spec.train_duration_s if which == "train" else spec.val_duration_s
    name = spec.dataset.partition(":")[0]
    if name == "synthetic":
        ds = _synthetic(spec.dataset, which, duration)
    else:
        from vio_bench.registry import default_datasets

        ds = default_datasets().open(spec.dataset)
        if not names:
            raise ConfigError(
                f"dataset '{spec.dataset}': give the {which} sequence names explicitly "
                f"(--{which}-names, or {which}_names in a recipe stage; only the synthetic "
                "dataset has seed splits)"
            )
    return [ds.load(n) for n in names]


class FrameCache:
    """Frames of unperturbed sequences at the model input size, loaded once per sequence.

    A perturbed copy whose camera loader is still the original one (``rot``, ``trans``,
    ``dt``, ``unsync``, ``imu-noise``) takes its frames from here; others (``focal``, ``pp``,
    ``image-noise``, ``frame-drop``) load them through their own loader every time.
    """

    def __init__(self, hw: tuple[int, int]) -> None:
        self.hw = hw
        self._frames: dict[int, tuple[Sequence, np.ndarray]] = {}

    def frames(self, base: Sequence) -> np.ndarray:
        """``(M, H, W) uint8`` every frame of ``base``."""
        key = id(base)
        if key not in self._frames:
            imgs = load_images(_throwaway_loader(base), np.arange(len(base.camera)), self.hw)
            imgs.setflags(write=False)
            self._frames[key] = (base, imgs)
        return self._frames[key][1]

    def put(self, base: Sequence, frames: np.ndarray) -> None:
        """Keep ``frames``, ``(M, H, W) uint8`` at :attr:`hw`, as every frame of ``base``
        (loaded elsewhere, e.g. by :func:`preload_frames`)."""
        frames = np.asarray(frames)
        want = (len(base.camera), *self.hw)
        if frames.dtype != np.uint8 or frames.shape != want:
            raise ValueError(f"frames of {base.id}: got {frames.dtype} {frames.shape}, "
                             f"expected uint8 {want}")
        frames.setflags(write=False)
        self._frames[id(base)] = (base, frames)

    def source_for(self, base: Sequence, seq: Sequence):
        """An image source for :func:`prepare_sequence` of ``seq`` (a copy of ``base``); a
        contiguous run of frames comes back as a read-only view of the cache, not a copy."""
        if seq.camera.loader is base.camera.loader and len(seq.camera) == len(base.camera):
            cached = self.frames(base)
            return lambda idx: _take(cached, np.asarray(idx))
        return lambda idx: load_images(seq, np.asarray(idx), self.hw)


def _throwaway_loader(seq: Sequence) -> Sequence:
    """``seq`` with a shallow copy of its frame loader, to render through once.

    The simulator's loader builds a renderer (with its world's textures, ~10 MB) and a frame
    memo on first use and keeps them; a copy leaves both behind (its pickled state holds
    neither), so they go with the copy once the frames are cached instead of staying alive
    for every training sequence. Other loaders copy to an equivalent loader.
    """
    import copy

    return replace(seq, camera=replace(seq.camera, loader=copy.copy(seq.camera.loader)))


def _take(frames: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """``frames[idx]``, as a view when ``idx`` is a run of consecutive indices."""
    if idx.ndim == 1 and idx.size and idx[0] >= 0 and np.all(np.diff(idx) == 1):
        return frames[int(idx[0]):int(idx[0]) + idx.size]
    return frames[idx]


def _render_chunk(spec: DataSpec, which: str, names: tuple[str, ...],
                  hw: tuple[int, int]) -> list[np.ndarray]:
    """Worker of :func:`preload_frames`: the frames of sequences ``names`` of a split."""
    sub = replace(spec, train=names) if which == "train" else replace(spec, val=names)
    return [load_images(s, np.arange(len(s.camera)), hw) for s in load_split(sub, which)]


def preload_frames(cache: FrameCache, spec: DataSpec, which: str, sequences: list[Sequence],
                   workers: int = 1, chunk: int = 4) -> None:
    """Load every frame of ``sequences`` (split ``which`` of ``spec``, as :func:`load_split`
    returned it) into ``cache``, with ``workers`` processes (1: here).

    Each worker opens the split's sequences by name, as this process did, and renders and
    resizes their frames; the frames do not depend on the number of workers. Workers are
    started fresh (``spawn``), nothing is forked from a process that may hold torch threads.
    """
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    if workers < 1:
        raise ConfigError(f"load_workers must be >= 1, got {workers}")
    if spec.mix:
        per_part = len(spec.train if which == "train" else spec.val)
        if per_part * len(spec.parts()) == len(sequences):
            for k, part in enumerate(spec.parts()):
                preload_frames(cache, part, which, sequences[k * per_part:(k + 1) * per_part],
                               workers, chunk)
            return
        spec = replace(spec, mix=())  # not the split's sequences: loaded here, one by one
    todo = [(k, s) for k, s in enumerate(sequences)]
    names = spec.train if which == "train" else spec.val
    if workers == 1 or len(todo) <= chunk or len(names) != len(sequences):
        for _, s in todo:
            cache.frames(s)
        return
    chunks = [todo[i:i + chunk] for i in range(0, len(todo), chunk)]
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
        futures = [pool.submit(_render_chunk, spec, which, tuple(names[k] for k, _ in part),
                               cache.hw) for part in chunks]
        for part, fut in zip(chunks, futures, strict=True):
            for (_, seq), frames in zip(part, fut.result(), strict=True):
                cache.put(seq, frames)
    log.info("frames of %d sequences loaded by %d processes", len(todo), workers)


@dataclass
class PassMaker:
    """``source(i, rng)`` of :class:`~vio_bench.learned.batcher.LaneBatcher`: sequence ``i``
    ready for a new pass, augmented when an augmentation is set.

    Attributes:
        sequences: the unperturbed training sequences.
        cache: their frames.
        augment: a range spec (:func:`vio_bench.perturb.parse_augment`) or ``None``.
        imu_bias: what comes off the IMU samples (:func:`~vio_bench.learned.data.prepare_sequence`).
        draws: the perturbation specs drawn so far (``(sequence id, spec, seed)``), newest last.
    """

    sequences: list[Sequence]
    cache: FrameCache
    augment: object | None = None
    imu_bias: str = "none"
    draws: list[tuple[str, str, int]] = field(default_factory=list)
    _plain: dict[int, SequenceArrays] = field(default_factory=dict)

    def __call__(self, i: int, rng: np.random.Generator) -> SequenceArrays:
        base = self.sequences[i]
        if self.augment is None or self.augment.is_empty:
            if i not in self._plain:
                self._plain[i] = prepare_sequence(base, self.cache.hw,
                                                  images=self.cache.source_for(base, base),
                                                  imu_bias=self.imu_bias)
            return self._plain[i]
        from vio_bench import perturb

        spec = perturb.sample(self.augment, rng)
        seed = int(rng.integers(0, 2**31 - 1))
        seq = perturb.apply(base, spec, seed)
        self.draws.append((base.id, spec.canonical(), seed))
        if len(self.draws) > 10_000:
            del self.draws[:5_000]
        return prepare_sequence(seq, self.cache.hw, images=self.cache.source_for(base, seq),
                                imu_bias=self.imu_bias)

    def lengths(self) -> list[int]:
        """Frames per sequence (unperturbed), to size an epoch; loads every sequence's frames
        into the cache, so that data loading happens before training starts."""
        out = []
        for i, base in enumerate(self.sequences):
            self.cache.frames(base)
            if self.augment is None or self.augment.is_empty:
                out.append(len(self(i, np.random.default_rng(0))))
            else:
                out.append(len(prepare_sequence(base, None)))
        return out


VALIDATION_DRAW_SEED = 0


def validation_arrays(sequences: list[Sequence], hw: tuple[int, int], augment=None,
                      imu_bias: str = "none") -> list[SequenceArrays]:
    """The validation sequences as arrays; with an augmentation, each once more perturbed.

    The perturbed copy of sequence ``k`` uses the augmentation draw of
    ``default_rng([VALIDATION_DRAW_SEED, k])``, so every run with the same augmentation
    validates on the same perturbed set; its id is ``"<sequence id>|<perturbation>"``.
    """
    arrays = [prepare_sequence(s, hw, imu_bias=imu_bias) for s in sequences]
    if augment is None or augment.is_empty:
        return arrays
    from vio_bench import perturb

    for k, base in enumerate(sequences):
        rng = np.random.default_rng([VALIDATION_DRAW_SEED, k])
        spec = perturb.sample(augment, rng)
        seq = perturb.apply(base, spec, int(rng.integers(0, 2**31 - 1)))
        arr = prepare_sequence(seq, hw, imu_bias=imu_bias)
        arrays.append(replace(arr, id=f"{base.id}|{spec.canonical()}"))
    return arrays
