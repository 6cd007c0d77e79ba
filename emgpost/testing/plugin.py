"""The pytest plugin of :mod:`emgpost.testing` (the ``pytest11`` entry point ``emgpost``): its fixtures.

It lives apart from the package's ``__init__`` so ``emgpost.testing.synth`` and the other demo generators
import without pytest (a wheel user's ``emgpost example`` and scripts need no test tools).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from emgpost.hookspecs import hookimpl
from emgpost.types import Demonstration, ReaderCapabilities


def _reference() -> Demonstration:
    from emgpost.testing.synth import experiment1_demo

    d = experiment1_demo(duration=8.0, rate=100.0, seed=5)
    return Demonstration(t=d.t, q=d.q, axes=("x", "y", "z"), sigma=d.sigma)


def _reference_joints(source: Path | None = None) -> Demonstration:
    t = np.arange(800) / 100.0
    q = np.column_stack(
        [0.4 * np.sin(2 * np.pi * t / 8 + k) + 0.05 * np.sin(2 * np.pi * (k + 1) * t / 4) for k in range(6)]
    )
    return Demonstration(
        t=t,
        q=q,
        axes=tuple(f"joint_{k + 1}" for k in range(6)),
        kind="joint",
        sigma=0.5 + 0.4 * np.sin(2 * np.pi * t / 4),
        source=source,
    )


class _ReferenceJoints:
    """A reader of the reference joint demonstration, for a job that fits it (any ``*.reference-joints`` path)."""

    name = "reference-joints"
    capabilities = ReaderCapabilities(
        suffixes=(".reference-joints",), description="emgpost.testing's 6-joint demonstration"
    )

    def can_read(self, path: Path) -> bool:
        return path.suffix == ".reference-joints"

    def read(self, path: Path, options: Any) -> Demonstration:
        return _reference_joints(path)


class _ReferenceJointsPlugin:
    @hookimpl
    def register_readers(self, register: Any) -> None:
        register(_ReferenceJoints())


@pytest.fixture(scope="session")
def emgpost_host() -> Any:
    """The plugin host from the installed entry points (as the CLI builds it)."""
    from emgpost.jobs import plugins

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
    from emgpost.job import Job, JobOptions
    from emgpost.jobs import pipeline
    from emgpost.testing.synth import experiment1_demo, write_csv

    src = tmp_path_factory.mktemp("emgpost-ref") / "reference.csv"
    write_csv(experiment1_demo(duration=8.0, rate=100.0, seed=5), src)
    job = Job(input=src, out=src.parent / "out", options=JobOptions(constraints="box", exporters=()))
    return pipeline.run(job, emgpost_host, progress=lambda _m: None).trajectory


@pytest.fixture(scope="session")
def reference_joint_demo() -> Demonstration:
    """6 joints [rad], 8 s at 100 Hz: offset sines with a faster ripple, σ oscillating in [0.1, 0.9]."""
    return _reference_joints()


@pytest.fixture(scope="session")
def reference_joint_trajectory(tmp_path_factory: pytest.TempPathFactory) -> Any:
    """A verified trajectory of ``reference_joint_demo`` (box constraints, default solver, joint tolerances)."""
    from emgpost.job import Job, JobOptions
    from emgpost.jobs import pipeline, plugins

    host = plugins.load(modules=[_ReferenceJointsPlugin()])  # its own host: the session's registry stays as installed
    src = tmp_path_factory.mktemp("emgpost-ref-joints") / "reference.reference-joints"
    src.write_text("")
    job = Job(input=src, out=src.parent / "out", options=JobOptions(exporters=()))
    return pipeline.run(job, host, progress=lambda _m: None).trajectory
