"""The via points are held to every sample's margins on the path as printed, not only on the unrounded one.

Where the tool stands still and turns, the chords split into segments a few µm long. Printing the points to 1 µm then
moves where a sample's image falls along such a segment by a good part of it, and the orientation slerped there with
it: on the demo below the certificate of the written KRL program (and of the RAPID and URScript ones) found
orientations up to 2.8 mrad outside their tolerance, which the planner, checking the unrounded points, had passed.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from emgpost.errors import ExportError
from emgpost.export import paths, program, robot, viapoints
from emgpost.jobs import pipeline, plugins
from emgpost.testing.bagfixtures import demo_quaternion
from emgpost.testing.synth import experiment1_demo

HOST = plugins.load()
PROGRAMS = ("krl", "rapid", "urscript")
MODELS = {"krl": "interpolating", "rapid": "blended-lines", "urscript": "blended-lines"}


def oriented_csv(path: Path, duration: float, rate: float, seed: int) -> Path:
    """experiment1_demo whose tool turns all along, through the stops too (bagfixtures' wobble)."""
    demo = experiment1_demo(duration=duration, rate=rate, seed=seed)
    with path.open("w") as fh:
        fh.write("t,x,y,z,qx,qy,qz,qw,sigma\n")
        data = np.column_stack([demo.t, demo.q, demo_quaternion(demo.t), demo.sigma])
        np.savetxt(fh, data, fmt="%.12f", delimiter=",")
    return path


@pytest.fixture(scope="module")
def turning(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """20 s at 1 kHz, fitted below with a tight orientation tolerance."""
    return oriented_csv(tmp_path_factory.mktemp("turning") / "turning.csv", 20.0, 1000.0, 9)


def options(*exporters: str) -> pipeline.JobOptions:
    return pipeline.JobOptions(
        exporters=exporters, orientation_rho_min=math.radians(0.05), orientation_rho_max=math.radians(0.25)
    )


def test_every_program_of_a_turning_stop_is_certified(turning: Path, tmp_path: Path) -> None:
    res = pipeline.run(
        pipeline.Job(input=turning, out=tmp_path, options=options(*PROGRAMS)), HOST, progress=lambda _m: None
    )
    certs = res.manifest["programs"]["certificates"]
    for name in PROGRAMS:
        assert certs[name]["passed"], name
        assert certs[name]["worst_orientation_margin_rad"] >= 0.0, name
        assert (tmp_path / certs[name]["files"][0]).is_file()


def plan(traj: Any, name: str) -> viapoints.ViaPoints:
    """The plan the exporter ``name`` makes (its path model, the common options' defaults, the fitted orientation)."""
    return program.plan(
        traj,
        model=MODELS[name],
        chord_share=robot.CHORD_SHARE,
        blend_cap=None,
        resolution=robot.RESOLUTION,
        quat=robot.fitted_orientation(traj, traj.u),
    )


@pytest.mark.parametrize("name", PROGRAMS)
def test_the_plan_keeps_its_margins_on_the_printed_points(turning: Path, tmp_path: Path, name: str) -> None:
    job = pipeline.Job(input=turning, out=tmp_path, options=options(name))
    traj = pipeline.compute(job, HOST, lambda _m: None, input_sha=lambda: "", env=dict).trajectory
    vp = plan(traj, name)
    dm = vp.demands
    assert dm.grid == robot.RESOLUTION and dm.req_o is not None
    on_grid = viapoints.printed(vp.path, dm.grid)
    moved = np.abs(on_grid.points - vp.points).max(axis=1)
    assert 0 < moved.max() <= 0.5 * dm.grid * (1 + 1e-9)
    chk = paths.check(on_grid, dm.cons, dm.pos, dm.u, dm.ocons)
    assert chk.orientation is not None
    assert np.all(chk.position >= dm.req - dm.res)
    assert np.all(chk.orientation >= dm.req_o)
    # the hard part is there: some segment is shorter than 20 print steps
    assert np.linalg.norm(np.diff(vp.points, axis=0), axis=1).min() < 20 * dm.grid


def test_where_no_printed_program_holds_the_plan_says_why_and_the_certificate_refuses(tmp_path: Path) -> None:
    # the tool creeps (< 0.5 µm a sample) while it turns 0.4 mrad a sample, next to a sample with 0.12 mrad of
    # orientation to spare: wherever the 1 µm rounding puts its image on its segment, the orientation there is off
    csv = oriented_csv(tmp_path / "creeping.csv", 10.0, 250.0, 12)
    job = pipeline.Job(input=csv, out=tmp_path / "out", options=options("rapid"))
    traj = pipeline.compute(job, HOST, lambda _m: None, input_sha=lambda: "", env=dict).trajectory
    assert plan(traj, "rapid").notes == (viapoints.CREEPING,)
    with pytest.raises(ExportError, match=r"rapid: .*the orientation at sample \d+ .* outside its tolerance"):
        pipeline.run(job, HOST, progress=lambda _m: None)
    assert not list((tmp_path / "out").glob("*.mod"))
