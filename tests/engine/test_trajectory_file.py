"""trajectory.json tells the truth under every time law.

Each case runs the CLI at 1 kHz, then reads the outputs as a user would, with numpy and scipy only
(:mod:`tests.trajfile`): trajectory.json is validated against the shipped schema, its one
``time_mapping`` is evaluated exactly as the file prints it, and

- that evaluation reproduces samples.csv at its rows' times to 1e-9 m (samples.csv prints 12
  significant digits: 5e-12 m at 5 m);
- finite differences of that evaluation at 1 kHz stay within the law's limits with no allowance
  (a difference quotient is a mean of the derivative over its step, so it can never pass the peak).

On a hidden-style demonstration (generated at 1 kHz) and on the real turtlesim bag
(``../shared/fixtures/third_party``, skipped cleanly when absent), then per kind: joint, with orientation.
"""

from __future__ import annotations

import json
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from emgpost.app import cli
from emgpost.testing.synth import experiment1_demo, write_csv

from .. import trajfile
from ..conftest import ROOT, SHARED

LIMITS = {
    "demo": [],
    "constant-speed": ["--speed", "0.1", "--accel", "0.5"],
    "time-optimal": ["--vmax", "0.25", "--amax", "1"],
}
RATE = 1000.0
TURTLE = SHARED / "fixtures" / "third_party" / "ros-bags" / "rosbag.js" / "fixtures" / "example.bag"
TURTLE_ARGS = ["--reader-option", "pose_topic=/turtle1/pose", "--reader-option", "constant_sigma=0.5", "-c", "box"]
MANIFEST_SCHEMA = json.loads((ROOT / "schemas" / "manifest.schema.json").read_text())
needs_turtle = pytest.mark.skipif(not TURTLE.is_file(), reason="../shared/fixtures/third_party is absent")


