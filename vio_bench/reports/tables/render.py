"""A table as text: Markdown, CSV, numeric CSV, LaTeX (booktabs) and HTML.

``md``, ``csv``, ``tex`` and ``html`` hold the cell texts of
:meth:`~vio_bench.reports.tables.stats.Cell.text`. ``csv-num`` is the numeric form for
analysis: an ``estimator`` column, then per table column ``<token>_mean``, ``<token>_std``
(sample standard deviation), ``<token>_n`` (runs) and ``<token>_n_failed`` (failed runs),
where ``<token>`` is the column's size and unit (``5deg``, ``-10ms``, ``2cm``, ``unsync``);
mean and std are empty where undefined.
"""

from __future__ import annotations

import csv
import html
import io
import math
from collections.abc import Callable

from vio_bench.core.errors import ConfigError
from vio_bench.reports.tables.stats import FAILS, MISSING
from vio_bench.reports.tables.table import Table

_TEX_ESCAPES = {
    "\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#", "_": r"\_",
    "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}", "^": r"\textasciicircum{}",
}


def tex_escape(text: str) -> str:
    """``text`` with LaTeX's special characters escaped."""
    return "".join(_TEX_ESCAPES.get(ch, ch) for ch in text)


def _grid(table: Table, precision: int, fmt: str, counts: bool) -> list[list[str]]:
    """Header row (column labels in ``fmt``) and one row of cell texts per estimator."""
    head = ["estimator"] + [c.label(fmt) for c in table.columns]
    body = [[est] + [table.cell(est, c.key).text(precision, counts=counts)
                     for c in table.columns]
            for est in table.estimators]
    return [head] + body


def _markdown(table: Table, precision: int, counts: bool) -> str:
    grid = _grid(table, precision, "md", counts)
    esc = [[s.replace("|", "\\|") for s in row] for row in grid]
    lines = [f"**{table.title}**", ""]
    lines.append("| " + " | ".join(esc[0]) + " |")
    lines.append("|" + "|".join([":---"] + ["---:"] * len(table.columns)) + "|")
    lines += ["| " + " | ".join(row) + " |" for row in esc[1:]]
    lines += ["", f"_{table.note}_", ""]
    return "\n".join(lines)


def _csv(table: Table, precision: int, counts: bool) -> str:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerows(_grid(table, precision, "csv", counts))
    return buf.getvalue()


def _csv_numeric(table: Table, precision: int, counts: bool) -> str:
    """Full precision (``precision`` and ``counts`` do not apply)."""
    def num(v: float) -> str:
        return format(v, ".10g") if math.isfinite(v) else ""

    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    head = ["estimator"]
    for c in table.columns:
        head += [f"{c.token}_mean", f"{c.token}_std", f"{c.token}_n", f"{c.token}_n_failed"]
    writer.writerow(head)
    for est in table.estimators:
        line = [est]
        for c in table.columns:
            cell = table.cell(est, c.key)
            line += [num(cell.mean), num(cell.std), str(cell.n_runs), str(cell.n_failed)]
        writer.writerow(line)
    return buf.getvalue()


def _latex(table: Table, precision: int, counts: bool) -> str:
    def cell(text: str) -> str:
        if text.startswith(FAILS):
            return r"\textsc{fails}" + tex_escape(text[len(FAILS):])
        if text == MISSING:
            return "---"
        return tex_escape(text).replace("±", r"$\pm$")

    head = ["Estimator"] + [c.label("tex") for c in table.columns]
    lines = [
        r"\begin{table}[t]",
        r"\centering",
        r"\caption{" + tex_escape(table.title) + ". "
        + tex_escape(table.note).replace("±", r"$\pm$").replace(MISSING, "---") + "}",
        r"\label{tab:" + table.kind + "}",
        r"\begin{tabular}{l" + "r" * len(table.columns) + "}",
        r"\toprule",
        " & ".join(head) + r" \\",
        r"\midrule",
    ]
    for est in table.estimators:
        cells = [cell(table.cell(est, c.key).text(precision, counts=counts))
                 for c in table.columns]
        lines.append(" & ".join([tex_escape(est)] + cells) + r" \\")
    lines += [r"\bottomrule", r"\end{tabular}", r"\end{table}", ""]
    return "\n".join(lines)


def _html(table: Table, precision: int, counts: bool) -> str:
    grid = _grid(table, precision, "html", counts)
    e = html.escape
    lines = [f'<table class="vio-bench-{table.kind}">',
             f"  <caption>{e(table.title)}</caption>",
             "  <thead>",
             "    <tr>" + "".join(f"<th>{e(h)}</th>" for h in grid[0]) + "</tr>",
             "  </thead>",
             "  <tbody>"]
    for row in grid[1:]:
        tds = "".join(
            f'<td class="fails">{e(v)}</td>' if v.startswith(FAILS) else f"<td>{e(v)}</td>"
            for v in row[1:])
        lines.append(f"    <tr><th>{e(row[0])}</th>{tds}</tr>")
    lines += ["  </tbody>", f"  <tfoot><tr><td colspan=\"{len(grid[0])}\">{e(table.note)}"
              "</td></tr></tfoot>", "</table>", ""]
    return "\n".join(lines)


#: Format name -> writer ``(table, precision, counts) -> text``.
_WRITERS: dict[str, Callable[[Table, int, bool], str]] = {
    "md": _markdown,
    "csv": _csv,
    "tex": _latex,
    "html": _html,
    "csv-num": _csv_numeric,
}

#: The formats of :func:`render`, e.g. for a command line's choices.
FORMATS: tuple[str, ...] = tuple(_WRITERS)


def render(table: Table, fmt: str = "md", precision: int = 2, *, counts: bool = False) -> str:
    """The table as text in ``md``, ``csv``, ``tex`` (booktabs), ``html`` or ``csv-num``.

    Args:
        table: from :func:`~vio_bench.reports.tables.query.build_table`.
        fmt: one of :data:`FORMATS`.
        precision: decimals in text cells (``csv-num`` writes full precision).
        counts: show run counts and failure shares in text cells (see
            :meth:`~vio_bench.reports.tables.stats.Cell.text`).

    Raises:
        ConfigError: unknown format.
    """
    if fmt not in _WRITERS:
        raise ConfigError(f"unknown table format '{fmt}'; expected one of: {', '.join(FORMATS)}")
    return _WRITERS[fmt](table, precision, counts)
