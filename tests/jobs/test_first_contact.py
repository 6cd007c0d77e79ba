"""First contact: the mistakes a new user makes with their own recording, each with its outcome.

One table. Each row is a realistic mistake: how its input is made (a real CSV, a real ROS 1 / ROS 2 bag
written with rosbags, a real MCAP file, or one of the real third-party bags when ``../shared`` is there),
the command line, the exit status, and what the message must say. A mistake the tool should simply take
(a BOM, upper-case column names, a ``;``-separated file, a planar x, y file) is a row with exit 0, and its
check says what was read. Every other row exits 2 with exactly one line on stderr, ``Error: ...``, that
names the file (or, for an option refused before the read, the option) and the fix; no traceback, and no
output folder is left behind.

The CSV reader reads ``;``-, tab- and blank-separated files (the header line says which, as a spreadsheet's
``sep=;`` line does) and refuses decimal commas with the fix: a ``;`` file with ``.`` decimals is unambiguous,
one with ``,`` decimals is not worth guessing at. A CSV with ``x, y`` and no ``z`` is a planar demonstration,
fitted with box constraints by default, like a turtlesim bag.

A recording without any stiffness source (a bag with poses only, a CSV without ``sigma``) runs at the tight
tolerance, ρ_min everywhere, with one note naming how to give σ. A tolerance the recording cannot meet
(position, orientation or joints) is exit 2, naming the problem, the option and a value that fits.
"""

from __future__ import annotations

import dataclasses
import json
import re
import shutil
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from emgpost.app import cli
from emgpost.testing import bagfixtures
from emgpost.testing.synth import experiment1_demo

from ..conftest import EXAMPLE, ROOT, SHARED

TURTLES = SHARED / "fixtures" / "third_party" / "ros-bags" / "rosbag.js" / "fixtures" / "example.bag"
FAST = ["-c", "box", "-s", "piqp"]  # where the solver is not the point

BASE = experiment1_demo(duration=4.0, rate=100.0, seed=11)  # 400 samples, about 0.2 m of path
COLS = {"t": BASE.t, "x": BASE.q[:, 0], "y": BASE.q[:, 1], "z": BASE.q[:, 2], "sigma": BASE.sigma}


def _text(header: list[str], columns: list[np.ndarray], sep: str = ",", fmt: str = "{:.17g}") -> str:
    rows = [sep.join(fmt.format(v) for v in vals) for vals in zip(*columns, strict=True)]
    return "\n".join([sep.join(header), *rows]) + "\n"


def csv(
    name: str = "demo.csv",
    *,
    header: list[str] | None = None,
    take: tuple[str, ...] = ("t", "x", "y", "z", "sigma"),
    scale: dict[str, float] | None = None,
    sep: str = ",",
    edit: Callable[[dict[str, np.ndarray]], None] | None = None,
    text: Callable[[str], str] | None = None,
    binary: Callable[[str], bytes] | None = None,
) -> Callable[[Path], Path]:
    """A builder of a CSV file from BASE: columns ``take`` (renamed to ``header``), scaled, edited, as text."""

    def build(tmp: Path) -> Path:
        cols = {k: np.array(COLS[k], dtype=np.float64) * (scale or {}).get(k, 1.0) for k in take}
        if edit is not None:
            edit(cols)
        body = _text(header or list(take), [cols[k] for k in take], sep)
        path = tmp / name
        if binary is not None:
            path.write_bytes(binary(body))
        else:
            path.write_text(text(body) if text is not None else body, encoding="utf-8", newline="")
        return path

    return build


def bag(
    name: str,
    fmt: str = "ros1",
    *,
    q_scale: float = 1.0,
    sigma_scale: float | None = None,
) -> Callable[[Path], Path]:
    """A real bag / MCAP file of BASE written by emgpost.testing.bagfixtures (rosbags, mcap)."""

    def build(tmp: Path) -> Path:
        demo = BASE if q_scale == 1.0 else dataclasses.replace(BASE, q=BASE.q * q_scale, q_ref=BASE.q_ref * q_scale)
        extra = {} if sigma_scale is None else {"sigma_t": BASE.t, "sigma_values": BASE.sigma * sigma_scale}
        return bagfixtures.write_demo(demo, tmp / name, fmt, **extra)

    return build


def turtles(tmp: Path) -> Path:
    if not TURTLES.is_file():
        pytest.skip(f"{TURTLES} is absent (../shared)")
    return TURTLES


def example(tmp: Path) -> Path:
    shutil.copy(EXAMPLE, tmp / "demo_small.csv")
    return tmp / "demo_small.csv"


