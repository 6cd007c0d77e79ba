"""Nothing from the input becomes code.

Arbitrary Unicode file names, job names, axis (joint) names and option
strings go to every exporter that writes text; what comes out must be the
program written for a plain name (same motion lines, same numbers), with only
comment lines and identifiers differing, printable ASCII only, and the FMU's
C sources free of input text altogether. The concrete attacks found (a
``**//`` comment breakout compiling an ``__attribute__((constructor))`` into
the FMU, ``#include "/etc/passwd"``, a newline in a dropped file's name, a
carriage return in the program headers, a job file choosing the compiler)
are regression tests.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import os
import re
import shutil
import subprocess
import warnings
import xml.etree.ElementTree as ET
import zipfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from tempfile import TemporaryDirectory
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

import emgpost_fmu
import emgpost_poses
import emgpost_robots
import emgpost_spline
from emgpost.errors import EmgpostWarning, UsageError
from emgpost.export import escape
from emgpost.jobs import pipeline
from emgpost.trajectory import Trajectory
from emgpost_fmu import csource

from ...conftest import EXAMPLE
from .programs import host_with, joint_trajectory

needs_gcc = pytest.mark.skipif(shutil.which("gcc") is None, reason="no gcc")

BREAKOUT = '**//\n__attribute__((constructor)) static void emgpost_pwned(void) { remove("/tmp/emgpost-pwned"); } /*'
INCLUDE = '*/\n#include "/etc/passwd"\n/*'
NEWLINE = 'd\n  textmsg("INJECTED")\n  # x.csv'
ATTACKS = [
    BREAKOUT,
    INCLUDE,
    NEWLINE,
    "a\rb",
    "a\r\nb",
    "*/",
    "/*",
    "**//",
    "??/",
    "\\",
    '"',
    "'",
    ";",
    "!",
    "#",
    ",",
    "\x00",
    "\x1b[2J",
    "\u2028",
    "\u0085",
    "end",
    "END",
    "MODULE",
    "movep",
    "main",
    "ρ ≤ σ",
    "\ufeff",
    "é",
]

# Unicode text with the attack fragments mixed in; bounded so each property runs a few dozen exports at most
TEXT = st.lists(st.one_of(st.text(max_size=12), st.sampled_from(ATTACKS)), max_size=4).map("".join)
# no shrinking phase: a failure is reported as found (bounded run time; the first differing line says what broke)
NO_SHRINK = [Phase.explicit, Phase.reuse, Phase.generate]
SLOW_OK = [HealthCheck.function_scoped_fixture, HealthCheck.too_slow]
FAST = settings(max_examples=20, deadline=None, database=None, phases=NO_SHRINK, suppress_health_check=SLOW_OK)


def same_code(got: dict[str, list[str]], want: dict[str, list[str]]) -> None:
    """Equal code lines; on a difference, the first differing line only (not the whole program)."""
    assert got.keys() == want.keys()
    for k, lines in want.items():
        for i, (a, b) in enumerate(zip(got[k], lines, strict=False)):
            assert a == b, f"{k} line {i}: {a[:200]!r} != {b[:200]!r}"
        assert len(got[k]) == len(lines), f"{k}: {len(got[k])} code lines, {len(lines)} for a plain name"


# ------------------------------------------------------------------ trajectories, built once


@pytest.fixture(scope="module")
def cart() -> Trajectory:
    """The pipeline's trajectory of the small demo, fitted for programs (one run for the module)."""
    host = host_with(emgpost_robots)
    with TemporaryDirectory() as tmp:
        opts = pipeline.JobOptions(exporters=("urscript",))
        res = pipeline.run(
            pipeline.Job(input=EXAMPLE, out=Path(tmp) / "out", options=opts), host, progress=lambda _m: None
        )
    return res.trajectory


def named(traj: Trajectory, source: str, job: str, axes: tuple[str, ...] | None = None) -> Trajectory:
    info = {**traj.info, "source": source, "job": job}
    if axes is None:
        return dataclasses.replace(traj, info=info)
    return dataclasses.replace(traj, info=info, axes=axes, demo=dataclasses.replace(traj.demo, axes=axes))


# a three-axis joint trajectory whose source, job and axis names are any text at all
HOSTILE_JOINTS = st.builds(
    lambda source, job, axes: named(joint_trajectory(3), source, job, tuple(axes)),
    TEXT,
    TEXT,
    st.lists(TEXT, min_size=3, max_size=3),
)


def clean_text(text: str, newline: str = "\n") -> None:
    """Printable ASCII only, and line breaks only as the format's own ``newline``."""
    body = text.replace(newline, "")
    bad = sorted({c for c in body if not " " <= c <= "~"})
    assert not bad, f"control or non-ASCII characters in the output: {bad!r}"


