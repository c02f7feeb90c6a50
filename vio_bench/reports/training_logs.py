"""Training-curve logs (the learned model's ``NAME-curves.csv``) read for the Fig. 5 plot."""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vio_bench.reports.missing import MissingData

log = logging.getLogger(__name__)

LOSS_KINDS = ("f2f", "se3", "joint")
X_COLUMNS = ("epoch", "step", "iteration", "iter", "global_step")


@dataclass(frozen=True, eq=False)
class TrainingLog:
    """One training run's curves.

    Attributes:
        label: the loss kind (``f2f``, ``se3``, ``joint``) or the file's stem.
        path: the CSV file.
        x_label: the x column (``epoch``, ``step``, …, or ``row``).
        x: ``(N,)`` x values.
        train: training curves, column name -> ``(N,)`` (NaN where a row has none).
        val: validation curves (``val_loss``, ``val_ate``, …), column name -> ``(N,)``.
    """

    label: str
    path: Path
    x_label: str
    x: np.ndarray
    train: dict[str, np.ndarray]
    val: dict[str, np.ndarray]


def read_training_log(path: str | Path, label: str | None = None) -> TrainingLog:
    """Read a training CSV log, tolerantly.

    Expected columns (header names are matched case-insensitively; others are ignored):

    - x: ``epoch`` (used when its values do not repeat), else ``step``, ``iteration``,
      ``iter`` or ``global_step``; without any, the row number;
    - training loss: ``train_loss``, ``loss`` or ``training_loss``; else every column starting
      with ``train`` (``vio_bench.learned.train_loop`` writes ``train_f2f`` and ``train_pose``,
      the two terms of the loss);
    - validation: the columns starting with ``val`` that hold ``ate`` (``val_ate``,
      ``val_ate_m``: what the learned model's log has), else every ``val…`` column
      (``val_loss``).

    This reads the ``NAME-curves.csv`` of ``vio_bench.learned.train_loop`` (``epoch, step, …,
    train_f2f, train_pose, val_ate_m, val_rot_deg``; its epoch-0 row holds validation only).

    Empty or non-numeric cells read as NaN; ``#`` lines are comments.

    Raises:
        MissingData: no header, or no training-loss and no validation column.
    """
    import csv

    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise MissingData(f"{path}: cannot read training log: {exc}") from exc
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    table = list(csv.reader(lines))
    if not table:
        raise MissingData(f"{path}: empty training log")
    head = [h.strip().lower() for h in table[0]]

    def column(i: int) -> np.ndarray:
        out = np.full(len(table) - 1, np.nan)
        for k, row in enumerate(table[1:]):
            try:
                out[k] = float(row[i])
            except (IndexError, ValueError):
                pass
        return out

    cols = {h: column(i) for i, h in enumerate(head) if h}
    x_label, x = "row", np.arange(len(table) - 1, dtype=np.float64)
    for name in X_COLUMNS:
        v = cols.get(name)
        if v is not None and np.isfinite(v).any() and (
                name != "epoch" or len(np.unique(v[np.isfinite(v)])) == np.isfinite(v).sum()
                or not any(n in cols for n in X_COLUMNS[1:])):
            x_label, x = name, v
            break
    train_names = [n for n in ("train_loss", "loss", "training_loss") if n in cols][:1]
    train_names = train_names or [n for n in cols if n.startswith("train")]
    train = {n: cols[n] for n in train_names if np.isfinite(cols[n]).any()}
    val = {n: v for n, v in cols.items() if n.startswith("val") and np.isfinite(v).any()}
    val = {n: v for n, v in val.items() if "ate" in n} or val
    if not train and not val:
        raise MissingData(f"{path}: no training-loss or validation column among "
                          f"{', '.join(head)} (expected e.g. epoch, train_loss, val_loss, val_ate)")
    if label is None:
        stem = path.stem.lower()
        label = next((k for k in LOSS_KINDS if k in stem), path.stem)
    return TrainingLog(label, path, x_label, x, train, val)


def read_training_logs(logs: str | Path | Mapping[str, str | Path]) -> list[TrainingLog]:
    """Every readable log of a folder of CSVs (sorted by loss kind), a file, or a mapping
    ``{label: path}``; unreadable files are skipped with a warning.

    Raises:
        MissingData: nothing readable.
    """
    if isinstance(logs, Mapping):
        items: list[tuple[str | None, Path]] = [(k, Path(v)) for k, v in logs.items()]
    else:
        p = Path(logs)
        if p.is_dir():
            items = [(None, f) for f in sorted(p.glob("*.csv"))]
        elif p.is_file():
            items = [(None, p)]
        else:
            raise MissingData(f"no training logs at {p}")
    out, problems = [], []
    for label, f in items:
        try:
            out.append(read_training_log(f, label))
        except MissingData as exc:
            log.warning("%s", exc)
            problems.append(str(exc))
    if not out:
        raise MissingData("no readable training log (CSV with epoch/step and train_loss/"
                          "val_loss/val_ate columns)" + (": " + "; ".join(problems)
                                                          if problems else f" in {logs}"))
    order = {k: i for i, k in enumerate(LOSS_KINDS)}
    return sorted(out, key=lambda r: (order.get(r.label, len(order)), r.label))
