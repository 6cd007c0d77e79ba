"""A user's own arm recording, as it comes.

The recordings are written by ``emgpost.testing.armbag`` (rosbags for ROS 1 / ROS 2, mcap for plain MCAP): a
``geometry_msgs/Pose`` without header at 25 Hz, a ``JointState`` with 7 arm joints and 2 fingers on a header
clock 203.6 s behind the log time, no σ and no EMG, with the position and orientation jitter of a real arm.
The real turtlesim bags of ``../shared`` (poses, no EMG) are run the same way; skipped when absent.

- Item 1: no stiffness source is not an error: σ is unknown at every sample, ρ = ρ_min everywhere, one note
  names how to give σ, and the manifest says ``stiffness.source: none`` with one ``no-source`` interval over
  the whole demonstration. The same for a CSV without a ``sigma`` column.
- Item 5: a JointState run states the tolerance it used in rad (``--joint-tol``), not the Cartesian metres;
  gripper joints are fitted only when asked for (``fingers=include``), after the arm joints, held to a
  tolerance in metres (``--rho-min/--rho-max``); the manifest records the clock used (``input.clock``) and one
  note names the 203.6 s between the pose's log time and the JointState's header clock.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import jsonschema
import numpy as np
import pytest

from emgpost.app import cli
from emgpost.jobs import pipeline
from emgpost.jobs.plugins import Host
from emgpost.testing import armbag
from emgpost.testing.synth import experiment1_demo, write_csv

from ...conftest import ROOT, SHARED

SCHEMA = json.loads((ROOT / "schemas" / "manifest.schema.json").read_text())
TURTLES = SHARED / "fixtures" / "third_party" / "ros-bags" / "rosbag.js" / "fixtures"
needs_turtles = pytest.mark.skipif(not TURTLES.is_dir(), reason="../shared/fixtures/third_party is absent")
NOTE = "no stiffness signal"


@pytest.fixture(scope="module")
def recording() -> armbag.ArmRecording:
    return armbag.arm_recording(seed=3)


@pytest.fixture(scope="module")
def arm_files(recording: armbag.ArmRecording, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("arm")
    return {f: armbag.write_arm(recording, root / f"panda-{f}{armbag.SUFFIX[f]}", f) for f in armbag.ARM_FORMATS}


def run(capsys: pytest.CaptureFixture[str], argv: list[str]) -> tuple[int, str, dict[str, Any] | None]:
    """exit code, stderr, and the manifest (validated against its schema) when one was written."""
    rc = cli.main(argv)
    err = capsys.readouterr().err
    out = Path(argv[argv.index("--out") + 1])
    doc = None
    if (out / "manifest.json").is_file():
        doc = json.loads((out / "manifest.json").read_text())
        jsonschema.validate(doc, SCHEMA)
    return rc, err, doc


def assert_tight_everywhere(doc: dict[str, Any], out: Path) -> None:
    """stiffness.source none, one no-source interval over every sample, ρ_min at every sample (samples.csv too)."""
    st, n = doc["stiffness"], doc["input"]["samples"]
    assert st["source"] == "none" and st["unknown_samples"] == n and st["sigma_median"] is None
    assert st["unknown_intervals"] == [
        {
            "start_s": 0.0,
            "end_s": pytest.approx(doc["input"]["duration_s"], abs=1e-9),
            "start_sample": 0,
            "end_sample": n - 1,
            "samples": n,
            "reason": "no-source",
        }
    ]
    assert sum(NOTE in s for s in st["notes"]) == 1
    tol = doc["tolerance"]
    assert tol["rho_used_min"] == tol["rho_used_max"] == tol["rho_min"]
    header = (out / "samples.csv").read_text().splitlines()[0].split(",")
    rho = np.loadtxt(out / "samples.csv", delimiter=",", skiprows=1, usecols=header.index("rho"))
    np.testing.assert_allclose(rho, tol["rho_min"], rtol=1e-12)


# --------------------------------------------------------------------------- the generated arm recording


def test_the_arm_recording_has_the_shape_of_a_real_one(recording: armbag.ArmRecording) -> None:
    rec = recording
    assert np.allclose(np.diff(rec.t), 1 / 25.0) and 20.0 < rec.t[-1] < 60.0
    assert 0.3 <= np.ptp(rec.position, axis=0).max() <= 0.6
    angle = 2 * np.degrees(np.arccos(np.abs(np.sum(rec.quat * rec.clean_quat, axis=1)).clip(0, 1)))
    assert 0.02 <= np.sqrt(np.mean(angle**2)) <= 0.05  # rms orientation jitter [deg]
    assert 4e-5 <= np.sqrt(np.mean((rec.position - rec.clean_position) ** 2)) <= 6e-5  # per axis [m]
    assert np.allclose(np.linalg.norm(rec.quat, axis=1), 1.0)
    assert rec.names == armbag.ARM_JOINTS + armbag.FINGER_JOINTS and rec.joints.shape[1] == 9
    fingers = rec.joints[:, 7:]
    assert fingers.min() >= 0.0 and fingers.max() <= 0.04 and np.ptp(fingers) > 0.02  # m, the gripper closes
    offset = (rec.joint_header_ns - rec.joint_log_ns) / 1e9
    assert np.allclose(offset, -armbag.HEADER_OFFSET_S, atol=2e-3)
    assert np.all(np.diff(rec.log_ns) > 0) and np.all(np.diff(rec.joint_log_ns) > 0)


def test_every_arm_format_holds_the_topics_as_recorded(arm_files: dict[str, Path]) -> None:
    import emgpost_ros.rosbag

    reader = emgpost_ros.rosbag.RosbagReader()
    for fmt, path in arm_files.items():
        assert reader.can_read(path), fmt  # a ROS 2 profile MCAP goes to the rosbag reader too
        demo = reader.read(path, {})
        assert demo.axes == ("x", "y", "z") and demo.quat is not None and demo.sigma is None and demo.emg is None
        pose = demo.meta["topics"]["pose"]
        assert (pose["topic"], pose["type"], pose["time_source"]) == (
            armbag.POSE_TOPIC,
            "geometry_msgs/msg/Pose",
            "log",
        ), fmt
        assert demo.n == 675 and np.allclose(demo.q[:, 0], armbag.arm_recording(seed=3).position[:, 0]), fmt


# --------------------------------------------------------------------------- item 1: no stiffness source


@pytest.mark.parametrize("fmt", armbag.ARM_FORMATS)
def test_arm_recording_without_stiffness_runs_at_rho_min(
    fmt: str, arm_files: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "o"
    rc, err, doc = run(capsys, ["run", str(arm_files[fmt]), "--out", str(out)])
    assert rc == 0, err
    assert doc is not None and doc["orientation"]["fitted"] is True
    assert_tight_everywhere(doc, out)
    notes = [line for line in err.splitlines() if NOTE in line]
    assert len(notes) == 1 and "sigma_topic=" in notes[0] and "emg_topic=" in notes[0] and "constant_sigma=" in notes[0]


def test_csv_without_sigma_column_runs_at_rho_min(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "nosig.csv"
    write_csv(experiment1_demo(duration=4.0, rate=50.0, seed=4), path)
    lines = path.read_text().splitlines()
    path.write_text("\n".join(",".join(line.split(",")[:4]) if not line.startswith("#") else line for line in lines))
    out = tmp_path / "o"
    rc, err, doc = run(capsys, ["run", str(path), "--out", str(out)])
    assert rc == 0, err
    assert doc is not None
    assert_tight_everywhere(doc, out)
    (note,) = [line for line in err.splitlines() if NOTE in line]
    assert "sigma column" in note and "nosig.emg.csv" in note and "sigma_topic" not in note
    rc, err, _ = run(capsys, ["run", str(path), "--out", str(tmp_path / "q"), "-q"])
    assert rc == 0 and err == ""


@needs_turtles
@pytest.mark.parametrize("name", ["example.bag", "example-lz4.bag", "example-bz2.bag"])
def test_turtlesim_bags_run_without_constant_sigma(
    name: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "o"
    # the turtle turns on the spot: its path needs ρ_min >= 11 mm (turtle units) and no fit of its heading
    args = ["run", str(TURTLES / name), "--out", str(out), "--reader-option", "pose_topic=/turtle1/pose", "-c", "box"]
    args += ["--rho-min", "0.015", "--rho-max", "0.05", "--no-orientation"]
    rc, err, doc = run(capsys, args)
    assert rc == 0, err
    assert doc is not None and doc["input"]["axes"] == ["x", "y"]
    assert_tight_everywhere(doc, out)


# --------------------------------------------------------------------------- item 5: joints and clocks

JOINTS = ["--reader-option", f"pose_topic={armbag.JOINT_TOPIC}"]


@pytest.mark.parametrize("fmt", ["ros1", "mcap-ros2"])
def test_joint_run_states_its_tolerance_in_rad_and_leaves_the_gripper_out(
    fmt: str, arm_files: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "o"
    rc, err, doc = run(capsys, ["run", str(arm_files[fmt]), "--out", str(out), *JOINTS])
    assert rc == 0, err
    assert doc is not None and doc["input"]["kind"] == "joint" and doc["input"]["axes"] == list(armbag.ARM_JOINTS)
    tol = doc["tolerance"]
    assert (tol["units"], tol["rho_min"], tol["rho_max"]) == ("rad", 0.005, 0.02)
    assert (tol["rho_min_rad"], tol["rho_max_rad"]) == (0.005, 0.02) and "rho_min_m" not in tol
    assert [a["unit"] for a in tol["axes"]] == ["rad"] * 7 and {a["kind"] for a in tol["axes"]} == {"revolute"}
    assert any(
        "panda_finger_joint1, panda_finger_joint2 left out (fingers=include" in n
        for n in doc["input"]["reader_notes"]["notes"]
    )
    assert_tight_everywhere(doc, out)


def test_prismatic_fingers_get_a_tolerance_in_metres(
    host: Host, recording: armbag.ArmRecording, arm_files: dict[str, Path], tmp_path: Path
) -> None:
    """σ = 0 everywhere: the arm joints may move ρ_max = 0.02 rad, the fingers ρ_max = 0.025 m, each in its unit."""
    ro = {"pose_topic": armbag.JOINT_TOPIC, "fingers": "include", "constant_sigma": 0.0}
    opts = pipeline.JobOptions(reader_options=ro)
    res = pipeline.run(pipeline.Job(input=arm_files["ros1"], out=tmp_path / "o", options=opts), host)
    traj = res.trajectory
    assert traj.axes == armbag.ARM_JOINTS + armbag.FINGER_JOINTS
    assert traj.demo is not None and traj.demo.meta["axis_units"] == ["rad"] * 7 + ["m"] * 2
    per = np.asarray(traj.tolerance.rho_axis)
    np.testing.assert_allclose(per[:, :7], 0.02)
    np.testing.assert_allclose(per[:, 7:], 0.025)
    err = np.abs(traj.position(traj.demo.t) - traj.demo.q)
    assert err[:, :7].max() <= 0.02 and err[:, 7:].max() <= 0.025
    doc = json.loads((tmp_path / "o" / "manifest.json").read_text())
    jsonschema.validate(doc, SCHEMA)
    tol = doc["tolerance"]
    assert (tol["rho_min_rad"], tol["rho_max_rad"], tol["rho_min_m"], tol["rho_max_m"]) == (0.005, 0.02, 0.005, 0.025)
    fingers = [a for a in tol["axes"] if a["kind"] == "prismatic"]
    assert [a["axis"] for a in fingers] == list(armbag.FINGER_JOINTS)
    assert all(a["unit"] == "m" and a["rho_used_max"] == pytest.approx(0.025) for a in fingers)
    assert "revolute joints" in tol["meaning"] and tol["loosened"] == []


def test_mixed_joint_units_need_per_axis_constraints(
    arm_files: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["run", str(arm_files["ros1"]), "--out", str(tmp_path / "o"), *JOINTS, "--reader-option", "fingers=include"]
    rc, err, doc = run(capsys, [*argv, "-c", "ball"])
    assert rc == 2 and doc is None and "Traceback" not in err
    (line,) = [ln for ln in err.splitlines() if ln.startswith("Error")]
    assert "radians and metres" in line and "panda_finger_joint1" in line and "-c box" in line
    # prismatic_joints=none: every joint in radians, so a ball is fine
    rc, err, doc = run(capsys, [*argv, "-c", "ball", "--reader-option", "prismatic_joints=none"])
    assert rc == 0, err
    assert doc is not None and doc["tolerance"]["units"] == "rad" and "rho_min_m" not in doc["tolerance"]


def test_the_clock_used_and_the_offset_of_the_other_are_told(
    arm_files: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    for args, used, other in (([], "log", armbag.JOINT_TOPIC), (JOINTS, "header", armbag.POSE_TOPIC)):
        out = tmp_path / used
        rc, err, doc = run(capsys, ["run", str(arm_files["ros2-sqlite3"]), "--out", str(out), *args])
        assert rc == 0, err
        assert doc is not None
        clock = doc["input"]["clock"]
        assert clock["used"] == used and clock["pose_topic"] != other
        offset = clock["offset_from_pose_clock_s"][other]
        assert offset == pytest.approx(armbag.HEADER_OFFSET_S * (-1 if used == "log" else 1), abs=2e-3)
        notes = [ln for ln in err.splitlines() if "clocks:" in ln]
        assert len(notes) == 1 and "203.6 s" in notes[0] and other in notes[0], err
        assert notes[0].removeprefix("emgpost: note: ") == clock["note"]


def test_no_clock_note_when_the_clocks_agree(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from emgpost.testing.bagfixtures import write_demo

    bag = write_demo(experiment1_demo(duration=3.0, rate=50.0, seed=2), tmp_path / "d.bag", "ros1")
    rc, err, doc = run(capsys, ["run", str(bag), "--out", str(tmp_path / "o")])
    assert rc == 0, err
    assert doc is not None and "clocks:" not in err
    clock = doc["input"]["clock"]
    assert clock["used"] == "header" and clock["note"] is None and clock["offset_from_pose_clock_s"] == {}
    assert abs(clock["header_minus_log_s"]["/robot/pose"]) < 1e-3  # the fixture's 0.2 ms recorder lag


def test_joint_choice_arm_first_fingers_when_asked_units_by_name_or_option(
    recording: armbag.ArmRecording, tmp_path: Path
) -> None:
    import dataclasses

    import emgpost_ros.rosbag
    from emgpost.errors import InputError

    # the file lists the fingers first: the arm joints still come first
    rec = dataclasses.replace(
        recording,
        names=armbag.FINGER_JOINTS + armbag.ARM_JOINTS,
        joints=np.column_stack([recording.joints[:, 7:], recording.joints[:, :7]]),
    )
    path = armbag.write_arm(rec, tmp_path / "fingers-first.bag", "ros1")
    reader = emgpost_ros.rosbag.RosbagReader()

    def read(**options: str) -> Any:
        return reader.read(path, {"pose_topic": armbag.JOINT_TOPIC, **options})

    d = read()
    assert d.axes == armbag.ARM_JOINTS and d.meta["axis_units"] == ["rad"] * 7
    np.testing.assert_array_equal(d.q, recording.joints[:, :7])
    d = read(fingers="include")
    assert d.axes == armbag.ARM_JOINTS + armbag.FINGER_JOINTS and d.meta["axis_units"] == ["rad"] * 7 + ["m"] * 2
    np.testing.assert_array_equal(d.q, recording.joints)
    d = read(joints="panda_finger_joint2,panda_joint1")  # named: in the order given, fingers and all
    assert d.axes == ("panda_finger_joint2", "panda_joint1") and d.meta["axis_units"] == ["m", "rad"]
    d = read(fingers="include", prismatic_joints="panda_joint7")
    assert d.meta["axis_units"] == ["rad"] * 6 + ["m"] + ["rad"] * 2
    with pytest.raises(InputError, match=r"fingers='some'; valid: include, exclude"):
        read(fingers="some")
    # a gripper's own topic: nothing else to fit, so its joints are fitted, in metres
    hand = dataclasses.replace(recording, names=armbag.FINGER_JOINTS, joints=recording.joints[:, 7:])
    d = reader.read(armbag.write_arm(hand, tmp_path / "hand.bag", "ros1"), {"pose_topic": armbag.JOINT_TOPIC})
    assert d.axes == armbag.FINGER_JOINTS and d.meta["axis_units"] == ["m", "m"]


def test_the_generator_imports_without_pytest_or_emgpost(tmp_path: Path) -> None:
    import subprocess
    import sys

    code = (
        "import importlib.util, sys\n"
        "sys.modules['pytest'] = None\n"
        f"spec = importlib.util.spec_from_file_location('armbag', {str(armbag.__file__)!r})\n"
        "m = importlib.util.module_from_spec(spec); sys.modules['armbag'] = m; spec.loader.exec_module(m)\n"
        f"assert m.main([{str(tmp_path)!r}]) == 0\n"
        "assert not [k for k in sys.modules if k == 'emgpost' or k.startswith('emgpost.')], 'imports emgpost'\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "panda.bag",
        "panda_mcap_ros2.mcap",
        "panda_ros2_mcap",
        "panda_ros2_sqlite3",
    ]
