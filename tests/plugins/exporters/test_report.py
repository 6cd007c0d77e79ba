"""The report exporter: report.html with matplotlib figures inline as SVG and Tables II and III, checked as text
(test_report_chromium.py renders it in headless Chromium)."""

from __future__ import annotations

import json
import re
from pathlib import Path
from xml.etree import ElementTree

import numpy as np
import pytest

from emgpost.app import cli
from emgpost.errors import UsageError
from emgpost.jobs import pipeline
from emgpost.jobs.plugins import Host
from emgpost.testing.synth import experiment1_demo, write_csv
from emgpost.types import Demonstration, ReaderCapabilities

from ...conftest import host_with_plugin

HOSTILE = "a<b>&$x$'\"</svg><script>alert(1)</script>"  # input text: a file name the page must escape
FIGURES = ("path", "position", "kinematics", "stiffness", "deviation", "margins")


@pytest.fixture(scope="module")
def job(host: Host, tmp_path_factory: pytest.TempPathFactory) -> tuple[pipeline.JobResult, Path]:
    """A job with a program exporter and the sensitivity columns, on an input with a hostile name."""
    d = tmp_path_factory.mktemp("report")
    src = d / (HOSTILE.replace("/", "_") + ".csv")
    write_csv(experiment1_demo(duration=4.0, rate=50.0, seed=3), src)
    opts = pipeline.JobOptions(
        exporters=("report", "spline-json", "krl"), export_options={"report": {"sensitivity": True}}
    )
    res = pipeline.run(pipeline.Job(input=src, out=d / "out", options=opts), host, progress=lambda _m: None)
    return res, d / "out" / "report.html"


def check_page(text: str, *, with_job: bool = True) -> None:
    """Static, self-contained, well-formed figures with unique ids, the metrics tables with their rows."""
    assert text.startswith("<!DOCTYPE html>") and text.rstrip().endswith("</html>")
    assert not re.search(r"<(script|link|img|iframe|object|embed)\b", text), "nothing active or fetched"
    assert not re.search(r"\s(src|href)\s*=", text)
    assert not re.search(r'href="(?!#)', text), "references stay inside the page (no data: images either)"
    svgs = re.findall(r"<svg .*?</svg>", text, re.DOTALL)
    assert [re.search(r'id="fig-(\w+)"', s).group(1) for s in svgs][: len(FIGURES)] == list(FIGURES)
    ids: list[str] = []
    for svg in svgs:  # each figure is well-formed SVG with drawing in it
        root = ElementTree.fromstring(svg)
        assert root.tag == "{http://www.w3.org/2000/svg}svg" and len(list(root.iter())) > 50
        ids += [e.get("id") for e in root.iter() if e.get("id")]
    assert len(ids) == len(set(ids)), "element ids are unique across the figures"
    for table in ("table-ii", "table-iii") if with_job else ("table-ii",):
        assert f'<table id="{table}">' in text
    for row in ("peak speed", "mean speed", "peak acceleration", "mean acceleration", "jerk MAV", "jerk MHAV"):
        assert f'<th scope="row">{row} [' in text
    for col in ("least squares (λ = 0)", "constrained smoothing, ρ = ρ*") if with_job else ():
        assert col in text


def test_report_page(job: tuple[pipeline.JobResult, Path]) -> None:
    res, path = job
    text = path.read_text(encoding="utf-8")
    check_page(text)
    m = res.manifest
    assert "report.html" in [o["path"] for o in m["outputs"]]
    # the report ran last: it has the program's certificate
    assert '<table id="certificates">' in text and '<th scope="row">krl</th>' in text
    kept = m["programs"]["certificates"]["krl"]["points_kept"]
    assert re.search(rf'<th scope="row">krl</th><td>{kept}</td>', text)
    # Table III's extra columns, rerun with the job's own fit
    assert "fit at ρ*/2" in text and "fit at 2ρ*" in text
    iii = re.search(r'<table id="table-iii">.*?</table>', text, re.DOTALL).group(0)
    n_row = re.search(r"N \(control points − 1\)</th>(.*?)</tr>", iii).group(1)
    ns = [int(v) for v in re.findall(r"<td>(\d+)</td>", n_row)]
    assert len(ns) == 5 and ns[2] == m["search"]["N"] and ns[3] >= ns[2] >= ns[4]  # half the tolerance: more points
    j1 = [float(v) for v in re.findall(r"<td>([-+0-9.e]+)</td>", re.search(r"J1 = .*?</tr>", iii).group(0))]
    assert j1[3] <= j1[2] <= j1[4]  # the paper's trend: tighter ρ, smaller J1
    # Table II holds the manifest's numbers, MHAV without outliers is "—"
    ii = re.search(r'<table id="table-ii">.*?</table>', text, re.DOTALL).group(0)
    peak = m["metrics"]["change"]["peak_acceleration"]
    assert f"{peak * 100:+.2f} %" in ii
    if m["metrics"]["after"]["jerk_MHAV"] is None:
        assert re.search(r"jerk MHAV \[[^<]*\]</th><td>[^<]*</td><td>—</td><td>—</td>", ii)
    # the margins are the verification's
    assert "verification&#x27;s own per-sample margins" in text
    # input text is escaped everywhere: the hostile name never appears raw
    assert "<b>" not in text and "alert(1)</script>" not in text
    assert html_escaped(HOSTILE.replace("/", "_")) in text


