"""PIQP backend: proximal interior point for sparse QPs (no cones beyond linear)."""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from emgpost import hookimpl
from emgpost.errors import SolverError
from emgpost.problem import apply_settings, linear_rows
from emgpost.types import ConicProblem, FloatArray, Solution, SolverCapabilities, Status

if TYPE_CHECKING:
    from collections.abc import Callable

    from emgpost.contracts import SolverBackend

DEFAULT_OPTIONS = {"eps_abs": 1e-9, "eps_rel": 1e-10, "max_iter": 250, "verbose": False}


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

        a_eq, b_eq, g, h = linear_rows(problem)
        solver = piqp.SparseSolver()
        apply_settings(solver.settings, {**DEFAULT_OPTIONS, **options}, "piqp")
        start = time.perf_counter()
        try:
            solver.setup(
                sp.triu(problem.P, format="csc"),
                np.asarray(problem.c),
                a_eq if a_eq.shape[0] else None,
                b_eq if a_eq.shape[0] else None,
                g if g.shape[0] else None,
                None,
                h if g.shape[0] else None,
            )
            status = solver.solve()
        except BaseException as exc:  # a native failure must name the backend
            if isinstance(exc, KeyboardInterrupt | SystemExit):
                raise
            raise SolverError(
                f"piqp failed on a problem with {problem.n_var} unknowns: {type(exc).__name__}: {exc}"
            ) from exc
        elapsed = time.perf_counter() - start
        mapped = {
            piqp.PIQP_SOLVED: Status.SOLVED,
            piqp.PIQP_MAX_ITER_REACHED: Status.MAX_ITER,
            piqp.PIQP_PRIMAL_INFEASIBLE: Status.INFEASIBLE,
            piqp.PIQP_DUAL_INFEASIBLE: Status.INFEASIBLE,
            piqp.PIQP_NUMERICS: Status.NUMERICAL,
        }.get(status, Status.FAILED)
        x = np.array(solver.result.x) if mapped is Status.SOLVED else None
        return Solution(
            x=x,
            status=mapped,
            backend=self.name,
            status_text=str(status).split(".")[-1],
            iterations=int(solver.result.info.iter),
            solve_time=elapsed,
        )


@hookimpl
def register_solvers(register: Callable[[SolverBackend], None]) -> None:
    """Register PIQP."""
    register(PiqpSolver())
