"""The mistakes tables of the first-contact tests (tests/jobs/test_first_contact*.py): a row, the builders of its
input from one synthetic demonstration (a CSV, a real bag or MCAP file, a real third-party bag), the checks of an
input the tool takes, and the check every row gets."""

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

from ..conftest import EXAMPLE, SHARED

TURTLES = SHARED / "fixtures" / "third_party" / "ros-bags" / "rosbag.js" / "fixtures" / "example.bag"
FAST = ["-c", "box", "-s", "piqp"]  # where the solver is not the point

BASE = experiment1_demo(duration=4.0, rate=100.0, seed=11)  # 400 samples, about 0.2 m of path
COLS = {"t": BASE.t, "x": BASE.q[:, 0], "y": BASE.q[:, 1], "z": BASE.q[:, 2], "sigma": BASE.sigma}


def text_of(header: list[str], columns: list[np.ndarray], sep: str = ",", fmt: str = "{:.17g}") -> str:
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
        body = text_of(header or list(take), [cols[k] for k in take], sep)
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


def dup_t(cols: dict[str, np.ndarray]) -> None:
    cols["t"][100] = cols["t"][99]


def back_t(cols: dict[str, np.ndarray]) -> None:
    cols["t"][100] = cols["t"][98]


def nan_x(cols: dict[str, np.ndarray]) -> None:
    cols["x"][50] = np.nan


def few_sigma_out(cols: dict[str, np.ndarray]) -> None:
    cols["sigma"][[10, 11, 200]] = [1.2, 1.3, -0.1]


def set_field(line: int, column: int, value: str) -> Callable[[str], str]:
    """Replace one field of a CSV text: ``line`` counted from 1 (the header is line 1), ``column`` from 0."""

    def edit(text: str) -> str:
        lines = text.split("\n")
        fields = lines[line - 1].split(",")
        fields[column] = value
        lines[line - 1] = ",".join(fields)
        return "\n".join(lines)

    return edit


def out_and_back(cols: dict[str, np.ndarray]) -> None:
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


def manifest_of(out: Path) -> dict:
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


def read_as(axes: list[str], rows: int = 400, constraints: str | None = None) -> Callable[[Path, str], None]:
    def check(out: Path, _err: str) -> None:
        doc = manifest_of(out)
        assert doc["input"]["axes"] == axes and doc["input"]["samples"] == rows, doc["input"]
        assert doc["verification"]["passed"]
        if constraints:
            assert doc["constraints"]["set"] == constraints, doc["constraints"]

    return check


def unknown_sigma(k: int) -> Callable[[Path, str], None]:
    def check(out: Path, err: str) -> None:
        doc = manifest_of(out)
        assert doc["stiffness"]["unknown_samples"] == k, doc["stiffness"]
        assert doc["verification"]["passed"]

    return check


def tight_everywhere(note: str) -> Callable[[Path, str], None]:
    def check(out: Path, err: str) -> None:
        doc = manifest_of(out)
        st = doc["stiffness"]
        assert st["source"] == "none" and st["unknown_samples"] == doc["input"]["samples"], st
        assert [i["reason"] for i in st["unknown_intervals"]] == ["no-source"], st["unknown_intervals"]
        assert note in err and doc["verification"]["passed"], err

    return check


def let_through(what: str) -> Callable[[Path, str], None]:
    def check(out: Path, err: str) -> None:
        assert re.search(rf"warning: .*{what}.*\(accepted: --allow-implausible\)", err), err
        doc = manifest_of(out)
        assert doc["options"]["allow_implausible"] is True and doc["verification"]["passed"]

    return check


RUN = ["run", "{input}", "--out", "{out}", "-q"]
LOUD = ["run", "{input}", "--out", "{out}"]  # the warnings of what --allow-implausible let through
OR_PASS = "or pass --allow-implausible"


def ids(rows: list[Row]) -> list[str]:
    """A test id per row, from what it is; no two alike."""
    out = [re.sub(r"[^a-z0-9]+", "-", r.what.lower()).strip("-") for r in rows]
    assert len(set(out)) == len(out), [i for i in out if out.count(i) > 1]
    return out


def check(row: Row, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The row's exit status; exit 0: its own check; exit 2: one ``Error:`` line saying what the row says, no
    traceback, the input unchanged, and no output folder or staging left behind."""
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
