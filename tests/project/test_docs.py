"""The plugin guide is true: every hook is in it, and its example package works, kind by kind, in real jobs.

The guide's code blocks are the package ``emgpost-hello``: they are written
to disk as they stand, with a ``.dist-info`` built from the guide's
``pyproject.toml`` so that the entry point is found as after ``pip install``
(in subprocesses only: this process's registry stays as installed). Each
kind is registered through the plugin manager and used in a job on
``fixtures/demo_small.csv``; the commands of section 4 and the package's
own tests (the contract classes) run as a user would run them.
"""

from __future__ import annotations

import inspect
import json
import os
import re
import shlex
import shutil
import subprocess
import sys
import tomllib
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
import pytest

from emgpost import hookspecs
from emgpost.errors import InputError
from emgpost.jobs import pipeline, plugins
from emgpost.jobs.plugins import Host

from ..conftest import EXAMPLE, ROOT

GUIDE = ROOT / "docs" / "writing-a-plugin.md"
KINDS = ["reader:stamped", "mapper:square", "constraint:ellipsoid", "solver:clarabel-qp", "exporter:gcode"]
T0_NS = 1_700_000_000_123_456_789


def test_every_hook_signature_and_docstring_is_in_the_guide() -> None:
    text = GUIDE.read_text()
    for name, fn in inspect.getmembers(hookspecs, inspect.isfunction):
        if hasattr(fn, "emgpost_spec"):
            assert f"def {name}{inspect.signature(fn)}" in text, f"hook {name} is missing from {GUIDE.name}"
            assert inspect.cleandoc(fn.__doc__ or "") in text, f"hook {name}'s docstring is stale in {GUIDE.name}"


def test_hook_reference_is_current() -> None:
    proc = subprocess.run([sys.executable, str(ROOT / "docs" / "hook_reference.py"), "--check"], check=False)
    assert proc.returncode == 0, "run: python docs/hook_reference.py"


# --------------------------------------------------------------------------- the package, from the guide


def fences() -> list[tuple[str, str]]:
    """Every fenced block of the guide as (language, text), in order."""
    out: list[tuple[str, str]] = []
    lang: str | None = None
    body: list[str] = []
    for line in GUIDE.read_text().splitlines():
        if line.startswith("```"):
            if lang is None:
                lang, body = line[3:].strip(), []
            else:
                out.append((lang, "\n".join(body) + "\n"))
                lang = None
        elif lang is not None:
            body.append(line)
    assert lang is None, f"an unclosed code block in {GUIDE.name}"
    return out


def blocks(lang: str) -> list[str]:
    """The guide's fenced blocks of one language (``""``: untagged), in order."""
    return [text for tag, text in fences() if tag == lang]


def guide_files() -> dict[str, str]:
    """``{relative path: source}`` of every code block that starts with its file name as a comment."""
    files = {}
    for code in blocks("python"):
        first = code.splitlines()[0]
        if re.fullmatch(r"# (emgpost_hello/\w+\.py|tests/test_hello\.py)", first):
            files[first[2:]] = code
    return files


@pytest.fixture(scope="module")
def package(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``emgpost-hello/`` written from the guide, and ``site/`` beside it with its installed metadata."""
    root = tmp_path_factory.mktemp("guide")
    pkg = root / "emgpost-hello"
    for rel, code in guide_files().items():
        (pkg / rel).parent.mkdir(parents=True, exist_ok=True)
        (pkg / rel).write_text(code)
    (toml,) = blocks("toml")
    (pkg / "pyproject.toml").write_text(toml)
    project = tomllib.loads(toml)["project"]
    info = root / "site" / f"{project['name'].replace('-', '_')}-{project['version']}.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {project['name']}\nVersion: {project['version']}\n")
    eps = project["entry-points"]["emgpost"]
    (info / "entry_points.txt").write_text("[emgpost]\n" + "".join(f"{k} = {v}\n" for k, v in eps.items()))
    return pkg


@pytest.fixture(scope="module")
def hello(package: Path) -> Iterator[ModuleType]:
    """The guide's package, imported from where it was written (no metadata on this process's path)."""
    sys.path.insert(0, str(package))
    try:
        import emgpost_hello

        yield emgpost_hello
    finally:
        sys.path.remove(str(package))
        for name in [m for m in sys.modules if m == "emgpost_hello" or m.startswith("emgpost_hello.")]:
            del sys.modules[name]


@pytest.fixture(scope="module")
def hello_host(hello: ModuleType) -> Host:
    """The installed plugins plus the guide's package, registered through the plugin manager."""
    return plugins.load(environ={}, modules=[hello])


def run(host: Host, out: Path, src: Path = EXAMPLE, **options: Any) -> pipeline.JobResult:
    opts = pipeline.JobOptions(**{"exporters": (), **options})
    return pipeline.run(pipeline.Job(input=src, out=out, options=opts), host, progress=lambda _m: None)


