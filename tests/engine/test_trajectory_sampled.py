"""Trajectory.sampled (what samples-csv writes) and Trajectory.motion (what the metrics read) are each of the
trajectory's own methods bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from emgpost import api
from emgpost.testing.synth import experiment1_demo


@pytest.mark.parametrize(
    "law",
    [
        {},
        {"time_law": "constant-speed", "speed": 0.1, "accel": 0.5},
        {"time_law": "time-optimal", "vmax": 0.25, "amax": 1.0},
    ],
)
def test_sampled_is_every_method_bit_for_bit(law: dict[str, object]) -> None:
    demo = experiment1_demo(duration=4.0, rate=100.0, seed=5)
    angle = np.linspace(0.0, 0.6, demo.t.size)
    quats = np.column_stack([np.zeros_like(angle), np.sin(angle / 2), np.zeros_like(angle), np.cos(angle / 2)])
    traj = api.fit(demo.t, demo.q, demo.sigma, quaternions=quats, **law).trajectory
    assert traj.orientation is not None
    t = traj.times(250.0)
    position, velocity, acceleration, rho, quat = traj.sampled(t)
    assert np.array_equal(position, traj.position(t))
    assert np.array_equal(velocity, traj.velocity(t))
    assert np.array_equal(acceleration, traj.acceleration(t))
    assert np.array_equal(rho, traj.tolerance_at(t))
    assert quat is not None and np.array_equal(quat, traj.quaternion(t))
    assert np.abs(acceleration).max() > 0  # a motion, not a constant
    moved = traj.motion(t)
    own = (traj.position(t), traj.velocity(t), traj.acceleration(t), traj.jerk(t))
    assert all(np.array_equal(a, b) for a, b in zip(moved, own, strict=True))
    assert np.abs(moved[3]).max() > 0


def test_sampled_without_orientation_has_no_quaternion() -> None:
    demo = experiment1_demo(duration=3.0, rate=100.0, seed=2)
    traj = api.fit(demo.t, demo.q, demo.sigma).trajectory
    t = traj.times(None)
    position, velocity, _, _, quat = traj.sampled(t)
    assert quat is None and traj.quaternion(t) is None
    assert np.array_equal(position, traj.position(t)) and np.array_equal(velocity, traj.velocity(t))
