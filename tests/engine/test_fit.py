"""The two-stage fit: N search (the paper's linear one and the fast one), constrained solve."""

from __future__ import annotations

import numpy as np
import pytest

from emgpost import problem
from emgpost.engine import search as fit
from emgpost.engine import solve
from emgpost.errors import InfeasibleError, SolverError
from emgpost.jobs.plugins import Host
from emgpost.types import ConeBlock, Solution, SolverCapabilities, Status
from emgpost_csv import CsvReader

from .. import fitref
from ..conftest import EXAMPLE


@pytest.fixture(scope="module")
def example(host: Host):
    demo = CsvReader().read(EXAMPLE, {})
    tol = host.registry.mappers["linear"].map(demo.sigma, 0.005, 0.025, {})
    return demo, fit.sample_parameters(demo.t), np.ones(demo.n), tol


def rows_for(host: Host, name: str, example) -> tuple[ConeBlock, ...]:
    from emgpost.types import ToleranceProfile

    demo, u, _w, tol = example
    return problem.shrink(host.registry.constraint_sets[name].rows(demo, u, ToleranceProfile(rho=tol), {}).blocks, 1e-6)


@pytest.mark.parametrize("cset", ["box", "ball", "cylinder"])
def test_fast_search_needs_far_fewer_solves(host: Host, example, cset: str) -> None:
    demo, u, w, _ = example
    blocks = rows_for(host, cset, example)
    linear = fit.search_n(u, demo.q, w, blocks, method="linear")
    fast = fit.search_n(u, demo.q, w, blocks, method="fast")
    print(f"{cset}: linear N={linear.N} in {linear.solves} solves; fast N={fast.N} in {fast.solves} solves")
    # the paper's search stops at the first feasible N; fast must find a feasible N too,
    # not below it (nothing feasible is below the linear answer) and with far fewer solves
    assert fast.N >= linear.N
    assert dict(fast.tried)[fast.N] >= 0 and dict(linear.tried)[linear.N] >= 0
    assert all(m < 0 for n, m in linear.tried if n < linear.N)
    assert fast.solves * 2 < linear.solves
    assert fast.N <= 1.2 * linear.N


def test_error_is_not_monotone_in_n(host: Host, example) -> None:
    """Paper Fig. 5: feasibility can come and go as N grows, so bisection alone is not enough."""
    demo, u, w, _ = example
    blocks = rows_for(host, "cylinder", example)
    margin = {}
    for n in range(30, 60):
        s = fitref.System(u, demo.q, w, n)
        margin[n] = problem.worst_margin(blocks, s.errors(s.solve(0.0)))
    signs = np.sign([margin[n] for n in sorted(margin)])
    assert np.count_nonzero(np.diff(signs)) >= 2, margin  # infeasible after feasible at least once


def test_search_reports_infeasible_with_best_margin(example) -> None:
    demo, u, w, _ = example
    j = np.arange(1, demo.n - 1)
    tiny = ConeBlock(
        kind="nonneg",
        label="box",
        samples=j,
        G=np.broadcast_to(np.vstack([np.eye(3), -np.eye(3)]), (len(j), 6, 3)),
        h=np.full((len(j), 6), 1e-9),
    )
    with pytest.raises(InfeasibleError, match=r"no N up to 40 .*\(best: N=\d+ with worst margin -"):
        fit.search_n(u, demo.q, w, (tiny,), method="fast", n_max=40)


class _Broken:
    name = "broken"
    capabilities = SolverCapabilities(cones=frozenset({"nonneg", "soc", "zero"}))

    def __init__(self, status: Status | None) -> None:
        self.status = status

    def solve(self, problem, *, x0, options) -> Solution:
        if self.status is None:
            raise RuntimeError("native library exploded")
        return Solution(
            x=None, status=self.status, backend=self.name, status_text="Whatever", iterations=7, solve_time=0.0
        )


@pytest.mark.parametrize("status", [Status.INFEASIBLE, Status.MAX_ITER, Status.NUMERICAL, None])
def test_backend_failures_become_solver_errors(host: Host, example, status: Status | None) -> None:
    demo, u, w, tol = example
    blocks = rows_for(host, "box", example)
    with pytest.raises(SolverError, match="solver 'broken'"):
        solve.solve_constrained(u, demo.q, w, blocks, 41, 1e-3, _Broken(status), scale=0.01)