def test_the_guide_has_every_file_of_its_tree() -> None:
    tree = blocks("")[0]
    listed = set(re.findall(r"(emgpost_hello/\w+\.py|tests/test_hello\.py)", tree))
    assert listed == set(guide_files()), "the package tree of section 1 and the code blocks disagree"


def test_one_entry_point_registers_every_kind(hello: ModuleType) -> None:
    host = plugins.load(entry_points=False, environ={}, modules=[hello])
    info = host.registry.plugins["emgpost_hello"]
    assert info.status == "loaded" and not info.errors and info.provides == KINDS


# --------------------------------------------------------------------------- each kind in a real job


def write_poses(src: pipeline.JobResult, path: Path) -> Path:
    d = src.trajectory.demo
    assert d.sigma is not None
    stamps = T0_NS + np.round((d.t - d.t[0]) * 1e9).astype(np.int64)
    rows = [f"{s} {x:.6f} {y:.6f} {z:.6f} {sg:.4f}" for s, (x, y, z), sg in zip(stamps, d.q, d.sigma, strict=True)]
    path.write_text("# demo_small as stamped poses\n# stamp_ns x y z sigma\n" + "\n".join(rows) + "\n")
    return path


@pytest.fixture(scope="module")
def csv_job(hello_host: Host, tmp_path_factory: pytest.TempPathFactory) -> pipeline.JobResult:
    return run(hello_host, tmp_path_factory.mktemp("csv") / "out", constraints="box", solver="clarabel")


def test_reader_reads_its_format_in_a_job(hello_host: Host, csv_job: pipeline.JobResult, tmp_path: Path) -> None:
    src = write_poses(csv_job, tmp_path / "demo.poses")
    res = run(hello_host, tmp_path / "out", src, constraints="box", solver="clarabel", exporters=("spline-json",))
    demo, ref = res.trajectory.demo, csv_job.trajectory.demo
    assert demo.sigma is not None and ref.sigma is not None
    assert res.manifest["input"]["reader"] == "stamped" and res.manifest["input"]["samples"] == ref.n
    assert demo.meta["t0_ns"] == T0_NS and type(demo.meta["t0_ns"]) is int
    assert res.manifest["input"]["reader_notes"]["t0_ns"] == T0_NS
    assert demo.t[0] == 0.0 and np.allclose(demo.t, ref.t - ref.t[0], atol=1e-9)
    assert np.allclose(demo.q, ref.q, atol=5e-7) and np.allclose(demo.sigma, ref.sigma, atol=5e-5)
    assert (
        res.manifest["verification"]["passed"]
        and abs(res.manifest["search"]["N"] - csv_job.manifest["search"]["N"]) <= 1
    )


def test_reader_errors_name_the_file_and_line(hello: ModuleType, tmp_path: Path) -> None:
    reader = hello.reader.StampedReader()
    cases = {
        "1 0 0 0 0.5\n2 0 0 0\n": r"short\.poses, line 2: expected 5 fields",
        "# head\n5 0 0 0 0.5\n4 0 0 0 0.5\n": r"short\.poses, line 3: stamp 4 does not increase",
        "1 0 0 0 0.5\n2 0 nan 0 0.5\n": r"short\.poses, line 2: x y z must be finite",
        "1 0 0 0 0.5\n2 0 0 0 0.5\n": r"short\.poses: 2 sample\(s\); a cubic B-spline needs at least 4",
    }
    for text, match in cases.items():
        (tmp_path / "short.poses").write_text(text)
        with pytest.raises(InputError, match=match):
            reader.read(tmp_path / "short.poses", {})
    (tmp_path / "unknown.poses").write_text("1 0 0 0 2.0\n2 0 0 0 nan\n3 0 0 0 0.5\n4 0 0 0 0.5\n")
    demo = reader.read(tmp_path / "unknown.poses", {})
    assert np.isnan(demo.sigma[:2]).all() and demo.sigma[2] == 0.5, "σ outside [0, 1] or NaN is unknown, not clipped"


def test_mapper_sets_the_jobs_tolerance(hello_host: Host, csv_job: pipeline.JobResult, tmp_path: Path) -> None:
    res = run(hello_host, tmp_path / "out", constraints="box", solver="clarabel", mapper="square")
    sigma = res.trajectory.demo.sigma
    assert sigma is not None
    assert res.manifest["tolerance"]["mapper"] == "square" and res.trajectory.tolerance.mapper == "square"
    assert np.allclose(res.trajectory.tolerance.rho, 0.025 - 0.02 * sigma**2)
    assert np.all(res.trajectory.tolerance.rho >= csv_job.trajectory.tolerance.rho - 1e-15)  # σ² ≤ σ: never tighter
    assert res.manifest["verification"]["passed"]


