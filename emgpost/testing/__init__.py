"""pytest plugin for emgpost plugin authors (registered as ``pytest11``).

Fixtures:

- ``emgpost_host``: the plugin host built from the installed entry points;
- ``reference_demo``: a small seeded synthetic demonstration (8 s, 100 Hz,
  3-D, stiffness high at welding points), as a ``Demonstration``;
- ``reference_demo_csv``: the same written as a CSV file in ``tmp_path``;
- ``reference_trajectory``: a verified ``Trajectory`` fitted to it.

Contract classes (defined in :mod:`emgpost.testing.contracts`, re-exported
here): subclass one in your plugin's test module and set the object under
test as a class attribute; every ``test_*`` method then checks one promise
of the contract in ``emgpost.contracts``::

    from emgpost.testing import ExporterContract
    from emgpost_fanuc import FanucLsExporter

    class TestFanuc(ExporterContract):
        exporter = FanucLsExporter()

The first-party plugins run the same classes in emgpost's own test suite.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from emgpost.testing.contracts import (
    PARSERS,
    ConstraintSetContract,
    ExporterContract,
    MapperContract,
    ReaderContract,
    SolverContract,
    output_pattern_matches,
)
from emgpost.types import Demonstration

__all__ = [
    "PARSERS", "ConstraintSetContract", "ExporterContract", "MapperContract", "ReaderContract", "SolverContract",
    "emgpost_host", "output_pattern_matches", "reference_demo", "reference_demo_csv", "reference_trajectory",
]


def _reference() -> Demonstration:
    from emgpost.testing.synth import experiment1_demo

    d = experiment1_demo(duration=8.0, rate=100.0, seed=5)
    return Demonstration(t=d.t, q=d.q, axes=("x", "y", "z"), sigma=d.sigma)


@pytest.fixture(scope="session")
def emgpost_host() -> Any:
    """The plugin host from the installed entry points (as the CLI builds it)."""
    from emgpost.run import plugins

    return plugins.load()


@pytest.fixture(scope="session")
def reference_demo() -> Demonstration:
    """8 s at 100 Hz of the synthetic experiment-1 demonstration (seed 5)."""
    return _reference()


@pytest.fixture
def reference_demo_csv(tmp_path: Path) -> Path:
    """``reference_demo`` as ``t,x,y,z,sigma`` CSV."""
    from emgpost.testing.synth import experiment1_demo, write_csv

    path = tmp_path / "reference.csv"
    write_csv(experiment1_demo(duration=8.0, rate=100.0, seed=5), path)
    return path


@pytest.fixture(scope="session")
def reference_trajectory(emgpost_host: Any, tmp_path_factory: pytest.TempPathFactory) -> Any:
    """A verified trajectory of the reference demonstration (box constraints, default solver)."""
    from emgpost.run import pipeline
    from emgpost.testing.synth import experiment1_demo, write_csv

    src = tmp_path_factory.mktemp("emgpost-ref") / "reference.csv"
    write_csv(experiment1_demo(duration=8.0, rate=100.0, seed=5), src)
    job = pipeline.Job(input=src, out=src.parent / "out", options=pipeline.JobOptions(constraints="box", exporters=()))
    return pipeline.run(job, emgpost_host, progress=lambda _m: None).trajectory
