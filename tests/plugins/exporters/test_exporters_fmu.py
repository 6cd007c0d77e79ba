"""FMI 2.0 / 3.0 Co-Simulation FMUs: validated and simulated by FMPy, compared with scipy's BSpline."""

from __future__ import annotations

import dataclasses
import shutil
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest
from scipy.interpolate import BSpline as ScipyBSpline

from emgpost.errors import EmgpostWarning, ExportError
from emgpost.jobs import pipeline
from emgpost.trajectory import Trajectory

from ...conftest import EXAMPLE

fmpy = pytest.importorskip("fmpy")
from fmpy import simulate_fmu  # noqa: E402
from fmpy.fmi1 import FMICallException  # noqa: E402  (FMPy raises it for FMI 2.0 and 3.0 calls too)
from fmpy.validation import validate_fmu  # noqa: E402

import emgpost_fmu  # noqa: E402
from emgpost_fmu import csource  # noqa: E402

from .programs import host_with, joint_trajectory  # noqa: E402

HEADERS = Path(fmpy.__file__).parent / "c-code"
needs_gcc = pytest.mark.skipif(shutil.which("gcc") is None, reason="no gcc")


@pytest.fixture(scope="module")
def fmus(tmp_path_factory: pytest.TempPathFactory) -> tuple[pipeline.JobResult, Path]:
    host = host_with(emgpost_fmu)
    out = tmp_path_factory.mktemp("fmu") / "out"
    opts = pipeline.JobOptions(exporters=("fmu2", "fmu3"))
    return pipeline.run(pipeline.Job(input=EXAMPLE, out=out, options=opts), host, progress=lambda _m: None), out


def law_of(traj: Trajectory) -> object:
    """u(t) of the trajectory (its time law, or the demonstration's timing)."""
    law = getattr(traj, "time_law", None)
    if law is not None:
        return law
    return lambda t: (np.clip(t / traj.duration, 0, 1), np.full_like(t, 1 / traj.duration), np.zeros_like(t))


def reference(traj: Trajectory, tau: np.ndarray, time_scale: float, start: float) -> tuple[np.ndarray, ...]:
    """Expected outputs from scipy's BSpline run by the time law: hold still outside the playback window."""
    s = ScipyBSpline(np.asarray(traj.spline.knots), np.asarray(traj.spline.coef), traj.spline.degree)
    tl = time_scale * (tau - start)
    u, ud, udd = law_of(traj)(tl)
    inside = ((tl >= 0) & (tl <= traj.duration))[:, None]
    k = time_scale
    vel = s.derivative(1)(u) * (ud * k)[:, None]
    acc = (s.derivative(2)(u) * (ud * ud)[:, None] + s.derivative(1)(u) * udd[:, None]) * k * k
    return s(u), np.where(inside, vel, 0.0), np.where(inside, acc, 0.0)


def outputs(traj: Trajectory) -> list[str]:
    return [f"{a}.{w}" for a in traj.axes for w in ("pos", "vel", "acc")]


@needs_gcc
@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize(("time_scale", "start"), [(1.0, 0.0), (2.5, 0.3)])
def test_fmu_validates_and_reproduces_the_spline(fmus: tuple, version: int, time_scale: float, start: float) -> None:
    res, out = fmus
    traj = res.trajectory
    fmu = out / f"demo_small_fmi{version}.fmu"
    assert validate_fmu(str(fmu)) == []
    stop = start + traj.duration / time_scale + 0.5  # run past the end: the axes must hold still
    step = traj.duration / 997
    r = simulate_fmu(
        str(fmu),
        fmi_type="CoSimulation",
        start_time=0.0,
        stop_time=stop,
        output_interval=step,
        start_values={"time_scale": time_scale, "start_time": start},
        output=outputs(traj),
    )
    assert len(r) >= int(stop / step)
    pos, vel, acc = reference(traj, r["time"], time_scale, start)
    for i, a in enumerate(traj.axes):
        assert np.abs(r[f"{a}.pos"] - pos[:, i]).max() <= 1e-9
        assert np.abs(r[f"{a}.vel"] - vel[:, i]).max() <= 1e-9
        assert np.abs(r[f"{a}.acc"] - acc[:, i]).max() <= 1e-9
    # the spline the FMU plays is the trajectory's (SI units, per second of robot time)
    inside = (r["time"] >= start) & (r["time"] <= start + traj.duration / time_scale)
    t_robot = traj.t0 + (r["time"][inside] - start) * time_scale
    np.testing.assert_allclose(r["x.pos"][inside], traj.position(t_robot)[:, 0], atol=1e-12)
    np.testing.assert_allclose(r["x.vel"][inside], traj.velocity(t_robot)[:, 0] * time_scale, atol=1e-9)


