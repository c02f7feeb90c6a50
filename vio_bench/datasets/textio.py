"""Text-file parsing shared by the dataset readers: numeric tables, exact decimal seconds, yaml.

Every problem with a file becomes a :class:`~vio_bench.core.errors.DataFormatError` that names
the file, the 1-based line and the column or key at fault, and says what was expected.

Convention: integer-nanosecond stamps are parsed exactly (``int``), and decimal seconds are
converted to nanoseconds with integer arithmetic (no float rounding), so that a file written
with :func:`ns_to_seconds_str` reads back to the same ``int64`` stamps.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping
from collections.abc import Sequence as Seq
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from vio_bench.core.errors import DataFormatError
from vio_bench.core.timeutil import NS_PER_S

KINDS = ("int", "float", "seconds", "text")
_INT64_MAX = np.iinfo(np.int64).max
_DECIMAL = re.compile(r"^([+-]?)(\d*)(?:\.(\d*))?(?:[eE]([+-]?\d+))?$")


@dataclass(frozen=True)
class Column:
    """One column of a table.

    Attributes:
        name: column name used in messages and for lookup.
        kind: ``"int"`` (exact integer, e.g. ns stamps), ``"float"``, ``"seconds"``
            (decimal seconds, stored as exact int64 nanoseconds) or ``"text"`` (kept as str).
        allow_nan: whether NaN/inf are accepted (floats only).
    """

    name: str
    kind: str = "float"
    allow_nan: bool = False

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"Column kind must be one of {KINDS}, got {self.kind!r}")


@dataclass(frozen=True, eq=False)
class Table:
    """Parsed rows of a text table.

    Attributes:
        path: the file.
        columns: names of the columns present (a prefix of the requested columns).
        data: name -> ``(N,)`` array (int64 for ``int``/``seconds`` columns, str for ``text``,
            float64 otherwise).
        line_no: ``(N,)`` 1-based line number of each row in the file.
        comments: the comment/header lines, stripped, in file order.
    """

    path: Path
    columns: tuple[str, ...]
    data: Mapping[str, np.ndarray]
    line_no: np.ndarray
    comments: tuple[str, ...]

    def __len__(self) -> int:
        return int(self.line_no.shape[0])

    def __getitem__(self, name: str) -> np.ndarray:
        return self.data[name]

    def has(self, name: str) -> bool:
        return name in self.data

    def stack(self, names: Iterable[str]) -> np.ndarray:
        """Columns side by side as a ``(N, k)`` float64 array."""
        return np.stack([np.asarray(self.data[n], dtype=np.float64) for n in names], axis=1)


def require_file(path: Path, what: str) -> Path:
    """Return ``path`` if it is a file, else raise naming what the file should hold."""
    path = Path(path)
    if not path.is_file():
        where = "is not a file" if path.exists() else "not found"
        raise DataFormatError(path, f"{what} {where}")
    return path


def require_dir(path: Path, what: str) -> Path:
    """Return ``path`` if it is a folder, else raise naming what it should hold."""
    path = Path(path)
    if not path.is_dir():
        where = "is not a folder" if path.exists() else "not found"
        raise DataFormatError(path, f"{what} {where}")
    return path


def read_text(path: Path) -> str:
    """Whole file as UTF-8 text; undecodable bytes are reported with their line."""
    path = Path(path)
    raw = path.read_bytes()
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise DataFormatError(path, f"not UTF-8 text ({exc.reason})", line=line) from None


# ---------------------------------------------------------------------------------------------
# numbers


def seconds_to_ns(text: str) -> int:
    """Exact nanoseconds of a decimal seconds string (``"1403715274.30214"``, ``"1e-3"``).

    Digits beyond the nanosecond are rounded half to even. Raises ``ValueError`` for anything
    that is not a finite decimal number or does not fit int64 nanoseconds.
    """
    m = _DECIMAL.match(text.strip())
    if m is None or not (m.group(2) or m.group(3)):
        raise ValueError(f"not a decimal number: {text!r}")
    sign, whole, frac, exp = m.group(1), m.group(2), m.group(3) or "", m.group(4)
    e = int(exp) if exp else 0
    if abs(e) > 40:
        raise ValueError(f"exponent out of range: {text!r}")
    mantissa = int((whole or "0") + frac)
    power = e - len(frac) + 9
    if power >= 0:
        ns = mantissa * 10**power
    else:
        div = 10**-power
        q, r = divmod(mantissa, div)
        if 2 * r > div or (2 * r == div and q % 2 == 1):
            q += 1
        ns = q
    if ns > _INT64_MAX:
        raise ValueError(f"out of int64 nanosecond range: {text!r}")
    return -ns if sign == "-" else ns


def ns_to_seconds_str(t_ns: int) -> str:
    """Seconds with exactly nine decimals from integer ns (``123`` -> ``"0.000000123"``)."""
    t = int(t_ns)
    sign = "-" if t < 0 else ""
    s, ns = divmod(abs(t), NS_PER_S)
    return f"{sign}{s}.{ns:09d}"


def format_float(x: float) -> str:
    """Shortest text that reads back to the same float64 (``repr``)."""
    return repr(float(x))


def _convert_one(path: Path, text: str, col: Column, line: int) -> int | float:
    try:
        if col.kind == "int":
            v: int | float = int(text)
            if not -_INT64_MAX - 1 <= v <= _INT64_MAX:
                raise ValueError
            return v
        if col.kind == "seconds":
            return seconds_to_ns(text)
        v = float(text)
    except ValueError:
        expected = {
            "int": "an integer",
            "seconds": "a decimal number of seconds",
            "float": "a number",
        }[col.kind]
        shown = text if len(text) <= 40 else text[:37] + "..."
        raise DataFormatError(path, f"expected {expected}, got {shown!r}", line=line,
                              field=col.name) from None
    if not col.allow_nan and not np.isfinite(v):
        raise DataFormatError(path, f"expected a finite number, got {text!r}", line=line,
                              field=col.name)
    return v


def _convert_column(path: Path, texts: list[str], col: Column, lines: list[int]) -> np.ndarray:
    if col.kind == "text":
        for t, ln in zip(texts, lines, strict=True):
            if not t:
                raise DataFormatError(path, "empty field, expected text", line=ln, field=col.name)
        return np.array(texts, dtype=object)
    if col.kind == "seconds":
        pairs = zip(texts, lines, strict=True)
        return np.array([_convert_one(path, t, col, ln) for t, ln in pairs], dtype=np.int64)
    dtype = np.int64 if col.kind == "int" else np.float64
    try:
        arr = np.array(texts).astype(dtype) if texts else np.zeros(0, dtype)
    except (ValueError, OverflowError):
        # locate the first bad field for the message
        for t, ln in zip(texts, lines, strict=True):
            _convert_one(path, t, col, ln)
        raise DataFormatError(path, "unparsable column", field=col.name) from None
    if col.kind == "float" and not col.allow_nan:
        bad = np.flatnonzero(~np.isfinite(arr))
        if bad.size:
            i = int(bad[0])
            raise DataFormatError(path, f"expected a finite number, got {texts[i]!r}",
                                  line=lines[i], field=col.name)
    return arr


def read_table(
    path: Path,
    columns: Seq[Column],
    *,
    delimiter: str | None = ",",
    comment: str = "#",
    counts: Seq[int] | None = None,
    header_lines: int = 0,
    increasing: str | None = None,
    min_rows: int = 1,
    text: str | None = None,
) -> Table:
    """Parse a delimited numeric text table with row-level validation.

    Args:
        path: the file (also used in messages when ``text`` is given).
        columns: the expected columns, in file order.
        delimiter: field separator; ``None`` splits on runs of whitespace. Fields are stripped.
        comment: lines starting with this (after leading blanks) are comments; blank lines
            are skipped.
        counts: accepted numbers of fields per row (default: exactly ``len(columns)``); a row
            with ``k`` fields fills the first ``k`` columns. Every row must have as many
            fields as the first data row.
        header_lines: number of leading non-comment lines to treat as header.
        increasing: name of an ``int``/``seconds`` column that must strictly increase.
        min_rows: fewest data rows accepted.
        text: file content, when already read.

    Returns:
        The parsed :class:`Table`.

    Raises:
        DataFormatError: missing file, wrong field count, unparsable or non-finite field,
            non-increasing stamps, too few rows.
    """
    path = Path(path)
    if text is None:
        require_file(path, "table")
        text = read_text(path)
    allowed = tuple(counts) if counts is not None else (len(columns),)
    if any(not 0 < k <= len(columns) for k in allowed):
        raise ValueError(f"counts {allowed} must lie in 1..{len(columns)}")
    comments: list[str] = []
    rows: list[list[str]] = []
    lines: list[int] = []
    n_fields: int | None = None
    first_line = 0
    skipped_header = 0
    for ln, raw in enumerate(text.splitlines(), start=1):
        s = raw.strip()
        if not s:
            continue
        if comment and s.startswith(comment):
            comments.append(s)
            continue
        if skipped_header < header_lines:
            comments.append(s)
            skipped_header += 1
            continue
        fields = [f.strip() for f in s.split(delimiter)] if delimiter else s.split()
        if delimiter and len(fields) > 1 and fields[-1] == "":
            fields.pop()  # tolerate one trailing separator
        k = len(fields)
        if n_fields is None:
            if k not in allowed:
                raise DataFormatError(
                    path, f"{k} fields, expected {_counts_text(allowed)} ({_names(columns)})",
                    line=ln)
            n_fields, first_line = k, ln
        elif k != n_fields:
            missing = columns[k].name if k < n_fields else None
            what = f"row truncated: {k} fields" if k < n_fields else f"{k} fields"
            raise DataFormatError(
                path, f"{what}, expected {n_fields} like line {first_line}",
                line=ln, field=missing)
        rows.append(fields)
        lines.append(ln)
    if len(rows) < min_rows:
        raise DataFormatError(path, f"{len(rows)} data rows, expected at least {min_rows}")
    used = columns[: n_fields or allowed[0]]
    data: dict[str, np.ndarray] = {}
    for j, col in enumerate(used):
        data[col.name] = _convert_column(path, [r[j] for r in rows], col, lines)
    line_no = np.asarray(lines, dtype=np.int64)
    if increasing is not None and increasing in data:
        check_increasing_column(path, data[increasing], line_no, increasing)
    return Table(path, tuple(c.name for c in used), data, line_no, tuple(comments))


def check_increasing_column(path: Path, t: np.ndarray, line_no: np.ndarray, name: str) -> None:
    """Raise unless stamps ``t`` strictly increase, naming the first offending line."""
    if t.size < 2:
        return
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        i = int(bad[0]) + 1
        rel = "equal to" if t[i] == t[i - 1] else "earlier than"
        raise DataFormatError(
            path,
            f"timestamp {int(t[i])} is {rel} the previous one {int(t[i - 1])} "
            f"(line {int(line_no[i - 1])}); expected strictly increasing stamps",
            line=int(line_no[i]), field=name)


def _counts_text(allowed: tuple[int, ...]) -> str:
    return " or ".join(str(k) for k in allowed)


def _names(columns: Seq[Column]) -> str:
    return ", ".join(c.name for c in columns)


# ---------------------------------------------------------------------------------------------
# yaml


class YamlMapping(dict):
    """A yaml mapping that remembers the 1-based line of each of its keys (``key_lines``),
    so errors about a field can name its line."""

    key_lines: dict[str, int]


class _Loader(yaml.SafeLoader):
    """Safe loader that also accepts OpenCV's ``!!opencv-matrix`` tag (as a plain mapping) and
    builds every other mapping as a :class:`YamlMapping`."""


def _construct_mapping(loader: _Loader, node: yaml.MappingNode) -> Any:
    data = YamlMapping()
    data.key_lines = {str(k.value): k.start_mark.line + 1 for k, _ in node.value
                      if isinstance(k, yaml.ScalarNode)}
    yield data
    data.update(loader.construct_mapping(node))


_Loader.add_constructor("tag:yaml.org,2002:map", _construct_mapping)


_Loader.add_constructor(
    "tag:yaml.org,2002:opencv-matrix",
    lambda loader, node: loader.construct_mapping(node, deep=True),
)


def load_yaml(path: Path) -> dict[str, Any]:
    """Top-level mapping of a yaml file; OpenCV's ``%YAML:1.0`` first line is accepted."""
    path = require_file(Path(path), "yaml file")
    text = read_text(path)
    lines = text.splitlines()
    if lines and lines[0].strip().startswith("%YAML:"):
        lines[0] = ""  # keep line numbers; OpenCV writes a directive PyYAML rejects
    try:
        doc = yaml.load("\n".join(lines), Loader=_Loader)  # noqa: S506 - safe subclass
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = mark.line + 1 if mark is not None else None
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise DataFormatError(path, f"invalid yaml: {problem}", line=line) from None
    if not isinstance(doc, dict):
        got = type(doc).__name__
        raise DataFormatError(path, f"expected a yaml mapping at top level, got {got}")
    return doc