@pytest.fixture(scope="module")
def hidden_demo(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("hidden") / "hidden_1khz.csv"
    write_csv(experiment1_demo(duration=20, rate=1000), path)
    return path


def run(src: Path, out: Path, law: str, *args: str) -> Path:
    assert cli.main(["run", str(src), "--out", str(out), "-q", "--rate", f"{RATE:g}", "--time-law", law, *args]) == 0
    return out


def printed(x: np.ndarray) -> np.ndarray:
    """Half a unit in the 12th significant digit: the most samples.csv's %.12g moves a value."""
    return 0.5 * 10.0 ** (np.floor(np.log10(np.maximum(np.abs(x), 1e-300))) - 11)


def sample_times(meta: dict) -> np.ndarray:
    """The rows' times exactly as samples.meta.json's ``sample_times`` says."""
    t0, t1, rate = meta["t0_s"], meta["t1_s"], meta["rate_hz"]
    t = t0 + np.arange(max(1, int(np.floor((t1 - t0) * rate + 1e-9))) + 1) / rate
    return np.append(t, t1) if t[-1] < t1 - 1e-12 else t


def assert_reproduces_samples(out: Path) -> tuple[dict, dict[str, np.ndarray]]:
    """trajectory.json, evaluated as it says at the samples' times, is samples.csv."""
    doc = trajfile.load(out / "trajectory.json")
    trajfile.check_continuity(doc)
    jsonschema.validate(json.loads((out / "manifest.json").read_text()), MANIFEST_SCHEMA)
    meta = json.loads((out / "samples.meta.json").read_text())
    lines = (out / "samples.csv").read_text().splitlines()
    table = np.loadtxt(lines[1:], delimiter=",", ndmin=2)
    cols = {c: table[:, k] for k, c in enumerate(lines[0].split(","))}
    tm = doc["time_mapping"]
    assert (meta["t0_s"], meta["t1_s"], meta["time_law"]) == (tm["t0"], tm["t1"], tm["law"])
    t = sample_times(meta)
    assert len(t) == len(table) == meta["rows"] and np.all(np.abs(cols["t"] - t) <= printed(t))
    pos, vel, acc = trajfile.evaluate(doc, t)
    at_column = trajfile.evaluate(doc, cols["t"])[0]  # what a user does: the times as printed
    for i, a in enumerate(doc["axes"]):
        assert np.abs(cols[a] - pos[:, i]).max() <= 1e-9, a  # m (rad for joints)
        assert np.abs(cols[a] - at_column[:, i]).max() <= 1e-9, a
        for name, want in ((f"v{a}", vel[:, i]), (f"a{a}", acc[:, i])):
            assert np.all(np.abs(cols[name] - want) <= printed(want) + 1e-12 * np.abs(want).max()), name
    return doc, cols


def assert_within_limits(doc: dict) -> dict[str, float]:
    """Finite differences of the file's evaluation at 1 kHz against the law's limits, no allowance."""
    tm, law = doc["time_mapping"], doc["time_law"]
    h = 1.0 / RATE
    t = tm["t0"] + np.arange(int(np.floor((tm["t1"] - tm["t0"]) * RATE + 1e-9)) + 1) * h
    p = trajfile.evaluate(doc, t)[0]
    v, a = np.diff(p, axis=0) / h, (p[2:] - 2 * p[1:-1] + p[:-2]) / h**2
    info = law["info"]
    if law["name"] == "constant-speed":  # the whole vector: speed, and tangential with centripetal
        ratios = {"speed": np.linalg.norm(v, axis=1).max() / info["speed"]}
        ratios["accel"] = np.linalg.norm(a, axis=1).max() / info["accel"]
    else:  # every axis
        ratios = {"velocity": (np.abs(v) / info["vmax"]).max(), "acceleration": (np.abs(a) / info["amax"]).max()}
    assert max(ratios.values()) <= 1.0, ratios
    assert max(ratios.values()) > 0.9, ratios  # a limit is reached: the test could fail
    return ratios


@pytest.mark.parametrize("law", list(LIMITS))
def test_the_file_is_the_motion_on_a_hidden_style_demo(hidden_demo: Path, tmp_path: Path, law: str) -> None:
    out = run(hidden_demo, tmp_path / "o", law, *LIMITS[law])
    doc, _ = assert_reproduces_samples(out)
    assert doc["format"] == "emgpost-spline/2" and doc["time_law"]["name"] == law
    assert doc["time_mapping"]["kind"] == ("linear" if law == "demo" else "piecewise-quadratic")
    if law != "demo":
        assert_within_limits(doc)
        assert doc["time_mapping"]["t1"] - doc["time_mapping"]["t0"] != pytest.approx(19.999, abs=0.5)


@needs_turtle
@pytest.mark.parametrize("law", list(LIMITS))
def test_the_file_is_the_motion_on_the_real_turtlesim_bag(tmp_path: Path, law: str) -> None:
    out = run(TURTLE, tmp_path / "o", law, *LIMITS[law], *TURTLE_ARGS)
    doc, _ = assert_reproduces_samples(out)
    if law != "demo":
        assert_within_limits(doc)


def test_the_old_linear_mapping_would_be_far_off(hidden_demo: Path, tmp_path: Path) -> None:
    """What format 1 told a reader to do under constant-speed, u = (t - t0)/(t1 - t0), is not the motion."""
    doc, cols = assert_reproduces_samples(run(hidden_demo, tmp_path / "o", "constant-speed", *LIMITS["constant-speed"]))
    linear = dict(doc, time_mapping={**doc["time_mapping"], "kind": "linear"})
    t = sample_times(json.loads((tmp_path / "o" / "samples.meta.json").read_text()))
    off = np.linalg.norm(trajfile.evaluate(linear, t)[0] - np.column_stack([cols[a] for a in "xyz"]), axis=1)
    assert off.max() > 0.01  # tens of mm: the reason format 2 has one mapping per law


@pytest.mark.parametrize("law", list(LIMITS))
def test_joint_demo_file_per_law(tmp_path: Path, law: str) -> None:
    from ..plugins.exporters.test_program_paths import joint_bag

    limits = {
        "constant-speed": ["--speed", "0.1", "--accel", "0.5"],
        "time-optimal": ["--vmax", "0.2", "--amax", "0.5"],
    }
    out = run(joint_bag(tmp_path), tmp_path / "o", law, *limits.get(law, []), "--reader-option", "constant_sigma=0.5")
    doc, _ = assert_reproduces_samples(out)
    assert doc["kind"] == "joint" and doc["units"] == "rad" and len(doc["axes"]) == 6
    if law != "demo":
        assert_within_limits(doc)


@pytest.mark.parametrize("law", list(LIMITS))
def test_orientation_follows_the_same_mapping(tmp_path: Path, law: str) -> None:
    """A pose bag with quaternions: the orientation spline, at the file's u(t), is samples.csv's quaternion."""
    from emgpost.testing.bagfixtures import write_demo

    bag = write_demo(experiment1_demo(duration=8.0, rate=100.0, seed=5), tmp_path / "pose.bag", "ros1")
    doc, cols = assert_reproduces_samples(run(bag, tmp_path / "o", law, *LIMITS[law]))
    o = doc["orientation"]
    assert o is not None and o["units"] == "rad"
    t = sample_times(json.loads((tmp_path / "o" / "samples.meta.json").read_text()))
    roll, pitch, yaw = trajfile.rpy(doc, t).T
    want = Rotation.from_quat(o["reference_quaternion_xyzw"]) * Rotation.from_euler("ZYX", np.c_[yaw, pitch, roll])
    got = Rotation.from_quat(np.column_stack([cols[c] for c in ("qx", "qy", "qz", "qw")]))
    assert (got.inv() * want).magnitude().max() < 1e-8  # rad: the CSV's 9 digits of a unit quaternion
    if law != "demo":
        assert_within_limits(doc)


def test_the_reader_in_docs_outputs_md_is_this_one(hidden_demo: Path, tmp_path: Path) -> None:
    """docs/outputs.md's Python, run as printed on a constant-speed output, gives samples.csv's motion."""
    import re

    out = run(hidden_demo, tmp_path / "o", "constant-speed", *LIMITS["constant-speed"])
    (code,) = re.findall(r"```python\n(.*?)```", (ROOT / "docs" / "outputs.md").read_text(), re.S)
    scope: dict = {}
    exec(code.replace('"out/demo/trajectory.json"', repr(str(out / "trajectory.json"))), scope)
    doc = trajfile.load(out / "trajectory.json")
    pos, vel, acc = trajfile.evaluate(doc, scope["t"])
    assert len(scope["t"]) > 10_000
    np.testing.assert_allclose(scope["position"], pos, rtol=0, atol=1e-12)
    np.testing.assert_allclose(scope["velocity"], vel, rtol=0, atol=1e-12)
    np.testing.assert_allclose(scope["acceleration"], acc, rtol=0, atol=1e-9)
