"""emgpost's outputs open in the tools integrators already have, with no options."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from emgpost.app import cli

from ... import trajfile
from ...conftest import EXAMPLE


def test_samples_csv_reads_in_pandas_and_numpy(tmp_path: Path) -> None:
    out = tmp_path / "o"
    assert cli.main(["run", str(EXAMPLE), "--out", str(out), "-q", "--rate", "200"]) == 0
    frame = pd.read_csv(out / "samples.csv")  # no options: no preamble, one header row
    meta = json.loads((out / "samples.meta.json").read_text())
    assert (
        list(frame.columns)
        == [c["name"] for c in meta["columns"]]
        == ["t", "x", "y", "z", "vx", "vy", "vz", "ax", "ay", "az", "rho"]
    )
    assert all(dtype == np.float64 for dtype in frame.dtypes) and len(frame) > 100
    assert {c["name"]: c["unit"] for c in meta["columns"]}["az"] == "m/s^2" and meta["rate_hz"] == 200.0
    arr = np.genfromtxt(out / "samples.csv", delimiter=",", names=True)
    np.testing.assert_array_equal(arr["rho"], frame["rho"].to_numpy())
    # the numbers are the trajectory's: the spline starts at its first control point and spans the demonstration
    spline = trajfile.load(out / "trajectory.json")  # and it is what its schema says
    manifest = json.loads((out / "manifest.json").read_text())
    assert frame["x"].iloc[0] == float(f"{spline['control_points'][0][0]:.12g}") and frame["t"].iloc[0] == 0.0
    assert frame["t"].iloc[-1] == float(f"{manifest['input']['duration_s']:.12g}")
    assert {"samples.csv", "samples.meta.json"} <= {o["path"] for o in manifest["outputs"]}


def test_batch_never_takes_emgpost_outputs_as_inputs(tmp_path: Path) -> None:
    """A `run --out` folder inside DIR (samples.csv, poses CSV) is an output set, not a demonstration."""
    src = tmp_path / "in"
    src.mkdir()
    (src / "a.csv").write_bytes(EXAMPLE.read_bytes())
    assert (
        cli.main(["run", str(src / "a.csv"), "--out", str(src / "earlier"), "-q", "-e", "samples-csv,poses-csv"]) == 0
    )
    assert (src / "earlier" / "samples.csv").is_file()
    assert cli.main(["batch", str(src), "--out", str(tmp_path / "out"), "--no-report"]) == 0
    assert sorted(p.name for p in (tmp_path / "out").iterdir() if not p.name.startswith(".")) == ["a"]


def test_batch_json_summary(tmp_path: Path, capsys) -> None:
    src = tmp_path / "in"
    src.mkdir()
    (src / "a.csv").write_bytes(EXAMPLE.read_bytes())
    (src / "bad.csv").write_text("t,x,y,z,sigma\n0,1,2\n")
    capsys.readouterr()
    rc = cli.main(["batch", str(src), "--out", str(tmp_path / "out"), "--no-report", "--json", "-q"])
    cap = capsys.readouterr()
    doc = json.loads(cap.out)  # stdout is the JSON object and nothing else
    assert rc == 1 and doc["counts"] == {"done": 1, "skipped": 0, "failed": 1}
    recs = {Path(r["input"]).name: r for r in doc["inputs"]}
    assert recs["a.csv"]["status"] == "done" and recs["a.csv"]["N"] > 3 and recs["a.csv"]["kind"] == "cartesian"
    assert recs["bad.csv"]["status"] == "failed" and recs["bad.csv"]["error"]["type"]
    assert "batch:" not in cap.err  # -q: no progress bar
    rc = cli.main(["batch", str(src), "--out", str(tmp_path / "out"), "--no-report", "--json", "-q"])
    again = json.loads(capsys.readouterr().out)
    assert again["counts"]["skipped"] == 1 and again["counts"]["done"] == 0


def _mixed(tmp_path: Path) -> Path:
    from emgpost.testing.bagfixtures import write_demo
    from emgpost.testing.synth import experiment1_demo

    src = tmp_path / "in"
    (src / "cell2").mkdir(parents=True)
    (src / "a.csv").write_bytes(EXAMPLE.read_bytes())
    write_demo(experiment1_demo(duration=3.0, rate=50.0, seed=3), src / "cell2" / "b.bag", "ros1", sigma_type="none")
    return src


JOB = """
rho_min = 0.004
[[inputs]]
glob = "cell2/*.bag"
constraints = "box"
[inputs.reader_options]
pose_topic = "robot/pose"
constant_sigma = 0.5
"""


def test_job_file_sections_fit_a_mixed_folder(tmp_path: Path, capsys) -> None:
    src = _mixed(tmp_path)
    job = tmp_path / "job.toml"
    job.write_text(JOB)
    rc = cli.main(
        [
            "batch",
            str(src),
            "--out",
            str(tmp_path / "out"),
            "--no-report",
            "--config",
            str(job),
            "--json",
            "-q",
            "--set",
            "rho_max=0.03",
        ]
    )
    doc = json.loads(capsys.readouterr().out)
    assert rc == 0 and doc["counts"] == {"done": 2, "skipped": 0, "failed": 0}, doc
    bag = json.loads((tmp_path / "out" / "cell2" / "b" / "manifest.json").read_text())
    csv = json.loads((tmp_path / "out" / "a" / "manifest.json").read_text())
    assert bag["options"]["reader_options"] == {"pose_topic": "robot/pose", "constant_sigma": 0.5}
    assert (
        bag["constraints"]["set"] == "box"
        and csv["constraints"]["set"] != "box"
        and not csv["options"].get("reader_options")
    )
    for m in (bag, csv):  # the file's top level and the command line hold for every input
        assert m["options"]["rho_min"] == 0.004 and m["options"]["rho_max"] == 0.03
    # the same reader options for every input (no section) fail the CSV, as the issue found
    flat = tmp_path / "flat.toml"
    flat.write_text('[reader_options]\npose_topic = "robot/pose"\nconstant_sigma = 0.5\n')
    rc = cli.main(
        ["batch", str(src), "--out", str(tmp_path / "out2"), "--no-report", "--config", str(flat), "--json", "-q"]
    )
    assert rc == 1 and json.loads(capsys.readouterr().out)["counts"]["failed"] == 1
    # a bad key in a section is refused before anything is read
    bad = tmp_path / "bad.toml"
    bad.write_text('[[inputs]]\nglob = "*.bag"\nrho_mn = 0.002\n')
    rc = cli.main(["batch", str(src), "--out", str(tmp_path / "out3"), "--no-report", "--config", str(bad)])
    err = capsys.readouterr().err
    assert (
        rc == 2
        and "[[inputs]] #1 (*.bag)" in err
        and "did you mean 'rho_min'" in err
        and not (tmp_path / "out3").exists()
    )


def test_watch_applies_the_matching_section(tmp_path: Path) -> None:
    from emgpost.app import service
    from emgpost.jobs import config
    from emgpost.jobs.plugins import load

    job = tmp_path / "job.toml"
    job.write_text(JOB.replace("cell2/*.bag", "*.bag"))
    host = load()
    log = (tmp_path / "log.jsonl").open("w", encoding="utf-8")
    s = service.Service(
        tmp_path / "inbox",
        tmp_path / "outbox",
        config.load(job, {"report": False}, host=host),
        host,
        settle=0.0,
        log=log,
        timeout=None,
    )
    try:
        s.start()
        src = _mixed(tmp_path)
        for p in (src / "a.csv", src / "cell2" / "b.bag"):
            p.rename(s.inbox / p.name)
        s.poll_once()
        recs = s.poll_once()
    finally:
        s.close()
        log.close()
    assert sorted(r.status for r in recs) == ["done", "done"], [r.error for r in recs]
    bag = json.loads((s.outbox / "b" / "manifest.json").read_text())
    assert bag["options"]["reader_options"]["pose_topic"] == "robot/pose" and bag["constraints"]["set"] == "box"
