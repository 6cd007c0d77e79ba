"""The first-party plugins keep the contracts that emgpost.testing gives plugin authors.

One test class per registered object, built from the live registry, so a
plugin is held to its contract the day it is installed.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from emgpost.testing.bagfixtures import write_demo
from emgpost.testing.synth import experiment1_demo, write_csv
from emgpost.testing import ConstraintSetContract, ExporterContract, MapperContract, ReaderContract, SolverContract

from .conftest import live_host

SAMPLES = {  # reader name -> how to write a valid input of its format
    "csv": lambda d: write_csv(experiment1_demo(duration=4.0, rate=100.0, seed=2), d / "demo.csv") or d / "demo.csv",
    "rosbag": lambda d: write_demo(experiment1_demo(duration=4.0, rate=100.0, seed=2), d / "demo.bag", "ros1"),
    "mcap": lambda d: write_demo(experiment1_demo(duration=4.0, rate=100.0, seed=2), d / "demo.mcap", "mcap-json"),
}
CLOCKED = {"csv": False, "rosbag": True, "mcap": True}  # a CSV has no clock; bags stamp every message

_reg = live_host().registry
for _name, _obj in sorted(_reg.readers.items()):
    if _name in SAMPLES:
        def _sample(self: object, tmp_path: Path, _make=SAMPLES[_name]) -> Path:  # noqa: ANN001
            return Path(_make(tmp_path))

        globals()[f"TestReader_{_name}"] = type(
            f"TestReader_{_name}", (ReaderContract,), {"reader": _obj, "clocked": CLOCKED.get(_name), "sample_input": pytest.fixture(_sample)}
        )
for _name, _obj in sorted(_reg.mappers.items()):
    globals()[f"TestMapper_{_name}"] = type(f"TestMapper_{_name}", (MapperContract,), {"mapper": _obj})
for _name, _obj in sorted(_reg.constraint_sets.items()):
    globals()[f"TestConstraintSet_{_name}"] = type(f"TestConstraintSet_{_name}", (ConstraintSetContract,), {"constraint_set": _obj})
for _name, _obj in sorted(_reg.solvers.items()):
    globals()[f"TestSolver_{_name}"] = type(f"TestSolver_{_name}", (SolverContract,), {"solver": _obj})
for _name, _obj in sorted(_reg.exporters.items()):
    globals()[f"TestExporter_{_name.replace('-', '_')}"] = type(f"TestExporter_{_name}", (ExporterContract,), {"exporter": _obj})


def test_every_registered_reader_has_a_sample() -> None:
    missing = sorted(set(_reg.readers) - set(SAMPLES))
    assert not missing, f"add a sample input for reader(s) {missing} so their contract runs"