def _yaml_number(v: Any) -> float | None:
    """A finite float from a yaml scalar; PyYAML leaves ``1e-05`` (no dot) as a string."""
    if isinstance(v, bool):
        return None
    if isinstance(v, str):
        try:
            v = float(v)
        except ValueError:
            return None
    if not isinstance(v, int | float) or not np.isfinite(v):
        return None
    return float(v)


def yaml_line(doc: Mapping[str, Any], key: str) -> int | None:
    """The 1-based line of ``key`` in the file ``doc`` was read from, if known."""
    return getattr(doc, "key_lines", {}).get(key)


def yaml_get(doc: Mapping[str, Any], key: str, path: Path, kind: type | None = None) -> Any:
    """``doc[key]``, checked for presence and (optionally) type (``float`` accepts ints)."""
    if key not in doc:
        raise DataFormatError(path, f"missing key (found: {', '.join(map(str, doc)) or 'none'})",
                              field=key)
    v = doc[key]
    line = yaml_line(doc, key)
    if kind is float:
        x = _yaml_number(v)
        if x is None:
            raise DataFormatError(path, f"expected a finite number, got {v!r}", field=key,
                                  line=line)
        return x
    if kind is int:
        if isinstance(v, bool) or not isinstance(v, int):
            raise DataFormatError(path, f"expected an integer, got {v!r}", field=key, line=line)
        return v
    if kind is not None and not isinstance(v, kind):
        raise DataFormatError(path, f"expected {kind.__name__}, got {v!r}", field=key,
                              line=line)
    return v


