"""Clarabel backend: interior point with native second-order cones."""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from emgpost import hookimpl
from emgpost.errors import SolverError
from emgpost.problem import apply_settings
from emgpost.types import ConicProblem, FloatArray, Solution, SolverCapabilities, Status

if TYPE_CHECKING:
    from collections.abc import Callable

    from emgpost.contracts import SolverBackend

DEFAULT_OPTIONS = {"max_iter": 200, "tol_gap_abs": 1e-9, "tol_gap_rel": 1e-9, "tol_feas": 1e-9, "verbose": False}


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
        start = time.perf_counter()
        try:
            solver = clarabel.DefaultSolver(
                sp.triu(problem.P, format="csc"),
                np.asarray(problem.c),
                sp.csc_matrix(problem.A),
                np.asarray(problem.b),
                cones,
                settings,
            )
            result = solver.solve()
        except BaseException as exc:  # pyo3 raises PanicException, a BaseException, on a Rust panic
            if isinstance(exc, KeyboardInterrupt | SystemExit):
                raise
            raise SolverError(
                f"clarabel failed on a problem with {problem.n_var} unknowns: {type(exc).__name__}: {exc}"
            ) from exc
        elapsed = time.perf_counter() - start
        text = str(result.status)
        status = {
            "Solved": Status.SOLVED,
            "AlmostSolved": Status.INACCURATE,
            "PrimalInfeasible": Status.INFEASIBLE,
            "AlmostPrimalInfeasible": Status.INFEASIBLE,
            "DualInfeasible": Status.INFEASIBLE,
            "AlmostDualInfeasible": Status.INFEASIBLE,
            "MaxIterations": Status.MAX_ITER,
            "MaxTime": Status.MAX_ITER,
            "NumericalError": Status.NUMERICAL,
            "InsufficientProgress": Status.NUMERICAL,
        }.get(text, Status.FAILED)
        x = np.asarray(result.x) if status in (Status.SOLVED, Status.INACCURATE) else None
        return Solution(
            x=x,
            status=status,
            backend=self.name,
            status_text=text,
            iterations=int(result.iterations),
            solve_time=elapsed,
        )


@hookimpl
def register_solvers(register: Callable[[SolverBackend], None]) -> None:
    """Register Clarabel."""
    register(ClarabelSolver())
