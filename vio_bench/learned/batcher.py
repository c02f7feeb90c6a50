"""Stateful truncated-BPTT batches: ``B`` lanes, each walking through whole sequence passes.

Lane ``b`` of consecutive batches holds consecutive windows of the same sequence pass, so the
LSTM state (and the composed pose) at the end of one window is the right starting state of the
next (the paper's Fig. 3: a sliding window over long sequences with the hidden state carried
over). When a lane's pass has fewer than ``T`` pairs left it takes the next sequence of a
shuffled queue and its ``reset`` flag is set: the trainer then zeroes that lane's state. Each
pass starts at a random offset in ``[0, T)`` so window boundaries move from pass to pass.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from vio_bench.core.errors import ConfigError
from vio_bench.learned.data import SequenceArrays, WindowBatch, collate, make_window

# source(i, rng) -> the arrays of sequence i for a new pass (augmentation drawn inside)
PassSource = Callable[[int, np.random.Generator], SequenceArrays]


@dataclass
class _Lane:
    seq: int = -1
    arr: SequenceArrays | None = None
    k: int = 0
    origin: int = 0
    draw: dict | None = None  # the generator's state just before ``arr`` was drawn


class LaneBatcher:
    """Yields :class:`WindowBatch` es for stateful TBPTT, forever (``len`` = one epoch).

    Args:
        source: prepares sequence ``i`` for a new pass (see :data:`PassSource`).
        lengths: number of frames of each sequence (to size an epoch and check lengths).
        batch_size: lanes ``B``.
        window: pairs per window ``T``.
        rng: generator for the queue order, offsets and ``source``.
        redraw_each_window: call ``source`` again before every window of a pass (a new
            augmentation draw per window; the frame indices of the pass are kept).
        random_offset: start each pass at a random frame in ``[0, T)``.
    """

    def __init__(
        self,
        source: PassSource,
        lengths: list[int],
        batch_size: int,
        window: int,
        rng: np.random.Generator,
        *,
        redraw_each_window: bool = False,
        random_offset: bool = True,
    ) -> None:
        if window < 1 or batch_size < 1:
            raise ConfigError(f"window ({window}) and batch_size ({batch_size}) must be >= 1")
        if not lengths:
            raise ConfigError("no training sequences")
        short = [i for i, n in enumerate(lengths) if n <= window]
        if short:
            raise ConfigError(
                f"training sequence(s) {short} have <= {window} frames: shorter than one window"
            )
        self.source = source
        self.lengths = list(lengths)
        self.B = batch_size
        self.T = window
        self.rng = rng
        self.redraw = redraw_each_window
        self.random_offset = random_offset
        self._queue: list[int] = []
        self._lanes = [_Lane() for _ in range(batch_size)]
        self.passes = 0

    def __len__(self) -> int:
        """Batches per epoch: every sequence's windows once, spread over the lanes."""
        windows = sum((n - 1) // self.T for n in self.lengths)
        return max(1, windows // self.B)

    def _next_sequence(self) -> int:
        if not self._queue:
            self._queue = list(self.rng.permutation(len(self.lengths)))
        return int(self._queue.pop())

    def _start_pass(self, lane: _Lane) -> None:
        i = self._next_sequence()
        lane.draw = self.rng.bit_generator.state
        arr = self.source(i, self.rng)
        if len(arr) <= self.T:
            raise ConfigError(f"sequence {arr.id}: {len(arr)} frames, fewer than a window")
        hi = min(self.T - 1, len(arr) - 1 - self.T)
        off = int(self.rng.integers(0, hi + 1)) if (self.random_offset and hi > 0) else 0
        lane.seq, lane.arr, lane.k, lane.origin = i, arr, off, off
        self.passes += 1

    def next_batch(self) -> WindowBatch:
        windows, origins, resets, starts = [], [], [], []
        for lane in self._lanes:
            reset = lane.arr is None or lane.k + self.T >= len(lane.arr)
            if reset:
                self._start_pass(lane)
            elif self.redraw:
                lane.draw = self.rng.bit_generator.state
                fresh = self.source(lane.seq, self.rng)
                if len(fresh) != len(lane.arr):
                    raise ConfigError(
                        "redrawing the augmentation per window changed the number of frames "
                        "(frame-drop cannot be redrawn per window)"
                    )
                lane.arr = fresh
            arr = lane.arr
            windows.append(make_window(arr, lane.k, self.T))
            origins.append(arr.T_W_I[lane.origin] if arr.T_W_I is not None else np.eye(4))
            starts.append((arr.v_I[lane.origin], arr.g_I[lane.origin])
                          if arr.v_I is not None else None)
            resets.append(bool(reset))
            lane.k += self.T
        return collate(windows, origins, resets, starts)

    def state_dict(self) -> dict:
        """Where the batcher stands (the generator, the queue, each lane's pass and window),
        as plain values: :meth:`load_state_dict` on a batcher made with the same source and
        settings continues with the same batches."""
        return {"rng": self.rng.bit_generator.state, "queue": [int(i) for i in self._queue],
                "passes": int(self.passes),
                "lanes": [{"seq": int(ln.seq), "k": int(ln.k), "origin": int(ln.origin),
                           "draw": ln.draw} for ln in self._lanes]}

    def load_state_dict(self, state: dict) -> None:
        """Continue from :meth:`state_dict`'s values: each lane's pass is drawn again from the
        generator state it was first drawn from."""
        lanes = state["lanes"]
        if len(lanes) != self.B:
            raise ConfigError(f"the saved batcher has {len(lanes)} lanes, this one {self.B}")
        for lane, saved in zip(self._lanes, lanes, strict=True):
            lane.seq, lane.k, lane.origin = int(saved["seq"]), int(saved["k"]), int(saved["origin"])
            lane.draw, lane.arr = saved["draw"], None
            if lane.seq >= 0:
                if not 0 <= lane.seq < len(self.lengths):
                    raise ConfigError(f"the saved batcher's lane sequence {lane.seq} is not one "
                                      f"of the {len(self.lengths)} training sequences")
                rng = np.random.Generator(type(self.rng.bit_generator)())
                rng.bit_generator.state = lane.draw
                lane.arr = self.source(lane.seq, rng)
        self._queue = [int(i) for i in state["queue"]]
        self.passes = int(state["passes"])
        self.rng.bit_generator.state = state["rng"]

    def __iter__(self):
        while True:
            yield self.next_batch()
