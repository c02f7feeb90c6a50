"""Time conventions: integer nanoseconds inside the library, seconds only at file edges."""

from __future__ import annotations

import numpy as np

NS_PER_S = 1_000_000_000


def sec_to_ns(t_s: np.ndarray | float) -> np.ndarray:
    """Seconds (float) to integer nanoseconds, rounded to the nearest ns. Returns ``int64``."""
    return np.rint(np.asarray(t_s, dtype=np.float64) * NS_PER_S).astype(np.int64)


def ns_to_sec(t_ns: np.ndarray | int) -> np.ndarray:
    """Integer nanoseconds to float seconds (``float64``).

    Exact in the round trip through :func:`sec_to_ns` only below 2**51 ns (~26 days), so
    absolute stamps (EuRoC's are Unix epoch nanoseconds) stay integer inside the library."""
    return np.asarray(t_ns, dtype=np.int64).astype(np.float64) / NS_PER_S


def check_increasing(t_ns: np.ndarray, name: str = "t_ns") -> None:
    """Raise ``ValueError`` unless ``t_ns`` is a 1-D strictly increasing integer array."""
    t_ns = np.asarray(t_ns)
    if t_ns.ndim != 1:
        raise ValueError(f"{name} must be 1-D, got shape {t_ns.shape}")
    if not np.issubdtype(t_ns.dtype, np.integer):
        raise ValueError(f"{name} must be integer nanoseconds, got dtype {t_ns.dtype}")
    if t_ns.size > 1:
        bad = np.flatnonzero(np.diff(t_ns) <= 0)
        if bad.size:
            i = int(bad[0])
            raise ValueError(
                f"{name} not strictly increasing at index {i + 1}: {t_ns[i]} then {t_ns[i + 1]}"
            )


def associate(
    t_a_ns: np.ndarray, t_b_ns: np.ndarray, max_diff_ns: int
) -> tuple[np.ndarray, np.ndarray]:
    """Nearest-neighbour association of two increasing stamp arrays.

    Each element of ``a`` is matched with its nearest stamp in ``b`` when they differ by at
    most ``max_diff_ns``; each ``b`` is used at most once (the closest ``a`` wins).

    Returns:
        ``(idx_a, idx_b)``: matched index arrays of equal length, increasing.
    """
    t_a = np.asarray(t_a_ns, dtype=np.int64)
    t_b = np.asarray(t_b_ns, dtype=np.int64)
    if t_a.size == 0 or t_b.size == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    j = np.searchsorted(t_b, t_a)
    lo = np.clip(j - 1, 0, t_b.size - 1)
    hi = np.clip(j, 0, t_b.size - 1)
    pick = np.where(np.abs(t_b[lo] - t_a) <= np.abs(t_b[hi] - t_a), lo, hi)
    diff = np.abs(t_b[pick] - t_a)
    ok = diff <= max_diff_ns
    idx_a = np.flatnonzero(ok)
    idx_b = pick[ok]
    # keep, for each b, only the closest a
    order = np.lexsort((diff[ok], idx_b))
    first = np.ones(order.size, dtype=bool)
    first[1:] = idx_b[order][1:] != idx_b[order][:-1]
    keep = np.sort(order[first])
    return idx_a[keep], idx_b[keep]
