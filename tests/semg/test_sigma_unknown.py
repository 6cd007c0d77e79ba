"""Unknown stiffness is tight.

σ from a σ topic (real ROS bags written with rosbags, real MCAP written with
mcap) or a CSV ``sigma`` column follows the raw-sEMG rule: pose samples
outside the σ stream, inside a gap of it longer than the bridge (0.1 s
default, reader option ``sigma_bridge``), where σ is NaN / empty or outside
[0, 1] get ρ_min, and the manifest's ``stiffness`` section names the
intervals and the reasons. Short gaps are interpolated over. Nothing is held,
interpolated over a long gap or clipped to a loose tolerance.
"""

from __future__ import annotations

import json
from pathlib import Path

import jsonschema
import numpy as np
import pytest

import emgpost_csv
import emgpost_ros.mcap
import emgpost_ros.rosbag
from emgpost.errors import InputError
from emgpost.job import SigmaOptions
from emgpost.jobs import pipeline
from emgpost.jobs.plugins import Host
from emgpost.testing import bagfixtures as bf
from emgpost.testing.bagfixtures import write_demo
from emgpost.testing.synth import SyntheticDemo, experiment1_demo

from ..conftest import ROOT, cli_run

SCHEMA = json.loads((ROOT / "schemas" / "manifest.schema.json").read_text())
BAG_FORMATS = ("ros1", "ros2-sqlite3", "mcap-ros1", "mcap-protobuf")  # written by rosbags (ROS 1/2) and mcap (MCAP)
RHO_MIN, RHO_MAX = 0.005, 0.025
SIG_DT = 0.004  # the σ topic's own clock: 250 Hz


@pytest.fixture(scope="module")
def demo() -> SyntheticDemo:
    return experiment1_demo(duration=10.0, rate=50.0, seed=5)  # 500 pose samples, 0.02 s apart


def reader(fmt: str) -> object:
    return emgpost_ros.mcap.McapReader() if fmt.startswith("mcap") else emgpost_ros.rosbag.RosbagReader()


def level(t: np.ndarray) -> np.ndarray:
    """A σ in [0.2, 0.5]: ρ is strictly looser than ρ_min wherever σ is known."""
    return 0.35 + 0.15 * np.sin(1.3 * t)


def ns(t: np.ndarray) -> np.ndarray:
    return np.round(np.asarray(t) * 1e9).astype(np.int64)


def in_gap(t_pose: np.ndarray, t_sig: np.ndarray, min_gap: float) -> np.ndarray:
    """Pose samples strictly inside an interval of the σ clock longer than ``min_gap`` (exact, in ns)."""
    p, s = ns(t_pose), ns(t_sig)
    out = np.zeros(p.shape, bool)
    for k in np.flatnonzero(np.diff(s) > round(min_gap * 1e9)):
        out |= (p > s[k]) & (p < s[k + 1])
    return out


def run_job(host: Host, path: Path, out: Path, **reader_options: object) -> tuple[pipeline.JobResult, dict, list[str]]:
    said: list[str] = []
    opts = pipeline.JobOptions(rho_min=RHO_MIN, rho_max=RHO_MAX, constraints="box", reader_options=reader_options)
    res = pipeline.run(pipeline.Job(input=path, out=out, options=opts), host, progress=said.append)
    doc = json.loads((out / "manifest.json").read_text())
    jsonschema.validate(doc, SCHEMA)
    return res, doc, said


def tight_at(res: pipeline.JobResult) -> np.ndarray:
    rho = np.asarray(res.trajectory.tolerance.rho)
    assert rho.min() == RHO_MIN or not np.any(rho == RHO_MIN)
    return rho == RHO_MIN


def samples_rho(out: Path) -> np.ndarray:
    rows = [ln for ln in (out / "samples.csv").read_text().splitlines() if not ln.startswith("#")]
    head = rows[0].split(",")
    return np.array([float(r.split(",")[head.index("rho")]) for r in rows[1:]])


def intervals(doc_or_report: dict) -> list[tuple[str, int, int]]:
    rep = doc_or_report.get("stiffness", doc_or_report)
    return [(iv["reason"], iv["start_sample"], iv["end_sample"]) for iv in rep["unknown_intervals"]]


