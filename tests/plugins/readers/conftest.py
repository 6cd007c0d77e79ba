"""The synthetic demonstration the bag reader tests write in every format (emgpost.testing.bagfixtures)."""

from __future__ import annotations

from pathlib import Path

import pytest

from emgpost.testing import bagfixtures as bf
from emgpost.testing.synth import SyntheticDemo, experiment1_demo
from emgpost.types import EmgStream


@pytest.fixture(scope="session")
def demo() -> SyntheticDemo:
    return experiment1_demo(duration=3.0, rate=100.0, seed=11)


@pytest.fixture(scope="session")
def emg(demo: SyntheticDemo) -> EmgStream:
    return bf.synthetic_emg(demo, rate=1000.0, channels=8, seed=11)


@pytest.fixture(scope="session")
def files(tmp_path_factory: pytest.TempPathFactory, demo: SyntheticDemo, emg: EmgStream) -> dict[str, Path]:
    """The demo with raw EMG and an MVC recording in every format."""
    folder = tmp_path_factory.mktemp("bags")
    mvc = bf.synthetic_emg(demo, rate=500.0, channels=8, seed=12)
    return {
        fmt: bf.write_demo(demo, folder / f"demo-{fmt}{bf.SUFFIX[fmt]}", fmt, emg=emg, mvc=mvc) for fmt in bf.FORMATS
    }
