"""First contact, the file itself: column names, separators, encodings and line endings, what the file is, and
numbers outside the CSV grammar (the table and its check: tests/jobs/mistakes.py)."""

from __future__ import annotations

from pathlib import Path

import pytest

from .mistakes import FAST, RUN, Row, bag, check, csv, example, folder, ids, missing, read_as, set_field

# a table, one mistake a row (two lines where it is long), left as written by the formatter
# fmt: off
ROWS: list[Row] = [
    # ---- columns
    Row("column names in upper case (X,Y,Z)", csv(header=["T", "X", "Y", "Z", "SIGMA"]), RUN, 0, check=read_as(["x", "y", "z"])),
    Row("'time' instead of t", csv(header=["time", "x", "y", "z", "sigma"]), RUN, 2, ["{name}", "missing column(s) t", "rename 'time' to 't'"]),
    Row("'timestamp' instead of t", csv(header=["timestamp", "x", "y", "z", "sigma"]), RUN, 2, ["{name}", "rename 'timestamp' to 't'"]),
    Row("pos_x, pos_y, pos_z", csv(header=["t", "pos_x", "pos_y", "pos_z", "sigma"]),
        RUN, 2, ["{name}", "missing column(s) x, y, z", "rename 'pos_x' to 'x', 'pos_y' to 'y', 'pos_z' to 'z'"]),
    Row("a ROS CSV export's field names", csv(header=["%time", "field.pose.position.x", "field.pose.position.y", "field.pose.position.z", "sigma"]),
        RUN, 2, ["{name}", "rename '%time' to 't', 'field.pose.position.x' to 'x'"]),
    Row("units in the header (t [s], x [m])", csv(header=["t [s]", "x [m]", "y [m]", "z [m]", "sigma"]),
        RUN, 2, ["{name}", "rename 't [s]' to 't', 'x [m]' to 'x'"]),
    Row("x_m, y_m, z_m", csv(header=["t", "x_m", "y_m", "z_m", "sigma"]), RUN, 2, ["{name}", "rename 'x_m' to 'x'"]),
    Row("no header line", csv(text=lambda s: s.split("\n", 1)[1]), RUN, 2, ["{name}", "line 1: the first line holds numbers", "add a header line"]),
    Row("quaternion with three of four columns", csv(header=["t", "x", "y", "z", "qx"], take=("t", "x", "y", "z", "sigma")),
        RUN, 2, ["{name}", "quaternion needs all of qx,qy,qz,qw"]),
    # ---- separators, encodings, line endings
    Row("';'-separated (a European spreadsheet)", csv(sep=";"), RUN, 0, check=read_as(["x", "y", "z"])),
    Row("';'-separated with decimal commas", csv(sep=";", text=lambda s: s.replace(".", ",")),
        RUN, 2, ["{name}", "line 2", "decimal commas", "'.' as the decimal separator"]),
    Row("tab-separated", csv(sep="\t"), RUN, 0, check=read_as(["x", "y", "z"])),
    Row("blank-separated (a logger's text file)", csv(sep="  "), RUN, 0, check=read_as(["x", "y", "z"])),
    Row("Excel's 'sep=;' first line", csv(sep=";", text=lambda s: "sep=;\n" + s), RUN, 0, check=read_as(["x", "y", "z"])),
    Row("a UTF-8 BOM", csv(binary=lambda s: ("\ufeff" + s).encode()), RUN, 0, check=read_as(["x", "y", "z"])),
    Row("Windows line endings", csv(text=lambda s: s.replace("\n", "\r\n")), RUN, 0, check=read_as(["x", "y", "z"])),
    Row("Latin-1 text (a degree sign in a comment)", csv(binary=lambda s: ("# 20 \xb0C\n" + s).encode("latin-1")),
        RUN, 2, ["{name}", "cannot read as UTF-8 text"]),
    # ---- the file itself
    Row("a 2-D CSV (x, y only): a planar demonstration", csv(take=("t", "x", "y", "sigma")), RUN, 0, check=read_as(["x", "y"], constraints="box")),
    Row("a 2-D CSV with -c cylinder", csv(take=("t", "x", "y", "sigma")),
        [*RUN, "-c", "cylinder"], 2, ["{name}", "the cylinder constraint takes 3-D demonstrations", "use -c box or -c ball"]),
    Row("a 2-D CSV to a KUKA program", csv(take=("t", "x", "y", "sigma")),
        [*RUN, "-e", "krl"], 2, ["{name}", "needs a 3-D Cartesian demonstration", "drop -e krl"]),
    Row("an empty file", csv(text=lambda _s: ""), RUN, 2, ["{name}", "no header line; expected columns t,x,y,z,sigma"]),
    Row("header only", csv(text=lambda s: s.split("\n", 1)[0] + "\n"), RUN, 2, ["{name}", "0 data row(s)", "at least 4 samples"]),
    Row("a ROS 1 bag named .csv", lambda tmp: bag("x.bag")(tmp).rename(tmp / "recording.csv"),
        RUN, 2, ["{name}", "this is a ROS 1 bag", "rename it to recording.bag"]),
    Row("an MCAP file named .csv", lambda tmp: bag("x.mcap", "mcap-json")(tmp).rename(tmp / "recording.csv"),
        RUN, 2, ["{name}", "this is an MCAP file", "rename it to recording.mcap"]),
    Row("an Excel sheet", lambda tmp: (tmp / "demo.xlsx").write_bytes(b"PK\x03\x04 not really") and tmp / "demo.xlsx",
        RUN, 2, ["{name}", "save the sheet as CSV"]),
    Row("a .txt file", csv("demo.txt"), RUN, 2, ["{name}", "no installed reader takes this input", "name one with --reader"]),
    Row("a .txt file with --reader csv", csv("demo.txt"), [*RUN, "--reader", "csv", *FAST], 0, check=read_as(["x", "y", "z"])),
    Row("a folder of recordings given to run", folder, RUN, 2, ["{name}", "a folder, not a recording", "emgpost batch"]),
    Row("a missing file (a typo of its name)", missing, RUN, 2, ["demo_smal.csv", "no such file or directory", "did you mean", "demo_small.csv"]),
    Row("the input given without 'run'", example, ["{input}", "--out", "{out}"], 2, ["demo_small.csv is an input, not a command", "emgpost run"]),
    Row("--out forgotten", example, ["run", "{input}"], 2, ["Missing option '--out'", "emgpost run --help"]),
    Row("--out names the input file", example,
        ["run", "{input}", "--out", "{input}"], 2, ["demo_small.csv exists and is not a directory", "choose another --out"]),
    # ---- numbers outside the CSV grammar
    Row("a digit group separator in a number (0.0_5)", csv(text=set_field(5, 1, "0.0_5")),
        RUN, 2, ["{name}", "line 5, column 'x': '0.0_5' is not a number", "ASCII digits"]),
    Row("Arabic-Indic digits", csv(text=set_field(7, 0, "\u0661\u0662")), RUN, 2, ["{name}", "line 7, column 't'", "is not a number", "ASCII digits"]),
]
# fmt: on


@pytest.mark.parametrize("row", ROWS, ids=ids(ROWS))
def test_first_contact(row: Row, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    check(row, tmp_path, capsys)
