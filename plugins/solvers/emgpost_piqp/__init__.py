"""PIQP backend: proximal interior point for sparse QPs (no cones beyond linear)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

from emgpost import hookimpl, lazy
from emgpost.types import ConicProblem, FloatArray, Solution, SolverCapabilities, Status

if TYPE_CHECKING:
    from collections.abc import Callable

    import numpy as np

    from emgpost.contracts import SolverBackend
else:  # on first use: registration (`emgpost plugins`, `emgpost backends`) imports no numpy
    np = lazy.module("numpy")

DEFAULT_OPTIONS = {"eps_abs": 1e-9, "eps_rel": 1e-10, "max_iter": 250, "verbose": False}

# piqp's status names by ours (a name not listed is FAILED)
STATUSES = {
    Status.SOLVED: ("PIQP_SOLVED",),
    Status.MAX_ITER: ("PIQP_MAX_ITER_REACHED",),
    Status.INFEASIBLE: ("PIQP_PRIMAL_INFEASIBLE", "PIQP_DUAL_INFEASIBLE"),
    Status.NUMERICAL: ("PIQP_NUMERICS",),
}


class PiqpSolver:
    """Linear equality and inequality rows; no warm start."""

    name = "piqp"
    capabilities = SolverCapabilities(
        cones=frozenset({"zero", "nonneg"}), warm_start=False, accuracy=1e-7, preference=10
    )  # fastest on box rows in bench/bench.py (60 s at 1 kHz: 77 ms vs 111 clarabel, 136 proxsuite)

    def solve(self, problem: ConicProblem, *, x0: FloatArray | None, options: Mapping[str, Any]) -> Solution:
        """Solve with piqp.SparseSolver (P as its upper triangle)."""
        import piqp
        import scipy.sparse as sp  # here, not at registration: start-up stays at the import floor

        from emgpost.problem import apply_settings, linear_rows, native_solution, run_native

        a_eq, b_eq, g, h = linear_rows(problem)
        solver = piqp.SparseSolver()
        apply_settings(solver.settings, {**DEFAULT_OPTIONS, **options}, "piqp")

        def call() -> Any:
            solver.setup(
                sp.triu(problem.P, format="csc"),
                np.asarray(problem.c),
                a_eq if a_eq.shape[0] else None,
                b_eq if a_eq.shape[0] else None,
                g if g.shape[0] else None,
                None,
                h if g.shape[0] else None,
            )
            return solver.solve()

        status, elapsed = run_native("piqp", problem.n_var, call)
        return native_solution(
            self.name,
            status,
            STATUSES,
            solver.result.x,
            iterations=int(solver.result.info.iter),
            solve_time=elapsed,
        )


@hookimpl
def register_solvers(register: Callable[[SolverBackend], None]) -> None:
    """Register PIQP."""
    register(PiqpSolver())
