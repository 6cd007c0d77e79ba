"""The robot certificate: robot models as a plugin kind, Pinocchio kinematics, IK, the certificate.

Every test uses the real model files of example-robot-data and real Pinocchio (the ``emgpost[robots]`` extra
the README's test command installs). Demonstrations that must fail are generated from a joint path through
the robot's own FK, so the failing sample is known.
"""

from __future__ import annotations

import importlib.util
import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy.spatial.transform import Rotation

import emgpost_robotmodels
from emgpost.app import cli
from emgpost.engine import kinematics
from emgpost.jobs import plugins
from emgpost.testing import RobotModelContract

from ..plugins.exporters.programs import rapidchecker

ROOT = Path(__file__).resolve().parents[2]
DEMO = ROOT / "fixtures" / "demo_small.csv"
FAST = ["-q", "--n-start", "8"]


@pytest.fixture(scope="module")
def reg() -> plugins.Registry:
    return plugins.load(environ={}).registry


def chain_of(reg: plugins.Registry, name: str, **kw: object) -> kinematics.Chain:
    return kinematics.load(reg.get("robot", name).describe(), **kw)  # type: ignore[arg-type]


def standing(reg: plugins.Registry, name: str, duration: float) -> tuple[kinematics.Chain, np.ndarray, np.ndarray]:
    """Robot ``name``'s chain, and ``duration`` seconds at 100 Hz of it standing at home: the times and the joints."""
    c = chain_of(reg, name)
    t = np.arange(0.0, duration, 0.01)
    return c, t, np.tile(c.home, (len(t), 1))


def run(capsys: pytest.CaptureFixture[str], argv: list[str]) -> tuple[int, str]:
    rc = cli.main(argv)
    return rc, capsys.readouterr().err


def write_demo(path: Path, t: np.ndarray, p: np.ndarray, r: np.ndarray | None, *, noise: float = 5e-5) -> Path:
    rng = np.random.default_rng(1)
    p = p + rng.normal(0.0, noise, p.shape)
    cols = [t, p[:, 0], p[:, 1], p[:, 2]]
    head = "t,x,y,z"
    if r is not None:
        q = Rotation.from_matrix(r).as_quat()  # x y z w
        q *= np.sign(q[:, 3:4] + 1e-300)
        cols += [q[:, i] for i in range(4)]
        head += ",qx,qy,qz,qw"
    cols.append(np.full(len(t), 0.5))
    path.write_text(head + ",sigma\n" + "\n".join(",".join(f"{v:.10g}" for v in row) for row in np.column_stack(cols)))
    return path


def demo_from_joints(
    chain: kinematics.Chain, q: np.ndarray, t: np.ndarray, path: Path, *, orientation: bool = True
) -> Path:
    p, r, _ = kinematics.fk_pinocchio(chain, q)
    return write_demo(path, t, p, r if orientation else None)


# --------------------------------------------------------------------------- item 1: the plugin kind, the models


def test_models_are_registered_and_each_loads(reg: plugins.Registry) -> None:
    assert {"panda", "ur3", "ur5", "ur10"} <= set(reg.robots)
    for name, dof in (("panda", 7), ("ur3", 6), ("ur5", 6), ("ur10", 6)):
        desc = reg.get("robot", name).describe()
        assert desc.urdf.is_file() and "example-robot-data" in str(desc.urdf)
        c = kinematics.load(desc)
        assert c.dof == dof == reg.robots[name].capabilities.joints
        assert np.all(c.lower < c.upper) and np.all(c.vmax > 0)
        assert np.all(c.home >= c.lower) and np.all(c.home <= c.upper)
    panda = chain_of(reg, "panda")
    assert panda.joints == tuple(f"panda_joint{i}" for i in range(1, 8))  # the fingers are not in the chain
    assert panda.amax is not None and panda.amax[1] == 7.5


def test_backends_lists_the_robots(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["backends", "--json"]) == 0
    items = json.loads(capsys.readouterr().out)["backends"]
    robots = {i["name"]: i for i in items if i["kind"] == "robot"}
    assert robots["panda"]["capabilities"]["joints"] == 7 and robots["ur5"]["plugin"] == "robotmodels"