def folder(tmp: Path) -> Path:
    d = tmp / "recordings"
    d.mkdir()
    csv()(d)
    return d


def missing(tmp: Path) -> Path:
    example(tmp)
    return tmp / "demo_smal.csv"


def job_file(text: str) -> Callable[[Path], Path]:
    def build(tmp: Path) -> Path:
        (tmp / "job.toml").write_text(text, encoding="utf-8")
        return csv()(tmp)

    return build


def _dup_t(cols: dict[str, np.ndarray]) -> None:
    cols["t"][100] = cols["t"][99]


def _back_t(cols: dict[str, np.ndarray]) -> None:
    cols["t"][100] = cols["t"][98]


def _nan_x(cols: dict[str, np.ndarray]) -> None:
    cols["x"][50] = np.nan


def _few_sigma_out(cols: dict[str, np.ndarray]) -> None:
    cols["sigma"][[10, 11, 200]] = [1.2, 1.3, -0.1]


def _field(line: int, column: int, value: str) -> Callable[[str], str]:
    """Replace one field of a CSV text: ``line`` counted from 1 (the header is line 1), ``column`` from 0."""

    def edit(text: str) -> str:
        lines = text.split("\n")
        fields = lines[line - 1].split(",")
        fields[column] = value
        lines[line - 1] = ",".join(fields)
        return "\n".join(lines)

    return edit