def svg_of(text: str, name: str) -> str:
    found = re.search(rf'<svg id="fig-{name}".*?</svg>', text, re.DOTALL)
    assert found, name
    return found.group(0)


def deviation_share(traj: object) -> np.ndarray:
    """|s(u_j) − q_j| / ρ_j, computed here from the trajectory, not by the report."""
    fitted = np.asarray(traj.spline(np.asarray(traj.u)))  # type: ignore[attr-defined]
    return np.linalg.norm(fitted - np.asarray(traj.demo.q), axis=1) / np.asarray(traj.tolerance.rho)  # type: ignore[attr-defined]


def test_report_shows_what_the_paper_shows(job: tuple[pipeline.JobResult, Path]) -> None:
    """The x–y, x–z and y–z views; position per axis with the ± ρ band; the deviation as a share of ρ; speed and
    acceleration on their own scales, each panel titled with its peak, which is Table II's."""
    res, path = job
    text = path.read_text(encoding="utf-8")
    path_svg = svg_of(text, "path")
    for view in ("x–y", "x–z", "y–z"):
        assert f">{view} projection<" in path_svg
    position = svg_of(text, "position")
    for axis in "xyz":
        assert f">{axis} [mm]<" in position
    assert ">demonstration ± ρ<" in position and ">fitted<" in position
    assert len(re.findall(r'<g id="position-axes_\d+"', position)) == 3
    share = deviation_share(res.trajectory)
    worst = int(np.argmax(share))
    t = np.asarray(res.trajectory.demo.t)
    assert (
        f">|deviation| / ρ: largest {share[worst]:.3f} at t = {t[worst]:.3f} s, median {np.median(share):.3f}<" in text
    )
    assert "β = 0.1: the fit's own bound" in svg_of(text, "deviation")  # a program exporter: the fit's (1 − β) ρ
    kin = svg_of(text, "kinematics")
    m = res.manifest["metrics"]
    for key, unit in (("peak_speed", "mm/s"), ("peak_acceleration", "mm/s²")):
        for when in ("before", "after"):
            assert f">peak {m[when][key] * 1e3:.4g} {unit}<" in kin, (key, when)


def test_deviation_share_stays_under_the_fits_bound_in_a_ball(host: Host, tmp_path: Path) -> None:
    """In a ball the share is the whole test: the fit was held to (1 − β) ρ, so no sample's share exceeds 1 − β."""
    src = tmp_path / "demo.csv"
    write_csv(experiment1_demo(duration=3.0, rate=50.0, seed=6), src)
    opts = pipeline.JobOptions(exporters=("report", "krl"), constraints="ball", rho_min=0.001, rho_max=0.003)
    res = pipeline.run(pipeline.Job(input=src, out=tmp_path / "out", options=opts), host, progress=lambda _m: None)
    share = deviation_share(res.trajectory)
    assert 0.5 < share.max() <= 0.9  # β = 0.1; the fit uses its tolerance somewhere
    shown = re.search(r"largest ([0-9.]+) at t", (tmp_path / "out" / "report.html").read_text(encoding="utf-8"))
    assert shown and float(shown.group(1)) == round(float(share.max()), 3)


class PlaneReader:
    """A 2-D Cartesian demonstration (``*.plane``) or a 4-joint one (``*joint*.plane``)."""

    name = "plane"
    capabilities = ReaderCapabilities(suffixes=(".plane",), description="test: a 2-D or joint demonstration")

    def can_read(self, path: Path) -> bool:
        return path.suffix == ".plane"

    def read(self, path: Path, options: object) -> Demonstration:
        t = np.arange(300) / 100.0
        rng = np.random.default_rng(7)
        joint = "joint" in path.stem
        q = np.column_stack([0.3 * np.sin(t + k) for k in range(4 if joint else 2)]) + rng.normal(0, 1e-4, (300, 1))
        axes = tuple(f"joint{k + 1}" for k in range(4)) if joint else ("x", "y")
        return Demonstration(
            t=t, q=q, axes=axes, kind="joint" if joint else "cartesian", sigma=np.full(len(t), 0.5), source=path
        )


