"""IK along a long path: the second level of keys gives the same joint path as the sequential keys alone.

The real Panda model of example-robot-data through Pinocchio; the path is FK of a known joint path, so the
solution is known too. The key counts are lowered so that a 6000-sample path is "long" (its sequential keys
are 60 samples apart, more than ``KEY_STEP``), as a 10 min demonstration at 1 kHz is with the real counts.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from emgpost.engine import kinematics, robot
from emgpost.jobs import plugins

REGISTRY = plugins.load(environ={}).registry


def chain_of(name: str) -> kinematics.Chain:
    return kinematics.load(REGISTRY.get("robot", name).describe())


@pytest.fixture(scope="module")
def panda() -> kinematics.Chain:
    return chain_of("panda")


def path(chain: kinematics.Chain, n: int) -> tuple[np.ndarray, np.ndarray, robot.Targets]:
    u = np.linspace(0.0, 1.0, n)
    s = 0.5 - 0.5 * np.cos(2 * math.pi * 3 * u)
    step = np.array([0.5, 0.3, -0.3, 0.4, 0.3, -0.3, 0.4])[: chain.dof]
    q = chain.home + np.outer(s, step) + 0.05 * np.sin(40 * u)[:, None]
    p, r, _ = kinematics.fk_pinocchio(chain, q)
    return u, q, robot.Targets(p, r)


@pytest.mark.parametrize(("name", "same"), [("ur5", 1e-10), ("panda", 1e-6)])
def test_second_level_keys_solve_the_same_path(name: str, same: float, monkeypatch: pytest.MonkeyPatch) -> None:
    """The same joints: to 1e-10 rad on the 6-axis UR5, whose IK solutions are isolated (and are the path's own);
    on the 7-axis Panda the same poses, and joints within 1e-6 rad of each other on the self-motion the branch
    from the home reaches (not the generating path's elbow: a redundant arm's IK has a manifold of solutions)."""
    panda = chain_of(name)
    u, q_true, tg = path(panda, 6000)
    monkeypatch.setattr(robot, "MAX_KEYS", 100)
    monkeypatch.setattr(robot, "KEY_STEP", 10**9)  # the sequential keys alone seed every point
    q_keys, _ = robot.along(panda, u, tg, panda.home)
    calls: list[int] = []
    real = robot.converge

    def counted(chain: kinematics.Chain, q: np.ndarray, targets: robot.Targets, **kw: object) -> robot.Reached:
        calls.append(len(q))
        return real(chain, q, targets, **kw)  # type: ignore[arg-type]

    monkeypatch.setattr(robot, "converge", counted)
    monkeypatch.setattr(robot, "KEY_STEP", 30)
    q_two, interp = robot.along(panda, u, tg, panda.home)
    assert calls == [200, 6000]  # a second level of 6000 / 30 keys, converged at once, then every sample
    assert np.abs(q_two - q_keys).max() < same
    if name == "ur5":
        assert np.abs(q_two - q_true).max() < same
    # the interpolant is that of the second level: the seed of the grid and the time law
    assert np.abs(interp(u) - q_two).max() < np.abs(CubicSpline(u[::60], q_two[::60], axis=0)(u) - q_two).max()
    at = robot.reached(panda, q_two, tg)
    assert at.residual_m.max() < 1e-10 and at.residual_rad is not None and at.residual_rad.max() < 1e-10


def test_a_short_path_keeps_its_keys(panda: kinematics.Chain) -> None:
    """Up to MAX_KEYS x KEY_STEP samples the sequential keys are at most KEY_STEP apart: no second level."""
    n = robot.MAX_KEYS * robot.KEY_STEP
    assert len(robot.keys_of(n)) == robot.MAX_KEYS
    assert len(robot.keys_of(n, max(robot.MAX_KEYS, -(-n // robot.KEY_STEP)))) == robot.MAX_KEYS
    assert len(robot.keys_of(10 * n, -(-10 * n // robot.KEY_STEP))) == 10 * robot.MAX_KEYS


@pytest.mark.parametrize("n", [3, 4, 100, robot.BLOCK - 1, robot.BLOCK + 1, robot.BLOCK + 2, 2 * robot.BLOCK + 3])
def test_blocked_rates_are_those_of_one_pass(n: int) -> None:
    """q̇ and q̈ block by block equal numpy's second-order differences over the whole path, bit for bit, on an
    uneven clock; with ``still_zero`` a held instant (two samples at one time) gives zero, not inf or NaN."""
    rng = np.random.default_rng(n)
    t = np.cumsum(rng.uniform(0.5, 1.5, n)) * 1e-3
    q = rng.normal(size=(n, 7))
    qd = np.gradient(q, t, axis=0, edge_order=2)
    qdd = np.gradient(qd, t, axis=0, edge_order=2)
    got = robot.derivatives(q, t)
    assert np.array_equal(got[0], qd) and np.array_equal(got[1], qdd)
    t[n // 2] = t[n // 2 - 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        qd = np.gradient(q, t, axis=0, edge_order=2)
        qdd = np.gradient(qd, t, axis=0, edge_order=2)
    assert not np.isfinite(qdd).all()
    got = robot.derivatives(q, t, still_zero=True)
    assert np.array_equal(got[0], np.where(np.isfinite(qd), qd, 0.0))
    assert np.array_equal(got[1], np.where(np.isfinite(qdd), qdd, 0.0))
