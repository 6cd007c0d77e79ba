"""Jobs that start from raw sEMG: σ from the chain, calibration, missing data."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from emgpost.app import cli
from emgpost.job import SigmaOptions
from emgpost.jobs import pipeline
from emgpost.jobs.plugins import Host
from emgpost.semg import stage
from emgpost.testing.synth_emg import write_demo_with_emg, write_emg_csv
from emgpost_csv import CsvReader

from ..conftest import cli_run


@pytest.fixture(scope="module")
def emg_demo(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    return write_demo_with_emg(tmp_path_factory.mktemp("emg"), duration=20.0, rate=100.0, seed=7)


def truth(path: Path) -> np.ndarray:
    return np.loadtxt(path, delimiter=",", comments="#", skiprows=3)[:, 4]


def emg_samples(emg_demo: dict[str, Path]) -> np.ndarray:
    """The demonstration's raw sEMG file as one array: t [s], then a column per channel."""
    return np.loadtxt(emg_demo["emg"], delimiter=",", comments="#", skiprows=3)


def with_emg(emg_demo: dict[str, Path], folder: Path, stem: str, emg: np.ndarray) -> Path:
    """The demonstration's pose and MVC files as ``folder/stem.csv`` and its companion, beside ``emg`` (t, channels)
    as ``stem.emg.csv``; the pose file's path."""
    pose = folder / f"{stem}.csv"
    pose.write_bytes(emg_demo["pose"].read_bytes())
    write_emg_csv(folder / f"{stem}.emg.csv", emg[:, 0], emg[:, 1:])
    (folder / f"{stem}.mvc.csv").write_bytes(emg_demo["mvc"].read_bytes())
    return pose


def run(host: Host, path: Path, out: Path, **kw: object) -> pipeline.JobResult:
    return pipeline.run(
        pipeline.Job(input=path, out=out, options=pipeline.JobOptions(**kw)), host, progress=lambda _m: None
    )


def test_sigma_from_raw_emg_tracks_the_intended_stiffness(emg_demo: dict[str, Path]) -> None:
    demo = CsvReader().read(emg_demo["pose"], {})
    assert demo.sigma is None and demo.emg is not None and demo.mvc is not None
    assert demo.emg.x.shape[1] == 8 and abs(demo.emg.rate - 1000.3) < 0.01
    sig = stage.compute(demo, SigmaOptions())
    err = sig.sigma - truth(emg_demo["pose"])
    rms = float(np.sqrt(np.mean(err**2)))
    print(f"σ RMS error vs the generator's intended stiffness: {rms:.4f}")
    assert rms < 0.05 and sig.known.all()
    assert sig.report.emg is not None and sig.report.emg.calibration.method == "robust"
    assert len(sig.report.emg.calibration.squeezes) == 3
    plain = stage.compute(demo, SigmaOptions(calibration="max"))
    assert np.median(plain.sigma) < np.median(sig.sigma)  # the paper's max reads σ low


def test_end_to_end_from_raw_emg_every_constraint_set(
    host: Host, constraint_set: object, emg_demo: dict[str, Path], tmp_path: Path
) -> None:
    res = run(host, emg_demo["pose"], tmp_path / "o", constraints=constraint_set.name)
    m = res.manifest
    assert m["stiffness"]["source"] == "sEMG chain" and m["stiffness"]["unknown_samples"] == 0
    assert m["verification"]["passed"] and m["verification"]["worst_margin"] >= 0
    assert json.loads((tmp_path / "o" / "manifest.json").read_text())["stiffness"]["calibration"]["e_max"] > 0