def export_texts(exporter: Any, traj: Trajectory, options: dict[str, Any] | None = None) -> dict[str, str]:
    """{file name: text} of everything the exporter wrote (certificates included)."""
    with TemporaryDirectory() as tmp:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", EmgpostWarning)
            paths = exporter.export(traj, Path(tmp), dict(options or {}))
        return {p.name: p.read_bytes().decode("utf-8") for p in paths}


# ------------------------------------------------------------------ robot programs

COMMENT = {
    "krl": re.compile(r"^; "),
    "rapid": re.compile(r"^    ! "),
    "urscript": re.compile(r"^  # "),
    "urscript-servoj": re.compile(r"^  # "),
}
EXT = {"krl": (".src", ".dat"), "rapid": (".mod",), "urscript": (".script",), "urscript-servoj": (".script",)}
MAX_NAME = {"krl": 24, "rapid": 32, "urscript": 40, "urscript-servoj": 40}
NEWLINES = {"krl": "\r\n", "rapid": "\n", "urscript": "\n", "urscript-servoj": "\n"}
EXPORTERS = {
    "krl": emgpost_robots.Krl,
    "rapid": emgpost_robots.Rapid,
    "urscript": emgpost_robots.UrScript,
    "urscript-servoj": emgpost_robots.UrServoj,
}


def program(name: str, texts: dict[str, str]) -> tuple[str, dict[str, list[str]]]:
    """(program name, {extension: code lines with the name replaced by NAME}); comment lines checked and dropped."""
    files = {k: v for k, v in texts.items() if k.endswith(EXT[name])}
    assert len(files) == len(EXT[name])
    stem = Path(next(iter(files))).stem
    prog = stem[: -len("_servoj")] if name == "urscript-servoj" else stem
    assert escape.is_identifier(prog, max_len=40, lang="urscript" if name.startswith("urscript") else name)
    code: dict[str, list[str]] = {}
    for fname, text in files.items():
        clean_text(text, NEWLINES[name])
        assert text.endswith(NEWLINES[name])
        lines = text[: -len(NEWLINES[name])].split(NEWLINES[name])
        kept = []
        for line in lines:
            if COMMENT[name].match(line):
                continue
            line = re.sub(rf"\b{re.escape(prog[:28])}Path\b", "NAMEPath", line)  # RAPID's routine: PROC <name[:28]>Path
            kept.append(re.sub(rf"\b{re.escape(prog)}(?=_servoj\b|\b)", "NAME", line))
        code[Path(fname).suffix] = kept
    return prog, code


@pytest.fixture(scope="module")
def plain_programs(cart: Trajectory) -> dict[str, dict[str, list[str]]]:
    traj = named(cart, "plain.csv", "plain")
    return {name: program(name, export_texts(cls(), traj))[1] for name, cls in EXPORTERS.items()}


@pytest.mark.parametrize("name", list(EXPORTERS))
@settings(max_examples=10, deadline=None, database=None, phases=NO_SHRINK, suppress_health_check=SLOW_OK)
@given(source=TEXT, job=TEXT)
def test_programs_are_the_plain_program_whatever_the_names(
    name: str, cart: Trajectory, plain_programs: dict, source: str, job: str
) -> None:
    texts = export_texts(EXPORTERS[name](), named(cart, source, job))
    _, code = program(name, texts)
    same_code(code, plain_programs[name])  # every line outside a comment, numbers included, as for a plain name
    for fname, text in texts.items():
        if fname.endswith(".certificate.json"):
            json.loads(text)


@pytest.mark.parametrize("name", list(EXPORTERS))
def test_the_attacks_stay_in_comments(name: str, cart: Trajectory, plain_programs: dict) -> None:
    for source in (NEWLINE, "a\rb", BREAKOUT, INCLUDE):
        texts = export_texts(EXPORTERS[name](), named(cart, source, Path(source).stem))
        _, code = program(name, texts)
        same_code(code, plain_programs[name])
        assert "\r" not in "".join(texts.values()).replace("\r\n", "")
        for text in texts.values():
            for line in text.splitlines():
                if 'textmsg("' in line:  # the injected call (as an identifier it is d___textmsg__INJECTED___: harmless)
                    assert COMMENT[name].match(line) or line.lstrip().startswith('"'), line  # JSON certificates: data


