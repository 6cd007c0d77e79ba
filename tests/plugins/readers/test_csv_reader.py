"""The CSV reader's documented format, beyond the error cases in test_bad_input.py."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from emgpost_csv import CsvReader


def write(tmp_path: Path, header: str, rows: list[str]) -> Path:
    path = tmp_path / "d.csv"
    path.write_text("# a comment\n" + header + "\n" + "\n".join(rows) + "\n", encoding="utf-8")
    return path


def test_column_order_extra_text_columns_and_out_of_range_sigma(tmp_path: Path) -> None:
    rows = [f"{s:.2f},{0.1 * i},{i / 10:.1f},label{i},0,1" for i, s in enumerate([-0.2, 0.3, 0.5, 1.4, 0.9])]
    demo = CsvReader().read(write(tmp_path, "sigma,x,t,note,y,z", rows), {})
    np.testing.assert_allclose(demo.t, [0, 0.1, 0.2, 0.3, 0.4])
    np.testing.assert_allclose(demo.q[:, 0], [0, 0.1, 0.2, 0.3, 0.4])
    np.testing.assert_allclose(demo.q[:, 2], 1.0)
    # Outside [0, 1] is unknown (NaN; the pipeline uses ρ_min there), never clipped.
    np.testing.assert_allclose(demo.sigma, [np.nan, 0.3, 0.5, np.nan, 0.9])
    assert demo.meta["ignored_columns"] == ["note"]
    assert [(iv["start_sample"], iv["reason"], iv["lines"]) for iv in demo.meta["sigma"]["unknown_intervals"]] == [
        (0, "out-of-range", [3, 3]),
        (3, "out-of-range", [6, 6]),
    ]
    assert demo.axes == ("x", "y", "z") and demo.kind == "cartesian"


def test_quaternion_columns(tmp_path: Path) -> None:
    rows = [f"{i / 10},0,0,{i / 100},0,0,{np.sin(i / 20):.12f},{np.cos(i / 20):.12f},0.5" for i in range(6)]
    demo = CsvReader().read(write(tmp_path, "t,x,y,z,qx,qy,qz,qw,sigma", rows), {})
    assert demo.quat is not None and demo.quat.shape == (6, 4)
    np.testing.assert_allclose(np.linalg.norm(demo.quat, axis=1), 1.0, atol=1e-9)


def test_utf8_bom_and_blank_lines(tmp_path: Path) -> None:
    path = tmp_path / "bom.csv"
    path.write_bytes("\ufefft,x,y,z,sigma\n\n0,0,0,0,0\n0.1,1,0,0,0\n\n0.2,2,0,0,0\n0.3,3,0,0,1\n".encode())
    demo = CsvReader().read(path, {})
    assert demo.n == 4 and demo.sigma[-1] == 1.0


@pytest.mark.parametrize("name,ok", [("a.csv", True), ("a.CSV", True), ("a.txt", False)])
def test_can_read(tmp_path: Path, name: str, ok: bool) -> None:
    path = tmp_path / name
    path.write_text("t,x,y,z,sigma\n")
    assert CsvReader().can_read(path) is ok


# ---- the number grammar: ASCII decimals; nan only where the column allows a missing value

GOOD = ["12", "-0.5", "+.5", "5.", "1e-3", "+1.5E+03", " 0.25 ", "007"]
BAD = ["0.0_5", "1_000", "١٢", "１２", "\u00a012", "0x1p3", "1,5", "1.5e", "e5", "+-1", "1d5", "0.5m", "½"]


@pytest.mark.parametrize("value", GOOD)
def test_numbers_of_the_grammar_are_read(tmp_path: Path, value: str) -> None:
    rows = [f"{i / 10},{value if i == 2 else 0},0,0,0.5" for i in range(5)]
    demo = CsvReader().read(write(tmp_path, "t,x,y,z,sigma", [r.replace("1,5", "1.5") for r in rows]), {})
    assert demo.q[2, 0] == float(value)


@pytest.mark.parametrize("value", BAD)
@pytest.mark.parametrize("column", ["x", "sigma", "t"])
def test_numbers_outside_the_grammar_are_refused_with_line_column_and_value(
    tmp_path: Path, value: str, column: str
) -> None:
    from emgpost.errors import InputError

    cols = ["t", "x", "y", "z", "sigma"]
    rows = []
    for i in range(5):
        vals = {"t": f"{i / 10}", "x": "0", "y": "0", "z": "0", "sigma": "0.5"}
        if i == 2:
            vals[column] = value
        rows.append(";".join(vals[c] for c in cols) if "," in value else ",".join(vals[c] for c in cols))
    header = (";" if "," in value else ",").join(cols)
    if "," in value:  # a ';' file with a decimal comma: its own message
        with pytest.raises(InputError, match="decimal commas"):
            CsvReader().read(write(tmp_path, header, rows), {})
        return
    with pytest.raises(InputError) as err:
        CsvReader().read(write(tmp_path, header, rows), {})
    msg = str(err.value)
    assert f"line 5, column '{column}': {value.strip(' ')!r} is not a number" in msg, msg
    assert "ASCII digits" in msg


def test_a_long_bad_value_is_cut(tmp_path: Path) -> None:
    from emgpost.errors import InputError

    rows = [f"{i / 10},{'1' * 5000 + '_' if i == 1 else 0},0,0" for i in range(5)]
    with pytest.raises(InputError, match=r"column 'x': '1{39}…' is not a number") as err:
        CsvReader().read(write(tmp_path, "t,x,y,z", rows), {})
    assert len(str(err.value)) < 300


def test_nan_and_empty_are_a_missing_sigma_only(tmp_path: Path) -> None:
    from emgpost.errors import InputError

    rows = [f"{i / 10},0,0,0,{s}" for i, s in enumerate(["0.5", "nan", "", "NaN", "0.5"])]
    demo = CsvReader().read(write(tmp_path, "t,x,y,z,sigma", rows), {})
    assert np.isnan(demo.sigma[1:4]).all() and demo.sigma[0] == 0.5
    for bad, say in (("nan", "value is nan"), ("", "'' is not a number"), ("inf", "value is inf")):
        rows = [f"{i / 10},{bad if i == 2 else 0},0,0,0.5" for i in range(5)]
        with pytest.raises(InputError, match=f"line 5, column 'x': {say}"):
            CsvReader().read(write(tmp_path, "t,x,y,z,sigma", rows), {})


def test_text_in_a_column_not_read_does_not_matter(tmp_path: Path) -> None:
    rows = [f"{i / 10},0,0,0,Übergang_{i}" for i in range(5)]
    demo = CsvReader().read(write(tmp_path, "t,x,y,z,note", rows), {})
    assert demo.n == 5 and demo.meta["ignored_columns"] == ["note"]


@pytest.mark.parametrize(
    "insert",
    [
        "# a comment between rows",
        "",
        "   ",
    ],
)
def test_one_loadtxt_call_reads_what_the_line_by_line_way_reads(tmp_path: Path, insert: str) -> None:
    """A file with nothing but numbers below its header is read in one loadtxt call; a comment or blank line sends
    it the line-by-line way: both give the same columns, and the line numbers of the file."""
    from emgpost.csvtable import read_header, read_table

    rng = np.random.default_rng(4)
    rows = [",".join(f"{v:.9g}" for v in (i / 100, *rng.normal(size=3), rng.uniform())) for i in range(200)]
    plain = tmp_path / "plain.csv"
    plain.write_text("t,x,y,z,sigma\n" + "\n".join(rows) + "\n", encoding="utf-8")
    mixed = tmp_path / "mixed.csv"
    mixed.write_text("t,x,y,z,sigma\n" + "\n".join([*rows[:50], insert, *rows[50:]]) + "\n", encoding="utf-8")
    used = ["t", "x", "z", "sigma"]
    a = read_table(plain, *read_header(plain, "t,x,y,z,sigma"), used)
    b = read_table(mixed, *read_header(mixed, "t,x,y,z,sigma"), used)
    for name in used:
        assert np.array_equal(a.columns[name], b.columns[name])
        assert a.columns[name].dtype == np.float64 and a.columns[name].shape == (200,)
    assert a.line_no.tolist() == list(range(2, 202))
    assert b.line_no.tolist() == [*range(2, 52), *range(53, 203)]
    np.testing.assert_array_equal(a.columns["t"], np.array([float(r.split(",")[0]) for r in rows]))


@pytest.mark.parametrize("bad_row", ["0.5,1,2,3", "0.5,1,2,3,0.5,9", "0.5,1,,3,0.5"])
def test_a_row_of_another_width_or_an_empty_field_is_still_refused_by_line(tmp_path: Path, bad_row: str) -> None:
    from emgpost.csvtable import read_header, read_table
    from emgpost.errors import InputError

    rows = [f"{i / 10},{i},0,0,0.5" for i in range(5)]
    path = tmp_path / "d.csv"
    path.write_text("t,x,y,z,sigma\n" + "\n".join([*rows, bad_row]) + "\n", encoding="utf-8")
    with pytest.raises(InputError, match=r"line 7"):
        read_table(path, *read_header(path, "t,x,y,z,sigma"), ["t", "x", "y", "z", "sigma"])
