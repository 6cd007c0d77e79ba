"""ProxSuite (ProxQP) backend: proximal augmented Lagrangian QP with warm start.

ProxQP is an active-set method on a sparse LDLᵀ factorisation: every row that enters or leaves its
active set is a row added to or deleted from the factorisation, at a cost that grows with the size of
the whole system, rows not active included. So the problem it gets is made as small as it can be
without changing its solution: no stored zeros, and each independent part (a box's axes do not meet)
solved on its own.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, NamedTuple

from emgpost import hookimpl, lazy
from emgpost.types import ConicProblem, FloatArray, IntArray, Solution, SolverCapabilities, Status

if TYPE_CHECKING:
    from collections.abc import Callable

    import numpy as np
    import scipy.sparse as sp

    from emgpost.contracts import SolverBackend
else:  # imported on first use, not at registration: start-up stays at the import floor
    np = lazy.module("numpy")
    sp = lazy.module("scipy.sparse")

# The duality-gap test matters: without it ProxQP stops ~1e-5 (relative) above the optimum. One step of
# iterative refinement per linear solve, not up to 10: the LDLᵀ factorisation is exact to rounding here and the
# iterations' own residual test still decides convergence (the same iterations, 45 % less CPU on the 60 s
# tight-ρ box, 25 % on the ball; bench/proxsuite_bench.py).
DEFAULT_OPTIONS = {
    "nb_iterative_refinement": 1,
    "eps_abs": 1e-9,
    "eps_rel": 0.0,
    "max_iter": 10000,
    "verbose": False,
    "check_duality_gap": True,
    "eps_duality_gap_abs": 1e-10,
    "eps_duality_gap_rel": 0.0,
    "eps_primal_inf": 1e-9,
}
# From a warm start near the optimum a stiff proximal term on the inequalities finds the active set in a few
# iterations, where ProxQP's default (0.1) relaxes it and tightens it again: the 60 s tight-ρ ball's cut
# rounds take 0.8 s of CPU against 2.6 s (bench/proxsuite_bench.py). Started at its floor (mu_min_in, 1e-8)
# it never updates it, and each update refactorises: 8-10 % less CPU there than from 1e-7, the box the same.
WARM_OPTIONS = {"default_mu_in": 1e-8}
INFINITE = 1e20  # ProxQP's "no bound"

# ProxQP's status names by ours (a name not listed is FAILED); "closest primal feasible": the rows cannot all hold
STATUSES = {
    Status.SOLVED: ("PROXQP_SOLVED",),
    Status.MAX_ITER: ("PROXQP_MAX_ITER_REACHED",),
    Status.INFEASIBLE: ("PROXQP_PRIMAL_INFEASIBLE", "PROXQP_DUAL_INFEASIBLE", "PROXQP_SOLVED_CLOSEST_PRIMAL_FEASIBLE"),
}


@dataclass(frozen=True, slots=True)
class _Part:
    """One independent part of a QP: its unknowns and the equality and inequality rows on them."""

    cols: IntArray
    eq: IntArray
    ineq: IntArray


class _Data(NamedTuple):
    """A part's QP: cost P and c, equality rows A x = b, inequality rows G x <= h."""

    p: sp.csc_matrix
    c: FloatArray
    eq: tuple[sp.csc_matrix, FloatArray]
    ineq: tuple[sp.csc_matrix, FloatArray]


