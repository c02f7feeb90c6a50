"""Tests of the shared text/yaml parsing helpers (all inputs are made in code)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vio_bench.core.errors import DataFormatError
from vio_bench.datasets import textio
from vio_bench.datasets.textio import Column, read_table

COLS = (Column("t", "int"), Column("a"), Column("b"))


def table(text: str, **kw):
    return read_table("mem.csv", COLS, text=text, **kw)


# --- seconds <-> ns -------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "ns"),
    [
        ("1403715274.30214", 1403715274302140000),
        ("0", 0),
        ("-1.5", -1_500_000_000),
        ("1.037359e-01", 103_735_900),
        ("4.705816e+02", 470_581_600_000),
        (".5", 500_000_000),
        ("5.", 5_000_000_000),
        ("0.0000000015", 2),  # half to even: 1.5 ns -> 2
        ("0.0000000025", 2),  # 2.5 ns -> 2
        ("46536.397971133", 46_536_397_971_133),
    ],
)
def test_seconds_to_ns_is_exact(text, ns):
    assert textio.seconds_to_ns(text) == ns


@pytest.mark.parametrize("text", ["", ".", "1.2.3", "nan", "inf", "1e", "abc", "1e99", "--1"])
def test_seconds_to_ns_rejects(text):
    with pytest.raises(ValueError):
        textio.seconds_to_ns(text)


@given(st.integers(min_value=-(2**63) + 1, max_value=2**63 - 1))
def test_ns_seconds_text_round_trip(t_ns):
    s = textio.ns_to_seconds_str(t_ns)
    assert len(s.split(".")[1]) == 9
    assert textio.seconds_to_ns(s) == t_ns


@given(st.floats(allow_nan=False, allow_infinity=False))
def test_format_float_round_trips(x):
    assert float(textio.format_float(x)) == x


def test_yaml_float_resolves_as_float_in_yaml():
    import yaml

    for x in (1e-05, 1e20, 0.1, -2.5e-9, 3.0):
        assert yaml.safe_load(f"v: {textio.yaml_float(x)}")["v"] == x


# --- tables ---------------------------------------------------------------------------------


def test_read_table_parses_comments_blank_lines_and_trailing_separator():
    t = table("#t,a,b\n\n1, 2.5 ,3\r\n2,4,5,\n")
    assert len(t) == 2
    assert t["t"].dtype == np.int64 and t["t"].tolist() == [1, 2]
    assert t["a"].tolist() == [2.5, 4.0]
    assert t.line_no.tolist() == [3, 4]
    assert t.comments == ("#t,a,b",)


def test_int_column_keeps_19_digit_stamps_exact():
    t = table("1403715273262142976,0,0\n1403715273267142912,0,0\n")
    assert t["t"].tolist() == [1403715273262142976, 1403715273267142912]


def test_truncated_row_names_line_and_first_missing_field():
    with pytest.raises(DataFormatError) as e:
        table("1,2,3\n2,4\n")
    assert e.value.line == 2 and e.value.field == "b"
    assert "truncated" in str(e.value) and "mem.csv" in str(e.value)


def test_wrong_column_count_on_first_row():
    with pytest.raises(DataFormatError) as e:
        table("1,2,3,4\n")
    assert e.value.line == 1 and "expected 3" in str(e.value)


def test_non_numeric_field():
    with pytest.raises(DataFormatError) as e:
        table("1,2,3\n2,x7,3\n")
    assert (e.value.line, e.value.field) == (2, "a")
    assert "expected a number" in str(e.value)


def test_non_integer_stamp():
    with pytest.raises(DataFormatError) as e:
        table("1.5,2,3\n")
    assert e.value.field == "t" and "integer" in str(e.value)


@pytest.mark.parametrize("bad", ["nan", "inf", "-inf", "1e400"])
def test_nan_not_allowed(bad):
    with pytest.raises(DataFormatError) as e:
        table(f"1,2,3\n2,3,{bad}\n")
    assert (e.value.line, e.value.field) == (2, "b") and "finite" in str(e.value)


def test_nan_allowed_when_column_says_so():
    t = read_table("m", (Column("t", "int"), Column("a", allow_nan=True)), text="1,nan\n")
    assert np.isnan(t["a"][0])


@pytest.mark.parametrize("rows", ["1,0,0\n1,0,0\n", "2,0,0\n1,0,0\n"])
def test_non_increasing_stamps(rows):
    with pytest.raises(DataFormatError) as e:
        table("#h\n" + rows, increasing="t")
    assert e.value.line == 3 and e.value.field == "t" and "line 2" in str(e.value)


def test_empty_table_is_an_error():
    with pytest.raises(DataFormatError, match="0 data rows"):
        table("# only a header\n")


def test_variable_counts_prefix_and_consistency():
    t = table("1,2\n2,3\n", counts=(2, 3))
    assert t.columns == ("t", "a") and not t.has("b")
    with pytest.raises(DataFormatError) as e:
        table("1,2\n2,3,4\n", counts=(2, 3))
    assert e.value.line == 2 and "like line 1" in str(e.value)


def test_seconds_and_whitespace_columns_and_header_lines():
    cols = (Column("time", "seconds"), Column("x"))
    t = read_table("m.txt", cols, delimiter=None, header_lines=1,
                   text="Time x\n46534.47837579   1\n46536.397971133\t2\n")
    assert t["time"].tolist() == [46_534_478_375_790, 46_536_397_971_133]
    assert t.comments == ("Time x",)


def test_missing_file_and_non_utf8(tmp_path):
    with pytest.raises(DataFormatError, match="not found"):
        read_table(tmp_path / "nope.csv", COLS)
    p = tmp_path / "bin.csv"
    p.write_bytes(b"1,2,3\n2,\xff\xfe,3\n")
    with pytest.raises(DataFormatError) as e:
        read_table(p, COLS)
    assert e.value.line == 2 and "UTF-8" in str(e.value)


def test_text_column_rejects_empty():
    cols = (Column("t", "int"), Column("name", "text"))
    assert read_table("m", cols, text="1,a.png\n")["name"].tolist() == ["a.png"]
    with pytest.raises(DataFormatError) as e:
        read_table("m", cols, text="1,a.png\n2,\n")
    # a trailing empty field is dropped, so this row is truncated
    assert e.value.line == 2 and e.value.field == "name"


# --- yaml -----------------------------------------------------------------------------------


def test_load_yaml_accepts_opencv_header_and_matrix_tag(tmp_path):
    p = tmp_path / "s.yaml"
    p.write_text(
        "%YAML:1.0\n---\nT: !!opencv-matrix\n  rows: 2\n  cols: 2\n  dt: d\n"
        "  data: [1.0, 2.0, 3.0, 4.0]\nnoise: 1e-05\n")
    doc = textio.load_yaml(p)
    assert textio.yaml_matrix(doc, "T", p, (2, 2)).tolist() == [[1, 2], [3, 4]]
    assert textio.yaml_get(doc, "noise", p, float) == 1e-05  # PyYAML leaves it a string


def test_yaml_errors_name_key_and_line(tmp_path):
    p = tmp_path / "s.yaml"
    p.write_text("a: 1\nb: [1, 2\nc: 3\n")
    with pytest.raises(DataFormatError) as e:
        textio.load_yaml(p)
    assert e.value.line is not None and "invalid yaml" in str(e.value)
    p.write_text("a: 1\nm: {rows: 2, cols: 2, data: [1, 2, 3]}\nv: [1, x]\n")
    doc = textio.load_yaml(p)
    with pytest.raises(DataFormatError) as e:
        textio.yaml_get(doc, "missing", p)
    assert e.value.field == "missing" and "missing key" in str(e.value)
    with pytest.raises(DataFormatError, match="3 numbers, expected 4"):
        textio.yaml_matrix(doc, "m", p, (2, 2))
    with pytest.raises(DataFormatError, match="entry 1"):
        textio.yaml_numbers(doc, "v", p, 2)
    p.write_text("- 1\n- 2\n")
    with pytest.raises(DataFormatError, match="mapping"):
        textio.load_yaml(p)


def test_yaml_matrix_block_reads_back_exactly(tmp_path):
    M = np.random.default_rng(0).normal(size=(4, 4)) * 1e-3
    p = tmp_path / "m.yaml"
    p.write_text(textio.yaml_matrix_block("T_BS", M))
    assert np.array_equal(textio.yaml_matrix(textio.load_yaml(p), "T_BS", p, (4, 4)), M)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.integers(0, 10**18), min_size=1, max_size=20, unique=True))
def test_int_stamps_survive_table_round_trip(stamps):
    stamps = sorted(stamps)
    text = "".join(f"{t},0.5,1\n" for t in stamps)
    assert table(text, increasing="t")["t"].tolist() == stamps


def test_yaml_field_errors_name_the_line(tmp_path):
    from vio_bench.core.errors import DataFormatError
    from vio_bench.datasets.textio import load_yaml, yaml_get, yaml_matrix, yaml_numbers

    path = tmp_path / "sensor.yaml"
    path.write_text("%YAML:1.0\nsensor_type: camera\n\nrate_hz: fast\n"
                    "intrinsics: [458.6, foo, 367.2, 248.4]\n"
                    "T_BS:\n  cols: 4\n  rows: 3\n  data: [1, 0, 0, 0]\n")
    doc = load_yaml(path)
    with pytest.raises(DataFormatError, match=r"line 4, field 'rate_hz': expected a finite"):
        yaml_get(doc, "rate_hz", path, float)
    with pytest.raises(DataFormatError, match=r"line 5, field 'intrinsics': entry 1 is 'foo'"):
        yaml_numbers(doc, "intrinsics", path, 4)
    with pytest.raises(DataFormatError, match=r"line 8, field 'T_BS.rows': expected 4, got 3"):
        yaml_matrix(doc, "T_BS", path, (4, 4))
    assert doc == {"sensor_type": "camera", "rate_hz": "fast",
                   "intrinsics": [458.6, "foo", 367.2, 248.4],
                   "T_BS": {"cols": 4, "rows": 3, "data": [1, 0, 0, 0]}}