def yaml_numbers(doc: Mapping[str, Any], key: str, path: Path, n: int | Seq[int]) -> np.ndarray:
    """A flat list of ``n`` finite numbers under ``key`` (``n`` may list accepted lengths)."""
    v = yaml_get(doc, key, path)
    return _as_numbers(v, path, key, (n,) if isinstance(n, int) else tuple(n),
                       yaml_line(doc, key))


def yaml_matrix(doc: Mapping[str, Any], key: str, path: Path, shape: tuple[int, int]) -> np.ndarray:
    """A matrix under ``key``: ASL/OpenCV ``{rows, cols, data}``, nested rows or a flat list."""
    v = yaml_get(doc, key, path)
    line = yaml_line(doc, key)
    rows, cols = shape
    if isinstance(v, Mapping):
        if "data" not in v:
            raise DataFormatError(path, "matrix without 'data' entry", field=f"{key}.data",
                                  line=line)
        for name, want in (("rows", rows), ("cols", cols)):
            if name in v and v[name] != want:
                raise DataFormatError(path, f"expected {want}, got {v[name]!r}",
                                      field=f"{key}.{name}", line=yaml_line(v, name) or line)
        line = yaml_line(v, "data") or line
        v = v["data"]
    if isinstance(v, list) and v and all(isinstance(r, list) for r in v):
        if len(v) != rows or any(len(r) != cols for r in v):
            raise DataFormatError(path, f"expected {rows} rows of {cols} numbers", field=key,
                                  line=line)
        v = [x for r in v for x in r]
    return _as_numbers(v, path, key, (rows * cols,), line).reshape(rows, cols)