@pytest.mark.parametrize(
    "stem, rows, views, unit",
    [("flat", 2, ["x–y"], "mm"), ("joint", 4, ["joint1–joint2", "joint1–joint3", "joint2–joint3"], "rad")],
)
def test_report_of_a_2d_and_a_joint_demo(stem: str, rows: int, views: list[str], unit: str, tmp_path: Path) -> None:
    """One position panel per axis, in the demonstration's units; the projections of the first three axes."""
    host = host_with_plugin("plane-plugin", "register_readers", PlaneReader())
    src = tmp_path / f"{stem}.plane"
    src.write_text("x")
    opts = pipeline.JobOptions(exporters=("report",))
    pipeline.run(pipeline.Job(input=src, out=tmp_path / "o", options=opts), host, progress=lambda _m: None)
    text = (tmp_path / "o" / "report.html").read_text(encoding="utf-8")
    position = svg_of(text, "position")
    assert len(re.findall(r'<g id="position-axes_\d+"', position)) == rows
    assert f">{'joint4' if stem == 'joint' else 'y'} [{unit}]<" in position
    assert re.findall(r">(\S+) projection<", text) == views
    assert 'id="fig-deviation"' in text and 'id="fig-kinematics"' in text


def html_escaped(s: str) -> str:
    import html

    return html.escape(s, quote=True)


def test_sensitivity_option_is_checked(job: tuple[pipeline.JobResult, Path], tmp_path: Path) -> None:
    from emgpost_report import page

    res, _ = job
    with pytest.raises(UsageError, match="sensitivity must be true or false"):
        page.render(res.trajectory, {"sensitivity": "maybe"})
    with pytest.raises(UsageError, match="needs a job"):  # a bare trajectory has no job to rerun
        page.render(res.trajectory, {"sensitivity": True})
    text = page.render(res.trajectory, {})  # without a job record: margins from the rows, metrics computed
    check_page(text, with_job=False)
    assert "computed once from the trajectory" in text and "Table III needs the job" in text


def test_run_report_flag(host: Host, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    src = tmp_path / "demo.csv"
    write_csv(experiment1_demo(duration=3.0, rate=40.0, seed=4), src)
    assert cli.main(["run", str(src), "-o", str(tmp_path / "o"), "--report", "-q"]) == 0
    m = json.loads((tmp_path / "o" / "manifest.json").read_text())
    assert [o["path"] for o in m["outputs"]] == ["trajectory.json", "samples.csv", "samples.meta.json", "report.html"]
    assert cli.main(["run", str(src), "-o", str(tmp_path / "e"), "-e", "report", "-q"]) == 0
    assert sorted(p.name for p in (tmp_path / "e").iterdir()) == ["manifest.json", "report.html"]
    capsys.readouterr()


def test_report_imports_only_the_face() -> None:
    """A plugin imports only emgpost's public face: the report reads the job record, it recomputes nothing with fit/run."""
    import ast

    from ...conftest import ROOT

    inner = ("emgpost.engine", "emgpost.jobs", "emgpost.app", "emgpost.semg", "emgpost.testing")
    for path in sorted((ROOT / "plugins" / "exporters" / "emgpost_report").glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            names = (
                [a.name for a in node.names]
                if isinstance(node, ast.Import)
                else [node.module or ""]
                if isinstance(node, ast.ImportFrom)
                else []
            )
            bad = [n for n in names if n.startswith(inner)]
            assert not bad, f"{path.name}:{node.lineno} imports {bad}"


def test_extremes_keep_every_runs_peak_and_dip() -> None:
    """The robot panel's lines: about 2 points a run of samples, each run's smallest and largest among them."""
    from emgpost_report.draw import extremes

    rng = np.random.default_rng(4)
    y = np.sin(np.linspace(0.0, 40.0, 60_001)) + rng.normal(0.0, 0.2, 60_001)
    k = extremes(y, 500)
    assert k[0] == 0 and k[-1] == len(y) - 1 and np.all(np.diff(k) > 0) and len(k) <= 2 * 500 + 2
    size = -(-len(y) // 500)
    for a in range(0, len(y), size):  # every run's extremes are drawn
        run = y[a : a + size]
        assert a + int(np.argmin(run)) in k and a + int(np.argmax(run)) in k
    assert np.array_equal(extremes(y[:900], 500), np.arange(900))  # few samples: all of them


def test_runs_by_level_draw_every_segment_once_in_its_colour() -> None:
    """The path figure's σ colours: one polyline per level, its runs of segments split by NaN rows, each segment
    (sample i to i + 1) in the polyline of its own level, none lost or joined across a gap."""
    from emgpost_report.page import runs_by_level

    rng = np.random.default_rng(7)
    pts = rng.normal(size=(400, 2))
    level = np.repeat(rng.integers(0, 32, 60), rng.integers(1, 12, 60))[: len(pts) - 1]
    level = np.concatenate([level, np.full(len(pts) - 1 - len(level), 5)])
    lines, levels = runs_by_level(pts, level)
    assert levels.tolist() == sorted(set(level.tolist())) and len(lines) == len(levels)
    drawn = {}
    for line, v in zip(lines, levels.tolist(), strict=True):
        for a, b in zip(line[:-1], line[1:], strict=True):
            if not (np.isnan(a).any() or np.isnan(b).any()):
                drawn[(*a.tolist(), *b.tolist())] = v
    assert drawn == {(*pts[i].tolist(), *pts[i + 1].tolist()): int(level[i]) for i in range(len(pts) - 1)}