def runs(mask: np.ndarray) -> list[tuple[int, int]]:
    idx = np.flatnonzero(mask)
    if not idx.size:
        return []
    cut = np.flatnonzero(np.diff(idx) > 1)
    starts, ends = np.r_[idx[0], idx[cut + 1]], np.r_[idx[cut], idx[-1]]
    return [(int(a), int(b)) for a, b in zip(starts, ends, strict=True)]


# --------------------------------------------------------------------------- σ topic with a 4 s hole


def gap_clock(demo: SyntheticDemo) -> np.ndarray:
    """250 Hz over the pose span, a 4 s hole (2.0..6.0 s) and a short 0.06 s one (7.5..7.56 s)."""
    t = np.arange(0.0, demo.t[-1] + SIG_DT / 2, SIG_DT)
    return t[~(((t > 2.0) & (t < 6.0)) | ((t > 7.5) & (t < 7.56)))]


@pytest.mark.parametrize("fmt", BAG_FORMATS)
def test_sigma_gap_is_unknown_short_gap_bridged(fmt: str, demo: SyntheticDemo, tmp_path: Path) -> None:
    ts = gap_clock(demo)
    path = bf.write_demo(demo, tmp_path / f"gap{bf.SUFFIX[fmt]}", fmt, sigma_t=ts, sigma_values=level(ts))
    d = reader(fmt).read(path, {})
    unknown = in_gap(d.t, ts, 0.1)
    assert 190 <= unknown.sum() <= 200  # 4 s at 50 Hz
    np.testing.assert_array_equal(np.isnan(d.sigma), unknown)
    info = d.meta["sigma"]
    assert info["source"] == f"sigma topic {bf.SIGMA_TOPIC}" and info["bridge_s"] == 0.1
    assert [(iv["reason"], iv["start_sample"], iv["end_sample"]) for iv in info["unknown_intervals"]] == [
        ("gap", a, b) for a, b in runs(unknown)
    ]
    iv = info["unknown_intervals"][0]
    assert 2.0 < iv["start_s"] <= 2.02 and 5.98 <= iv["end_s"] < 6.0
    # The short hole is interpolated over: known, linear between its σ neighbours (float32 on the wire).
    short = (d.t > 7.5) & (d.t < 7.56)
    assert short.sum() >= 2 and info["bridged_gaps"] == 1
    np.testing.assert_allclose(d.sigma[short], np.interp(d.t[short], ts, level(ts)), atol=1e-6)
    np.testing.assert_allclose(d.sigma[~unknown], np.interp(d.t[~unknown], ts, level(ts)), atol=1e-6)
    # A wider bridge (reader option) interpolates over the 4 s hole too.
    wide = reader(fmt).read(path, {"sigma_bridge": 5})
    assert not np.isnan(wide.sigma).any() and wide.meta["sigma"]["bridge_s"] == 5.0


def test_sigma_gap_gives_rho_min_there_in_the_job(host: Host, demo: SyntheticDemo, tmp_path: Path) -> None:
    ts = gap_clock(demo)
    path = bf.write_demo(demo, tmp_path / "gap.bag", "ros1", sigma_t=ts, sigma_values=level(ts))
    res, doc, said = run_job(host, path, tmp_path / "out")
    unknown = in_gap(res.trajectory.demo.t, ts, 0.1)
    np.testing.assert_array_equal(tight_at(res), unknown)  # ρ_min exactly there, looser everywhere else
    st = doc["stiffness"]
    assert st["source"] == f"sigma topic {bf.SIGMA_TOPIC}" and st["unknown_samples"] == unknown.sum()
    assert intervals(doc) == [("gap", a, b) for a, b in runs(unknown)]
    assert st["bridge_s"] == 0.1 and st["bridged_gaps"] == 1
    assert any("longer than the bridge" in n and "ρ_min" in n for n in st["notes"])
    assert any("short gap" in n and "interpolated" in n for n in st["notes"])
    assert any(
        f"{unknown.sum()} samples with unknown stiffness use the tightest tolerance" in n
        for n in doc["tolerance"]["notes"]
    )
    assert any("σ unknown" in s for s in said)
    rho_csv = samples_rho(tmp_path / "out")
    if rho_csv.shape == unknown.shape:  # samples.csv at the demo's own rate: the same instants
        np.testing.assert_allclose(rho_csv[unknown], RHO_MIN, rtol=1e-8)
        assert np.all(rho_csv[~unknown] > RHO_MIN * (1 + 1e-6))


