"""Infeasible fits say what failed, and the default orientation tolerance fits real pose noise.

An infeasible fit is a property of the input and its options: the CLI exits 2 with one line naming the
problem (position, orientation, joints), the file, the worst margin in the problem's unit, the option that
loosens it and the smallest value of that option that makes the least-squares fit at one of the N the
search tried feasible; running again with that value succeeds. The recordings are generated
(tests/noisy_pose.py): CSV and ROS 1 bags shaped like a hand-guided arm, with white orientation noise of
a real sensor.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import pytest

from emgpost.app import cli
from emgpost.job import JobOptions

from .. import noisy_pose

pytest.importorskip("rosbags")

ONE = ["-q", "--force"]
BAG = ["--reader-option", "constant_sigma=1"]


def run(capsys: pytest.CaptureFixture[str], path: Path, out: Path, *args: str) -> tuple[int, str]:
    capsys.readouterr()
    rc = cli.main(["run", str(path), "--out", str(out), *ONE, *args])
    return rc, capsys.readouterr().err


def one_error_line(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("Error: "), err
    assert "Traceback" not in err
    return lines[0]


CASES = [
    # problem, file maker, options that make it infeasible, the tolerance they give (option's unit), option
    # flag(s), margin unit, pattern of the suggestion
    pytest.param(
        "orientation",
        lambda d: noisy_pose.write_csv(d / "noisy.csv", 25.0, 0.05, duration=20.0),
        ["--orientation-tol-deg", "0.01,0.02"],
        (0.01, 0.02),
        "--orientation-tol-deg",
        "°",
        r"--orientation-tol-deg (?P<lo>[0-9.e-]+),(?P<hi>[0-9.e-]+) is the smallest value",
        id="orientation",
    ),
    pytest.param(
        "position",
        lambda d: noisy_pose.write_csv(d / "noisy.csv", 25.0, 0.05, duration=20.0),
        ["--rho-min", "1e-5", "--rho-max", "2e-5", "--no-orientation"],
        (1e-5, 2e-5),
        "--rho-min/--rho-max",
        " mm",
        r"--rho-min (?P<lo>[0-9.e-]+) --rho-max (?P<hi>[0-9.e-]+) is the smallest value",
        id="position",
    ),
    pytest.param(
        "joint",
        lambda d: noisy_pose.write_joint_bag(d / "joints.bag", 25.0, 1e-4),
        ["--joint-tol", "1e-5,1e-5", *BAG],
        (1e-5, 1e-5),
        "--joint-tol",
        " rad",
        r"--joint-tol (?P<lo>[0-9.e-]+),(?P<hi>[0-9.e-]+) is the smallest value",
        id="joints",
    ),
]


@pytest.mark.parametrize(("problem", "make", "tight", "given", "flag", "unit", "suggestion"), CASES)
def test_an_infeasible_problem_names_itself_and_the_value_that_fits(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    problem: str,
    make: object,
    tight: list[str],
    given: tuple[float, float],
    flag: str,
    unit: str,
    suggestion: str,
) -> None:
    path = make(tmp_path)  # type: ignore[operator]
    out = tmp_path / "out"
    rc, err = run(capsys, path, out, *tight)
    line = one_error_line(err)
    assert rc == 2, err
    assert not out.exists()
    assert line.startswith(f"Error: {path.name}: the {problem} fit is infeasible"), line
    margin = re.search(rf"worst margin (-[0-9.e-]+){re.escape(unit)}\)", line)
    assert margin, line
    assert f"loosen {flag} (job file: " in line, line
    found = re.search(suggestion, line)
    assert found, line
    # The value is in the option's own unit and above what was given (the fit was infeasible there).
    lo, hi = float(found["lo"]), float(found["hi"])
    assert lo > given[0] and hi > given[1] and hi / lo == pytest.approx(given[1] / given[0], rel=0.01)
    if problem == "position":
        # the margin is in mm, the option in m: the residual beyond the tolerance is of the order of the noise (0.1 mm)
        assert -1.0 < float(margin.group(1)) < -0.001, line
        again = ["--rho-min", found["lo"], "--rho-max", found["hi"], "--no-orientation"]
    else:
        again = [flag, f"{found['lo']},{found['hi']}", *tight[2:]]
    rc, err = run(capsys, path, out, *again)
    assert rc == 0, err
    assert json.loads((out / "manifest.json").read_text())["verification"]["passed"]


def test_the_margin_is_said_in_the_options_unit(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The orientation's margin is in degrees, as --orientation-tol-deg is, never a bare number in rad."""
    path = noisy_pose.write_csv(tmp_path / "noisy.csv", 25.0, 0.1, duration=20.0)
    rc, err = run(capsys, path, tmp_path / "out", "--orientation-tol-deg", "0.02,0.02")
    line = one_error_line(err)
    assert rc == 2
    worst = float(re.search(r"worst margin (-[0-9.e-]+)°", line).group(1))  # type: ignore[union-attr]
    # white noise of 0.1° rms: the least-squares residual at the N tried is some hundredths of a degree
    assert -0.5 < worst < -0.005, line
    assert "ρ_min" not in line and "raise" not in line  # the position's knob is not the orientation's


