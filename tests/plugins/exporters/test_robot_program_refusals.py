"""What the robot-program exporters refuse, and what they leave behind when they do: nothing."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import emgpost_robots
from emgpost.errors import ExportError, UsageError
from emgpost.export import files as robot_files
from emgpost.jobs import plugins

from ...conftest import EXAMPLE
from .programs import joint_trajectory, parse_urscript, run


@pytest.mark.parametrize("name", ["krl", "rapid", "urscript"])
def test_joint_demo_to_cartesian_language_is_refused(name: str, tmp_path: Path) -> None:
    exp = {e.name: e for e in (emgpost_robots.Krl(), emgpost_robots.Rapid(), emgpost_robots.UrScript())}[name]
    with pytest.raises(UsageError, match="Cartesian tool poses.*joint demonstration"):
        exp.export(joint_trajectory(), tmp_path, {})
    assert not list(tmp_path.iterdir())


def test_servoj_takes_a_six_axis_joint_demo(tmp_path: Path) -> None:
    traj = joint_trajectory()
    path, cert = emgpost_robots.UrServoj().export(traj, tmp_path, {"servo_rate": 125})
    assert cert.name == "joints.urscript-servoj.certificate.json"
    calls = parse_urscript(path.read_text())["calls"]
    q = np.array([c[1][0] for c in calls if c[0] == "servoj"])
    np.testing.assert_allclose(q, traj.position(traj.times(125.0)), atol=6e-7)
    with pytest.raises(UsageError, match="6 joints"):
        emgpost_robots.UrServoj().export(joint_trajectory(7), tmp_path, {})


def test_orientation_required_for_a_position_only_demo(rhost: plugins.Host, tmp_path: Path) -> None:
    with pytest.raises(UsageError, match="orientation=demo.*positions only"):
        run(rhost, EXAMPLE, tmp_path / "o", ("krl",), krl={"orientation": "demo"})
    assert not (tmp_path / "o").exists() and not list(tmp_path.glob(".*"))


@pytest.mark.parametrize(
    ("options", "match"),
    [
        # refused before the read by their declarations
        ({"servo_rate": 0}, r"option servo_rate=0: must be a number in \[125, 500\]"),
        ({"servo_rate": 1000}, r"option servo_rate=1000: must be a number in \[125, 500\]"),
        ({"speed": 0}, r"option speed=0: must be demo or a number in \(0, 2\]"),
        ({"approximation": -1}, "option approximation=-1: must be tolerance|none or a number"),
        ({"orientation": [0, 0, 0, 2]}, r"option orientation=\[0, 0, 0, 2\]: must be auto\|demo\|down or 4 values"),
        ({"name": "9lives"}, 'option name="9lives": must be an identifier of at most 40 characters'),
        # what no schema states, at export: a quaternion of norm 1
        ({"orientation": [0, 0, 0, 0.5]}, "norm 1"),
    ],
)
def test_bad_options(rhost: plugins.Host, tmp_path: Path, options: dict, match: str) -> None:
    with pytest.raises(UsageError, match=match):
        run(rhost, EXAMPLE, tmp_path / "o", ("urscript-servoj",), **{"urscript-servoj": options})
    assert not (tmp_path / "o").exists()


def test_unwritable_or_missing_output(oriented: tuple, tmp_path: Path) -> None:
    traj = oriented[0].trajectory
    with pytest.raises(ExportError, match="does not exist"):
        emgpost_robots.Rapid().export(traj, tmp_path / "missing", {})
    (tmp_path / "file").write_text("x")
    with pytest.raises(ExportError, match="not a directory"):
        emgpost_robots.Krl().export(traj, tmp_path / "file", {})


def test_pipeline_unwritable_out_is_a_clear_error(rhost: plugins.Host, tmp_path: Path) -> None:
    (tmp_path / "file").write_text("x")
    from emgpost.errors import EmgpostError

    with pytest.raises(EmgpostError, match=r"cannot write the output directory .*file/out.*choose another --out"):
        run(rhost, EXAMPLE, tmp_path / "file" / "out", ("krl",))


def test_name_clash_is_an_error_and_nothing_is_overwritten(oriented: tuple, tmp_path: Path) -> None:
    traj = oriented[0].trajectory
    first = emgpost_robots.Krl().export(traj, tmp_path, {"name": "same"})
    before = {p: p.read_bytes() for p in first}
    with pytest.raises(ExportError, match="same.src, same.dat already exists"):
        emgpost_robots.Krl().export(traj, tmp_path, {"name": "same", "motion": "lin"})
    assert {p: p.read_bytes() for p in first} == before and sorted(p.name for p in tmp_path.iterdir()) == [
        "same.dat",
        "same.krl.certificate.json",
        "same.src",
    ]


def test_pipeline_name_clash_leaves_nothing(rhost: plugins.Host, tmp_path: Path) -> None:
    with pytest.raises(ExportError, match="already exists"):
        run(rhost, EXAMPLE, tmp_path / "o", ("krl", "krl"))
    assert not (tmp_path / "o").exists() and not list(tmp_path.glob(".*"))


def test_failure_on_the_second_file_removes_the_first(
    oriented: tuple, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    real = robot_files.atomic.write_text
    calls = []

    def flaky(path: Path, text: str) -> Path:
        calls.append(path)
        if len(calls) == 2:
            raise OSError(28, "No space left on device")
        return real(path, text)

    monkeypatch.setattr(robot_files.atomic, "write_text", flaky)
    with pytest.raises(ExportError, match="No space left"):
        emgpost_robots.Krl().export(oriented[0].trajectory, tmp_path, {})
    assert list(tmp_path.iterdir()) == []
