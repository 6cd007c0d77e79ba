"""pytest plugin for emgpost plugin authors (registered as ``pytest11``: :mod:`emgpost.testing.plugin`).

The package itself imports without pytest, so its demo generators (:mod:`emgpost.testing.synth`,
``synth_emg``, ``synth6d``, ``bagfixtures``) work in any install; the contract classes and fixtures below
are loaded from it on first use, and need pytest.

Fixtures:

- ``emgpost_host``: the plugin host built from the installed entry points;
- ``reference_demo``: a small seeded synthetic demonstration (8 s, 100 Hz,
  3-D, stiffness high at welding points), as a ``Demonstration``;
- ``reference_demo_csv``: the same written as a CSV file in ``tmp_path``;
- ``reference_trajectory``: a verified ``Trajectory`` fitted to it;
- ``reference_joint_demo`` and ``reference_joint_trajectory``: the same
  for a 6-joint demonstration (8 s, 100 Hz, radians).

Contract classes (defined in :mod:`emgpost.testing.contracts`, and
``ProgramExporterContract`` in :mod:`emgpost.testing.programcontract`, re-exported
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

from typing import TYPE_CHECKING

from emgpost import lazy

if TYPE_CHECKING:  # for the type checker; at run time each name is imported on first use (they import pytest)
    from emgpost.testing.contracts import (
        PARSERS,
        ConstraintSetContract,
        ExporterContract,
        MapperContract,
        ReaderContract,
        SolverContract,
        output_pattern_matches,
    )
    from emgpost.testing.plugin import (
        emgpost_host,
        reference_demo,
        reference_demo_csv,
        reference_joint_demo,
        reference_joint_trajectory,
        reference_trajectory,
    )
    from emgpost.testing.programcontract import ProgramExporterContract
    from emgpost.testing.robotcontract import RobotModelContract

__all__ = [
    "PARSERS",
    "ConstraintSetContract",
    "ExporterContract",
    "MapperContract",
    "ProgramExporterContract",
    "ReaderContract",
    "RobotModelContract",
    "SolverContract",
    "emgpost_host",
    "output_pattern_matches",
    "reference_demo",
    "reference_demo_csv",
    "reference_joint_demo",
    "reference_joint_trajectory",
    "reference_trajectory",
]


def _needs_pytest(name: str, exc: ModuleNotFoundError) -> Exception | None:
    if exc.name != "pytest":
        return None
    return ImportError(
        f"emgpost.testing.{name} needs pytest (pip install pytest); the demo generators "
        "(emgpost.testing.synth, ...) do not"
    )


# each name above from the first of these that has it, imported on first access (all of them import pytest)
__getattr__, __dir__ = lazy.exports(
    globals(),
    (
        "emgpost.testing.plugin",
        "emgpost.testing.contracts",
        "emgpost.testing.robotcontract",
        "emgpost.testing.programcontract",
    ),
    missing=_needs_pytest,
)