def test_unknown_stiffness_uses_the_tightest_tolerance(host: Host, emg_demo: dict[str, Path], tmp_path: Path) -> None:
    # cut 3 s out of the EMG: a long gap, where σ is unknown
    data = np.loadtxt(emg_demo["emg"], delimiter=",", comments="#", skiprows=3)
    keep = (data[:, 0] < 8.0) | (data[:, 0] > 11.0)
    pose = tmp_path / "gap.csv"
    pose.write_bytes(emg_demo["pose"].read_bytes())
    write_emg_csv(tmp_path / "gap.emg.csv", data[keep, 0], data[keep, 1:])
    (tmp_path / "gap.mvc.csv").write_bytes(emg_demo["mvc"].read_bytes())
    res = run(host, pose, tmp_path / "o", constraints="box", rho_min=0.004, rho_max=0.02)
    t, rho = res.trajectory.demo.t, res.trajectory.tolerance.rho
    inside = (t > 8.3) & (t < 10.7)
    assert np.all(rho[inside] == 0.004)
    assert res.manifest["stiffness"]["unknown_samples"] >= inside.sum()
    assert any("tightest tolerance" in n for n in res.manifest["tolerance"]["notes"])
    assert any("8." in n or "gap" in n.lower() for n in res.manifest["stiffness"]["notes"])


def test_given_e_max_and_cli_options(
    emg_demo: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "o"
    assert (
        cli.main(["run", str(emg_demo["pose"]), "-o", str(out), "-c", "box", "-s", "piqp", "--e-max", "2.0", "-q"]) == 0
    )
    m = json.loads((out / "manifest.json").read_text())
    assert m["stiffness"]["calibration"] == {**m["stiffness"]["calibration"], "method": "given", "e_max": 2.0}
    capsys.readouterr()
    assert cli.main(["run", str(emg_demo["pose"]), "-o", str(tmp_path / "p"), "--mvc-window", "30:20"]) == 2
    assert "--mvc-window must be START:END with END > START" in capsys.readouterr().err
    assert cli.main(["run", str(emg_demo["pose"]), "-o", str(tmp_path / "p"), "--mvc-window", "abc"]) == 2
    assert "--mvc-window must look like START:END" in capsys.readouterr().err
    assert not (tmp_path / "p").exists()


def test_emg_that_misses_the_pose_is_rejected(
    emg_demo: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = emg_samples(emg_demo)
    data[:, 0] += 100.0
    pose = with_emg(emg_demo, tmp_path, "late", data)
    assert cli.main(["run", str(pose), "-o", str(tmp_path / "o"), "-q"]) == 2
    err = capsys.readouterr().err
    assert "late.emg.csv" in err and "no overlap" in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()


def test_wrong_channel_count_is_named(
    emg_demo: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = emg_samples(emg_demo)
    pose = with_emg(emg_demo, tmp_path, "six", data[:, :7])
    assert cli.main(["run", str(pose), "-o", str(tmp_path / "o"), "-q"]) == 2
    err = capsys.readouterr().err
    assert "6" in err and "8" in err and "Traceback" not in err


def test_nan_emg_samples_are_lost_samples_not_errors(host: Host, emg_demo: dict[str, Path], tmp_path: Path) -> None:
    data = emg_samples(emg_demo)
    data[5000:5012, 3] = np.nan  # 12 ms of one channel lost: bridged
    data[9000:11000, 1:] = np.nan  # 2 s of everything lost: unknown
    pose = with_emg(emg_demo, tmp_path, "nan", data)
    res = run(host, pose, tmp_path / "o", constraints="box")
    t, rho = res.trajectory.demo.t, res.trajectory.tolerance.rho
    lost = (t > data[9100, 0]) & (t < data[10900, 0])
    assert np.all(rho[lost] == 0.005) and res.manifest["stiffness"]["unknown_samples"] >= lost.sum()
    assert res.manifest["verification"]["passed"]


def test_an_e_max_that_pins_sigma_warns(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "d").mkdir()
    pose = write_demo_with_emg(tmp_path / "d", duration=10.0)["pose"]
    notes = {}
    for e_max in ("1e-6", "1e6", None):
        out = tmp_path / f"o{e_max}"
        rc, _out, err = cli_run(
            capsys, ["run", str(pose), "-o", str(out), "-c", "box", *(["--e-max", e_max] if e_max else [])]
        )
        assert rc == 0, err
        notes[e_max] = [
            n
            for n in json.loads((out / "manifest.json").read_text())["stiffness"]["notes"]
            if n.startswith("warning: σ")
        ]
        assert all(n in err for n in notes[e_max])
    assert "saturated at 1" in notes["1e-6"][0] and "larger --e-max" in notes["1e-6"][0]
    assert "σ is below 0.01" in notes["1e6"][0] and "smaller --e-max" in notes["1e6"][0]
    assert notes[None] == []
