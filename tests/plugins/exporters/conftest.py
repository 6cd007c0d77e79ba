"""The robot-program fixtures: the host with the robot exporters, and one job with a known orientation."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import emgpost_robots
from emgpost.run import pipeline, plugins
from emgpost.testing.synth import experiment1_demo

from .programs import ALL, host_with, known_rotation, run


@pytest.fixture(scope="session")
def rhost() -> plugins.Host:
    return host_with(emgpost_robots)


@pytest.fixture(scope="session")
def oriented_csv(tmp_path_factory: pytest.TempPathFactory) -> Path:
    demo = experiment1_demo(duration=8.0, rate=100.0, seed=5)
    quat = known_rotation(demo.q).as_quat()
    path = tmp_path_factory.mktemp("ori") / "oriented.csv"
    data = np.column_stack([demo.t, demo.q, quat, demo.sigma])
    with path.open("w") as fh:
        fh.write("# synthetic demo with a known orientation\nt,x,y,z,qx,qy,qz,qw,sigma\n")
        np.savetxt(fh, data, fmt="%.12f", delimiter=",")
    return path


@pytest.fixture(scope="session")
def oriented(
    rhost: plugins.Host, oriented_csv: Path, tmp_path_factory: pytest.TempPathFactory
) -> tuple[pipeline.JobResult, Path]:
    out = tmp_path_factory.mktemp("prog") / "out"
    return run(rhost, oriented_csv, out, ALL), out