# --------------------------------------------------------------------------- σ topic that stops half way


@pytest.mark.parametrize("fmt", ["ros2-mcap", "mcap-protobuf"])
def test_sigma_that_stops_early_is_not_held(fmt: str, host: Host, demo: SyntheticDemo, tmp_path: Path) -> None:
    ts = np.arange(0.0, demo.t[-1] / 2, SIG_DT)
    path = bf.write_demo(demo, tmp_path / f"early{bf.SUFFIX[fmt]}", fmt, sigma_t=ts, sigma_values=level(ts))
    d = reader(fmt).read(path, {})
    after = ns(d.t) > ns(ts)[-1]
    assert 245 <= after.sum() <= 255
    np.testing.assert_array_equal(np.isnan(d.sigma), after)
    if fmt != "ros2-mcap":
        return
    res, doc, _ = run_job(host, path, tmp_path / "out")
    np.testing.assert_array_equal(tight_at(res), after)
    ((a, b),) = runs(after)
    assert intervals(doc) == [("after-stream", a, b)] and b == demo.t.size - 1
    iv = doc["stiffness"]["unknown_intervals"][0]
    assert iv["start_s"] == pytest.approx(res.trajectory.demo.t[a]) and iv["end_s"] == pytest.approx(
        res.trajectory.demo.t[-1]
    )
    assert any("after the last sigma sample" in n for n in doc["stiffness"]["notes"])


def test_sigma_that_starts_late_is_unknown_before(demo: SyntheticDemo, tmp_path: Path) -> None:
    ts = np.arange(1.0, demo.t[-1] + SIG_DT / 2, SIG_DT)
    path = bf.write_demo(demo, tmp_path / "late.bag", "ros1", sigma_t=ts, sigma_values=level(ts))
    d = reader("ros1").read(path, {})
    before = ns(d.t) < ns(ts)[0]
    assert before.sum() == 50
    np.testing.assert_array_equal(np.isnan(d.sigma), before)
    assert intervals(d.meta["sigma"]) == [("before-stream", 0, 49)]


# --------------------------------------------------------------------------- NaN and out-of-range σ


BAD_AT = {37: np.nan, 38: np.nan, 120: -0.2, 300: 1.3, 301: 1.3, 450: np.nan}


def bad_values(demo: SyntheticDemo) -> np.ndarray:
    v = level(demo.t)
    for i, x in BAD_AT.items():
        v[i] = x
    return v


def expected_intervals() -> list[tuple[str, int, int]]:
    return [("nan", 37, 38), ("out-of-range", 120, 120), ("out-of-range", 300, 301), ("nan", 450, 450)]


@pytest.mark.parametrize("fmt", BAG_FORMATS)
def test_nan_and_out_of_range_on_the_pose_clock_are_unknown(fmt: str, demo: SyntheticDemo, tmp_path: Path) -> None:
    path = bf.write_demo(demo, tmp_path / f"bad{bf.SUFFIX[fmt]}", fmt, sigma_values=bad_values(demo))
    d = reader(fmt).read(path, {})
    bad = np.zeros(demo.t.size, bool)
    bad[list(BAD_AT)] = True
    np.testing.assert_array_equal(np.isnan(d.sigma), bad)  # -0.2 and 1.3 are not clipped to 0 and 1
    assert d.meta["topics"]["sigma"]["resampled"] is False
    assert intervals(d.meta["sigma"]) == expected_intervals()


def test_bad_values_on_its_own_clock_spoil_the_samples_made_from_them(demo: SyntheticDemo, tmp_path: Path) -> None:
    ts = np.arange(0.0, demo.t[-1] + SIG_DT / 2, SIG_DT) + 0.001  # never on a pose instant
    v = level(ts)
    v[500], v[1000] = np.nan, -0.2  # 2.001 s and 4.001 s
    path = bf.write_demo(demo, tmp_path / "own.bag", "ros1", sigma_t=ts, sigma_values=v)
    d = reader("ros1").read(path, {})
    unk = np.flatnonzero(np.isnan(d.sigma))
    # the pose samples whose neighbouring σ samples include a bad one (and before the first σ sample)
    assert d.t[unk].tolist() == pytest.approx([0.0, 2.0, 4.0])
    assert intervals(d.meta["sigma"]) == [("before-stream", 0, 0), ("nan", 100, 100), ("out-of-range", 200, 200)]