def test_joint_limit_options_only_lower(reg: plugins.Registry) -> None:
    urdf = chain_of(reg, "panda")
    low = chain_of(reg, "panda", vmax=(1.0,), amax=(5.0, 5.0, 5.0, 5.0, 50.0, 50.0, 50.0))
    assert np.allclose(low.vmax, 1.0)
    assert urdf.amax is not None and low.amax is not None
    assert np.allclose(low.amax, np.minimum(urdf.amax, [5, 5, 5, 5, 50, 50, 50]))  # 50 does not raise 15, 20, 20
    assert np.allclose(chain_of(reg, "panda", vmax=(100.0,)).vmax, urdf.vmax)


# --------------------------------------------------------------------------- item 2: the kinematics


@pytest.mark.parametrize("name", ["panda", "ur3", "ur5", "ur10"])
def test_vectorised_fk_and_jacobian_equal_pinocchio(reg: plugins.Registry, name: str) -> None:
    c = chain_of(reg, name, base=(0.1, -0.2, 0.3, 0.4, -0.5, 0.6))
    q = np.random.default_rng(0).uniform(c.lower, c.upper, (200, c.dof))
    p, r, j = kinematics.fk(c, q)
    pp, rr, jj = kinematics.fk_pinocchio(c, q)
    assert j is not None
    assert np.abs(p - pp).max() < 1e-12 and np.abs(r - rr).max() < 1e-12 and np.abs(j - jj).max() < 1e-12


def panda_dh_fk(q: np.ndarray) -> np.ndarray:
    """The Panda's tool (hand TCP) position from Franka's published modified (Craig) DH parameters, in numpy.

    a, d, alpha per joint (FCI docs, "Robot and interface specifications"), the flange d = 0.107 m, then the
    Franka Hand: rotated -45° about z, TCP 0.1034 m along z.
    """
    dh = [
        (0.0, 0.333, 0.0),
        (0.0, 0.0, -math.pi / 2),
        (0.0, 0.316, math.pi / 2),
        (0.0825, 0.0, math.pi / 2),
        (-0.0825, 0.384, -math.pi / 2),
        (0.0, 0.0, math.pi / 2),
        (0.088, 0.0, math.pi / 2),
    ]

    def craig(a: float, d: float, alpha: float, theta: np.ndarray) -> np.ndarray:
        n = theta.size
        ct, st, ca, sa = np.cos(theta), np.sin(theta), math.cos(alpha), math.sin(alpha)
        m = np.zeros((n, 4, 4))
        m[:, 0, 0], m[:, 0, 1], m[:, 0, 3] = ct, -st, a
        m[:, 1, 0], m[:, 1, 1], m[:, 1, 2], m[:, 1, 3] = st * ca, ct * ca, -sa, -sa * d
        m[:, 2, 0], m[:, 2, 1], m[:, 2, 2], m[:, 2, 3] = st * sa, ct * sa, ca, ca * d
        m[:, 3, 3] = 1.0
        return m

    t = np.broadcast_to(np.eye(4), (len(q), 4, 4))
    for i, (a, d, alpha) in enumerate(dh):
        t = t @ craig(a, d, alpha, q[:, i])
    t = t @ craig(0.0, 0.107, 0.0, np.zeros(len(q)))  # flange
    t = t @ craig(0.0, 0.1034, 0.0, np.full(len(q), -math.pi / 4))  # hand and its TCP
    return t[:, :3, 3]