def _orientation(out: Path) -> dict[str, object]:
    ori: dict[str, object] = json.loads((out / "manifest.json").read_text())["orientation"]
    return ori


@pytest.mark.parametrize("rate", [25.0, 50.0, 100.0])
@pytest.mark.parametrize("noise", [0.05, 0.1])
def test_the_default_orientation_tolerance_fits_real_noise(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], rate: float, noise: float
) -> None:
    """25-100 Hz, white noise up to 0.1° rms per axis, every sample at ρ_min: a smoothing fit, not an interpolation."""
    path = noisy_pose.write_csv(tmp_path / "rec.csv", rate, noise)
    rc, err = run(capsys, tmp_path / "rec.csv", tmp_path / "out", "-c", "box")
    assert rc == 0, err
    ori = _orientation(tmp_path / "out")
    samples = len(path.read_text().splitlines()) - 1
    assert ori["fitted"] and int(ori["N"]) <= samples // 20, ori  # type: ignore[call-overload]
    assert ori["rho_min_rad"] == pytest.approx(JobOptions().orientation_rho_min)
    assert ori["verification"]["worst_margin"] > 0  # type: ignore[index]


def test_the_default_fits_a_pose_bag_without_header(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The issue's recording in shape: a 25 Hz geometry_msgs/Pose topic (log time), no EMG, arm-like noise."""
    path = noisy_pose.write_bag(tmp_path / "panda.bag", 25.0, 0.06)
    rc, err = run(capsys, path, tmp_path / "out", *BAG)
    assert rc == 0, err
    ori = _orientation(tmp_path / "out")
    assert ori["fitted"] and int(ori["N"]) < 100, ori  # type: ignore[call-overload]
    # The paper's 0.1° is below this noise's peak: no smoothing fit holds it.
    rc, err = run(capsys, path, tmp_path / "old", *BAG, "--orientation-tol-deg", "0.1,1")
    if rc == 0:
        assert int(_orientation(tmp_path / "old")["N"]) > 1000  # type: ignore[call-overload]
    else:
        assert rc == 2 and "the orientation fit is infeasible" in err and "--orientation-tol-deg" in err, err
    assert math.degrees(JobOptions().orientation_rho_min) == pytest.approx(0.5)


def test_the_linear_search_says_the_same(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The paper's search tries every N; the message and its value come from the best and the densest of them."""
    path = noisy_pose.write_csv(tmp_path / "short.csv", 25.0, 0.05, duration=6.0)
    rc, err = run(capsys, path, tmp_path / "out", "--search", "linear", "--orientation-tol-deg", "0.005,0.01")
    line = one_error_line(err)
    assert rc == 2 and "the orientation fit is infeasible" in line, line
    found = re.search(r"--orientation-tol-deg ([0-9.e-]+,[0-9.e-]+) is the smallest value", line)
    assert found, line
    rc, err = run(capsys, path, tmp_path / "out", "--search", "linear", "--orientation-tol-deg", found.group(1))
    assert rc == 0, err


def test_the_fast_search_looks_below_a_singular_largest_n() -> None:
    """Doubling overshoots to the largest N, which is singular here; a slightly smaller N fits, and it is found."""
    import numpy as np

    from emgpost import orientation
    from emgpost.engine import search
    from emgpost.types import ConeBlock

    t, _, quat = noisy_pose.recording(25.0, 0.05)
    rpy, _, _ = orientation.local_rpy(quat, t, "rec")
    n = len(t)
    u = search.sample_parameters(t)
    w = np.ones(n)
    box = ConeBlock(
        kind="nonneg",
        label="box",
        samples=np.arange(1, n - 1),
        G=np.broadcast_to(np.vstack([np.eye(3), -np.eye(3)]), (n - 2, 6, 3)),
        h=np.full((n - 2, 6), math.radians(0.1)),
    )
    assert search.least_squares_margin(u, rpy, w, (box,), n - 1) == -math.inf  # the largest N is singular
    got = search.search_n(u, rpy, w, (box,)).N
    assert got < n - 1 and search.least_squares_margin(u, rpy, w, (box,), got) >= 0
    assert got > n // 2  # 0.1° is below this noise's peak: only a near-interpolation holds it


@pytest.mark.parametrize("rate", [25.0, 50.0, 100.0])
@pytest.mark.parametrize("noise", [0.03, 0.17])  # rms rotation angle: the arm generator's, and 0.1° per axis
def test_the_default_fits_the_arm_recording(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], rate: float, noise: float
) -> None:
    """The generated Panda recording (emgpost.testing.armbag): header-less Pose, no EMG, so ρ_min everywhere."""
    from emgpost.testing import armbag

    path = armbag.write_arm(armbag.arm_recording(rate=rate, orientation_noise_deg=noise), tmp_path / "arm.bag", "ros1")
    rc, err = run(capsys, path, tmp_path / "out")
    assert rc == 0, err
    ori = _orientation(tmp_path / "out")
    assert ori["fitted"] and int(ori["N"]) < 60, ori  # type: ignore[call-overload]


def test_joints_in_two_units_name_both_options(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Arm joints [rad] and gripper fingers [m]: both options loosen the fit, each value in its own unit."""
    from emgpost.testing import armbag

    path = armbag.write_arm(armbag.arm_recording(), tmp_path / "arm.bag", "ros1")
    joints = ["--reader-option", "pose_topic=/joint_states", "--reader-option", "fingers=include", "-c", "box"]
    rc, err = run(
        capsys, path, tmp_path / "out", *joints, "--joint-tol", "2e-6,2e-6", "--rho-min", "2e-6", "--rho-max", "2e-6"
    )
    line = one_error_line(err)
    assert rc == 2 and line.startswith("Error: arm.bag: the joint fit is infeasible"), line
    assert "within --joint-tol 2e-06,2e-06 and --rho-min 2e-06 --rho-max 2e-06" in line, line
    assert re.search(r"worst margin -[0-9.e-]+ rad \(prismatic joints: m\)", line), line
    assert "loosen --joint-tol (job file: joint_tol) and --rho-min/--rho-max (job file: rho_min, rho_max)" in line
    found = re.search(
        r"--joint-tol ([0-9.e-]+,[0-9.e-]+) and --rho-min ([0-9.e-]+) --rho-max ([0-9.e-]+) are the smallest values",
        line,
    )
    assert found, line
    rc, err = run(
        capsys, path, tmp_path / "out", *joints, "--joint-tol", found[1], "--rho-min", found[2], "--rho-max", found[3]
    )
    assert rc == 0, err
