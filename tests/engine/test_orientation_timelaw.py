"""Orientation (6-D demos), joint demos, time laws and metrics."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from emgpost import orientation
from emgpost.app import cli
from emgpost.engine import metrics
from emgpost.errors import InputError
from emgpost.jobs import pipeline
from emgpost.jobs.plugins import Host
from emgpost.testing.synth6d import experiment2_demo, write_csv
from emgpost.types import Demonstration, ReaderCapabilities

from ..conftest import EXAMPLE, host_with_plugin


def run(host: Host, path: Path, out: Path, **kw: object) -> pipeline.JobResult:
    return pipeline.run(
        pipeline.Job(input=path, out=out, options=pipeline.JobOptions(**kw)), host, progress=lambda _m: None
    )


@pytest.fixture(scope="module")
def six_dof(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("e2") / "tilted.csv"
    write_csv(experiment2_demo(duration=16.0, rate=100.0, seed=4), str(path))
    return path


def test_rpy_convention_matches_scipy() -> None:
    from scipy.spatial.transform import Rotation

    rpy = np.random.default_rng(1).uniform(-1.2, 1.2, (200, 3))
    q = orientation.rpy_to_quat(rpy)
    ref = Rotation.from_euler("ZYX", rpy[:, ::-1]).as_quat()
    assert np.allclose(np.abs(np.einsum("ij,ij->i", q, ref)), 1.0, atol=1e-12)
    np.testing.assert_allclose(orientation.quat_to_rpy(q), rpy, atol=1e-12)


@pytest.mark.parametrize("cset", ["cylinder", "box", "ball"])
def test_six_dof_demo_end_to_end(host: Host, six_dof: Path, tmp_path: Path, cset: str) -> None:
    res = run(host, six_dof, tmp_path / "o", constraints=cset, lam=1e-3)
    m = res.manifest
    assert m["verification"]["passed"] and m["verification"]["worst_margin"] >= 0
    o = m["orientation"]
    assert o["fitted"] and o["verification"]["passed"] and o["verification"]["worst_margin"] >= 0
    assert o["sign_flips_fixed"] > 0 and "ZYX" in o["convention"]
    ori = res.orientation  # the typed problem (a FitSpec of its own, not a disguised joint demo)
    assert ori is not None and ori.problem == "orientation" and res.position.problem == "position"
    assert (ori.search.N, ori.fit.J1, ori.verification.worst_margin, ori.constraints.name) == (
        o["N"],
        o["J1"],
        o["verification"]["worst_margin"],
        "box",
    )
    assert ori.constraints.safety == pytest.approx(
        1e-3 * res.constraints.safety
    )  # radians: a thousandth of the metres'
    assert {"orientation_constraints", "orientation_search", "orientation_solve", "orientation_verify"} <= set(
        res.timings.stages
    )
    assert {label for label, _, _ in ori.verification.margins} == set(ori.constraints.rows_per_block)
    traj, demo = res.trajectory, res.trajectory.demo
    # every sample within its RPY box: the rotation between fit and demo is at most √3 ρ
    fitted = traj.quaternion(demo.t)
    ang = orientation.angle_between(fitted, orientation.make_continuous(demo.quat)[0])
    assert np.all(ang <= math.sqrt(3) * traj.orientation_tolerance + 1e-9)
    # and the tilt the operator taught is there: ±30° at the two welding points
    roll = orientation.quat_to_rpy(orientation.quat_mul(np.array([[-1.0, 0, 0, 0]]), fitted))[:, 0]
    assert np.degrees(roll).max() == pytest.approx(30, abs=1.5) and np.degrees(roll).min() == pytest.approx(
        -30, abs=1.5
    )
    assert (tmp_path / "o" / "samples.csv").read_text().splitlines()[0].endswith("qx,qy,qz,qw")


def test_orientation_can_be_skipped(host: Host, six_dof: Path, tmp_path: Path) -> None:
    res = run(host, six_dof, tmp_path / "o", constraints="box", orientation=False)
    assert (
        res.manifest["orientation"] == {"fitted": False, "reason": "--no-orientation"}
        and res.trajectory.quaternion([0.0]) is None
    )


def test_bad_quaternions_are_named(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rows = [f"{i / 10},{i / 100},0,0,0,0,0,1,0.5" for i in range(10)]
    rows[6] = "0.6,0.06,0,0,0,0,0,0,0.5"
    path = tmp_path / "zero.csv"
    path.write_text("t,x,y,z,qx,qy,qz,qw,sigma\n" + "\n".join(rows) + "\n")
    assert cli.main(["run", str(path), "-o", str(tmp_path / "o"), "-c", "box"]) == 2
    err = capsys.readouterr().err
    assert "zero.csv, line 8: quaternion norm is 0, expected 1" in err and not (tmp_path / "o").exists()
    with pytest.raises(InputError, match=r"quaternion at sample 2 \(t = 0.2000 s\) is zero"):
        orientation.check_quaternions(
            np.array([[0, 0, 0, 1.0], [0, 0, 0, 1], [0, 0, 0, 0]]), np.array([0, 0.1, 0.2]), "x"
        )


def test_gimbal_lock_is_refused_with_the_time() -> None:
    t = np.linspace(0, 10, 500)
    pitch = np.radians(87.0) * np.sin(2 * np.pi * t / 10)  # swings ±87° about the mean
    q = orientation.rpy_to_quat(np.column_stack([np.zeros_like(t), pitch, np.zeros_like(t)]))
    with pytest.raises(
        InputError, match=r"within 10° of the roll-pitch-yaw singularity \(local pitch 8\d\.\d° at t = \d"
    ):
        orientation.local_rpy(q, t, "swing.csv")


def test_time_optimal_respects_limits_and_is_faster(host: Host, tmp_path: Path) -> None:
    vmax, amax = (0.2, 0.3, 0.25), (0.8, 1.0, 1.2)
    res = run(host, EXAMPLE, tmp_path / "o", constraints="box", time_law="time-optimal", vmax=vmax, amax=amax)
    traj = res.trajectory
    assert traj.duration < traj.demo.duration
    t = np.arange(traj.t0, traj.t1, 1e-3)
    assert np.all(np.abs(traj.velocity(t)) <= np.array(vmax))  # no allowance (emgpost.engine.timelaw)
    assert np.all(np.abs(traj.acceleration(t)) <= np.array(amax))
    # some limit is reached: it is time-optimal, not just slow
    assert max(np.max(np.abs(traj.velocity(t)) / vmax), np.max(np.abs(traj.acceleration(t)) / amax)) > 0.98
    # the geometry is the same spline whatever the timing
    np.testing.assert_allclose(traj.position(np.array([traj.t0, traj.t1])), traj.demo.q[[0, -1]], atol=1e-9)
    assert res.manifest["time_law"]["name"] == "time-optimal"


def test_constant_speed_is_constant(host: Host, tmp_path: Path) -> None:
    res = run(host, EXAMPLE, tmp_path / "o", constraints="box", time_law="constant-speed", speed=0.08, accel=0.4)
    traj, info = res.trajectory, res.manifest["time_law"]
    t = np.arange(traj.t0, traj.t1, 1e-3)
    v = np.linalg.norm(traj.velocity(t), axis=1)
    assert v.max() <= 0.08
    # cruising wherever the path allows it: the slowdowns are where it curves (timelaw: ‖a‖ <= accel)
    cruise = np.abs(v / 0.08 - 1) < 0.01
    assert np.sum(v[cruise]) * 1e-3 / info["length"] > 0.75 and 0 < info["speed_limited_fraction"] < 0.25
    # the metrics sum chords at 100 Hz, a little short of the arc length at the sharp stops
    assert info["length"] == pytest.approx(res.manifest["metrics"]["after"]["path_length"], rel=5e-3)


def test_bundled_example_metrics(host: Host, tmp_path: Path) -> None:
    m = run(host, EXAMPLE, tmp_path / "o").manifest["metrics"]
    assert m["change"]["peak_acceleration"] <= -0.80  # the paper reports -93 %
    assert m["after"]["jerk_MAV"] < 0.05 * m["before"]["jerk_MAV"]
    assert m["after"]["path_length"] < m["before"]["path_length"]  # smoothing shortens the path (paper sec. VI-B)
    assert set(m["before"]["peak_velocity_per_axis"]) == {"x", "y", "z"}


class _JointReader:
    name = "joints-test"
    capabilities = ReaderCapabilities(suffixes=(".joints",))

    def can_read(self, path: Path) -> bool:
        return path.suffix == ".joints"

    def read(self, path: Path, options: Any) -> Demonstration:
        t = np.arange(1500) / 100.0
        rng = np.random.default_rng(0)
        q = np.column_stack([0.3 * np.sin(2 * np.pi * t / 15 + k) for k in range(7)]) + rng.normal(
            scale=2e-4, size=(1500, 7)
        )
        return Demonstration(
            t=t,
            q=q,
            axes=tuple(f"joint{k + 1}" for k in range(7)),
            kind="joint",
            sigma=0.5 + 0.4 * np.sin(t),
            source=path,
        )


def test_joint_demo(tmp_path: Path) -> None:
    host = host_with_plugin("joints-plugin", "register_readers", _JointReader())
    path = tmp_path / "arm.joints"
    path.write_text("x")
    res = run(host, path, tmp_path / "o", lam=1e-3, joint_rho_min=0.002, joint_rho_max=0.01)
    m = res.manifest
    assert m["constraints"]["set"] == "box" and m["input"]["kind"] == "joint" and res.trajectory.units == "rad"
    assert m["tolerance"]["rho_used_min"] >= 0.002 and m["tolerance"]["rho_used_max"] <= 0.01
    assert m["verification"]["passed"]
    assert res.position.problem == "joints" and res.orientation is None and m["search"]["N"] == res.search.N
    # refused right after the read, naming the file (emgpost.jobs.options.check_demo)
    with pytest.raises(
        Exception,
        match=r"arm\.joints: the cylinder constraint takes 3-D demonstrations, this one has 7 axes .*; use -c box",
    ):
        run(host, path, tmp_path / "p", constraints="cylinder")


@pytest.mark.parametrize(
    "args,msg",
    [
        (["--time-law", "time-optimal", "--vmax", "0"], "--vmax must be positive"),
        (["--time-law", "time-optimal", "--amax", "-1,1,1"], "--amax must be positive"),
        (["--time-law", "constant-speed", "--speed", "0"], "--speed must be a positive path speed"),
        (["--orientation-tol-deg", "1,0.1"], "--orientation-tol-deg MIN,MAX must satisfy 0 < MIN <= MAX, got 1,0.1"),
        (["--joint-tol", "0,0.1"], "--joint-tol MIN,MAX must satisfy"),
    ],
)
def test_bad_limits(args: list[str], msg: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["run", str(EXAMPLE), "-o", str(tmp_path / "o"), "-c", "box", "-q", *args]) == 2
    err = capsys.readouterr().err
    assert msg in err and "Traceback" not in err and not (tmp_path / "o").exists()


def test_jerk_mhav_is_null_without_outliers() -> None:
    t = np.linspace(0.0, 1.0, 201)
    z = np.zeros_like(t)
    pos, vel, acc = (np.column_stack([t**k, z, z]) for k in (4, 3, 2))
    jerk = np.column_stack([24 * t, z, z])  # |jerk| uniform over [0, 24]: no upper outliers
    m = metrics.profile(t, pos, vel, acc, jerk, ("x", "y", "z"))
    assert m["jerk_outliers"] == 0 and m["jerk_MHAV"] is None
    assert "jerk_MHAV" not in metrics.reduction(m, metrics.profile(t, pos, vel, acc, 2 * jerk, ("x", "y", "z")))
    spiky = jerk.copy()
    spiky[100, 0] = 100.0
    s = metrics.profile(t, pos, vel, acc, spiky, ("x", "y", "z"))
    assert s["jerk_outliers"] == 1 and s["jerk_MHAV"] == 100.0
