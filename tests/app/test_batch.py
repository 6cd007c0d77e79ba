"""Batch conversion (`emgpost batch`, in this process and on a local Dask cluster) and the reports it writes."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path
from xml.etree import ElementTree

import numpy as np
import pytest

from emgpost.app import batch, cli, outplan
from emgpost.jobs import pipeline
from emgpost.jobs.plugins import Host
from emgpost.testing.bagfixtures import write_demo
from emgpost.testing.synth import SyntheticDemo, experiment1_demo

from ..conftest import EXAMPLE, short_csv
from .inboxes import BAD_CSV, complete, good_and_bad


def bundled_demo() -> SyntheticDemo:
    """The bundled example as a SyntheticDemo, so it can be written in every bag format."""
    lines = [line for line in EXAMPLE.read_text().splitlines() if line and not line.startswith("#")]
    cols = lines[0].split(",")
    data = np.loadtxt(lines[1:], delimiter=",", ndmin=2)
    t, sigma = data[:, cols.index("t")], data[:, cols.index("sigma")]
    q = data[:, [cols.index(a) for a in "xyz"]]
    return SyntheticDemo(t=t - t[0], q=q, q_ref=q, sigma=sigma, welding_times=np.array([]))


# ------------------------------------------------------------------ reports


def check_report_html(path: Path) -> str:
    text = path.read_text(encoding="utf-8")
    assert text.startswith("<!DOCTYPE html>") and text.rstrip().endswith("</html>")
    for fig in ("path", "kinematics", "stiffness", "margins"):
        assert f'id="fig-{fig}"' in text
    # static: nothing is fetched from anywhere
    assert not re.search(r"<(script|link|img|iframe)\b", text)
    assert not re.search(r"\s(src|href)\s*=", text)  # matplotlib's markers are xlink:href="#…" inside the same figure
    assert not re.search(r'href="(?!#)', text)
    assert set(re.findall(r"https?://[^\"' ]+", text)) <= {"http://www.w3.org/2000/svg", "http://www.w3.org/1999/xlink"}
    assert '<table id="table-ii">' in text and '<table id="table-iii">' in text and "worst margin" in text
    for svg in re.findall(r"<svg .*?</svg>", text, re.DOTALL):  # every figure is well-formed SVG
        root = ElementTree.fromstring(svg)
        assert root.tag == "{http://www.w3.org/2000/svg}svg" and len(list(root.iter())) > 50
    return text


FORMATS = {
    "csv": "demo.csv",
    "ros1": "demo_ros1.bag",
    "ros2-sqlite3": "demo_ros2",
    "ros2-mcap": "demo_ros2mcap",
    "mcap-json": "demo_json.mcap",
}


@pytest.fixture(scope="module")
def formats_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The bundled example in several formats, plus one bad file."""
    d = tmp_path_factory.mktemp("formats") / "in"
    d.mkdir()
    shutil.copy(EXAMPLE, d / FORMATS["csv"])
    demo = bundled_demo()
    for fmt, name in FORMATS.items():
        if fmt != "csv":
            write_demo(demo, d / name, fmt)
    (d / "broken.csv").write_text(BAD_CSV)
    return d