def write_csv(path: Path, demo: SyntheticDemo, sigma: list[str]) -> Path:
    lines = ["# t [s], x y z [m], sigma", "t,x,y,z,sigma"]
    lines += [f"{t:.6f},{q[0]:.9f},{q[1]:.9f},{q[2]:.9f},{s}" for t, q, s in zip(demo.t, demo.q, sigma, strict=True)]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def csv_sigma(demo: SyntheticDemo) -> list[str]:
    out = [f"{x:.6f}" for x in level(demo.t)]
    out[37], out[38] = "nan", ""  # NaN and an empty field: missing
    out[120], out[300], out[301], out[450] = "-0.2", "1.3", "1.3", "NaN"
    return out


def test_csv_nan_empty_and_out_of_range_sigma_give_rho_min_exactly_there(
    host: Host, demo: SyntheticDemo, tmp_path: Path
) -> None:
    path = write_csv(tmp_path / "bad.csv", demo, csv_sigma(demo))
    d = emgpost_csv.CsvReader().read(path, {})
    bad = np.zeros(demo.t.size, bool)
    bad[list(BAD_AT)] = True
    np.testing.assert_array_equal(np.isnan(d.sigma), bad)
    res, doc, said = run_job(host, path, tmp_path / "out")
    np.testing.assert_array_equal(tight_at(res), bad)
    st = doc["stiffness"]
    assert st["source"] == "sigma column" and st["unknown_samples"] == 6 and st["bridge_s"] is None
    assert intervals(doc) == expected_intervals()
    # file lines: a comment and the header come first, so row i is line i + 3
    assert [iv["lines"] for iv in st["unknown_intervals"]] == [[40, 41], [123, 123], [303, 304], [453, 453]]
    assert any("sigma outside [0, 1]" in n and "ρ_min" in n for n in st["notes"])
    assert any("NaN" in n for n in st["notes"])
    assert "note: 3 stiffness values outside [0, 1] were treated as unknown (tolerance ρ_min there)" in said
    assert not any("clipped" in s for s in said)
    rho_csv = samples_rho(tmp_path / "out")
    if rho_csv.shape == bad.shape:
        np.testing.assert_allclose(rho_csv[bad], RHO_MIN, rtol=1e-8)
    from emgpost_report import page

    assert "<svg" in page.render(res.trajectory, {})  # plots σ as used: 1 where unknown, not NaN