def test_real_backends_report_failures(host: Host, solver: object, example) -> None:
    """An iteration cap of 1 must come back as a clear SolverError naming the backend and its status."""
    demo, u, w, _ = example
    blocks = rows_for(host, "box", example)
    with pytest.raises(
        SolverError, match=rf"solver '{solver.name}' stopped with status .*(max-iterations|numerical|failed)"
    ):
        solve.solve_constrained(u, demo.q, w, blocks, 41, 1e-3, solver, scale=0.01, options={"max_iter": 1})


def test_warm_start_is_used_where_declared(host: Host, solver: object, example) -> None:
    demo, u, w, _ = example
    blocks = rows_for(host, "box", example)
    res = solve.solve_constrained(u, demo.q, w, blocks, 41, 1e-3, solver, scale=0.01)
    assert res.solution is not None and res.solution.warm_started == solver.capabilities.warm_start


def test_inscribed_polytope_is_inside_the_ball() -> None:
    rng = np.random.default_rng(0)
    for dim, k in ((2, 8), (2, 16), (3, 24), (3, 48), (4, 0)):
        a, c = problem.inscribed_normals(dim, k)
        # vertices of {a_i v <= c} lie within the unit ball: sample random directions,
        # walk to the boundary of the polytope, and check the norm
        d = rng.normal(size=(5000, dim))
        d /= np.linalg.norm(d, axis=1)[:, None]
        proj = d @ a.T
        radius = c / np.max(proj, axis=1)
        assert radius.max() <= 1 + 1e-12
        assert radius.min() >= c - 1e-12  # and it contains the ball of radius c


@pytest.mark.parametrize("solver_name", ["clarabel", "piqp", "proxsuite"])
@pytest.mark.parametrize("seed", [1, 2])
@pytest.mark.parametrize("cset", ["box", "ball", "cylinder"])
def test_working_set_finds_the_full_problems_optimum(host: Host, cset: str, seed: int, solver_name: str) -> None:
    """The working-set solve and the full formulation reach the same optimum."""
    from emgpost.testing.synth import experiment1_demo
    from emgpost.types import ToleranceProfile

    synth = experiment1_demo(duration=8.0, rate=200.0, seed=seed)
    from emgpost.types import Demonstration

    demo = Demonstration(t=synth.t, q=synth.q, axes=("x", "y", "z"), sigma=synth.sigma)
    u, w = fit.sample_parameters(demo.t), np.ones(demo.n)
    rho = host.registry.mappers["linear"].map(demo.sigma, 0.005, 0.025, {})
    blocks = problem.shrink(
        host.registry.constraint_sets[cset].rows(demo, u, ToleranceProfile(rho=rho), {}).blocks, 1e-6
    )
    solver = host.registry.solvers[solver_name]  # QP-only backends: exact cones by cuts in both strategies
    n = fit.search_n(u, demo.q, w, blocks).N
    ws = solve.solve_constrained(u, demo.q, w, blocks, n, 1e-2, solver, scale=0.01, strategy="working-set")
    full = solve.solve_constrained(u, demo.q, w, blocks, n, 1e-2, solver, scale=0.01, strategy="full")
    assert ws.solution is not None and full.solution is not None
    assert pytest.approx(full.J, rel=1e-6) == ws.J
    assert ws.rounds[0]["samples"] < demo.n  # it really worked on a subset
    # cuts stop within the solver's accuracy of the cone, on a cost that is flat along the active
    # cones: the same J to 1e-6 can sit a few µm apart in the control points
    cuts = "soc" in {b.kind for b in blocks} and not solver.capabilities.second_order_cones
    np.testing.assert_allclose(ws.spline.coef, full.spline.coef, atol=1e-5 if cuts else 1e-6)
    e = ws.spline(u) - demo.q
    assert problem.worst_margin(blocks, e) >= -1e-9
    if "soc" in {b.kind for b in blocks}:
        clar = solve.solve_constrained(u, demo.q, w, blocks, n, 1e-2, host.registry.solvers["clarabel"], scale=0.01)
        assert pytest.approx(clar.J, rel=1e-6) == ws.J


def test_polytope_margin_screening_is_exact_in_sign() -> None:
    from emgpost_constraints.ball import ball_block

    rng = np.random.default_rng(3)
    for d in (2, 3):
        j = np.arange(2000)
        blk = ball_block(j, np.full(2000, 0.01), d, "ball")
        (poly,), _ = problem.inscribe((blk,), 24)
        e = rng.normal(scale=0.007, size=(2000, d))
        fast = poly.margin(e)
        exact = poly.slack(e).min(axis=1)
        assert np.array_equal(fast >= 0, exact >= 0)
        assert np.all(fast <= exact + 1e-15)
        np.testing.assert_array_equal(fast[exact < 0], exact[exact < 0])
