"""Does a calibration sweep of the learned estimators show the paper's shape?

Reads a results store that holds the calibration sweep

    vio-bench run --estimators vinet,vinet-aug,vnet,imu-only,zero-motion \\
        --sweep rot=0,5,10,15deg --seeds 3

(plus, for the last check, the classical estimators' sweep in the same store) and checks what
VINet's Table 1 shows:

1. ``vinet-aug`` at 15° is within 1.5× of its own 0° ATE (mean over runs);
2. ``vinet`` without augmentation degrades: ≥ 1.5× its 0° ATE at 15°;
3. at 0°, ``vinet`` beats ``imu-only``, ``zero-motion`` and ``vnet`` on every test sequence,
   in ATE (posyaw) and in final position error (each a mean over the seeds of that sequence);
4. ``vinet-aug`` beats every fixed-calibration classical estimator in the store at 10° and
   15° (a classical cell that FAILS counts as beaten).

Prints the per-sequence numbers and one line per check; exits 1 when a check fails, 2 when
the store lacks the runs a check needs.

    python benchmarks/learned_shape.py --results vio-bench-results
"""

from __future__ import annotations

import argparse
import math
import sys
from collections import defaultdict

from vio_bench.reports.tables import build_table, column_of
from vio_bench.runner.store import ResultsStore

LEARNED = ("vinet", "vinet-aug", "vnet")
FLOORS = ("imu-only", "zero-motion")
ONLINE_CALIBRATION_SUFFIX = "-calib"  # estimators that estimate the calibration themselves
METRICS = ("ate_posyaw", "final_position_error")


def per_sequence(store: ResultsStore, dataset: str, key: str) -> tuple[dict, dict]:
    """``{estimator: {sequence: {metric: mean over done seeds}}}`` of the calibration column
    ``key`` (``"rot=0"`` holds the unperturbed runs and ``rot=0deg`` alike), and the failed
    counts ``{estimator: {sequence: n}}``."""
    acc: dict = defaultdict(lambda: defaultdict(lambda: defaultdict(list)))
    failed: dict = defaultdict(lambda: defaultdict(int))
    for row in store.rows(dataset=dataset):
        column = column_of("calibration", row["perturbation"])
        if column is None or column.key != key:
            continue
        if row["status"] != "done":
            failed[row["estimator"]][row["sequence"]] += 1
            continue
        for m in METRICS:
            v = row.get(m)
            if v is not None and math.isfinite(v):
                acc[row["estimator"]][row["sequence"]][m].append(v)
    means = {
        est: {s: {m: sum(v) / len(v) for m, v in ms.items()} for s, ms in seqs.items()}
        for est, seqs in acc.items()
    }
    return means, failed


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--results", default="vio-bench-results", help="results folder")
    ap.add_argument("--dataset", default="synthetic:euroc-like")
    args = ap.parse_args(argv)

    store = ResultsStore(args.results, create=False)
    table = build_table(args.results, "calibration", dataset=args.dataset)
    keys = [c.key for c in table.columns]
    missing = [k for k in ("rot=0", "rot=10", "rot=15") if k not in keys]
    if missing or not set(LEARNED) <= set(table.estimators):
        print(f"the store lacks the sweep: columns {keys}, estimators {table.estimators}")
        return 2

    def mean(est: str, key: str) -> float:
        cell = table.cell(est, key)
        return math.inf if cell.fails else cell.mean

    print("calibration table (ATE posyaw, m):")
    for est in table.estimators:
        print(f"  {est:16s}" + "".join(f" {table.cell(est, k).text():>26s}" for k in keys))

    means, failed = per_sequence(store, args.dataset, "rot=0")
    sequences = sorted(means.get("vinet", {}))
    print("\nat 0°, per test sequence (mean over seeds): ATE posyaw / final position error, m")
    for est in (*LEARNED, *FLOORS):
        cells = []
        for s in sequences:
            ms = means.get(est, {}).get(s, {})
            fails = failed.get(est, {}).get(s, 0)
            text = " / ".join(f"{ms[m]:.2f}" if m in ms else "—" for m in METRICS)
            cells.append(text + (f" ({fails} failed)" if fails else ""))
        pairs = zip(sequences, cells, strict=True)
        print(f"  {est:12s}" + "".join(f"{s}: {c:24s}" for s, c in pairs))

    checks: list[tuple[str, bool]] = []
    a0, a15 = mean("vinet-aug", "rot=0"), mean("vinet-aug", "rot=15")
    checks.append((f"vinet-aug 15° / 0° = {a15 / a0:.2f} (≤ 1.5)", a15 <= 1.5 * a0))
    v0, v15 = mean("vinet", "rot=0"), mean("vinet", "rot=15")
    checks.append((f"vinet 15° / 0° = {v15 / v0:.2f} (≥ 1.5)", v15 >= 1.5 * v0))
    for other in ("imu-only", "zero-motion", "vnet"):
        for m in METRICS:
            ok = bool(sequences) and all(
                m in means["vinet"][s] and failed.get("vinet", {}).get(s, 0) == 0
                and means["vinet"][s][m] < means.get(other, {}).get(s, {}).get(m, math.inf)
                for s in sequences
            )
            checks.append((f"0°: vinet < {other} in {m} on every test sequence", ok))
    classical = [e for e in table.estimators
                 if e not in (*LEARNED, *FLOORS) and not e.endswith(ONLINE_CALIBRATION_SUFFIX)]
    for key in ("rot=10", "rot=15"):
        aug = mean("vinet-aug", key)
        for est in classical:
            other = mean(est, key)
            shown = "FAILS" if math.isinf(other) else f"{other:.2f}"
            checks.append((f"{key}: vinet-aug {aug:.2f} < {est} {shown}", aug < other))

    print()
    for text, ok in checks:
        print(("PASS " if ok else "FAIL ") + text)
    return 0 if all(ok for _, ok in checks) else 1


if __name__ == "__main__":
    sys.exit(main())
