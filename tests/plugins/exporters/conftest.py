"""The robot-program fixtures: the host with the robot exporters, and one job with a known orientation."""

from __future__ import annotations

from pathlib import Path

import pytest

import emgpost_robots
from emgpost.jobs import pipeline, plugins
from emgpost.testing.synth import experiment1_demo

from .programs import ALL, host_with, run, write_oriented_csv


@pytest.fixture(scope="session")
def rhost() -> plugins.Host:
    return host_with(emgpost_robots)


@pytest.fixture(scope="session")
def oriented_csv(tmp_path_factory: pytest.TempPathFactory) -> Path:
    demo = experiment1_demo(duration=8.0, rate=100.0, seed=5)
    path = tmp_path_factory.mktemp("ori") / "oriented.csv"
    return write_oriented_csv(demo, path, "synthetic demo with a known orientation")


@pytest.fixture(scope="session")
def oriented(
    rhost: plugins.Host, oriented_csv: Path, tmp_path_factory: pytest.TempPathFactory
) -> tuple[pipeline.JobResult, Path]:
    out = tmp_path_factory.mktemp("prog") / "out"
    return run(rhost, oriented_csv, out, ALL), out