class ProxsuiteSolver:
    """Linear rows; starts from the point it is given (the least-squares fit, or a round's feasible start)."""

    name = "proxsuite"
    capabilities = SolverCapabilities(
        cones=frozenset({"zero", "nonneg"}),
        warm_start=True,
        accuracy=1e-7,
        preference=30,
        note=(
            "slow on tight second-order cones, which it gets as tangent-plane cuts: a tight ball (60 s, rho "
            "2.5-12.5 mm) fits in about 3x Clarabel's time (2.6-3.9x over runs; 9 rounds of cuts against 4), a "
            "large N (60 s box, rho 0.5-2.5 mm, N 1133) in 1.5-1.9x (bench/proxsuite_bench.py); prefer clarabel "
            "or piqp for balls and cylinders"
        ),
    )

    def solve(self, problem: ConicProblem, *, x0: FloatArray | None, options: Mapping[str, Any]) -> Solution:
        """Solve with proxsuite.proxqp.sparse.QP, warm-started from ``x0``, part by independent part."""
        from emgpost.problem import linear_rows  # at solve time: registering the backend needs none of it

        a_eq, b_eq, g, h = linear_rows(problem)
        a_eq, g = _without_zeros(a_eq), _without_zeros(g)
        p = _without_zeros(sp.csc_matrix(problem.P))
        c = np.asarray(problem.c, dtype=np.float64)
        warm = x0 is not None
        if _empty_rows_infeasible(a_eq, b_eq, g, h):
            return Solution(
                x=None,
                status=Status.INFEASIBLE,
                backend=self.name,
                status_text="a row with no entry that cannot hold",
                iterations=0,
                solve_time=0.0,
                warm_started=warm,
            )
        x = np.zeros(problem.n_var)
        iterations, seconds, last = 0, 0.0, None
        for part in _parts(p, a_eq, g):
            last = self._solve_part(
                _Data(
                    _sub(p, part.cols, part.cols),
                    c[part.cols],
                    (_sub(a_eq, part.eq, part.cols), b_eq[part.eq]),
                    (_sub(g, part.ineq, part.cols), h[part.ineq]),
                ),
                None if x0 is None else np.asarray(x0, dtype=np.float64)[part.cols],
                options,
            )
            iterations, seconds = iterations + last.iterations, seconds + last.solve_time
            if last.x is None:
                break
            x[part.cols] = last.x
        if last is None:  # no unknown at all
            return Solution(
                x=x, status=Status.SOLVED, backend=self.name, status_text="PROXQP_SOLVED", iterations=0, solve_time=0.0
            )
        return dataclasses.replace(
            last, x=x if last.x is not None else None, iterations=iterations, solve_time=seconds, warm_started=warm
        )

    def _solve_part(self, data: _Data, x0: FloatArray | None, options: Mapping[str, Any]) -> Solution:
        """One part: with the warm settings first, and once more with ProxQP's own if those did not converge."""
        sol = self._solve_qp(data, x0, {**(WARM_OPTIONS if x0 is not None else {}), **options})
        if sol.status is Status.MAX_ITER and x0 is not None and not WARM_OPTIONS.keys() & options.keys():
            again = self._solve_qp(data, x0, options)
            sol = dataclasses.replace(
                again, iterations=sol.iterations + again.iterations, solve_time=sol.solve_time + again.solve_time
            )
        return sol

    def _solve_qp(self, data: _Data, x0: FloatArray | None, options: Mapping[str, Any]) -> Solution:
        """One proxsuite.proxqp.sparse.QP, solved."""
        import proxsuite

        from emgpost.problem import apply_settings, native_solution, run_native

        p, c, (a, b), (g, h) = data
        qp = proxsuite.proxqp.sparse.QP(p.shape[0], a.shape[0], g.shape[0])
        # Its "Automatic" backend picks the matrix-free one on these problems, ~10x slower per solve here than the
        # sparse Cholesky factorisation (54 s against 23 s for the tight-rho 60 s ball fit's cut rounds)
        backend = {"sparse_backend": proxsuite.proxqp.SparseBackend.SparseCholesky}
        apply_settings(qp.settings, {**DEFAULT_OPTIONS, **backend, **options}, "proxsuite")
        if x0 is not None:
            qp.settings.initial_guess = proxsuite.proxqp.InitialGuess.WARM_START

        def call() -> None:
            qp.init(
                p,
                c,
                a if a.shape[0] else None,
                b if a.shape[0] else None,
                g if g.shape[0] else None,
                np.full(g.shape[0], -INFINITE) if g.shape[0] else None,
                h if g.shape[0] else None,
            )
            if x0 is not None:
                qp.solve(x0, None, None)
            else:
                qp.solve()

        _, elapsed = run_native("proxsuite", p.shape[0], call)
        return native_solution(
            self.name,
            qp.results.info.status,
            STATUSES,
            qp.results.x,
            iterations=int(qp.results.info.iter),
            solve_time=elapsed,
            warm_started=x0 is not None,
        )


