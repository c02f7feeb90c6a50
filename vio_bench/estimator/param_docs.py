"""Parameter fields that carry their own meaning and unit, and the descriptions made from them
(for an estimator's optional ``describe_params()`` hook).

A parameter dataclass declares each field with :func:`param`, so the text that
``describe_params()`` shows sits next to the default it describes and cannot drift from it.
"""

from __future__ import annotations

import dataclasses
from typing import Any

DOC = "doc"
UNIT = "unit"

#: The meaning of the ``init`` parameter every baseline has
#: (:mod:`vio_bench.estimator.initial`).
INIT_DOC = ("initial-state policy: 'groundtruth' (pose, velocity and biases at the start frame) "
            "or 'groundtruth-pose-only' (pose; velocity and biases zero)")


#: The meaning of a ``max_position_m`` parameter (:func:`vio_bench.estimator.check_divergence`).
MAX_POSITION_DOC = ("the run fails as diverged when the position gets farther than this from "
                    "the initial position [m]")


def param(default: Any, doc: str, unit: str = "") -> Any:
    """A dataclass field with a default, its meaning and its unit.

    Args:
        default: the default value (an immutable scalar).
        doc: what the parameter means, in a short phrase.
        unit: the value's unit (``"m"``, ``"deg/sqrt(s)"``, ...); empty for counts, flags,
            names and ratios.
    """
    return dataclasses.field(default=default, metadata={DOC: doc, UNIT: unit})


def describe(doc: str, unit: str = "") -> str:
    """One description: ``"meaning [unit]"``, or the meaning alone without a unit."""
    return f"{doc} [{unit}]" if unit else doc


def field_docs(cls: type, prefix: str = "") -> dict[str, str]:
    """``prefix + field name -> description`` for every field of a dataclass, in field order.

    Raises:
        TypeError: a field declared without a ``doc`` (use :func:`param`).
    """
    out: dict[str, str] = {}
    for f in dataclasses.fields(cls):
        if DOC not in f.metadata:
            raise TypeError(f"{cls.__name__}.{f.name} has no doc: declare it with param()")
        out[prefix + f.name] = describe(f.metadata[DOC], f.metadata.get(UNIT, ""))
    return out