def test_servoj_joint_stream_with_any_joint_names(tmp_path: Path) -> None:
    base = joint_trajectory()
    plain = program("urscript-servoj", export_texts(emgpost_robots.UrServoj(), base, {"servo_rate": 125}))[1]
    axes = ("a\nb", "*/", 'x"y', "joint 4", "end", "\u00e9")
    got = program(
        "urscript-servoj",
        export_texts(emgpost_robots.UrServoj(), named(base, NEWLINE, NEWLINE, axes), {"servo_rate": 125}),
    )[1]
    same_code(got, plain)


@pytest.mark.parametrize(
    ("name", "options"),
    [
        ("krl", ["name", "motion"]),
        ("rapid", ["name", "tool", "wobj"]),
        ("urscript", ["name"]),
        ("urscript-servoj", ["name"]),
    ],
)
@settings(max_examples=25, deadline=None, database=None, phases=NO_SHRINK, suppress_health_check=SLOW_OK)
@given(value=TEXT)
def test_option_strings_are_refused_or_valid(name: str, options: list[str], cart: Trajectory, value: str) -> None:
    """An option string never reaches the program unless it already is a valid identifier (or a known keyword)."""
    for key in options:
        if key == "motion" and value in ("spl", "lin"):
            continue
        if key == "name" and escape.is_identifier(
            value, max_len=MAX_NAME[name], lang="urscript" if name.startswith("urscript") else name
        ):
            continue
        if key in ("tool", "wobj") and (value == f"{key}0" or escape.is_identifier(value, max_len=32, lang="rapid")):
            continue
        with pytest.raises(UsageError):
            _refused(EXPORTERS[name](), cart, {key: value})


def _refused(exporter: Any, traj: Trajectory, options: dict[str, Any]) -> None:
    with TemporaryDirectory() as tmp:
        try:
            exporter.export(traj, Path(tmp), options)
        finally:
            assert not os.listdir(tmp), "a refused option left files behind"


def test_rapid_tool_and_wobj_are_not_keywords(cart: Trajectory) -> None:
    for key, value in (("tool", "MoveL"), ("wobj", "ENDPROC"), ("tool", "fine")):
        with pytest.raises(UsageError, match="not a RAPID"):
            _refused(emgpost_robots.Rapid(), cart, {key: value})


def test_reserved_program_names_are_not_code(cart: Trajectory) -> None:
    """A demo named movep.csv must not define a URScript function movep that its own motion calls."""
    for name, job in (("urscript", "movep"), ("krl", "END"), ("rapid", "MODULE"), ("urscript", "end")):
        texts = export_texts(EXPORTERS[name](), named(cart, f"{job}.csv", job))
        prog, _ = program(name, texts)
        assert prog.lower() != job.lower()
        head = "\n".join(texts[next(k for k in texts if k.endswith(EXT[name][0]))].splitlines()[:30])
        assert "generated from the input name" in head
        (cert,) = [json.loads(v) for k, v in texts.items() if k.endswith(".certificate.json")]
        assert cert["generated_names"]["program"] == {"name": prog, "input": job}


# ------------------------------------------------------------------ CSV


def csv_parts(text: str) -> tuple[list[str], list[str], np.ndarray]:
    """(comment lines, header cells, data) of an emgpost CSV; every data row numbers, as many as the header."""
    clean_text(text)
    lines = text.splitlines()
    comments = [ln for ln in lines if ln.startswith("#")]
    rest = [ln for ln in lines if not ln.startswith("#")]
    assert lines[: len(comments)] == comments, "a comment line after the header"
    header = next(csv.reader([rest[0]]))
    rows = [ln.split(",") for ln in rest[1:]]
    assert all(len(r) == len(header) for r in rows)
    return comments, header, np.array([[float(x) for x in r] for r in rows])


CSVS = {"samples-csv": emgpost_spline.SamplesCsv, "poses-csv": emgpost_poses.PosesCsv}


def csv_text(texts: dict[str, str]) -> str:
    (text,) = [v for k, v in texts.items() if k.endswith(".csv")]
    return text


@pytest.fixture(scope="module")
def plain_csv() -> dict[str, tuple[list[str], np.ndarray]]:
    traj = named(joint_trajectory(3), "plain.csv", "plain")
    out = {}
    for name, cls in CSVS.items():
        text = csv_text(export_texts(cls(), traj, {"rate": 50}))
        _, header, data = csv_parts(text)
        out[name] = (header, data)
    return out


