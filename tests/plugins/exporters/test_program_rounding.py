"""The via points are held to every sample's margins on the path as printed, not only on the unrounded one.

Where the tool stands still and turns, the chords split into segments a few µm long. Printing the points to 1 µm then
moves where a sample's image falls along such a segment by a good part of it, and the orientation slerped there with
it: on the demo below the certificate of the written KRL program (and of the RAPID and URScript ones) found
orientations up to 2.8 mrad outside their tolerance, which the planner, checking the unrounded points, had passed.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from emgpost.export import paths, program, robot, viapoints
from emgpost.jobs import pipeline, plugins
from emgpost.testing.bagfixtures import demo_quaternion
from emgpost.testing.synth import experiment1_demo

HOST = plugins.load()
PROGRAMS = ("krl", "rapid", "urscript")
MODELS = {"krl": "interpolating", "rapid": "blended-lines", "urscript": "blended-lines"}


@pytest.fixture(scope="module")
def turning(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """20 s at 1 kHz whose tool turns through the stops (bagfixtures' wobble), with a tight orientation tolerance."""
    demo = experiment1_demo(duration=20.0, rate=1000.0, seed=9)
    path = tmp_path_factory.mktemp("turning") / "turning.csv"
    with path.open("w") as fh:
        fh.write("t,x,y,z,qx,qy,qz,qw,sigma\n")
        data = np.column_stack([demo.t, demo.q, demo_quaternion(demo.t), demo.sigma])
        np.savetxt(fh, data, fmt="%.12f", delimiter=",")
    return path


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


@pytest.mark.parametrize("name", PROGRAMS)
def test_the_plan_keeps_its_margins_on_the_printed_points(turning: Path, tmp_path: Path, name: str) -> None:
    job = pipeline.Job(input=turning, out=tmp_path, options=options(name))
    traj = pipeline.compute(job, HOST, lambda _m: None, input_sha=lambda: "", env=dict).trajectory
    vp = program.plan(
        traj,
        model=MODELS[name],
        chord_share=robot.CHORD_SHARE,
        blend_cap=None,
        resolution=robot.RESOLUTION,
        quat=robot.fitted_orientation(traj, traj.u),
    )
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