def test_independent_dh_fk_of_joints_csv_lands_on_the_certified_path(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    rc, err = run(capsys, ["run", str(DEMO), "--out", str(out), "--robot", "panda", "-q"])
    assert rc == 0, err
    joints = pd.read_csv(out / "joints.csv")
    samples = pd.read_csv(out / "samples.csv")
    assert list(joints.columns) == ["t", *(f"panda_joint{i}" for i in range(1, 8))]
    assert np.array_equal(joints["t"].to_numpy(), samples["t"].to_numpy())
    p = panda_dh_fk(joints.iloc[:, 1:].to_numpy())
    err_m = np.linalg.norm(p - samples[["x", "y", "z"]].to_numpy(), axis=1)
    assert err_m.max() < 1e-6, err_m.max()
    doc = json.loads((out / "manifest.json").read_text())
    cert = doc["robot"]
    assert cert["passed"] and cert["robot"] == "panda" and len(cert["urdf_sha256"]) == 64
    assert cert["ik_residual_max_m"] < 1e-9 and cert["joint_speed_ratio_max"]["value"] < 1.0
    assert cert["points_checked"] >= 1000 * 19.9 and cert["rate_hz"] == 1000


# --------------------------------------------------------------------------- item 3/4: pass and fail


def test_panda_workspace_demo_with_noise_passes(
    reg: plugins.Registry, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    c = chain_of(reg, "panda")
    t = np.arange(0.0, 8.0, 0.01)
    s = 0.5 - 0.5 * np.cos(2 * math.pi * t / 8.0)
    q = c.home + np.outer(s, [0.5, 0.3, -0.3, 0.4, 0.3, -0.3, 0.4])
    src = demo_from_joints(c, q, t, tmp_path / "ok.csv")
    rc, err = run(capsys, ["run", str(src), "--out", str(tmp_path / "out"), "--robot", "panda", *FAST])
    assert rc == 0, err
    cert = json.loads((tmp_path / "out" / "manifest.json").read_text())["robot"]
    assert cert["passed"] and cert["path"] == "position and orientation"
    assert cert["ik_residual_max_rad"] < 1e-9 and cert["sigma_min"]["value"] > 0.01


def failing(capsys: pytest.CaptureFixture[str], src: Path, out: Path, *args: str) -> tuple[str, dict]:
    rc, err = run(capsys, ["run", str(src), "--out", str(out), *FAST, *args])
    assert rc == 2, err
    assert len(err.strip().splitlines()) == 1 and "not certified" in err and not out.exists()
    rc, err2 = run(capsys, ["run", str(src), "--out", str(out), *FAST, *args, "--allow-uncertified"])
    assert rc == 0, err2
    cert = json.loads((out / "manifest.json").read_text())["robot"]
    assert not cert["passed"] and cert["allow_uncertified"]
    assert f"sample {cert['first_failure']['sample']}" in err
    return err, cert


def test_demo_leaving_the_workspace_fails_at_its_sample(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    t = np.arange(0.0, 6.0, 0.01)
    x = 0.4 + 0.7 * t / t[-1]  # out to 1.1 m from the base: the Panda reaches about 0.85 m
    p = np.column_stack([x, np.zeros_like(t), np.full_like(t, 0.4)])
    src = write_demo(tmp_path / "far.csv", t, p, None)
    err, cert = failing(capsys, src, tmp_path / "out", "--robot", "panda")
    reach = [f for f in cert["failures"] if f["figure"] == "reach"][0]
    shoulder = np.array([0.0, 0.0, 0.333])
    dist = np.linalg.norm(p - shoulder, axis=1)
    assert 0.8 < dist[reach["sample"]] < 0.95  # where the straight line leaves the reach, not at its start or end
    # approaching the edge the arm stretches out to its singularity: that may fail first, but not far before
    first = cert["first_failure"]
    assert first["sample"] <= reach["sample"] and dist[first["sample"]] > 0.7


def test_demo_through_a_wrist_singularity_fails(
    reg: plugins.Registry, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    c, t, q = standing(reg, "ur5", 10.0)
    q[:, 4] = -0.6 + 1.2 * t / t[-1]  # wrist 2 through 0: wrist 1 and wrist 3 line up at t = 5 s
    q[:, 0] += 0.2 * t / t[-1]
    src = demo_from_joints(c, q, t, tmp_path / "wrist.csv")
    err, cert = failing(capsys, src, tmp_path / "out", "--robot", "ur5")
    f = cert["first_failure"]
    assert f["figure"] == "singularity" and "singularity" in err
    assert 3.5 < f["t"] < 5.0


def test_demo_needing_joint_4_beyond_its_limit_fails(
    reg: plugins.Registry, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    c, t, q = standing(reg, "panda", 8.0)
    # the elbow folds to -3.2 rad, past the lower limit -3.0718 at t = 7.36 s (its upper limit, -0.0698, is next
    # to the stretched-out singularity, which would fail first)
    q[:, 3] = -1.6 - 1.6 * t / t[-1]
    src = demo_from_joints(c, q, t, tmp_path / "elbow.csv")
    err, cert = failing(capsys, src, tmp_path / "out", "--robot", "panda")
    f = cert["first_failure"]
    assert f["figure"] == "joint limit" and f["joint"] == "panda_joint4" and "joint 4 (panda_joint4)" in err
    crossing = (3.0718 - 1.6) / 1.6 * 8.0
    assert abs(f["t"] - crossing) < 0.4


def test_time_optimal_law_over_a_joint_speed_limit_fails(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    t = np.arange(0.0, 12.0, 0.01)
    ang = math.pi * (0.5 - 0.5 * np.cos(math.pi * t / t[-1]))  # half a circle about the base at 0.35 m
    p = np.column_stack([0.35 * np.cos(ang), 0.35 * np.sin(ang), np.full_like(t, 0.5)])
    src = write_demo(tmp_path / "arc.csv", t, p, None)
    rc, err = run(capsys, ["run", str(src), "--out", str(tmp_path / "ok"), *FAST, "--robot", "panda"])
    assert rc == 0, err  # at the demonstration's pace the joints keep to their limits
    law = ["--time-law", "time-optimal", "--vmax", "2", "--amax", "20"]  # 2 m/s at 0.35 m: 5.7 rad/s on joint 1
    # the law under the Cartesian limits only (the joint limits ignored): the certificate catches it
    err, cert = failing(capsys, src, tmp_path / "out", "--robot", "panda", *law, "--no-joint-time-law")
    f = cert["first_failure"]
    assert f["figure"] in ("joint speed", "joint acceleration") and "x its limit" in err
    assert cert["time_law"] == "time-optimal" and cert["joint_speed_ratio_max"]["value"] > 1.0
    # planned with the joint limits too (item 6: TOPP-RA on the joint path), the same law is certified
    out = tmp_path / "joint-law"
    rc, err = run(capsys, ["run", str(src), "--out", str(out), *FAST, "--robot", "panda", *law])
    assert rc == 0, err
    doc = json.loads((out / "manifest.json").read_text())
    info, cert = doc["time_law"], doc["robot"]
    assert info["joint_velocity_ratio"] <= 1.0 and info["joint_acceleration_ratio"] <= 1.0
    assert info["velocity_ratio"] <= 1.0 and info["acceleration_ratio"] <= 1.0
    assert cert["passed"] and cert["joint_speed_ratio_max"]["value"] <= 1.0
    assert cert["joint_speed_ratio_max"]["value"] > 0.5  # the law uses the joints' speed, it is not merely slow


# --------------------------------------------------------------------------- a JointState demo with fingers


def test_joint_state_demo_with_fingers_certifies_the_arm(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from emgpost.testing import armbag

    bag = armbag.write_arm(armbag.arm_recording(), tmp_path / "arm.bag", "ros1")
    ro = ["--reader-option", f"pose_topic={armbag.JOINT_TOPIC}", "--reader-option", "fingers=include"]
    out = tmp_path / "out"
    rc, err = run(capsys, ["run", str(bag), "--out", str(out), "-q", *ro, "--robot", "panda"])
    assert rc == 0, err
    cert = json.loads((out / "manifest.json").read_text())["robot"]
    assert cert["path"] == "joint" and cert["joints"] == list(armbag.ARM_JOINTS) and cert["passed"]
    joints = pd.read_csv(out / "joints.csv")
    samples = pd.read_csv(out / "samples.csv")
    assert list(joints.columns[1:]) == list(armbag.ARM_JOINTS)  # the fingers are not the arm's
    assert np.allclose(joints.iloc[:, 1:].to_numpy(), samples[list(armbag.ARM_JOINTS)].to_numpy(), atol=1e-8)


# --------------------------------------------------------------------------- bad input: exit 2, one line


URDF_HEAD = '<?xml version="1.0"?>\n<robot name="two">\n<link name="base"/><link name="l1"/><link name="tip"/>\n'


@pytest.mark.parametrize(
    ("case", "expect"),
    [
        ("unknown", "did you mean 'panda'?"),
        ("garbage", "not a URDF Pinocchio can parse"),
        ("frame", "no frame 'flange' in the URDF"),
        ("limits", "has no limits"),
        ("no-tool", "needs --tool-frame"),
    ],
)
def test_bad_robot_input_exits_2_with_one_line(
    case: str, expect: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    urdf = tmp_path / "arm.urdf"
    if case == "garbage":
        urdf.write_text("<robot name='x'><link name='a'>\n")
    else:
        urdf.write_text(
            URDF_HEAD
            + '<joint name="j1" type="continuous"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/></joint>\n'
            + '<joint name="j2" type="fixed"><parent link="l1"/><child link="tip"/><origin xyz="0.3 0 0"/></joint>\n'
            + "</robot>\n"
        )
    args = {
        "unknown": ["--robot", "pandas"],
        "garbage": ["--robot-urdf", str(urdf), "--tool-frame", "tip"],
        "frame": ["--robot-urdf", str(urdf), "--tool-frame", "flange"],
        "limits": ["--robot-urdf", str(urdf), "--tool-frame", "tip"],
        "no-tool": ["--robot-urdf", str(urdf)],
    }[case]
    out = tmp_path / "out"
    rc, err = run(capsys, ["run", str(DEMO), "--out", str(out), "-q", *args])
    assert rc == 2, err
    assert len(err.strip().splitlines()) == 1 and expect in err and "Traceback" not in err
    assert not out.exists()


def test_without_the_extra_robot_says_how_to_install_it(tmp_path: Path) -> None:
    code = (
        "import sys; sys.modules['pinocchio'] = None\n"  # what `import pinocchio` does when pin is not installed
        "from emgpost.app import cli\n"
        f"sys.exit(cli.main(['run', {str(DEMO)!r}, '--out', {str(tmp_path / 'o')!r}, '--robot', 'panda']))\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "pip install 'emgpost[robots]'" in lines[0]
    assert not (tmp_path / "o").exists()


def test_startup_does_not_import_pinocchio() -> None:
    code = "import sys; from emgpost.app import cli; cli.host(); print('pinocchio' in sys.modules)"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    assert proc.stdout.strip() == "False"


# --------------------------------------------------------------------------- programs, job files, batch


def test_uncertified_programs_say_so_in_their_header(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    t = np.arange(0.0, 6.0, 0.01)
    p = np.column_stack([0.4 + 0.7 * t / t[-1], np.zeros_like(t), np.full_like(t, 0.4)])
    src = write_demo(tmp_path / "far.csv", t, p, None)
    out = tmp_path / "out"
    rc, err = run(capsys, ["run", str(src), "--out", str(out), *FAST, "--robot", "panda", "-e", "krl,urscript"])
    assert rc == 2 and "not certified" in err and not out.exists()
    rc, err = run(
        capsys,
        ["run", str(src), "--out", str(out), *FAST, "--robot", "panda", "-e", "krl,urscript", "--allow-uncertified"],
    )
    assert rc == 0, err
    doc = json.loads((out / "manifest.json").read_text())
    for name, program in (("krl", "far.src"), ("urscript", "far.script")):
        assert "robot certificate: NOT CERTIFIED on panda" in (out / program).read_text()
        robot_cert = doc["programs"]["certificates"][name]["robot"]
        assert not robot_cert["passed"] and robot_cert["first_failure"]["figure"] == "reach"


def test_certified_programs_hold_every_image(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out"
    rc, err = run(capsys, ["run", str(DEMO), "--out", str(out), "-q", "--robot", "ur5", "-e", "rapid,urscript"])
    assert rc == 0, err
    doc = json.loads((out / "manifest.json").read_text())
    for name in ("rapid", "urscript"):
        c = doc["programs"]["certificates"][name]["robot"]
        assert c["passed"] and c["samples_checked"] == 2000 and c["ik_residual_max_m"] < 1e-9
    assert "robot certificate: certified on ur5" in (out / "demo_small.script").read_text()


def test_batch_with_a_job_file_naming_the_robot(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    inbox = tmp_path / "in"
    inbox.mkdir()
    (inbox / "demo_small.csv").write_bytes(DEMO.read_bytes())
    job = tmp_path / "job.toml"
    job.write_text('robot = "ur5"\nrobot_base = [0.05, 0.0, 0.05]\njoint_vmax = [2.0]\n')
    assert cli.main(["config", "check", str(job)]) == 0, capsys.readouterr().err
    rc = cli.main(["batch", str(inbox), "--out", str(tmp_path / "out"), "--config", str(job), "-q"])
    assert rc == 0, capsys.readouterr().err
    cert = json.loads((tmp_path / "out" / "demo_small" / "manifest.json").read_text())["robot"]
    assert cert["robot"] == "ur5" and cert["robot_base"] == [0.05, 0.0, 0.05] and cert["passed"]
    assert max(cert["limits"]["velocity"]) == 2.0  # lowered from the URDF's 3.15 / 3.2 rad/s
    assert (tmp_path / "out" / "demo_small" / "joints.csv").is_file()


def test_report_has_a_robot_panel(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out"
    rc, err = run(capsys, ["run", str(DEMO), "--out", str(out), "-q", "--robot", "panda", "-e", "report"])
    assert rc == 0, err
    html = (out / "report.html").read_text()
    assert html.count('id="fig-robot"') == 1 and "panda_joint7" in html and "The path on panda (certified)" in html
    rc, err = run(capsys, ["run", str(DEMO), "--out", str(tmp_path / "plain"), "-q", "-e", "report"])
    assert rc == 0, err
    assert 'id="fig-robot"' not in (tmp_path / "plain" / "report.html").read_text()


# --------------------------------------------------------------------------- item 7: a joint-space program


def test_servoj_joint_space_program_is_certified_by_fk_of_its_printed_joints(
    reg: plugins.Registry, tmp_path: Path
) -> None:
    import re

    from emgpost.job import Job, JobOptions
    from emgpost.jobs import pipeline

    opts = JobOptions(
        robot="ur5", exporters=("urscript-servoj",), export_options={"urscript-servoj": {"space": "joint"}}
    )
    res = pipeline.run(Job(input=DEMO, out=tmp_path / "out", options=opts), plugins.load(environ={}))
    text = (tmp_path / "out" / "demo_small_servoj.script").read_text()
    rows = re.findall(r"^  servoj\(\[([^\]]*)\]", text, flags=re.M)
    q = np.array([[float(v) for v in r.split(",")] for r in rows])
    traj = res.trajectory
    t = traj.times(500.0)
    assert q.shape == (len(t), 6)
    p, _, _ = kinematics.fk_pinocchio(chain_of(reg, "ur5"), q)  # Pinocchio's own FK of the numbers as printed
    assert np.abs(p - traj.position(t)).max() < 5e-6  # 6 decimals of a radian: a few µm at the UR5's reach
    cert = res.manifest["programs"]["certificates"]["urscript-servoj"]
    assert cert["passed"] and cert["space"] == "joint" and cert["samples_checked"] == 2000
    assert "robot certificate: certified on ur5" in text


def test_servoj_joint_space_needs_a_six_axis_robot(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["run", str(DEMO), "--out", str(tmp_path / "o"), "-q", "-e", "urscript-servoj"]
    rc, err = run(capsys, [*argv, "--export-option", "urscript-servoj.space=joint", "--robot", "panda"])
    assert rc == 2 and "6-axis robot" in err and "panda has 7 joints" in err and len(err.strip().splitlines()) == 1
    rc, err = run(capsys, [*argv, "--export-option", "urscript-servoj.space=joint"])
    assert rc == 2 and "--robot" in err


# --------------------------------------------------------------------------- item 9: the contract, a robot of our own


@pytest.mark.parametrize("model", emgpost_robotmodels.MODELS, ids=lambda m: m.name)
class TestBuiltInRobots(RobotModelContract):
    @pytest.fixture(autouse=True)
    def _robot(self, model: object) -> None:
        type(self).robot = model


class TestIrb120(RobotModelContract):
    robot = emgpost_robotmodels.IRB120


def irb120_dh_fk(q: np.ndarray) -> np.ndarray:
    """The IRB 120's flange (tool0) pose from its classic DH table (a, alpha, d, theta offset), in numpy."""
    table = [
        (0.0, -math.pi / 2, 0.290, 0.0),
        (0.270, 0.0, 0.0, -math.pi / 2),
        (0.070, -math.pi / 2, 0.0, 0.0),
        (0.0, math.pi / 2, 0.302, 0.0),
        (0.0, -math.pi / 2, 0.0, 0.0),
        (0.0, 0.0, 0.072, math.pi),
    ]
    out = []
    for qi in q:
        t = np.eye(4)
        for (a, alpha, d, _off), th in zip(table, qi + np.array([r[3] for r in table]), strict=True):
            ct, st, ca, sa = math.cos(th), math.sin(th), math.cos(alpha), math.sin(alpha)
            t = t @ np.array(
                [[ct, -st * ca, st * sa, a * ct], [st, ct * ca, -ct * sa, a * st], [0, sa, ca, d], [0, 0, 0, 1]]
            )
        out.append(t)
    return np.asarray(out)


def test_irb120_urdf_is_its_dh_table(reg: plugins.Registry) -> None:
    c = chain_of(reg, "irb120")
    q = np.random.default_rng(3).uniform(c.lower, c.upper, (100, 6))
    p, r, _ = kinematics.fk_pinocchio(c, q)
    t = irb120_dh_fk(q)
    assert np.abs(t[:, :3, 3] - p).max() < 1e-12 and np.abs(t[:, :3, :3] - r).max() < 1e-12
    assert np.allclose(np.degrees(c.upper), [165, 110, 70, 160, 120, 400], atol=1e-4)
    assert np.allclose(np.degrees(c.vmax), [250, 250, 250, 320, 320, 420], atol=1e-4)


def test_irb120_certifies_the_bundled_demo_and_refuses_it_near_its_reach(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rc, err = run(capsys, ["run", str(DEMO), "--out", str(tmp_path / "a"), "-q", "--robot", "irb120"])
    assert rc == 0, err
    assert json.loads((tmp_path / "a" / "manifest.json").read_text())["robot"]["passed"]
    # 0.1 m further out and up: the IRB 120 (0.58 m reach) stretches out, joint 3 goes past 250 °/s
    rc, err = run(
        capsys, ["run", str(DEMO), "--out", str(tmp_path / "b"), "-q", "--robot", "irb120", "--robot-base", "0.1,0,0.1"]
    )
    assert rc == 2 and "not certified" in err and "joint 3" in err


@pytest.mark.parametrize(
    ("program", "motion", "pattern"),
    [
        ("rapid", "absj", r"CONST jointtarget jEmg\d+ := \[\[([^\]]*)\]"),
        ("krl", "ptp-axis", r"DECL E6AXIS XA\d+=\{A1 ([^,]*),A2 ([^,]*),A3 ([^,]*),A4 ([^,]*),A5 ([^,]*),A6 ([^,]*),"),
    ],
)
def test_joint_space_krl_and_rapid_on_the_irb120(program: str, motion: str, pattern: str, tmp_path: Path) -> None:
    import re

    from emgpost.job import Job, JobOptions
    from emgpost.jobs import pipeline

    opts = JobOptions(robot="irb120", exporters=(program,), export_options={program: {"motion": motion}})
    res = pipeline.run(Job(input=DEMO, out=tmp_path / "out", options=opts), plugins.load(environ={}))
    name = "demo_small.mod" if program == "rapid" else "demo_small.dat"
    text = (tmp_path / "out" / name).read_text()
    rows = re.findall(pattern, text)
    q = np.radians(np.array([[float(v) for v in (r.split(",") if isinstance(r, str) else r)] for r in rows]))
    cert = res.manifest["programs"]["certificates"][program]
    assert cert["passed"] and cert["space"] == "joint" and cert["joint_points"] == len(q) >= 2
    # each printed joint target, through the IRB 120's DH table (not Pinocchio), is a point of the fitted path
    p = irb120_dh_fk(q)[:, :3, 3]
    path = np.asarray(res.trajectory.spline(res.trajectory.u))
    nearest = np.linalg.norm(p[:, None, :] - path[None, :, :], axis=2).min(axis=1)
    assert nearest.max() < 5e-6, nearest.max()
    assert "robot certificate: certified on irb120" in text
    if program == "rapid" and importlib.util.find_spec("rapidchecker") is not None:
        shutil.copy(tmp_path / "out" / name, tmp_path / "absj.mod")
        proc = rapidchecker(tmp_path, "absj.mod")
        assert proc.returncode == 0, proc.stdout


def test_each_program_states_its_joint_speeds_under_the_time_law(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A program's certificate holds the largest joint speed and acceleration of its path as ratios of the limits,
    at the times the job's time law reaches each sample; a program whose joints would run too fast fails by name."""
    out = tmp_path / "ok"
    assert run(capsys, ["run", str(DEMO), "--out", str(out), "--robot", "panda", "-e", "krl", "-q"])[0] == 0
    r = json.loads((out / "demo_small.krl.certificate.json").read_text())["robot"]
    assert 0 < r["joint_speed_ratio_max"]["value"] <= 1 and 0 < r["joint_accel_ratio_max"]["value"] <= 1
    assert r["passed"] is True
    fast = ["--time-law", "time-optimal", "--vmax", "2", "--amax", "20", "--no-joint-time-law"]
    out = tmp_path / "fast"
    argv = ["run", str(DEMO), "--out", str(out), "--robot", "panda", "-e", "krl", "-q", *fast, "--allow-uncertified"]
    assert run(capsys, argv)[0] == 0
    r = json.loads((out / "demo_small.krl.certificate.json").read_text())["robot"]
    assert r["passed"] is False and r["joint_speed_ratio_max"]["value"] > 1
    assert r["first_failure"]["figure"] == "joint speed" and "its speed limit" in r["first_failure"]["what"]
