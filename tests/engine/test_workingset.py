"""The working set for an active-set backend: each round starts where its rows hold, and inactive rows go."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from emgpost import problem
from emgpost.engine import search as fit
from emgpost.engine import solve
from emgpost.engine.workingset import feasible_start
from emgpost.jobs.plugins import Host
from emgpost.testing.synth import experiment1_demo
from emgpost.types import ConeSpec, ConicProblem, Demonstration, ToleranceProfile


def _rows_problem(a: np.ndarray, b: np.ndarray, zero_rows: int = 0) -> ConicProblem:
    cones = (ConeSpec(kind="zero", dim=zero_rows),) if zero_rows else ()
    return ConicProblem(
        P=sp.csc_matrix(np.eye(a.shape[1])),
        c=np.zeros(a.shape[1]),
        A=sp.csc_matrix(a),
        b=b,
        cones=(*cones, ConeSpec(kind="nonneg", dim=a.shape[0] - zero_rows)),
    )


def test_feasible_start_is_the_first_point_of_the_segment_that_meets_every_row() -> None:
    rng = np.random.default_rng(4)
    a = rng.normal(size=(200, 6))
    inside = rng.normal(size=6)
    b = a @ inside + rng.uniform(0.01, 1.0, 200)  # inside meets every row with room to spare
    prob = _rows_problem(a, b)
    x0 = inside + 3.0 * rng.normal(size=6)  # violates some rows
    assert np.any(b - a @ x0 < 0)
    got = feasible_start(prob, x0, inside)
    assert np.all(b - a @ got >= -1e-12)  # every row met
    t = np.linalg.norm(got - x0) / np.linalg.norm(inside - x0)
    np.testing.assert_allclose(got, x0 + t * (inside - x0), atol=1e-12)  # on the segment
    assert 0 < t < 1 and np.min(b - a @ got) == pytest.approx(0.0, abs=1e-12)  # no further than needed: one row tight
    ok = inside + 0.001 * (x0 - inside)
    assert np.array_equal(feasible_start(prob, ok, inside), ok)  # a start that meets every row stays where it is


def test_feasible_start_leaves_equality_rows_to_the_backend() -> None:
    a = np.array([[1.0, 1.0], [-1.0, 0.0]])  # x0 + x1 = 5 (never met by moving along the segment), -x0 <= -1
    prob = _rows_problem(a, np.array([5.0, -1.0]), zero_rows=1)
    got = feasible_start(prob, np.array([0.0, 0.0]), np.array([2.0, 0.0]))
    np.testing.assert_allclose(got, [1.0, 0.0])  # moved only for the inequality


def test_active_set_backend_holds_only_the_active_rows_and_reaches_clarabels_optimum(host: Host) -> None:
    # a tight box on a long demo: most rows the rounds add are inactive at the optimum, and they are dropped
    synth = experiment1_demo(duration=20.0, rate=250.0, seed=3)
    demo = Demonstration(t=synth.t, q=synth.q, axes=("x", "y", "z"), sigma=synth.sigma)
    u, w = fit.sample_parameters(demo.t), np.ones(demo.n)
    rho = host.registry.mappers["linear"].map(demo.sigma, 0.001, 0.005, {})
    rows = host.registry.constraint_sets["box"].rows(demo, u, ToleranceProfile(rho=rho), {}).blocks
    blocks = problem.shrink(rows, 1e-6)
    n = fit.search_n(u, demo.q, w, blocks).N
    scale, lam = float(np.median(rho)), 1e-2
    ref = solve.solve_constrained(u, demo.q, w, blocks, n, lam, host.registry.solvers["clarabel"], scale=scale)
    got = solve.solve_constrained(u, demo.q, w, blocks, n, lam, host.registry.solvers["proxsuite"], scale=scale)
    assert ref.solution is not None and got.solution is not None
    assert pytest.approx(ref.J, rel=1e-7) == got.J
    assert problem.worst_margin(blocks, got.spline(u) - demo.q) >= -1e-7 * scale
    assert got.rounds[-1]["rows"] < 0.5 * ref.rounds[-1]["rows"]  # Clarabel keeps every row it was given
