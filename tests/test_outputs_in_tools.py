"""emgpost's outputs open in the tools integrators already have, with no options (issue 17)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from emgpost import cli

from .conftest import EXAMPLE


def test_samples_csv_reads_in_pandas_and_numpy(tmp_path: Path) -> None:
    out = tmp_path / "o"
    assert cli.main(["run", str(EXAMPLE), "--out", str(out), "-q", "--rate", "200"]) == 0
    frame = pd.read_csv(out / "samples.csv")  # no options: no preamble, one header row
    meta = json.loads((out / "samples.meta.json").read_text())
    assert list(frame.columns) == [c["name"] for c in meta["columns"]] == ["t", "x", "y", "z", "vx", "vy", "vz", "ax", "ay", "az", "rho"]
    assert all(dtype == np.float64 for dtype in frame.dtypes) and len(frame) > 100
    assert {c["name"]: c["unit"] for c in meta["columns"]}["az"] == "m/s^2" and meta["rate_hz"] == 200.0
    arr = np.genfromtxt(out / "samples.csv", delimiter=",", names=True)
    np.testing.assert_array_equal(arr["rho"], frame["rho"].to_numpy())
    # the numbers are the trajectory's: the spline starts at its first control point and spans the demonstration
    spline = json.loads((out / "trajectory.json").read_text())
    manifest = json.loads((out / "manifest.json").read_text())
    assert frame["x"].iloc[0] == float(f"{spline['control_points'][0][0]:.9g}") and frame["t"].iloc[0] == 0.0
    assert frame["t"].iloc[-1] == float(f"{manifest['input']['duration_s']:.9g}")
    assert {"samples.csv", "samples.meta.json"} <= {o["path"] for o in manifest["outputs"]}


def test_batch_never_takes_emgpost_outputs_as_inputs(tmp_path: Path) -> None:
    """A `run --out` folder inside DIR (samples.csv, poses CSV) is an output set, not a demonstration."""
    src = tmp_path / "in"
    src.mkdir()
    (src / "a.csv").write_bytes(EXAMPLE.read_bytes())
    assert cli.main(["run", str(src / "a.csv"), "--out", str(src / "earlier"), "-q", "-e", "samples-csv,poses-csv"]) == 0
    assert (src / "earlier" / "samples.csv").is_file()
    assert cli.main(["batch", str(src), "--out", str(tmp_path / "out"), "--no-report"]) == 0
    assert sorted(p.name for p in (tmp_path / "out").iterdir() if not p.name.startswith(".")) == ["a"]


def test_batch_json_summary(tmp_path: Path, capsys) -> None:  # noqa: ANN001 - pytest fixture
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
