"""Cartesian programs of a JointState demonstration on its robot: FK of the certified joint path gives their tool poses.

The demonstration is a real ROS 1 bag (emgpost.testing.armbag: a hand-guided Panda's /joint_states, the fingers
included), the robot the real Panda model of example-robot-data through Pinocchio. The programs are read back
with the exporter tests' own parsers, and the demonstrated joints are put through an FK of the tests' own (the
Panda's published modified-DH parameters in numpy), not emgpost's.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from emgpost.app import cli
from emgpost.errors import ExportError, InputError
from emgpost.job import Job, JobOptions
from emgpost.jobs import pipeline, plugins
from emgpost.testing import armbag

from ..plugins.exporters.test_program_paths import rebuild
from .test_robots import panda_dh_fk

HOST = plugins.load(environ={})
PROGRAMS = ("krl", "rapid", "urscript")
READ = {"pose_topic": armbag.JOINT_TOPIC, "fingers": "include"}


@pytest.fixture(scope="module")
def bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return armbag.write_arm(armbag.arm_recording(), tmp_path_factory.mktemp("arm") / "arm.bag", "ros1")


@pytest.fixture(scope="module")
def job(bag: Path, tmp_path_factory: pytest.TempPathFactory) -> pipeline.JobResult:
    """The armbag on the Panda with krl, rapid and urscript."""
    opts = JobOptions(robot="panda", reader_options=READ, exporters=PROGRAMS)
    out = tmp_path_factory.mktemp("job") / "out"
    return pipeline.run(Job(input=bag, out=out, options=opts), HOST, progress=lambda _m: None)


def nearest(points: np.ndarray, path: np.ndarray) -> np.ndarray:
    """Distance from each point to the nearest point of a densified path, in blocks (810 x 10⁵ pairs)."""
    out = np.empty(len(points))
    for i in range(0, len(points), 64):
        d = np.linalg.norm(points[i : i + 64, None, :] - path[None, :, :], axis=2)
        out[i : i + 64] = d.min(axis=1)
    return out


def test_joint_demo_programs_hold_fk_of_the_demonstrated_joints(job: pipeline.JobResult) -> None:
    traj = job.trajectory
    assert traj.kind == "joint" and len(traj.axes) == 9  # seven arm joints and two fingers
    out = job.outputs[0].parent if job.outputs else None
    assert out is not None
    # no σ in the bag: every sample has ρ_min = 5 mm, in a cylinder whose straight-line bound is √2 ρ
    bound = math.sqrt(2.0) * 0.005
    q_demo = np.asarray(traj.demo.q)[:, [traj.axes.index(j) for j in armbag.ARM_JOINTS]]
    p_demo = panda_dh_fk(q_demo)
    for name in PROGRAMS:
        cert = job.manifest["programs"]["certificates"][name]
        assert cert["passed"] and cert["samples_checked"] == traj.demo.n and cert["worst_margin"] >= 0
        assert cert["worst_orientation_margin_rad"] is not None and cert["worst_orientation_margin_rad"] >= 0
        held = cert["tool_path"]["position"]
        assert held["constraints"] == "cylinder" and held["rho_min_m"] == 0.005
        assert abs(held["straight_line_bound_max_m"] - bound) < 1e-12
        assert cert["tool_path"]["orientation"]["rho_min_deg"] == 0.5
        robot = cert["robot"]
        assert robot["passed"] and robot["ik_residual_max_m"] < 1e-9 and robot["samples_checked"] == traj.demo.n
        images = robot["joint_images"]
        assert images["held"] is False and set(images["deviation_max"]) == set(armbag.ARM_JOINTS)
        # the program as printed, its controller path rebuilt by the exporter tests' parsers
        path = rebuild(name, {}, out)
        gap = nearest(p_demo, path)
        assert gap.max() <= bound, (name, gap.max())
        assert gap.max() > 1e-4  # the path is the program's, not the demonstration copied
        text = next(p for p in out.iterdir() if p.suffix in (".src", ".mod", ".script")).read_text()
        assert "written as its tool path" in text and "tool path: FK on panda of the fitted joint path" in text
        assert "robot certificate: certified on panda" in text
        assert json.loads((out / f"arm.{name}.certificate.json").read_text()) == cert
    jsonschema = pytest.importorskip("jsonschema")
    schema = json.loads((Path(__file__).parents[2] / "schemas" / "manifest.schema.json").read_text())
    jsonschema.validate(json.loads((out / "manifest.json").read_text()), schema)


@pytest.mark.parametrize("name", PROGRAMS)
def test_a_misprinted_point_of_a_joint_demo_program_is_caught(
    name: str, job: pipeline.JobResult, tmp_path: Path
) -> None:
    assert job.trajectory.robot is not None and job.trajectory.robot.cartesian is not None
    tool = job.trajectory.robot.cartesian()
    exporter = HOST.registry.get("exporter", name)
    opts = exporter.common_options(tool, {})
    program = exporter.plan(tool, {}, opts)
    k = program.kept // 2
    offset = np.array([0.0, 0.012, 0.0])  # 12 mm in y on one printed point: past the 7.07 mm straight-line bound
    with pytest.raises(ExportError, match=r"leaves the demonstration's tolerance.*sample \d+"):
        exporter.certify(program, tmp_path, exporter.write(program.moved(k, offset)))
    assert not list(tmp_path.iterdir())
    # the same program as planned passes: the misprint alone fails it
    written = exporter.certify(program, tmp_path, exporter.write(program))
    assert written and json.loads(written[-1].read_text())["passed"]


def test_servoj_poses_and_the_fanuc_example_take_the_tool_path(bag: Path, tmp_path: Path) -> None:
    exporters = ("urscript-servoj", "fanuc-ls")
    if "fanuc-ls" not in HOST.registry.exporters:
        exporters = exporters[:1]
    opts = JobOptions(
        robot="panda",
        reader_options=READ,
        exporters=exporters,
        export_options={"urscript-servoj": {"space": "pose"}},
    )
    res = pipeline.run(Job(input=bag, out=tmp_path / "out", options=opts), HOST, progress=lambda _m: None)
    for name in exporters:
        cert = res.manifest["programs"]["certificates"][name]
        assert cert["passed"] and cert["robot"]["passed"] and cert["tool_path"]["held_against"]
    servoj = (tmp_path / "out" / "arm_servoj.script").read_text()
    assert "get_inverse_kin(p[" in servoj and "tool path: FK on panda" in servoj
    assert res.manifest["programs"]["certificates"]["urscript-servoj"]["space"] == "pose"


def test_without_a_robot_the_refusal_says_robot_makes_it_possible(
    bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    ro = ["--reader-option", f"pose_topic={armbag.JOINT_TOPIC}"]
    rc = cli.main(["run", str(bag), "--out", str(tmp_path / "o"), "-q", *ro, "-e", "krl"])
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert "joint demonstration" in err and "--robot NAME" in err and not (tmp_path / "o").exists()


def test_fk_of_a_fit_looser_than_the_cartesian_tolerance_is_refused_by_name(bag: Path, tmp_path: Path) -> None:
    """A 1 mm position tolerance is tighter than FK of a fit held to 5 mrad per joint keeps: no program can hold it."""
    opts = JobOptions(robot="panda", reader_options=READ, exporters=("krl",), rho_min=0.001, rho_max=0.001)
    with pytest.raises(InputError, match=r"at sample \d+ \(t = [\d.]+ s\) it is .* mm outside the position tolerance"):
        pipeline.run(Job(input=bag, out=tmp_path / "out", options=opts), HOST, progress=lambda _m: None)
    assert not (tmp_path / "out").exists()