def test_cli_says_out_of_range_sigma_is_unknown(
    demo: SyntheticDemo, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from emgpost.app import cli

    path = write_csv(tmp_path / "oor.csv", demo, csv_sigma(demo))
    assert cli.main(["run", str(path), "-o", str(tmp_path / "out"), "-c", "box"]) == 0
    text = capsys.readouterr()
    said = text.out + text.err
    assert "3 stiffness values outside [0, 1] were treated as unknown" in said and "were clipped" not in said


def test_inf_sigma_stays_an_error(demo: SyntheticDemo, tmp_path: Path) -> None:
    v = level(demo.t)
    v[10] = np.inf
    path = bf.write_demo(demo, tmp_path / "inf.bag", "ros1", sigma_values=v)
    with pytest.raises(InputError, match=r"infinite sigma at message 11"):
        reader("ros1").read(path, {})


def test_sigma_bridge_option_is_checked(demo: SyntheticDemo, tmp_path: Path) -> None:
    path = bf.write_demo(demo, tmp_path / "ok.bag", "ros1")
    with pytest.raises(InputError, match=r"sigma_bridge=-1.*must be in \[0\.0, inf\]"):
        reader("ros1").read(path, {"sigma_bridge": -1})


def test_source_wording(demo: SyntheticDemo, tmp_path: Path) -> None:
    from emgpost.semg import stage

    path = bf.write_demo(demo, tmp_path / "ok.bag", "ros1")
    topic = reader("ros1").read(path, {})
    const = reader("ros1").read(path, {"constant_sigma": 0.25})
    col = emgpost_csv.CsvReader().read(write_csv(tmp_path / "ok.csv", demo, [f"{x:.6f}" for x in level(demo.t)]), {})
    opts = SigmaOptions()
    assert stage.compute(topic, opts).report.source == f"sigma topic {bf.SIGMA_TOPIC}"
    assert stage.compute(const, opts).report.source == "constant sigma 0.25 (reader option constant_sigma)"
    rep = stage.compute(col, opts).report
    assert rep.source == "sigma column" and rep.unknown_samples == 0 and rep.unknown_intervals == ()


def test_bag_without_sigma_runs_tight_and_names_the_reader_fix(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """No σ topic and no EMG: not an error, ρ_min everywhere, one note naming the bag's ways to give σ."""
    bag = write_demo(experiment1_demo(duration=3.0, rate=50.0, seed=1), tmp_path / "n.bag", "ros1", sigma_type="none")
    rc, out, err = cli_run(capsys, ["run", str(bag), "--out", str(tmp_path / "o")])
    assert rc == 0 and "(verified)" in out, err
    notes = [line for line in err.splitlines() if "no stiffness signal" in line]
    assert len(notes) == 1 and "constant_sigma=" in notes[0] and "sigma_topic=" in notes[0], err
    assert "sigma column" not in notes[0]  # the CSV wording does not fit a bag
    m = json.loads((tmp_path / "o" / "manifest.json").read_text())
    assert m["stiffness"]["source"] == "none" and m["tolerance"]["rho_used_max"] == m["tolerance"]["rho_min_m"]
    rc, out, err = cli_run(
        capsys, ["run", str(bag), "--out", str(tmp_path / "o"), "--reader-option", "constant_sigma=0.5"]
    )
    assert rc == 0 and "(verified)" in out and "no stiffness signal" not in err, err
    rc, out, err = cli_run(capsys, ["run", str(bag), "--out", str(tmp_path / "q"), "-q"])
    assert rc == 0 and err == "", err  # -q silences the note; the manifest still has it


@pytest.mark.parametrize("fmt,name", [("ros1", "d.bag"), ("ros2-mcap", "d2")])
def test_stiffness_source_names_the_bag_topic(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], fmt: str, name: str
) -> None:
    bag = write_demo(experiment1_demo(duration=3.0, rate=50.0, seed=4), tmp_path / name, fmt)
    rc, out, err = cli_run(capsys, ["run", str(bag), "--out", str(tmp_path / "o")])
    assert rc == 0, err
    source = json.loads((tmp_path / "o" / "manifest.json").read_text())["stiffness"]["source"]
    assert source == "sigma topic /emg/sigma" and "column" not in source


def _runs_one_by_one(t: np.ndarray, reason: np.ndarray) -> list[tuple[str, int, int, float, float]]:
    """The intervals sample by sample: each run of one non-empty reason, as the manifest lists them."""
    out, i, n = [], 0, len(reason)
    while i < n:
        if not reason[i]:
            i += 1
            continue
        j = i
        while j + 1 < n and reason[j + 1] == reason[i]:
            j += 1
        out.append((str(reason[i]), i, j, float(t[i]), float(t[j])))
        i = j + 1
    return out


@pytest.mark.parametrize("seed", range(6))
def test_unknown_intervals_are_the_runs_of_each_reason(seed: int) -> None:
    from emgpost.sigma import unknown_intervals

    rng = np.random.default_rng(seed)
    n = int(rng.integers(0, 400))
    # long and one-sample runs, reasons next to each other, known samples between
    reason = np.repeat(rng.choice(["", "", "emg-missing", "outside-emg", "gap"], size=n), rng.integers(1, 9, n))
    reason = reason.astype(object)
    t = np.cumsum(rng.uniform(0.001, 0.01, reason.size))
    got = [
        (iv["reason"], iv["start_sample"], iv["end_sample"], iv["start_s"], iv["end_s"])
        for iv in unknown_intervals(t, reason)
    ]
    assert got == _runs_one_by_one(t, reason)
    assert all(iv["samples"] == iv["end_sample"] - iv["start_sample"] + 1 for iv in unknown_intervals(t, reason))
