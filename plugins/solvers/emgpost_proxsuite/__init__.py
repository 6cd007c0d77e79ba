"""ProxSuite (ProxQP) backend: proximal augmented Lagrangian QP with warm start."""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np
import scipy.sparse as sp

from emgpost import hookimpl
from emgpost.problem import apply_settings, linear_rows, native_solution, run_native
from emgpost.types import ConicProblem, FloatArray, Solution, SolverCapabilities, Status

if TYPE_CHECKING:
    from collections.abc import Callable

    from emgpost.contracts import SolverBackend

# The duality-gap test matters: without it ProxQP stops ~1e-5 (relative) above the optimum.
DEFAULT_OPTIONS = {
    "eps_abs": 1e-9,
    "eps_rel": 0.0,
    "max_iter": 10000,
    "verbose": False,
    "check_duality_gap": True,
    "eps_duality_gap_abs": 1e-10,
    "eps_duality_gap_rel": 0.0,
    "eps_primal_inf": 1e-9,
}

# ProxQP's status names by ours (a name not listed is FAILED); "closest primal feasible": the rows cannot all hold
STATUSES = {
    Status.SOLVED: ("PROXQP_SOLVED",),
    Status.MAX_ITER: ("PROXQP_MAX_ITER_REACHED",),
    Status.INFEASIBLE: ("PROXQP_PRIMAL_INFEASIBLE", "PROXQP_DUAL_INFEASIBLE", "PROXQP_SOLVED_CLOSEST_PRIMAL_FEASIBLE"),
}


class ProxsuiteSolver:
    """Linear rows; starts from the least-squares fit (feasible) when given one."""

    name = "proxsuite"
    capabilities = SolverCapabilities(
        cones=frozenset({"zero", "nonneg"}), warm_start=True, accuracy=1e-7, preference=30
    )  # slowest of the three on these problems; its strength is warm starts

    def solve(self, problem: ConicProblem, *, x0: FloatArray | None, options: Mapping[str, Any]) -> Solution:
        """Solve with proxsuite.proxqp.sparse.QP, warm-started from ``x0``."""
        import proxsuite

        a_eq, b_eq, g, h = linear_rows(problem)
        n = problem.n_var
        qp = proxsuite.proxqp.sparse.QP(n, a_eq.shape[0], g.shape[0])
        # Its "Automatic" backend picks the matrix-free one on these problems, ~10x slower per solve here than the
        # sparse Cholesky factorisation (54 s against 23 s for the tight-rho 60 s ball fit's cut rounds)
        backend = {"sparse_backend": proxsuite.proxqp.SparseBackend.SparseCholesky}
        apply_settings(qp.settings, {**DEFAULT_OPTIONS, **backend, **options}, "proxsuite")
        warm = x0 is not None
        if warm:
            qp.settings.initial_guess = proxsuite.proxqp.InitialGuess.WARM_START

        def call() -> None:
            qp.init(
                sp.csc_matrix(problem.P),
                np.asarray(problem.c),
                a_eq if a_eq.shape[0] else None,
                b_eq if a_eq.shape[0] else None,
                g if g.shape[0] else None,
                np.full(g.shape[0], -1e20) if g.shape[0] else None,
                h if g.shape[0] else None,
            )
            if warm:
                qp.solve(np.asarray(x0, dtype=np.float64), None, None)
            else:
                qp.solve()

        _, elapsed = run_native("proxsuite", n, call)
        return native_solution(
            self.name,
            qp.results.info.status,
            STATUSES,
            qp.results.x,
            iterations=int(qp.results.info.iter),
            solve_time=elapsed,
            warm_started=warm,
        )


@hookimpl
def register_solvers(register: Callable[[SolverBackend], None]) -> None:
    """Register ProxSuite."""
    register(ProxsuiteSolver())