def test_constraint_set_fit_is_verified_inside_the_ellipsoid(
    hello_host: Host, csv_job: pipeline.JobResult, tmp_path: Path
) -> None:
    res = run(hello_host, tmp_path / "out", constraints="ellipsoid", constraint_options={"z_scale": 0.4})
    m, tr = res.manifest, res.trajectory
    assert (
        m["constraints"]["set"] == "ellipsoid" and m["constraints"]["cones"] == ["soc"] and m["verification"]["passed"]
    )
    assert m["tolerance"]["meaning"] == "ellipsoid: ≤ ρ across, ≤ 0.4 ρ in z; straight-line deviation ≤ ρ"
    e = (tr.spline(tr.u) - tr.demo.q)[1:-1]
    rho = tr.tolerance.rho[1:-1]
    inside = np.sqrt(e[:, 0] ** 2 + e[:, 1] ** 2 + (e[:, 2] / 0.4) ** 2) / rho
    assert inside.max() <= 1.0 + 1e-9, "every interior sample's error is inside its ellipsoid"
    assert np.max(np.abs(e[:, 2]) / rho) <= 0.4 + 1e-9
    assert inside.max() > 0.9, "the ellipsoid binds somewhere"
    box = csv_job.trajectory
    assert np.max(np.abs((box.spline(box.u) - box.demo.q)[1:-1, 2]) / box.tolerance.rho[1:-1]) > 0.4, (
        "with a box the fit uses more than 0.4 ρ in z: the ellipsoid is what holds it"
    )


def test_solver_matches_clarabel(hello_host: Host, csv_job: pipeline.JobResult, tmp_path: Path) -> None:
    res = run(hello_host, tmp_path / "out", constraints="box", solver="clarabel-qp")
    ref = csv_job.manifest
    assert res.manifest["solver"]["name"] == "clarabel-qp" and res.manifest["solver"]["status"] == "solved"
    assert res.manifest["solver"]["capabilities"]["cones"] == ["nonneg", "zero"]
    assert res.manifest["search"]["N"] == ref["search"]["N"]
    assert res.manifest["cost"]["J"] == pytest.approx(ref["cost"]["J"], rel=1e-6)
    assert res.manifest["verification"]["passed"]


def test_solver_gets_second_order_cones_as_cuts(hello_host: Host, tmp_path: Path) -> None:
    res = run(hello_host, tmp_path / "out", constraints="ellipsoid", solver="clarabel-qp")
    assert res.manifest["solver"]["name"] == "clarabel-qp" and res.manifest["verification"]["passed"]
    assert "soc" not in res.manifest["solver"]["capabilities"]["cones"]


def test_exporter_writes_a_certified_program(hello: ModuleType, hello_host: Host, tmp_path: Path) -> None:
    res = run(hello_host, tmp_path / "out", constraints="ball", exporters=("gcode",))
    ngc, cert = tmp_path / "out" / "demo_small.ngc", tmp_path / "out" / "demo_small.gcode.certificate.json"
    assert {p.name for p in res.outputs} >= {ngc.name, cert.name}
    doc = json.loads(cert.read_text())
    assert doc["passed"] is True and doc["files"] == [ngc.name] and doc["samples_checked"] == res.trajectory.demo.n
    assert res.manifest["programs"]["certificates"]["gcode"]["passed"] is True
    text = ngc.read_text()
    assert text.startswith("(emgpost ") and "G21 G90 G17 G61" in text and text.rstrip().endswith("M2")
    assert all(" " <= ch <= "~" for ch in text.replace("\n", "")), "printable ASCII only"
    # read back independently of the plugin's parser: the polyline stays within ρ of every sample (a ball)
    pts = np.array(re.findall(r"^G1 X(\S+) Y(\S+) Z(\S+)$", text, re.MULTILINE), dtype=float) * 1e-3
    assert 2 < len(pts) < res.trajectory.demo.n / 10
    path = hello.gcode.parse(text, np.arange(len(pts)))
    assert np.array_equal(path.points, pts) and path.model == "blended-lines" and not path.blend.any()
    q, rho = res.trajectory.demo.q, res.trajectory.tolerance.rho
    a, d = pts[:-1], np.diff(pts, axis=0)
    rel = q[:, None, :] - a[None]
    s = np.clip(np.einsum("nkd,kd->nk", rel, d) / np.einsum("kd,kd->k", d, d), 0, 1)
    dist = np.linalg.norm(rel - s[..., None] * d[None], axis=2).min(axis=1)
    assert np.all(dist[1:-1] <= rho[1:-1])