def _without_zeros(m: sp.spmatrix) -> sp.csc_matrix:
    """The matrix without stored zeros: a box row is stored with its other axes' zeros (two thirds of it in 3-D),
    and ProxQP's factorisation carries every stored entry (the 60 s tight-ρ box: 7.1 s a round against 1.6 s)."""
    out = sp.csc_matrix(m, copy=True)
    out.eliminate_zeros()
    return out


def _empty_rows_infeasible(a_eq: sp.csc_matrix, b_eq: FloatArray, g: sp.csc_matrix, h: FloatArray) -> bool:
    """Whether a row with no entry left asks for the impossible (0 = b ≠ 0, or 0 <= h < 0)."""
    eq_empty = np.diff(sp.csr_matrix(a_eq).indptr) == 0
    in_empty = np.diff(sp.csr_matrix(g).indptr) == 0
    return bool(np.any(np.abs(b_eq[eq_empty]) > 1e-12) or np.any(h[in_empty] < -1e-12))


def _parts(p: sp.csc_matrix, a_eq: sp.csc_matrix, g: sp.csc_matrix) -> list[_Part]:
    """The independent parts: unknowns joined by the cost or by a row, and the rows on each (empty rows in none)."""
    from scipy.sparse.csgraph import connected_components

    n = p.shape[0]
    eq_r, in_r = sp.csr_matrix(a_eq), sp.csr_matrix(g)
    if n == 0:
        return []
    # One node per unknown and per row; an edge for each entry of P and of each row
    pc = p.tocoo()
    row_nodes = n + np.repeat(
        np.arange(eq_r.shape[0] + in_r.shape[0]), np.r_[np.diff(eq_r.indptr), np.diff(in_r.indptr)]
    )
    src = np.concatenate([pc.row, row_nodes])
    dst = np.concatenate([pc.col, eq_r.indices, in_r.indices])
    size = n + eq_r.shape[0] + in_r.shape[0]
    graph = sp.csr_matrix((np.ones(len(src), dtype=np.int8), (src, dst)), shape=(size, size))
    count, raw = connected_components(graph, directed=False)
    label = np.asarray(raw, dtype=np.int64)
    eq_label, in_label = _row_labels(eq_r, label), _row_labels(in_r, label)
    parts = {int(k) for k in np.unique(label[:n])}
    if count == 1 or len(parts) == 1:
        return [_Part(np.arange(n), np.flatnonzero(eq_label >= 0), np.flatnonzero(in_label >= 0))]
    return [
        _Part(np.flatnonzero(label[:n] == k), np.flatnonzero(eq_label == k), np.flatnonzero(in_label == k))
        for k in sorted(parts)
    ]


def _non_empty(rows: sp.csr_matrix) -> IntArray:
    return np.flatnonzero(np.diff(rows.indptr) > 0)


def _row_labels(rows: sp.csr_matrix, label: IntArray) -> IntArray:
    """The part of each row (that of its first entry: a row's entries are all in one part), -1 for an empty row."""
    out = np.full(rows.shape[0], -1, dtype=np.int64)
    full = _non_empty(rows)
    out[full] = label[rows.indices[rows.indptr[full]]]
    return out


def _sub(m: sp.csc_matrix, rows: IntArray, cols: IntArray) -> sp.csc_matrix:
    if len(rows) == m.shape[0] and len(cols) == m.shape[1]:  # the whole matrix (one part, no empty row)
        return m
    return sp.csc_matrix(sp.csr_matrix(m)[rows][:, cols])


@hookimpl
def register_solvers(register: Callable[[SolverBackend], None]) -> None:
    """Register ProxSuite."""
    register(ProxsuiteSolver())
