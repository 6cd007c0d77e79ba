"""What the rosbag and mcap reader tests share: the readers, the third-party folders, the round-trip check."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

import emgpost_ros.mcap
import emgpost_ros.rosbag
from emgpost.errors import InputError
from emgpost.testing import bagfixtures as bf
from emgpost.testing.synth import SyntheticDemo
from emgpost.types import Demonstration, EmgStream

from ...conftest import SHARED

THIRD = SHARED / "fixtures" / "third_party"
ROSBAGS = THIRD / "ros-bags"
CONFORMANCE = THIRD / "mcap-conformance"
needs_shared = pytest.mark.skipif(
    not (ROSBAGS.is_dir() and CONFORMANCE.is_dir()), reason="../shared/fixtures/third_party is absent"
)

ROSBAG = emgpost_ros.rosbag.RosbagReader()
MCAP = emgpost_ros.mcap.McapReader()


def reader_for(fmt: str) -> Any:
    return MCAP if fmt.startswith("mcap") else ROSBAG


def assert_same_demo(d: Demonstration, demo: SyntheticDemo, emg: EmgStream | None) -> None:
    assert isinstance(d, Demonstration) and d.kind == "cartesian" and d.axes == ("x", "y", "z")
    np.testing.assert_array_equal(d.t, demo.t - demo.t[0])
    np.testing.assert_array_equal(d.q, demo.q)
    np.testing.assert_array_equal(d.quat, bf.demo_quaternion(demo.t))
    np.testing.assert_allclose(d.sigma, demo.sigma, rtol=0, atol=6e-8)  # float32 on the wire
    np.testing.assert_array_equal(d.sigma, demo.sigma.astype(np.float32).astype(np.float64))
    if emg is not None:
        assert d.emg is not None and d.emg.channels == emg.channels
        np.testing.assert_array_equal(d.emg.x, emg.x)
        np.testing.assert_allclose(d.emg.t, emg.t, rtol=0, atol=1e-9)


def collected(path: Path, bulk: bool, monkeypatch: pytest.MonkeyPatch) -> dict[str, Any] | str:
    """What RosbagSource.collect gives for every topic (or the error), with or without emgpost_ros.bulk."""
    monkeypatch.setattr(emgpost_ros.rosbag, "FAST_READ", bulk)
    try:
        with emgpost_ros.rosbag.RosbagSource(path) as source:
            topics = sorted(source.topics())
            sets = source.collect(topics)
            notes = list(source.notes)
    except InputError as exc:
        return str(exc)
    return {
        "notes": notes,
        **{t: (ms.msgtype, ms.log_ns.tolist(), list(ms.raws), ms.wire, ms.typename) for t, ms in sets.items()},
    }