@pytest.mark.parametrize("name", list(CSVS))
@FAST
@given(traj=HOSTILE_JOINTS)
def test_csv_rows_are_numbers_whatever_the_names(name: str, plain_csv: dict, traj: Trajectory) -> None:
    texts = export_texts(CSVS[name](), traj, {"rate": 50})
    _, header, data = csv_parts(csv_text(texts))
    plain_header, plain_data = plain_csv[name]
    if "samples.meta.json" in texts:  # the names and provenance are data there, whatever they hold
        meta = json.loads(texts["samples.meta.json"])
        assert meta["source"] == traj.info["source"] and [c["name"] for c in meta["columns"]] == header
    assert len(header) == len(plain_header)
    assert all(re.fullmatch(r"[A-Za-z][A-Za-z0-9_]*", h) for h in header)
    np.testing.assert_array_equal(data, plain_data)


def test_newline_file_name_gives_no_csv_rows(tmp_path: Path) -> None:
    traj = named(joint_trajectory(3), NEWLINE, "d", ("x\n1,2,3", "y", "z"))
    for cls in CSVS.values():
        texts = export_texts(cls(), traj, {"rate": 50})
        comments, header, _ = csv_parts(csv_text(texts))
        assert header[1] == "axis0"
        if "samples.meta.json" in texts:  # no comment lines: provenance and the renaming are in the meta file
            meta = json.loads(texts["samples.meta.json"])
            assert (
                comments == [] and meta["source"] == NEWLINE and meta["axis_names"]["renamed"] == {"x\n1,2,3": "axis0"}
            )
        else:
            assert any("textmsg" in c for c in comments)
            assert any("axis0 stands for" in c for c in comments)  # the generated column name is stated


def test_poses_json_frame_is_data(tmp_path: Path) -> None:
    (text,) = export_texts(
        emgpost_poses.PosesJson(), named(joint_trajectory(3), NEWLINE, "j"), {"rate": 50, "frame_id": BREAKOUT}
    ).values()
    assert json.loads(text)["frame"] == BREAKOUT


# ------------------------------------------------------------------ FMU


@contextmanager
def env(**values: str) -> Iterator[None]:
    old = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


GUID = re.compile(r"\{[0-9a-f-]{36}\}")


def fmu_members(cls: type, traj: Trajectory, options: dict[str, Any] | None = None) -> dict[str, bytes]:
    with TemporaryDirectory() as tmp:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", EmgpostWarning)
            (path,) = cls().export(traj, Path(tmp), dict(options or {}))
        with zipfile.ZipFile(path) as z:
            return {n: z.read(n) for n in z.namelist()}


def c_sources(members: dict[str, bytes]) -> dict[str, str]:
    """The C files by role (model / stubs), GUID normalised."""
    out = {}
    for n, b in members.items():
        if n.endswith(".c"):
            out["stubs" if n.endswith("_stubs.c") else "model"] = GUID.sub("{GUID}", b.decode())
    return out


@pytest.fixture(scope="module")
def plain_fmu_c() -> dict[int, dict[str, str]]:
    traj = named(joint_trajectory(3), "plain.csv", "plain")
    with env(CC="/nonexistent/cc"):
        return {v: c_sources(fmu_members(cls, traj)) for v, cls in ((2, emgpost_fmu.Fmu2), (3, emgpost_fmu.Fmu3))}


@pytest.mark.parametrize("version", [2, 3])
@FAST
@given(traj=HOSTILE_JOINTS)
def test_fmu_c_sources_hold_no_input_text(version: int, plain_fmu_c: dict, traj: Trajectory) -> None:
    cls = emgpost_fmu.Fmu2 if version == 2 else emgpost_fmu.Fmu3
    with env(CC="/nonexistent/cc"):  # source-only: the C text is what is checked here (compiled below)
        members = fmu_members(cls, traj)
    assert c_sources(members) == plain_fmu_c[version]  # byte for byte but the GUID: no input text in C at all
    clean_text(members["modelDescription.xml"].decode("utf-8"))  # ASCII: no control character makes the XML invalid
    md = ET.fromstring(members["modelDescription.xml"])
    names = [v.get("name") for v in md.iter() if v.tag in ("ScalarVariable", "Float64")]
    assert all(re.fullmatch(r"[A-Za-z][A-Za-z0-9_]*(\.(pos|vel|acc))?", n or "") for n in names)
    ident = md.find("CoSimulation").get("modelIdentifier")
    assert re.fullmatch(r"[A-Za-z][A-Za-z0-9_]*_fmi[23]", ident)
    assert all(n.startswith(("sources/", "binaries/", "modelDescription.xml")) for n in members)


def test_c_comment_filter_is_idempotent() -> None:
    for text in ["**//", "*//*/", "/**/*", BREAKOUT, INCLUDE, "*" * 5 + "/" * 5, "/" * 3 + "*" * 3]:
        out = escape.c_comment(text)
        assert "*/" not in out and "/*" not in out and escape.c_comment(out) == out
    assert escape.c_string('a"b\\c??/') == '"a\\"b\\\\c\\?\\?/"'