def test_exporter_refuses_a_hostile_name(hello: ModuleType, hello_host: Host, tmp_path: Path) -> None:
    hostile = tmp_path / "x)\nM2 (.csv"
    shutil.copy(EXAMPLE, hostile)
    run(hello_host, tmp_path / "out", hostile, constraints="ball", exporters=("gcode",))
    (ngc,) = (tmp_path / "out").glob("*.ngc")
    assert re.fullmatch(r"[A-Za-z][A-Za-z0-9_]*\.ngc", ngc.name)
    lines = ngc.read_text().splitlines()
    assert lines[0].startswith("(emgpost ") and lines[0].endswith(")") and lines[0].count(")") == 1, (
        "the input's name stays inside one comment"
    )
    program = r"\([^()]*\)|G21 G90 G17 G61|F\d+\.\d|G1 X-?\d+\.\d{3} Y-?\d+\.\d{3} Z-?\d+\.\d{3}|M2"
    assert all(re.fullmatch(program, ln) for ln in lines) and lines.count("M2") == 1 and lines[-1] == "M2"


# --------------------------------------------------------------------------- as a user runs it (section 4)


def _env(package: Path) -> dict[str, str]:
    path = os.pathsep.join([str(package), str(package.parent / "site"), os.environ.get("PYTHONPATH", "")])
    return {**os.environ, "PYTHONPATH": path.rstrip(os.pathsep)}


def test_section_4_commands(package: Path, tmp_path: Path) -> None:
    (sh,) = blocks("sh")
    commands = [shlex.split(line) for line in sh.splitlines() if line.startswith(("emgpost ", "pytest "))]
    assert [c[:2] for c in commands] == [["emgpost", "plugins"], ["emgpost", "run"], ["pytest", "emgpost-hello/tests"]]
    (tmp_path / "fixtures").mkdir()
    shutil.copy(EXAMPLE, tmp_path / "fixtures")
    shutil.copytree(package, tmp_path / "emgpost-hello")  # `pip install -e emgpost-hello`: the source and its metadata
    shutil.copytree(package.parent / "site", tmp_path / "site")
    env = _env(tmp_path / "emgpost-hello")
    out = {}
    for cmd in commands:
        argv = (
            [sys.executable, "-m", "emgpost.app.cli", *cmd[1:]]
            if cmd[0] == "emgpost"
            else [sys.executable, "-m", "pytest", "-p", "no:cacheprovider", "-v", *cmd[1:]]
        )
        proc = subprocess.run(argv, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600, check=False)
        assert proc.returncode == 0, f"{shlex.join(cmd)} failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
        out[cmd[1]] = proc.stdout
    line = next(ln for ln in out["plugins"].splitlines() if ln.startswith("hello "))
    (documented,) = [b for b in blocks("") if b.startswith("hello ")]
    assert line.split() == documented.split(), "the `emgpost plugins` line of section 4"
    listed = json.loads(
        subprocess.run(
            [sys.executable, "-m", "emgpost.app.cli", "plugins", "--json"],
            env=env,
            capture_output=True,
            text=True,
            check=True,
        ).stdout
    )
    assert next(e for e in listed if e["name"] == "hello") == json.loads(blocks("json")[0])
    m = json.loads((tmp_path / "out" / "hello" / "manifest.json").read_text())
    assert (m["tolerance"]["mapper"], m["constraints"]["set"], m["solver"]["name"]) == (
        "square",
        "ellipsoid",
        "clarabel-qp",
    )
    assert m["programs"]["certificates"]["gcode"]["passed"] is True and m["verification"]["passed"]
    assert {"demo_small.ngc", "demo_small.gcode.certificate.json", "trajectory.json", "manifest.json"} <= {
        p.name for p in (tmp_path / "out" / "hello").iterdir()
    }
    report = out["emgpost-hello/tests"]
    assert "TestSquare::test_endpoints_and_monotone PASSED" in report
    for cls in ("TestStamped", "TestSquare", "TestEllipsoid", "TestClarabelQp", "TestGcode"):
        assert f"{cls}::test_declares_itself PASSED" in report
    assert (
        "TestGcode::test_program_certificate_passed[cartesian] PASSED" in report
        and "TestStamped::test_stamped_on_its_clock PASSED" in report
    )
    summary = report.strip().splitlines()[-1]
    assert re.fullmatch(r"=+ \d+ passed(, \d+ skipped)? in .*", summary), summary


def test_tutorial_is_what_its_commands_print() -> None:
    """docs/tutorial.md's command outputs are what the commands print now (docs/make_tutorial.py --check)."""
    proc = subprocess.run([sys.executable, str(ROOT / "docs" / "make_tutorial.py"), "--check"], check=False)
    assert proc.returncode == 0, "run: python docs/make_tutorial.py"
    page = (ROOT / "docs" / "tutorial.md").read_text()
    for picture in ("tutorial/report-top.png", "tutorial/report-full.png"):
        assert picture in page and (ROOT / "docs" / picture).stat().st_size > 10_000