def _as_numbers(v: Any, path: Path, key: str, lengths: tuple[int, ...],
                line: int | None = None) -> np.ndarray:
    if not isinstance(v, list):
        want = _counts_text(lengths)
        raise DataFormatError(path, f"expected a list of {want} numbers, got {v!r}", field=key,
                              line=line)
    if len(v) not in lengths:
        raise DataFormatError(path, f"{len(v)} numbers, expected {_counts_text(lengths)}",
                              field=key, line=line)
    out = np.empty(len(v))
    for i, x in enumerate(v):
        num = _yaml_number(x)
        if num is None:
            raise DataFormatError(path, f"entry {i} is {x!r}, expected a finite number",
                                  field=key, line=line)
        out[i] = num
    return out


def yaml_float(x: float) -> str:
    """``repr`` of a float in a form YAML 1.1 resolves as a float (``1e-05`` -> ``1.0e-05``)."""
    s = format_float(x)
    if "e" in s and "." not in s:
        s = s.replace("e", ".0e", 1)
    return s


def yaml_matrix_block(key: str, M: np.ndarray, indent: str = "") -> str:
    """ASL/Kalibr style matrix entry (``rows``/``cols``/``data``), numbers in ``repr`` form."""
    M = np.asarray(M, dtype=np.float64)
    rows, cols = M.shape
    pad = indent + "  "
    head = f"{pad}data: ["
    body = (",\n" + " " * len(head)).join(
        ", ".join(yaml_float(x) for x in M[r]) for r in range(rows))
    return f"{indent}{key}:\n{pad}cols: {cols}\n{pad}rows: {rows}\n{head}{body}]\n"


def yaml_list(values: Iterable[float]) -> str:
    """Flow-style list of numbers in ``repr`` form (``[1.0, 2.5]``)."""
    return "[" + ", ".join(yaml_float(v) for v in values) + "]"
