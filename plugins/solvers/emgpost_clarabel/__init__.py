"""Clarabel backend: interior point with native second-order cones."""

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

DEFAULT_OPTIONS = {"max_iter": 200, "tol_gap_abs": 1e-9, "tol_gap_rel": 1e-9, "tol_feas": 1e-9, "verbose": False}

# Clarabel's status names by ours (a name not listed is FAILED); AlmostSolved is kept, as INACCURATE
STATUSES = {
    Status.SOLVED: ("Solved",),
    Status.INACCURATE: ("AlmostSolved",),
    Status.INFEASIBLE: ("PrimalInfeasible", "AlmostPrimalInfeasible", "DualInfeasible", "AlmostDualInfeasible"),
    Status.MAX_ITER: ("MaxIterations", "MaxTime"),
    Status.NUMERICAL: ("NumericalError", "InsufficientProgress"),
}


class ClarabelSolver:
    """Zero, non-negative and second-order cones; no warm start (interior point)."""

    name = "clarabel"
    capabilities = SolverCapabilities(
        cones=frozenset({"zero", "nonneg", "soc"}), warm_start=False, accuracy=1e-7, preference=20
    )  # the only native second-order-cone backend here: exact balls and cylinders

    def solve(self, problem: ConicProblem, *, x0: FloatArray | None, options: Mapping[str, Any]) -> Solution:
        """Solve with clarabel.DefaultSolver; P is passed as its upper triangle."""
        import clarabel
        import scipy.sparse as sp  # here, not at registration: start-up stays at the import floor

        from emgpost.problem import apply_settings, native_solution, run_native

        opts = {**DEFAULT_OPTIONS, **options}
        settings = clarabel.DefaultSettings()
        apply_settings(settings, opts, "clarabel")
        cones: list[Any] = []
        for c in problem.cones:
            if c.kind == "zero":
                cones.append(clarabel.ZeroConeT(c.dim * c.count))
            elif c.kind == "nonneg":
                cones.append(clarabel.NonnegativeConeT(c.dim * c.count))
            else:
                cones.extend(clarabel.SecondOrderConeT(c.dim) for _ in range(c.count))
        result, elapsed = run_native(
            "clarabel",
            problem.n_var,
            lambda: clarabel.DefaultSolver(
                sp.triu(problem.P, format="csc"),
                np.asarray(problem.c),
                sp.csc_matrix(problem.A),
                np.asarray(problem.b),
                cones,
                settings,
            ).solve(),
        )
        return native_solution(
            self.name,
            result.status,
            STATUSES,
            result.x,
            iterations=int(result.iterations),
            solve_time=elapsed,
            usable=frozenset({Status.SOLVED, Status.INACCURATE}),
        )


@hookimpl
def register_solvers(register: Callable[[SolverBackend], None]) -> None:
    """Register Clarabel."""
    register(ClarabelSolver())
