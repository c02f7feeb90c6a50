"""The faults the runner tests inject and what came of each, for the end of the test report.

Tests call :func:`record` once per injected fault; ``conftest.py`` prints the tally in the
terminal summary, so every test run (``-q`` included) shows how many faults were injected and
their outcomes.
"""

from __future__ import annotations

from collections import Counter

_TALLY: dict[str, Counter[str]] = {}


def record(fault: str, outcome: str) -> None:
    """Count one injected ``fault`` (e.g. ``"SIGKILL of a sweep"``) with its ``outcome``."""
    _TALLY.setdefault(fault, Counter())[outcome] += 1


def lines() -> list[str]:
    """One line per kind of fault: how many were injected, then each outcome's count."""
    out = []
    for fault, outcomes in sorted(_TALLY.items()):
        parts = "; ".join(f"{n} x {what}" for what, n in sorted(outcomes.items()))
        out.append(f"{fault}: {sum(outcomes.values())} injected -> {parts}")
    return out