@needs_gcc
@pytest.mark.parametrize("version", [2, 3])
def test_fmu_layout_and_exports(fmus: tuple, version: int, tmp_path: Path) -> None:
    out = fmus[1]
    ident = f"demo_small_fmi{version}"
    with zipfile.ZipFile(out / f"{ident}.fmu") as z:
        names = set(z.namelist())
        z.extractall(tmp_path)
    folder = "linux64" if version == 2 else "x86_64-linux"
    assert {
        "modelDescription.xml",
        f"sources/{ident}.c",
        f"sources/{ident}_stubs.c",
        f"binaries/{folder}/{ident}.so",
    } <= names
    assert (version == 3) == ("sources/buildDescription.xml" in names)
    md = (tmp_path / "modelDescription.xml").read_text()
    assert 'name="time_scale"' in md and 'unit="m/s2"' in md and "emgpost" in md
    assert "static const double KNOTS0" in (tmp_path / "sources" / f"{ident}.c").read_text()
    # every function the headers declare is exported (FMI 3.0.1 requires all; FMPy binds all)
    types_h = (HEADERS / f"fmi{version}FunctionTypes.h").read_text()
    declared = {name for _, name, _ in csource.TYPEDEF.findall(types_h)}
    if shutil.which("nm"):
        nm = subprocess.run(
            ["nm", "-D", "--defined-only", str(tmp_path / "binaries" / folder / f"{ident}.so")],
            capture_output=True,
            text=True,
            check=True,
        ).stdout
        exported = {line.split()[-1] for line in nm.splitlines() if line.split()[-1].startswith(f"fmi{version}")}
        assert exported == declared
    # the shipped sources build warning-free with strict flags
    cc = subprocess.run(
        [
            "gcc",
            "-std=c99",
            "-Wall",
            "-Wextra",
            "-Wpedantic",
            "-Werror",
            "-Wno-unused-parameter",
            "-fPIC",
            "-shared",
            f"-I{HEADERS}",
            "-o",
            str(tmp_path / "x.so"),
            *(str(p) for p in (tmp_path / "sources").glob("*.c")),
            "-lm",
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    assert cc.returncode == 0, cc.stderr


@needs_gcc
@pytest.mark.parametrize("version", [2, 3])
def test_time_scale_zero_is_rejected_by_the_fmu(fmus: tuple, version: int) -> None:
    fmu = fmus[1] / f"demo_small_fmi{version}.fmu"
    with pytest.raises(FMICallException, match="ExitInitializationMode"):
        simulate_fmu(str(fmu), fmi_type="CoSimulation", stop_time=1.0, start_values={"time_scale": 0.0})


@pytest.mark.parametrize("cls", [emgpost_fmu.Fmu2, emgpost_fmu.Fmu3])
def test_no_compiler_writes_a_source_fmu_that_builds_elsewhere(
    fmus: tuple, cls: type, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    traj = fmus[0].trajectory
    monkeypatch.setenv("CC", "/nonexistent/cc")  # the compiler comes from the environment only
    with pytest.warns(EmgpostWarning, match="no C compiler.*source-only FMU"):
        (fmu,) = cls().export(traj, tmp_path, {"name": "src_only"})
    monkeypatch.delenv("CC")
    names = zipfile.ZipFile(fmu).namelist()
    assert not any(n.startswith("binaries/") for n in names) and any(n.startswith("sources/") for n in names)
    assert validate_fmu(str(fmu)) == []
    if shutil.which("cmake") is None or shutil.which("gcc") is None:
        pytest.skip("no cmake/gcc to build the source FMU with FMPy")
    # another machine builds it with FMPy's own CMake project from the sources/ folder
    unz = tmp_path / "unz"
    zipfile.ZipFile(fmu).extractall(unz)
    from fmpy.build import build_platform_binary

    (tmp_path / "build").mkdir()
    build_platform_binary(str(unz.resolve()), build_dir=str(tmp_path / "build"))
    rebuilt = shutil.make_archive(str(tmp_path / "rebuilt"), "zip", unz)
    r = simulate_fmu(
        rebuilt,
        fmi_type="CoSimulation",
        stop_time=traj.duration,
        output_interval=traj.duration / 200,
        output=outputs(traj),
    )
    pos, _, _ = reference(traj, r["time"], 1.0, 0.0)
    assert np.abs(r["y.pos"] - pos[:, 1]).max() <= 1e-9


@needs_gcc
def test_joint_trajectory_fmu_in_radians(tmp_path: Path) -> None:
    traj = joint_trajectory()
    (fmu,) = emgpost_fmu.Fmu3().export(traj, tmp_path, {})
    assert validate_fmu(str(fmu)) == []
    md = zipfile.ZipFile(fmu).read("modelDescription.xml").decode()
    assert 'name="joint1.pos"' in md and 'unit="rad/s2"' in md
    r = simulate_fmu(str(fmu), fmi_type="CoSimulation", stop_time=2.0, output_interval=0.01, output=outputs(traj))
    pos, vel, acc = reference(traj, r["time"], 1.0, 0.0)
    assert np.abs(r["joint6.acc"] - acc[:, 5]).max() <= 1e-9 and np.abs(r["joint3.vel"] - vel[:, 2]).max() <= 1e-9


def grid_law(duration: float) -> object:
    """A time law on a grid (constant ü per interval) that slows down in the middle of the path."""
    timelaw = pytest.importorskip("emgpost.engine.timelaw")
    u = np.linspace(0.0, 1.0, 41)
    sd = (1.0 + 0.6 * np.cos(2 * np.pi * u)) / duration  # du/dt
    dt = 2 * np.diff(u) / (sd[:-1] + sd[1:])
    udd = (sd[1:] ** 2 - sd[:-1] ** 2) / (2 * np.diff(u))
    return timelaw.TimeLaw(name="test-grid", t=np.concatenate([[0.0], np.cumsum(dt)]), u=u, ud=sd, udd=udd)


@needs_gcc
def test_fmu_plays_the_time_law(fmus: tuple, tmp_path: Path) -> None:
    traj = fmus[0].trajectory
    if not hasattr(traj, "law"):
        pytest.skip("this emgpost has no time laws")
    law = grid_law(traj.duration)
    timed = dataclasses.replace(traj, law=law, t1=traj.t0 + law.duration)
    for cls in (emgpost_fmu.Fmu2, emgpost_fmu.Fmu3):
        (fmu,) = cls().export(timed, tmp_path, {"name": f"law{cls.version}"})
        assert validate_fmu(str(fmu)) == []
        for time_scale in (1.0, 1.7):
            stop = timed.duration / time_scale + 0.2
            r = simulate_fmu(
                str(fmu),
                fmi_type="CoSimulation",
                stop_time=stop,
                output_interval=stop / 700,
                start_values={"time_scale": time_scale},
                output=outputs(timed),
            )
            pos, vel, acc = reference(timed, r["time"], time_scale, 0.0)
            for i, a in enumerate(timed.axes):
                assert np.abs(r[f"{a}.pos"] - pos[:, i]).max() <= 1e-9
                assert np.abs(r[f"{a}.vel"] - vel[:, i]).max() <= 1e-9
                assert np.abs(r[f"{a}.acc"] - acc[:, i]).max() <= 1e-9
            inside = r["time"] * time_scale <= timed.duration
            t_robot = timed.t0 + r["time"][inside] * time_scale
            got = np.column_stack([r[f"{a}.vel"] for a in timed.axes])[inside]
            np.testing.assert_allclose(
                got, timed.velocity(t_robot) * time_scale, atol=1e-9
            )  # the trajectory's own velocity


@needs_gcc
@pytest.mark.parametrize("law_name", ["constant-speed", "time-optimal"])
def test_fmu_plays_the_law_trajectory_json_describes(fmus: tuple, tmp_path: Path, law_name: str) -> None:
    """Under every time law the FMU plays the one mapping trajectory.json's time_mapping gives."""
    import emgpost_spline

    from ... import trajfile

    timelaw = pytest.importorskip("emgpost.engine.timelaw")
    traj = fmus[0].trajectory
    if law_name == "constant-speed":
        law = timelaw.constant_speed(traj.spline, 0.2, 1.0)
    else:
        law = timelaw.time_optimal(traj.spline, 0.25, 1.0)
    timed = dataclasses.replace(traj, law=law, t1=traj.t0 + law.duration)
    emgpost_spline.SplineJson().export(timed, tmp_path, {})
    doc = trajfile.load(tmp_path / "trajectory.json")
    assert doc["time_mapping"]["kind"] == "piecewise-quadratic" and doc["time_mapping"]["law"] == law_name
    for cls in (emgpost_fmu.Fmu2, emgpost_fmu.Fmu3):
        (fmu,) = cls().export(timed, tmp_path, {"name": f"cs{cls.version}"})
        assert validate_fmu(str(fmu)) == []
        r = simulate_fmu(
            str(fmu),
            fmi_type="CoSimulation",
            stop_time=timed.duration,
            output_interval=timed.duration / 1500,
            output=outputs(timed),
        )
        pos, vel, acc = trajfile.evaluate(doc, timed.t0 + r["time"])
        for i, a in enumerate(timed.axes):
            assert np.abs(r[f"{a}.pos"] - pos[:, i]).max() <= 1e-9
            assert np.abs(r[f"{a}.vel"] - vel[:, i]).max() <= 1e-9
            assert np.abs(r[f"{a}.acc"] - acc[:, i]).max() <= 1e-9
        # and it is the law's own motion, not the demonstration's timing: the duration is the law's
        assert abs(timed.duration - traj.demo.duration) > 1.0


def test_fmu_bad_output_and_clash(fmus: tuple, tmp_path: Path) -> None:
    traj = fmus[0].trajectory
    with pytest.raises(ExportError, match="does not exist"):
        emgpost_fmu.Fmu2().export(traj, tmp_path / "nope", {})
    (tmp_path / "x_fmi2.fmu").write_bytes(b"keep")
    with pytest.raises(ExportError, match="already exists"):
        emgpost_fmu.Fmu2().export(traj, tmp_path, {"name": "x"})
    assert (tmp_path / "x_fmi2.fmu").read_bytes() == b"keep" and sorted(p.name for p in tmp_path.iterdir()) == [
        "x_fmi2.fmu"
    ]


def test_compile_failure_is_an_export_error(fmus: tuple, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    fake = tmp_path / "badcc"
    fake.write_text("#!/bin/sh\necho 'fatal: simulated compiler failure' >&2\nexit 1\n")
    fake.chmod(0o755)
    monkeypatch.setenv("CC", str(fake))
    with pytest.raises(ExportError, match="simulated compiler failure"):
        emgpost_fmu.Fmu3().export(fmus[0].trajectory, tmp_path, {})
    assert sorted(p.name for p in tmp_path.iterdir()) == ["badcc"]


@needs_gcc
@pytest.mark.parametrize("version", [2, 3])
def test_fmu_outputs_the_fitted_orientation(version: int, tmp_path: Path) -> None:
    """A demonstration with a taught orientation: the FMU plays the fitted quaternion and its roll, pitch, yaw."""
    from emgpost.orientation import quat_to_rpy
    from emgpost.testing.synth import experiment1_demo

    from .programs import write_oriented_csv

    src = write_oriented_csv(experiment1_demo(duration=6.0, rate=100.0, seed=5), tmp_path / "oriented.csv")
    host = host_with(emgpost_fmu)
    res = pipeline.run(
        pipeline.Job(input=src, out=tmp_path / "o", options=pipeline.JobOptions(exporters=(f"fmu{version}",))),
        host,
        progress=lambda _m: None,
    )
    traj = res.trajectory
    assert traj.orientation is not None
    fmu = tmp_path / "o" / f"oriented_fmi{version}.fmu"
    assert validate_fmu(str(fmu)) == []
    names = [f"orientation.{c}" for c in ("qx", "qy", "qz", "qw", "roll", "pitch", "yaw")]
    r = simulate_fmu(
        str(fmu),
        fmi_type="CoSimulation",
        start_time=0.0,
        stop_time=traj.duration,
        output_interval=traj.duration / 499,
        output=names,
    )
    t_robot = traj.t0 + r["time"]
    q = traj.quaternion(t_robot)
    got = np.column_stack([r[n] for n in names[:4]])
    np.testing.assert_allclose(got, q, atol=1e-12)
    rpy = np.column_stack([r[n] for n in names[4:]])
    np.testing.assert_allclose(rpy, quat_to_rpy(q), atol=1e-11)
    assert np.ptp(rpy[:, 2]) > 0.5  # the orientation really turns (the demo's yaw sweeps)
    xml = zipfile.ZipFile(tmp_path / "o" / f"oriented_fmi{version}.fmu").read("modelDescription.xml").decode()
    assert 'name="orientation.yaw"' in xml and "Rz(yaw) Ry(pitch) Rx(roll)" in xml


@needs_gcc
@pytest.mark.parametrize("version", [2, 3])
def test_position_only_fmu_has_no_orientation_outputs(fmus: tuple, version: int) -> None:
    xml = zipfile.ZipFile(fmus[1] / f"demo_small_fmi{version}.fmu").read("modelDescription.xml").decode()
    assert "orientation." not in xml and fmus[0].trajectory.orientation is None