def _out_and_back(cols: dict[str, np.ndarray]) -> None:
    """A hand that goes 0.2 m along x and straight back: a cusp no time law can run through at speed."""
    n = len(cols["t"])
    cols["x"] = np.r_[np.linspace(0.0, 0.2, n // 2), np.linspace(0.2, 0.0, n - n // 2)]
    cols["y"] = np.zeros(n)
    cols["z"] = np.zeros(n)


def fanuc(build: Callable[[Path], Path]) -> Callable[[Path], Path]:
    def with_fanuc(tmp: Path) -> Path:
        import importlib.util

        if importlib.util.find_spec("emgpost_fanuc") is None:
            pytest.skip("examples/emgpost-fanuc is not installed")
        return build(tmp)

    return with_fanuc


def arm(fmt: str, name: str) -> Callable[[Path], Path]:
    """The generated Panda-like recording (Pose at 25 Hz without header, JointState on another clock, no EMG)."""

    def build(tmp: Path) -> Path:
        from emgpost.testing import armbag

        return armbag.write_arm(armbag.arm_recording(seed=3), tmp / name, fmt)

    return build


def _manifest(out: Path) -> dict:
    return json.loads((out / "manifest.json").read_text(encoding="utf-8"))


@dataclass(frozen=True)
class Row:
    """One mistake: ``build(tmp) -> input``, argv (``{input}``, ``{out}``, ``{tmp}``), exit status, what to say."""

    what: str
    build: Callable[[Path], Path | None]
    argv: list[str]
    rc: int
    say: list[str] = field(default_factory=list)  # substrings of the one error line; "{name}": the input's name
    check: Callable[[Path, str], None] | None = None  # exit 0: (out folder, stderr) -> assertions


def _read_as(axes: list[str], rows: int = 400, constraints: str | None = None) -> Callable[[Path, str], None]:
    def check(out: Path, _err: str) -> None:
        doc = _manifest(out)
        assert doc["input"]["axes"] == axes and doc["input"]["samples"] == rows, doc["input"]
        assert doc["verification"]["passed"]
        if constraints:
            assert doc["constraints"]["set"] == constraints, doc["constraints"]

    return check


def _unknown_sigma(k: int) -> Callable[[Path, str], None]:
    def check(out: Path, err: str) -> None:
        doc = _manifest(out)
        assert doc["stiffness"]["unknown_samples"] == k, doc["stiffness"]
        assert doc["verification"]["passed"]

    return check


def _tight_everywhere(note: str) -> Callable[[Path, str], None]:
    def check(out: Path, err: str) -> None:
        doc = _manifest(out)
        st = doc["stiffness"]
        assert st["source"] == "none" and st["unknown_samples"] == doc["input"]["samples"], st
        assert [i["reason"] for i in st["unknown_intervals"]] == ["no-source"], st["unknown_intervals"]
        assert note in err and doc["verification"]["passed"], err

    return check


def _let_through(what: str) -> Callable[[Path, str], None]:
    def check(out: Path, err: str) -> None:
        assert re.search(rf"warning: .*{what}.*\(accepted: --allow-implausible\)", err), err
        doc = _manifest(out)
        assert doc["options"]["allow_implausible"] is True and doc["verification"]["passed"]

    return check


RUN = ["run", "{input}", "--out", "{out}", "-q"]
LOUD = ["run", "{input}", "--out", "{out}"]  # the warnings of what --allow-implausible let through
OR_PASS = "or pass --allow-implausible"

ROWS: list[Row] = [
    # ---- columns
    Row(
        "column names in upper case (X,Y,Z)",
        csv(header=["T", "X", "Y", "Z", "SIGMA"]),
        RUN,
        0,
        check=_read_as(["x", "y", "z"]),
    ),
    Row(
        "'time' instead of t",
        csv(header=["time", "x", "y", "z", "sigma"]),
        RUN,
        2,
        ["{name}", "missing column(s) t", "rename 'time' to 't'"],
    ),
    Row(
        "'timestamp' instead of t",
        csv(header=["timestamp", "x", "y", "z", "sigma"]),
        RUN,
        2,
        ["{name}", "rename 'timestamp' to 't'"],
    ),
    Row(
        "pos_x, pos_y, pos_z",
        csv(header=["t", "pos_x", "pos_y", "pos_z", "sigma"]),
        RUN,
        2,
        ["{name}", "missing column(s) x, y, z", "rename 'pos_x' to 'x', 'pos_y' to 'y', 'pos_z' to 'z'"],
    ),
    Row(
        "a ROS CSV export's field names",
        csv(header=["%time", "field.pose.position.x", "field.pose.position.y", "field.pose.position.z", "sigma"]),
        RUN,
        2,
        ["{name}", "rename '%time' to 't', 'field.pose.position.x' to 'x'"],
    ),
    Row(
        "units in the header (t [s], x [m])",
        csv(header=["t [s]", "x [m]", "y [m]", "z [m]", "sigma"]),
        RUN,
        2,
        ["{name}", "rename 't [s]' to 't', 'x [m]' to 'x'"],
    ),
    Row("x_m, y_m, z_m", csv(header=["t", "x_m", "y_m", "z_m", "sigma"]), RUN, 2, ["{name}", "rename 'x_m' to 'x'"]),
    Row(
        "no header line",
        csv(text=lambda s: s.split("\n", 1)[1]),
        RUN,
        2,
        ["{name}", "line 1: the first line holds numbers", "add a header line"],
    ),
    Row(
        "quaternion with three of four columns",
        csv(header=["t", "x", "y", "z", "qx"], take=("t", "x", "y", "z", "sigma")),
        RUN,
        2,
        ["{name}", "quaternion needs all of qx,qy,qz,qw"],
    ),
    # ---- separators, encodings, line endings
    Row("';'-separated (a European spreadsheet)", csv(sep=";"), RUN, 0, check=_read_as(["x", "y", "z"])),
    Row(
        "';'-separated with decimal commas",
        csv(sep=";", text=lambda s: s.replace(".", ",")),
        RUN,
        2,
        ["{name}", "line 2", "decimal commas", "'.' as the decimal separator"],
    ),
    Row("tab-separated", csv(sep="\t"), RUN, 0, check=_read_as(["x", "y", "z"])),
    Row("blank-separated (a logger's text file)", csv(sep="  "), RUN, 0, check=_read_as(["x", "y", "z"])),
    Row(
        "Excel's 'sep=;' first line",
        csv(sep=";", text=lambda s: "sep=;\n" + s),
        RUN,
        0,
        check=_read_as(["x", "y", "z"]),
    ),
    Row("a UTF-8 BOM", csv(binary=lambda s: ("\ufeff" + s).encode()), RUN, 0, check=_read_as(["x", "y", "z"])),
    Row("Windows line endings", csv(text=lambda s: s.replace("\n", "\r\n")), RUN, 0, check=_read_as(["x", "y", "z"])),
    Row(
        "Latin-1 text (a degree sign in a comment)",
        csv(binary=lambda s: ("# 20 \xb0C\n" + s).encode("latin-1")),
        RUN,
        2,
        ["{name}", "cannot read as UTF-8 text"],
    ),
    # ---- the file itself
    Row(
        "a 2-D CSV (x, y only): a planar demonstration",
        csv(take=("t", "x", "y", "sigma")),
        RUN,
        0,
        check=_read_as(["x", "y"], constraints="box"),
    ),
    Row(
        "a 2-D CSV with -c cylinder",
        csv(take=("t", "x", "y", "sigma")),
        [*RUN, "-c", "cylinder"],
        2,
        ["{name}", "the cylinder constraint takes 3-D demonstrations", "use -c box or -c ball"],
    ),
    Row(
        "a 2-D CSV to a KUKA program",
        csv(take=("t", "x", "y", "sigma")),
        [*RUN, "-e", "krl"],
        2,
        ["{name}", "needs a 3-D Cartesian demonstration", "drop -e krl"],
    ),
    Row("an empty file", csv(text=lambda _s: ""), RUN, 2, ["{name}", "no header line; expected columns t,x,y,z,sigma"]),
    Row(
        "header only",
        csv(text=lambda s: s.split("\n", 1)[0] + "\n"),
        RUN,
        2,
        ["{name}", "0 data row(s)", "at least 4 samples"],
    ),
    Row(
        "a ROS 1 bag named .csv",
        lambda tmp: bag("x.bag")(tmp).rename(tmp / "recording.csv"),
        RUN,
        2,
        ["{name}", "this is a ROS 1 bag", "rename it to recording.bag"],
    ),
    Row(
        "an MCAP file named .csv",
        lambda tmp: bag("x.mcap", "mcap-json")(tmp).rename(tmp / "recording.csv"),
        RUN,
        2,
        ["{name}", "this is an MCAP file", "rename it to recording.mcap"],
    ),
    Row(
        "an Excel sheet",
        lambda tmp: (tmp / "demo.xlsx").write_bytes(b"PK\x03\x04 not really") and tmp / "demo.xlsx",
        RUN,
        2,
        ["{name}", "save the sheet as CSV"],
    ),
    Row(
        "a .txt file",
        csv("demo.txt"),
        RUN,
        2,
        ["{name}", "no installed reader takes this input", "name one with --reader"],
    ),
    Row(
        "a .txt file with --reader csv",
        csv("demo.txt"),
        [*RUN, "--reader", "csv", *FAST],
        0,
        check=_read_as(["x", "y", "z"]),
    ),
    Row(
        "a folder of recordings given to run", folder, RUN, 2, ["{name}", "a folder, not a recording", "emgpost batch"]
    ),
    Row(
        "a missing file (a typo of its name)",
        missing,
        RUN,
        2,
        ["demo_smal.csv", "no such file or directory", "did you mean", "demo_small.csv"],
    ),
    Row(
        "the input given without 'run'",
        example,
        ["{input}", "--out", "{out}"],
        2,
        ["demo_small.csv is an input, not a command", "emgpost run"],
    ),
    Row("--out forgotten", example, ["run", "{input}"], 2, ["Missing option '--out'", "emgpost run --help"]),
    Row(
        "--out names the input file",
        example,
        ["run", "{input}", "--out", "{input}"],
        2,
        ["demo_small.csv exists and is not a directory", "choose another --out"],
    ),
    # ---- time
    Row(
        "duplicated timestamps",
        csv(edit=_dup_t),
        RUN,
        2,
        ["{name}", "duplicated timestamp", "timestamps must strictly increase"],
    ),
    Row(
        "time going backwards",
        csv(edit=_back_t),
        RUN,
        2,
        ["{name}", "decreasing timestamp", "timestamps must strictly increase"],
    ),
    Row(
        "time in ms (a 4 s demo read as 67 min at 0.1 Hz)",
        csv(scale={"t": 1000.0}),
        RUN,
        2,
        ["{name}", "0.1 Hz, below 5 Hz", "is t in milliseconds? give it in seconds (divide by 1000)", OR_PASS],
    ),
    Row(
        "time in ns (ROS stamps)",
        csv(edit=lambda c: c.__setitem__("t", 1.7e18 + c["t"] * 1e9)),
        RUN,
        2,
        ["{name}", "below 5 Hz", "is t in nanoseconds?", "divide by 1e+09"],
    ),
    Row(
        "time as absolute epoch seconds",
        csv(edit=lambda c: c.__setitem__("t", 1.7e9 + c["t"])),
        [*RUN, *FAST],
        0,
        check=_read_as(["x", "y", "z"]),
    ),
    Row(
        "a genuinely slow recording (1 Hz)",
        csv(edit=lambda c: c.__setitem__("t", np.arange(len(c["t"])) * 1.0)),
        RUN,
        2,
        ["{name}", "1 Hz, below 5 Hz", "record the pose at 5 Hz or more", OR_PASS],
    ),
    Row(
        "time in ms with --allow-implausible",
        csv(scale={"t": 1000.0}),
        [*LOUD, *FAST, "--allow-implausible"],
        0,
        check=_let_through("below 5 Hz"),
    ),
    # ---- positions
    Row(
        "positions in mm",
        csv(scale={"x": 1e3, "y": 1e3, "z": 1e3}),
        RUN,
        2,
        ["{name}", "positions span", "more than 20 m", "are they in mm? divide by 1000", OR_PASS],
    ),
    Row(
        "positions in cm",
        csv(scale={"x": 100.0, "y": 100.0, "z": 100.0}),
        RUN,
        2,
        ["{name}", "more than 20 m", "are they in mm or cm? divide by 1000 or by 100"],
    ),
    Row(
        "NaN in a position",
        csv(edit=_nan_x),
        RUN,
        2,
        ["{name}", "column 'x': value is nan", "remove or repair those rows"],
    ),
    # ---- stiffness σ
    Row(
        "σ in percent",
        csv(scale={"sigma": 100.0}),
        RUN,
        2,
        ["{name}", "every value of the sigma column lies outside [0, 1]", "is it in percent? divide by 100", OR_PASS],
    ),
    Row(
        "σ in percent with --allow-implausible",
        csv(scale={"sigma": 100.0}),
        [*LOUD, *FAST, "--allow-implausible"],
        0,
        check=_let_through("outside \\[0, 1\\]"),
    ),
    Row(
        "a few σ outside [0, 1]: unknown there, not an error",
        csv(edit=_few_sigma_out),
        [*RUN, *FAST],
        0,
        check=_unknown_sigma(3),
    ),
    Row(
        "σ with an offset, all negative",
        csv(edit=lambda c: c.__setitem__("sigma", c["sigma"] * 10 - 20)),
        RUN,
        2,
        ["{name}", "lies outside [0, 1]", "rescale it"],
    ),
    # ---- tolerances
    Row(
        "--rho-min 5 --rho-max 25 meant as mm",
        csv(),
        [*RUN, "--rho-min", "5", "--rho-max", "25"],
        2,
        [
            "{name}",
            "ρ_min (--rho-min, rho_min) = 5 m is larger than the whole path",
            "give them in metres (--rho-min 0.005 --rho-max 0.025)",
            OR_PASS,
        ],
    ),
    Row(
        "rho_min in mm through --set",
        csv(),
        [*RUN, "--set", "rho_min=5", "--set", "rho_max=25"],
        2,
        ["{name}", "is larger than the whole path", "--rho-min 0.005"],
    ),
    Row(
        "rho_min > rho_max",
        csv(),
        [*RUN, "--rho-min", "0.03", "--rho-max", "0.01"],
        2,
        ["--rho-min (0.03 m) is larger than --rho-max (0.01 m); swap them"],
    ),
    Row(
        "a unit in a number ('5mm')",
        csv(),
        [*RUN, "--rho-min", "5mm"],
        2,
        ["'5mm' is not a valid float", "emgpost run --help"],
    ),
    # ---- plugin names and options
    Row("-e krll", csv(), [*RUN, "-e", "krll"], 2, ["no exporter named 'krll'", "did you mean 'krl'?"]),
    Row(
        "-c cylnder",
        csv(),
        [*RUN, "-c", "cylnder"],
        2,
        ["no constraint set named 'cylnder'", "did you mean 'cylinder'?"],
    ),
    Row(
        "-s clarabell", csv(), [*RUN, "-s", "clarabell"], 2, ["no solver named 'clarabell'", "did you mean 'clarabel'?"]
    ),
    Row(
        "--mapper lineer",
        csv(),
        [*RUN, "--mapper", "lineer"],
        2,
        ["no stiffness mapper named 'lineer'", "did you mean 'linear'?"],
    ),
    Row(
        "--time-law constant_speed",
        csv(),
        [*RUN, "--time-law", "constant_speed"],
        2,
        ["'constant_speed' is not one of", "'constant-speed'"],
    ),
    Row(
        "a typo'd --constraint-option",
        csv(),
        [*RUN, "--constraint-option", "stop_sped=0.01"],
        2,
        ["--constraint-option stop_sped", "did you mean 'stop_speed'?"],
    ),
    Row(
        "a typo'd --solver-option",
        csv(),
        [*RUN, "-s", "clarabel", "--solver-option", "max_itr=50"],
        2,
        ["--solver-option max_itr", "did you mean 'max_iter'?"],
    ),
    Row(
        "a typo'd --export-option",
        csv(),
        [*RUN, "-e", "krl", "--export-option", "krl.moton=lin"],
        2,
        ["export option krl.moton", "did you mean 'motion'?"],
    ),
    Row(
        "a typo'd --mapper-option",
        csv(),
        [*RUN, "--mapper", "power", "--mapper-option", "gama=2"],
        2,
        ["'power' has no option 'gama'", "valid options: gamma"],
    ),
    Row(
        "a bag's reader option on a CSV",
        csv(),
        [*RUN, "--reader-option", "pose_topic=/robot/pose"],
        2,
        ["{name}", "unknown reader option(s) pose_topic", "a CSV file has none"],
    ),
    Row(
        "a typo'd CSV reader option",
        csv(),
        [*RUN, "--reader-option", "emg_scal=2"],
        2,
        ["{name}", "did you mean 'emg_scale'?"],
    ),
    Row(
        "an unknown --set key",
        csv(),
        [*RUN, "--set", "rho_mn=0.004"],
        2,
        ["unknown key 'rho_mn'", "did you mean 'rho_min'?"],
    ),
    # ---- exporter options: bounded, and checked before the read
    Row(
        "urscript.feature=1e308",
        csv(),
        [*RUN, "-e", "urscript", "--export-option", "urscript.feature=[1e308,0,0,0,0,0]"],
        2,
        ["exporter 'urscript': option feature=[1e+308, 0, 0, 0, 0, 0]", "must be 6 values", "emgpost backends"],
    ),
    Row(
        "krl.tool=99 with a misspelt input: the option is refused first",
        missing,
        [*RUN, "-e", "krl", "--export-option", "krl.tool=99"],
        2,
        ["exporter 'krl': option tool=99: must be an integer in 1..16"],
    ),
    Row(
        "a NaN exporter option",
        csv(),
        [*RUN, "-e", "krl", "--export-option", "krl.speed=NaN"],
        2,
        ["exporter 'krl': option speed=NaN: must be demo or a number in (0, 2]"],
    ),
    Row(
        "Fanuc uframe=99",
        fanuc(csv()),
        [*RUN, "-e", "fanuc-ls", "--set", "fanuc-ls.uframe=99"],
        2,
        ["exporter 'fanuc-ls': option uframe=99: must be an integer in 0..9"],
    ),
    Row(
        "an exporter option out of bounds in the job file",
        job_file('exporters = ["krl"]\n[export_options.krl]\nbase = 99\n'),
        [*RUN, "--config", "{tmp}/job.toml"],
        2,
        ["job.toml", "option base=99: must be an integer in 0..32"],
    ),
    # ---- numbers outside the CSV grammar
    Row(
        "a digit group separator in a number (0.0_5)",
        csv(text=_field(5, 1, "0.0_5")),
        RUN,
        2,
        ["{name}", "line 5, column 'x': '0.0_5' is not a number", "ASCII digits"],
    ),
    Row(
        "Arabic-Indic digits",
        csv(text=_field(7, 0, "\u0661\u0662")),
        RUN,
        2,
        ["{name}", "line 7, column 't'", "is not a number", "ASCII digits"],
    ),
    # ---- exit 2 for what is the input's, not emgpost's: these exited 1
    Row(
        "a path that turns straight back, run time-optimal",
        csv(edit=_out_and_back),
        [*RUN, *FAST, "--time-law", "time-optimal"],
        2,
        ["{name}", "--time-law time-optimal", "cusp", "smooth the fit more"],
    ),
    Row(
        "a demonstration faster than the Panda's limits",
        csv(edit=lambda c: c.__setitem__("t", c["t"] / 100)),
        [*RUN, *FAST, "-e", "poses-csv", "--export-option", "poses-csv.limits=panda"],
        2,
        ["{name}", "exceeds the Panda limit 1.7", "slow the playback down"],
    ),
    Row(
        "a clock jump to 1e308 s in the last row",
        csv(text=_field(401, 0, "1e308")),
        RUN,
        2,
        ["{name}", "the 400 samples span 1e+308 s", "check the t column"],
    ),
    Row(
        "timestamps 1e-300 s apart",
        csv(edit=lambda c: c.__setitem__("t", np.arange(len(c["t"])) * 1e-300)),
        RUN,
        2,
        ["{name}"],  # the rate or the span: either refusal names the file
    ),
    # ---- job files
    Row(
        "--config names a missing file",
        csv(),
        [*RUN, "--config", "{tmp}/nosuch.toml"],
        2,
        ["nosuch.toml: cannot read the job file"],
    ),
    Row("--config names the CSV", csv(), [*RUN, "--config", "{input}"], 2, ["demo.csv: not valid TOML"]),
    Row(
        "a typo'd key in the job file",
        job_file('consraints = "box"\n'),
        [*RUN, "--config", "{tmp}/job.toml"],
        2,
        ["job.toml: unknown key 'consraints'", "did you mean 'constraints'?"],
    ),
    # ---- bags and MCAP
    Row(
        "a typo'd pose topic (ROS 1 bag)",
        bag("demo.bag"),
        [*RUN, "--reader-option", "pose_topic=/robot/pse"],
        2,
        ["{name}", "pose_topic='/robot/pse': no such topic", "did you mean '/robot/pose'?"],
    ),
    Row(
        "a typo'd reader option (ROS 1 bag)",
        bag("demo.bag"),
        [*RUN, "--reader-option", "pose_topc=/robot/pose"],
        2,
        ["{name}", "unknown reader option(s) pose_topc", "did you mean 'pose_topic'?"],
    ),
    Row(
        "a relative topic name (ROS 1 bag): taken",
        bag("demo.bag"),
        [*RUN, *FAST, "--reader-option", "pose_topic=robot/pose"],
        0,
        check=_read_as(["x", "y", "z"]),
    ),
    Row(
        "σ topic in percent (rosbag2, MCAP storage)",
        bag("rec", "ros2-mcap", sigma_scale=100.0),
        RUN,
        2,
        ["{name}", "every value of the sigma topic /emg/sigma lies outside [0, 1]", "is it in percent? divide by 100"],
    ),
    Row(
        "positions in mm (plain MCAP, JSON)",
        bag("demo.mcap", "mcap-json", q_scale=1000.0),
        RUN,
        2,
        ["{name}", "are they in mm? divide by 1000"],
    ),
    Row(
        "constant_sigma in percent (ROS 1 bag)",
        bag("demo.bag"),
        [*RUN, "--reader-option", "constant_sigma=50"],
        2,
        ["{name}", "constant_sigma=50 must be in [0.0, 1.0]", "give constant_sigma=0.5"],
    ),
    Row(
        "real turtlesim bag, a typo'd topic",
        turtles,
        [*RUN, "--reader-option", "pose_topic=/turtle1/pse"],
        2,
        ["example.bag", "no such topic", "did you mean '/turtle1/pose'?"],
    ),
    Row(
        "real turtlesim bag, as the README says",
        turtles,
        [*RUN, "--reader-option", "pose_topic=/turtle1/pose", "--reader-option", "constant_sigma=0.5", "-c", "box"],
        0,
        check=_read_as(["x", "y"], rows=1344),
    ),
    # ---- no stiffness, and tolerances the recording cannot meet
    Row(
        "an arm bag with poses only, no EMG and no sigma topic (ROS 1)",
        arm("ros1", "panda.bag"),
        LOUD,
        0,
        check=_tight_everywhere("constant_sigma="),
    ),
    Row(
        "an arm recording as plain MCAP with no stiffness",
        arm("mcap-ros2", "panda.mcap"),
        LOUD,
        0,
        check=_tight_everywhere("sigma_topic="),
    ),
    Row(
        "a CSV without a sigma column",
        csv(take=("t", "x", "y", "z")),
        [*LOUD, *FAST],
        0,
        check=_tight_everywhere("sigma"),
    ),
    Row(
        "an orientation tolerance of 0.001 deg, below a real arm's noise",
        arm("ros1", "panda.bag"),
        [*RUN, "--orientation-tol-deg", "0.001,0.002"],
        2,
        ["{name}", "orientation fit is infeasible", "--orientation-tol-deg", "is the smallest value"],
    ),
    Row(
        "a position tolerance of 1 um on a hand-guided path",
        csv(),
        [*RUN, *FAST, "--rho-min", "1e-6", "--rho-max", "2e-6"],
        2,
        ["{name}", "position fit is infeasible", "--rho-min", "mm"],
    ),
    # ---- emgpost example
    Row("example over an existing file", example, ["example", "{input}"], 2, ["demo_small.csv exists; pass --force"]),
    Row(
        "example to a non-CSV name",
        lambda tmp: None,
        ["example", "{tmp}/demo.txt"],
        2,
        ["demo.txt: the example is a CSV file", "ending in .csv"],
    ),
]
assert len(ROWS) >= 40
IDS = [re.sub(r"[^a-z0-9]+", "-", r.what.lower()).strip("-") for r in ROWS]
assert len(set(IDS)) == len(IDS), [i for i in IDS if IDS.count(i) > 1]


@pytest.mark.parametrize("row", ROWS, ids=IDS)
def test_first_contact(row: Row, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    src = row.build(tmp_path)
    out = tmp_path / "out"
    subst = {"{input}": str(src) if src is not None else "", "{out}": str(out), "{tmp}": str(tmp_path)}
    argv = [subst.get(a, a) for a in row.argv]
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    before = src.read_bytes() if src is not None and src.is_file() else None
    rc = cli.main(argv)
    cap = capsys.readouterr()
    assert "Traceback" not in cap.out + cap.err
    assert rc == row.rc, cap.out + cap.err
    if before is not None:
        assert src.read_bytes() == before, "the input was changed"
    if row.rc == 0:
        assert row.check is not None
        row.check(out, cap.err)
        return
    lines = cap.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("Error: "), cap.err
    for want in row.say:
        want = want.replace("{name}", src.name if src is not None else "")
        assert want in lines[0], f"{want!r} not in {lines[0]!r}"
    assert not out.exists()
    assert not [p for p in tmp_path.iterdir() if ".staging" in p.name or p.name.endswith(".part")]


def test_the_table_holds_the_mistakes_the_issue_names() -> None:
    text = " ".join(r.what for r in ROWS)
    for mistake in ("time", "pos_x", "percent", "mm", "ms", "';'", "2-D", "topic", "krll", "cylnder", "clarabell"):
        assert mistake in text, mistake
    assert sum(r.rc == 2 for r in ROWS) >= 40


def test_the_example_command_writes_the_bundled_demo(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """`emgpost example` writes the package data, a byte-for-byte copy of fixtures/demo_small.csv, and runs."""
    shipped = ROOT / "emgpost" / "data" / "demo_small.csv"
    assert shipped.read_bytes() == EXAMPLE.read_bytes(), "copy fixtures/demo_small.csv to emgpost/data/"
    monkeypatch.chdir(tmp_path)
    assert cli.main(["example"]) == 0
    assert (tmp_path / "demo_small.csv").read_bytes() == EXAMPLE.read_bytes()
    assert cli.main(["example", "--force", "other.csv"]) == 0 and (tmp_path / "other.csv").is_file()
    assert cli.main(["example"]) == 2  # never overwrites without --force
    assert cli.main(["example", "--force"]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["demo_small.csv", "other.csv"]  # atomic: no .part left
    assert cli.main(["run", "demo_small.csv", "--out", "out/demo", "-q", *FAST]) == 0
    assert _manifest(tmp_path / "out" / "demo")["verification"]["passed"]


def test_demo_generators_import_without_pytest(tmp_path: Path) -> None:
    """emgpost.testing's generators import where pytest is not installed."""
    import subprocess
    import sys

    code = (
        "import sys; sys.modules['pytest'] = None\n"
        "import emgpost.testing.synth, emgpost.testing.synth_emg, emgpost.testing.bagfixtures\n"
        "assert emgpost.testing.synth.experiment1_demo(duration=1.0, rate=50.0, seed=1).t.size == 50\n"
        "try:\n    from emgpost.testing import ExporterContract\nexcept ImportError as e:\n    print(e)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 0, proc.stderr
    assert "ExporterContract needs pytest" in proc.stdout


def test_joint_demonstrations_get_the_rate_and_sigma_checks_only() -> None:
    """Radians are not metres: a 30 rad joint excursion and ρ_min above it pass; 2 Hz and σ in percent do not."""
    from emgpost.errors import InputError
    from emgpost.job import JobOptions
    from emgpost.jobs import plausible
    from emgpost.types import Demonstration

    t = np.arange(400) / 100.0
    q = np.column_stack([30.0 * t / t[-1], 0.001 * np.sin(t)])
    wide = Demonstration(t=t, q=q, axes=("joint_1", "joint_2"), kind="joint", sigma=np.full(400, 0.5))
    assert plausible.check("j.bag", JobOptions(rho_min=5.0, rho_max=25.0), wide) == []
    percent = dataclasses.replace(wide, sigma=np.full(400, 50.0))
    with pytest.raises(InputError, match=r"j\.bag: every value of the σ signal lies outside \[0, 1\] \(σ runs 50–50\)"):
        plausible.check("j.bag", JobOptions(), percent)
    slow = Demonstration(t=t * 50.0, q=q, axes=("joint_1", "joint_2"), kind="joint")
    with pytest.raises(InputError, match=r"j\.bag: samples 0\.5 s apart \(median\), 2 Hz, below 5 Hz"):
        plausible.check("j.bag", JobOptions(), slow)
    flat = Demonstration(t=t, q=np.column_stack([30.0 * t / t[-1], 0.0 * t]), axes=("x", "y"))
    with pytest.raises(InputError, match=r"p\.csv: positions span 30 m, more than 20 m"):
        plausible.check("p.csv", JobOptions(), flat)
    notes = plausible.check("p.csv", JobOptions(allow_implausible=True), flat)
    assert notes == ["warning: positions span 30 m, more than 20 m (accepted: --allow-implausible)"]
