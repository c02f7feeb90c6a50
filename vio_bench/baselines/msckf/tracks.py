"""Feature tracks over the MSCKF window: which observations each track has, and which to use.

A track collects ``(clone id, x, y)`` observations (normalised coordinates) while the front-end
follows it. It is used in an update, once, when it ends (the front-end lost it) or when the
window is about to drop the oldest clone it was seen in; a used track that is still followed
starts collecting afresh, so no observation is used twice.
"""

from __future__ import annotations

import numpy as np


class TrackBook:
    """Observations of the live feature tracks, by track id."""

    def __init__(self) -> None:
        self._obs: dict[int, list[tuple[int, float, float]]] = {}

    def __len__(self) -> int:
        return len(self._obs)

    def add_frame(self, clone_id: int, ids: np.ndarray, norm: np.ndarray
                  ) -> dict[int, list[tuple[int, float, float]]]:
        """Record a frame's features; return the tracks that ended (not in this frame)."""
        seen = set()
        for tid, (x, y) in zip(ids.tolist(), norm.tolist(), strict=True):
            self._obs.setdefault(tid, []).append((clone_id, x, y))
            seen.add(tid)
        ended = {t: o for t, o in self._obs.items() if t not in seen}
        for t in ended:
            del self._obs[t]
        return ended

    def seen_in(self, clone_id: int) -> dict[int, list[tuple[int, float, float]]]:
        """The live tracks with an observation in clone ``clone_id``."""
        return {t: o for t, o in self._obs.items() if o and o[0][0] <= clone_id}

    def consume(self, track_id: int) -> None:
        """Forget a used track's observations (it keeps collecting if still followed)."""
        if track_id in self._obs:
            self._obs[track_id] = []

    def drop_clone(self, clone_id: int) -> None:
        """Remove the observations in clone ``clone_id`` (it leaves the window)."""
        for t in list(self._obs):
            o = self._obs[t]
            if o and o[0][0] == clone_id:
                del o[0]
            if not o:
                del self._obs[t]