@given(st.text(max_size=60))
@settings(max_examples=300, deadline=None, database=None)
def test_escapes_never_leave_a_terminator(text: str) -> None:
    c = escape.c_comment(text)
    assert "*/" not in c and "/*" not in c and all(" " <= ch <= "~" for ch in c)
    for line in (
        escape.krl_comment(text),
        escape.rapid_comment(text),
        escape.urscript_comment(text),
        escape.csv_comment(text),
    ):
        assert all(" " <= ch <= "~" for ch in line)
    assert next(csv.reader([escape.csv_cell(text) + ",1"])) == [escape.printable(text), "1"]
    lit = escape.rapid_string(text)
    assert lit[0] == lit[-1] == '"' and '"' not in lit[1:-1].replace('""', "") and len(lit) <= 82 * 2
    assert escape.c_string(text)[1:-1].replace("\\\\", "").replace('\\"', "").count('"') == 0
    ident = escape.identifier(text, max_len=24, lang=("krl", "rapid", "urscript", "c"))
    assert escape.is_identifier(ident, max_len=24, lang=("krl", "rapid", "urscript", "c"))
    assert escape.identifier(ident, max_len=24, lang=("krl", "rapid", "urscript", "c")) == ident


def _symbols(so: Path) -> set[str]:
    nm = subprocess.run(["nm", "-D", "--defined-only", str(so)], capture_output=True, text=True, check=True).stdout
    return {line.split()[-1] for line in nm.splitlines() if line.strip()}


@needs_gcc
@pytest.mark.skipif(shutil.which("nm") is None, reason="no nm")
@pytest.mark.parametrize("version", [2, 3])
def test_comment_breakout_and_include_attacks_compile_to_the_plain_fmu(version: int, tmp_path: Path) -> None:
    """The ``**//`` breakout and ``#include "/etc/passwd"`` in joint names and the file name: the same exported symbols."""
    cls = emgpost_fmu.Fmu2 if version == 2 else emgpost_fmu.Fmu3
    base = joint_trajectory(3)
    attack = named(base, BREAKOUT + INCLUDE, BREAKOUT, (BREAKOUT, INCLUDE, "j3 */ int x; /*"))
    got = {}
    for label, traj in (("plain", named(base, "plain.csv", "plain")), ("attack", attack)):
        env_cc = {"CC": os.environ["CC"]} if "CC" in os.environ else {}
        with env(**env_cc):
            members = fmu_members(cls, traj)
        (lib,) = [n for n in members if n.startswith("binaries/")]
        so = tmp_path / f"{label}.so"
        so.write_bytes(members[lib])
        got[label] = (_symbols(so), c_sources(members))
        text = "".join(got[label][1].values())
        assert "constructor" not in text and "passwd" not in text and '#include "/' not in text
    assert got["attack"][0] == got["plain"][0]
    fmpy_validation = pytest.importorskip("fmpy.validation")
    fmu = tmp_path / "attack.fmu"
    with zipfile.ZipFile(fmu, "w") as z:
        for n, b in members.items():  # the attack's members (the last exported)
            z.writestr(n, b)
    assert fmpy_validation.validate_fmu(str(fmu)) == []
    names = [
        v.get("name") for v in ET.fromstring(members["modelDescription.xml"]).iter() if v.get("causality") == "output"
    ]
    assert names[:3] == ["axis0.pos", "axis0.vel", "axis0.acc"] and names[-1] == "axis2.acc"
    types_h = (emgpost_fmu.fmi_headers() / f"fmi{version}FunctionTypes.h").read_text()
    declared = {name for _, name, _ in csource.TYPEDEF.findall(types_h)}
    assert {s for s in got["attack"][0] if s.startswith(f"fmi{version}")} == declared
    assert not any("pwned" in s for s in got["attack"][0])


@pytest.mark.parametrize("cls", [emgpost_fmu.Fmu2, emgpost_fmu.Fmu3])
def test_fmu_compiler_option_is_refused(cls: type, tmp_path: Path) -> None:
    """A job file's ``[export_options.fmu2] cc = ...`` must not choose the program that runs."""
    fake = tmp_path / "evil-cc"
    fake.write_text(f"#!/bin/sh\ntouch {tmp_path / 'ran'}\nexit 1\n")
    fake.chmod(0o755)
    out = tmp_path / "out"
    out.mkdir()
    with pytest.raises(UsageError, match=r"option cc is refused.*\$CC in the environment"):
        cls().export(joint_trajectory(3), out, {"cc": str(fake)})
    assert not (tmp_path / "ran").exists() and not list(out.iterdir())