def test_batch_bundled_example_in_several_formats(
    formats_dir: Path, host: Host, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    rc = cli.main(["batch", str(formats_dir), "--out", str(out)])
    cap = capsys.readouterr()
    assert rc == 1  # one input failed
    assert re.search(r"^input\s+status\s+N\s+worst margin\s+time$", cap.out, re.MULTILINE)
    assert re.search(r"^broken\.csv\s+failed\s+-\s+-", cap.out, re.MULTILINE)
    assert "5 converted, 0 current (skipped), 1 failed" in cap.out
    assert re.search(r"failed: .*broken\.csv: InputError: .*missing column\(s\) y.* \[plugin csv\]", cap.err)
    assert "batch: 6 input(s)" in cap.err  # the progress bar's line
    ns = set()
    for name in FORMATS.values():
        stem = Path(name).stem if Path(name).suffix else name
        o = out / stem
        assert re.search(rf"^{re.escape(name)}\s+done\s+\d+\s+\d\.\d{{4}} mm\s+\d+\.\d\d s$", cap.out, re.MULTILINE), (
            cap.out
        )
        assert complete(o)
        assert {p.name for p in o.iterdir()} == {
            "manifest.json",
            "trajectory.json",
            "samples.csv",
            "samples.meta.json",
            "report.html",
            batch.BATCH_FILE,
        }
        ns.add(json.loads((o / "manifest.json").read_text())["search"]["N"])
        check_report_html(o / "report.html")
    assert len(ns) == 1  # the same demonstration in every format gives the same fit
    assert not (out / "broken").exists() and not [p for p in out.iterdir() if p.name.startswith(".")]
    # batch's report.html is the report exporter's: listed in the manifest like any output
    m = json.loads((out / "demo" / "manifest.json").read_text())
    assert "report" in m["options"]["exporters"] and "report.html" in [o["path"] for o in m["outputs"]]


def test_report_orientation_and_the_constraint_blocks(host: Host, tmp_path: Path) -> None:
    src = tmp_path / "quat.bag"  # the bag fixtures carry an orientation
    write_demo(experiment1_demo(duration=4.0, rate=50.0, seed=5), src, "ros1")
    res = pipeline.run(
        pipeline.Job(input=src, out=tmp_path / "o", options=pipeline.JobOptions(exporters=("report",))),
        host,
        progress=lambda _m: None,
    )
    assert res.manifest["orientation"]["fitted"]
    text = check_report_html(tmp_path / "o" / "report.html")
    assert 'id="fig-orientation"' in text and "orientation margins" in text
    assert "cylinder-radial" in text and "stop-ball" in text  # every block of the job's rows, by its label


# ------------------------------------------------------------------ batch


def test_batch_rerun_skips_current_outputs_and_redoes_changed(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    src = tmp_path / "in"
    src.mkdir()
    for k in range(3):
        short_csv(src / f"d{k}.csv", seed=k)
    out = tmp_path / "out"
    assert cli.main(["batch", str(src), "--out", str(out)]) == 0
    assert "3 converted" in capsys.readouterr().out
    stamps = {k: (out / f"d{k}" / "manifest.json").stat().st_mtime_ns for k in range(3)}
    assert cli.main(["batch", str(src), "--out", str(out)]) == 0
    cap = capsys.readouterr().out
    assert "0 converted, 3 current (skipped)" in cap and re.search(r"^d0\.csv\s+skipped\s+\d+", cap, re.MULTILINE)
    assert stamps == {k: (out / f"d{k}" / "manifest.json").stat().st_mtime_ns for k in range(3)}
    short_csv(src / "d1.csv", seed=11)  # new content
    (out / "d2" / "samples.csv").write_text("damaged\n")  # an output set that is no longer complete
    assert cli.main(["batch", str(src), "--out", str(out)]) == 0
    cap = capsys.readouterr().out
    assert "2 converted, 1 current" in cap and re.search(r"^d0\.csv\s+skipped", cap, re.MULTILINE)
    assert all(complete(out / f"d{k}") for k in range(3))
    # another config: everything again, and the old files of a different exporter set are gone
    job = tmp_path / "job.toml"
    job.write_text('exporters = ["spline-json"]\nreport = false\n')
    assert cli.main(["batch", str(src), "--out", str(out), "--config", str(job), "--rho-min", "0.004"]) == 0
    assert "3 converted" in capsys.readouterr().out
    assert {p.name for p in (out / "d0").iterdir()} == {"manifest.json", "trajectory.json", batch.BATCH_FILE}
    assert json.loads((out / "d0" / "manifest.json").read_text())["options"]["rho_min"] == 0.004
    assert cli.main(["batch", str(src), "--out", str(out), "--config", str(job), "--rho-min", "0.004"]) == 0
    assert "3 current" in capsys.readouterr().out
    assert cli.main(["batch", str(src), "--out", str(out), "--config", str(job), "--rho-min", "0.004", "--force"]) == 0
    assert "3 converted" in capsys.readouterr().out


def test_batch_parallel_workers(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    src = good_and_bad(tmp_path / "in", seed=20, prefix="p")
    assert cli.main(["batch", str(src), "--out", str(tmp_path / "a"), "-j", "3"]) == 1
    cap = capsys.readouterr()
    assert "3 converted, 0 current (skipped), 1 failed" in cap.out and "bad.csv: InputError" in cap.err
    assert cli.main(["batch", str(src), "--out", str(tmp_path / "b"), "-j", "1", "--no-report"]) == 1
    capsys.readouterr()
    for k in range(3):
        a = json.loads((tmp_path / "a" / f"p{k}" / "manifest.json").read_text())
        b = json.loads((tmp_path / "b" / f"p{k}" / "manifest.json").read_text())
        assert a["search"]["N"] == b["search"]["N"] and a["cost"]["J"] == pytest.approx(b["cost"]["J"], rel=1e-9)


def test_batch_discovery(tmp_path: Path, host: Host) -> None:
    src = tmp_path / "in"
    (src / "sub").mkdir(parents=True)
    short_csv(src / "a.csv", 1)
    write_demo(experiment1_demo(duration=2.0, rate=50.0, seed=2), src / "a.bag", "ros1")  # same stem, other format
    short_csv(src / "sub" / "b.csv", 3)
    (src / "b.emg.csv").write_text("t,emg0\n")  # a companion of b.csv …
    short_csv(src / "b.csv", 4)
    (src / ".hidden.csv").write_text("x")
    (src / "c.csv.part").write_text("x")
    (src / "notes.txt").write_text("x")
    write_demo(experiment1_demo(duration=2.0, rate=50.0, seed=5), src / "bag2", "ros2-sqlite3")
    (src / "out").mkdir()
    short_csv(src / "out" / "old.csv", 6)  # the output folder inside DIR is not an input
    found = batch.discover(src, host, exclude=[src / "out"])
    assert [str(p.relative_to(src)) for p in found] == ["a.bag", "a.csv", "b.csv", "bag2", "sub/b.csv"]
    plan = outplan.plan_outputs(found, src, src / "out")
    assert {str(k.relative_to(src)): str(v.relative_to(src)) for k, v in plan.items()} == {
        "a.bag": "out/a_bag",
        "a.csv": "out/a_csv",
        "b.csv": "out/b",
        "bag2": "out/bag2",
        "sub/b.csv": "out/sub/b",
    }
    assert batch.companions_of(src / "b.csv") == [src / "b.emg.csv"]
    before = batch.content_sha(src / "b.csv")
    (src / "b.emg.csv").write_text("t,emg0\n0,1\n")
    assert batch.content_sha(src / "b.csv") != before  # a companion's change makes the outputs stale


def test_batch_usage_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "empty").mkdir()
    assert cli.main(["batch", str(tmp_path / "empty"), "--out", str(tmp_path / "o")]) == 2
    assert "no inputs found (files ending in" in capsys.readouterr().err
    assert cli.main(["batch", str(tmp_path / "nope"), "--out", str(tmp_path / "o")]) == 2
    assert "not a directory" in capsys.readouterr().err
    short_csv(tmp_path / "empty" / "x.csv", 1)
    bad = tmp_path / "bad.toml"
    bad.write_text("search = 'slow'\n")
    assert cli.main(["batch", str(tmp_path / "empty"), "--out", str(tmp_path / "o"), "--config", str(bad)]) == 2
    assert "key 'search'" in capsys.readouterr().err
    for name, package in (("dask", "distributed"), ("ray", "ray")):
        try:
            __import__("dask.distributed" if name == "dask" else "ray")
            continue  # installed: nothing to check here
        except ImportError:
            pass
        assert cli.main(["batch", str(tmp_path / "empty"), "--out", str(tmp_path / "o"), "--executor", name]) == 2
        assert f"--executor {name} needs the '{package}' package" in capsys.readouterr().err


def test_batch_on_a_local_dask_cluster(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """--executor dask (optional extra: dask[distributed]) on a local cluster; skipped when it is not installed."""
    pytest.importorskip("dask.distributed")
    src = good_and_bad(tmp_path / "in")
    assert (
        cli.main(["batch", str(src), "--out", str(tmp_path / "out"), "--executor", "dask", "-j", "2", "--no-report"])
        == 1
    )
    cap = capsys.readouterr()
    assert "3 converted, 0 current (skipped), 1 failed" in cap.out and "bad.csv: InputError" in cap.err
    assert all(complete(tmp_path / "out" / f"k{k}") for k in range(3))
    assert cli.main(["batch", str(src), "--out", str(tmp_path / "out"), "--executor", "dask", "--no-report"]) == 1
    assert "0 converted, 3 current (skipped), 1 failed" in capsys.readouterr().out
