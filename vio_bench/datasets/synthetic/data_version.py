"""The simulator's data version: what a stored result records as the data it was made on.

A result row carries the fingerprint of its data (``simulator.<DATA_VERSION>``; the semi-real
datasets append it to their own), and a row made under another one is stale: it is run
again (docs/running.md, Staleness and fingerprints). The version names what the simulator
outputs, not its source bytes, so a change that keeps every sequence and frame the same (a
refactor, a new option that is off by default) keeps the stored rows current.

``tests/datasets/test_data_versions.py`` compares the simulator's output on a few
sequences (IMU, ground truth, camera poses and frames, each preset and option) with the
reference recorded for this version. When a change alters the output on purpose, give
:data:`DATA_VERSION` a new value and record the reference again::

    python tests/datasets/data_reference.py --write

The caches (:mod:`.cache`, :mod:`.frame_cache`) stay keyed by the source code: a cached
array never outlives the code that made it.
"""

from __future__ import annotations

# the source hash of the simulator that first made these outputs (its code version then)
DATA_VERSION = "65f9680e8c3f0812"


def data_fingerprint() -> str:
    """``simulator.<DATA_VERSION>``: the data fingerprint of a simulated sequence."""
    return f"simulator.{DATA_VERSION}"
