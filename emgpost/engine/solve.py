"""The second stage of Algorithm 1: the constrained smoothing problem at the N found, on a solver backend.

J = J1 + λ J2 is minimised over the interior control points subject to every
row, as a conic problem over a working set of samples (``solve_constrained``):
the rows of a few samples first, then those the solution still violates. A
backend without second-order cones gets them as tangent planes (the working
sets and cuts are :mod:`emgpost.engine.workingset`). Notation follows the paper
(``emgpost.engine.search``).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from emgpost import lazy
from emgpost import spline as bs
from emgpost.engine import lsq
from emgpost.engine.search import MIN_N
from emgpost.engine.workingset import CutSet, WorkingSet, feasible_start, pick, restrict
from emgpost.errors import SolverError, UsageError
from emgpost.problem import BasisRows, assemble, gather_errors, plan_cones, sample_groups
from emgpost.types import (
    CONE_KINDS,
    ConeBlock,
    ConicProblem,
    FloatArray,
    IntArray,
    Solution,
    Status,
)

if TYPE_CHECKING:
    import scipy.sparse as sp
else:  # on first use: a job imports it in its imports stage (emgpost.jobs.warm)
    sp = lazy.module("scipy.sparse")


@dataclass(frozen=True, eq=False, slots=True, kw_only=True)
class ConstrainedFit:
    """The result of the second stage."""

    spline: bs.BSpline
    N: int
    lam: float
    J1: float
    J2: float
    solution: Solution | None  # None when the unconstrained optimum was already feasible
    n_constraint_rows: int
    notes: tuple[str, ...] = ()
    baseline: dict[str, float] = field(default_factory=dict)  # J of the LS and smoothing fits
    strategy: str = "full"
    rounds: tuple[dict[str, float], ...] = ()  # per solve: samples, rows, iterations, seconds

    @property
    def J(self) -> float:
        """J1 + λ J2."""
        return self.J1 + self.lam * self.J2


def solve_constrained(
    u: FloatArray,
    q: FloatArray,
    w: FloatArray,
    blocks: tuple[ConeBlock, ...],
    n: int,
    lam: float,
    solver: Any,
    *,
    scale: float,
    options: Mapping[str, Any] | None = None,
    strategy: str = "working-set",
    near: float = 0.1,
    stride_per_ctrl: float = 0.25,
    max_rounds: int = 60,
    fan: float | None = None,
    prune: float | None = 1e-4,
) -> ConstrainedFit:
    """Minimise J1 + λ J2 over the interior control points subject to ``blocks``.

    The unknown is the deviation from the unconstrained smoothing fit P_s,
    scaled by ``scale`` (a typical tolerance): at P_s the gradient vanishes,
    so J(P_s + scale·Z) = J_s + scale² tr(Zᵀ H Z) and the solver sees a pure
    quadratic of order one with constraint data of order one, instead of a
    huge constant that would eat its relative tolerances.

    ``strategy="working-set"`` (default) solves with the rows of a subset of
    samples and adds the samples the solution violates until none is: the
    subset's feasible set contains the full one, so a subset optimum that
    meets every row is the optimum of the full problem. ``"full"`` hands
    every row to the solver at once (the baseline).

    A backend without second-order cones (``solver.capabilities.cones``
    lacks ``"soc"``) gets every cone of ``blocks`` as tangent planes, added
    where the solution leaves the exact cone (``CutSet``): each cut holds
    on the whole cone, so every QP is a relaxation of the true problem, J
    only grows from round to round, and the loop stops when every sample
    meets the exact cone within the solver's accuracy: the SOCP optimum,
    approached from outside. ``fan`` adds planes at ±(fan·√(2ε)) around each
    new one (ε: the relative violation) so the cuts close in faster (None:
    0.5); cuts with slack above ``prune``·scale at the current solution are
    dropped (for a warm-started, active-set backend: above its accuracy, if
    that is less), and for such a backend so are the rows of
    the working set (``WorkingSet.prune``), whose every round starts where
    its rows all hold (``feasible_start``).
    ``max_rounds`` bounds the rounds (a ``SolverError`` for cuts).
    """
    _check_arguments(lam, strategy, n)
    start = _Start.fit(u, q, w, n, lam)
    n_rows = sum(b.G.shape[0] * b.G.shape[1] for b in blocks)
    groups = sample_groups(blocks)
    es_b = gather_errors(blocks, start.e_s, groups)
    margins_s = [blk.margin_cols(eb) for blk, eb in zip(blocks, es_b, strict=True)]
    if lam == 0 or all(m.min(initial=math.inf) >= 0 for m in margins_s):
        return start.unconstrained(n_rows)
    backend = _Backend(start, u, solver, options, scale)
    how = _Picking.of(
        strategy,
        blocks,
        solver,
        fan=fan,
        prune_above=None if prune is None else prune * scale,
        tol=backend.tol,
        near=near * scale,
        stride_per_ctrl=stride_per_ctrl,
        n_samples=len(u),
    )
    sets, spacing = _initial_sets(blocks, start, es_b, margins_s, how, groups)
    x0 = ((start.p_ls - start.p_s)[1:-1] / scale).ravel()
    if strategy == "full" and not how.cuts:
        sub, samples = restrict(blocks, sets)
        sol, p, rows_used = backend.solve_on(sub, samples, x0)
        rounds, e = [_round(len(u), rows_used, sol)], None
    else:
        sol, p, e, rounds = _refine_rounds(backend, blocks, sets, groups, x0, spacing, how.cuts, max_rounds)
    return start.constrained(p, e, sol, rounds, n_rows=n_rows, strategy=strategy, solver=solver.name)


def _check_arguments(lam: float, strategy: str, n: int) -> None:
    if lam < 0:
        raise UsageError(f"λ must be >= 0, got {lam}")
    if strategy not in ("working-set", "full"):
        raise UsageError(f"unknown solve strategy {strategy!r}; valid: working-set, full")
    if n < MIN_N:
        raise UsageError(f"N must be at least {MIN_N} (N+1 control points of a cubic), got {n}")


@dataclass(frozen=True, eq=False, slots=True, kw_only=True)
class _Start:
    """The unconstrained fits at N: least squares (P_ls) and smoothing (P_s), where the solve starts from."""

    moments: lsq.MomentFit
    n: int
    lam: float
    knots: FloatArray
    gram: FloatArray
    band_s: FloatArray
    tau: FloatArray
    bounds: np.ndarray
    p_ls: FloatArray
    p_s: FloatArray
    e_ls: FloatArray  # (d, n) errors of P_ls
    e_s: FloatArray  # (d, n) errors of P_s

    @classmethod
    def fit(cls, u: FloatArray, q: FloatArray, w: FloatArray, n: int, lam: float) -> _Start:
        moments = lsq.MomentFit(u, q, w)
        gram = lsq.gram_band_uniform(n)
        band_ls, rhs, tau, bounds = moments.normal(n)
        band_s = band_ls + lam * gram
        p_ls = moments.pinned_solve(band_ls, rhs)
        p_s = moments.pinned_solve(band_s, rhs)
        return cls(
            moments=moments,
            n=n,
            lam=lam,
            knots=bs.clamped_uniform_knots(n + 1),
            gram=gram,
            band_s=band_s,
            tau=tau,
            bounds=bounds,
            p_ls=p_ls,
            p_s=p_s,
            e_ls=moments.errors(p_ls, tau, bounds),
            e_s=moments.errors(p_s, tau, bounds),
        )

    def errors(self, p: FloatArray) -> FloatArray:
        """The (d, n) errors of control points ``p``."""
        return self.moments.errors(p, self.tau, self.bounds)

    def costs(self, p: FloatArray, e: FloatArray) -> tuple[float, float]:
        """J1 and J2 of control points ``p`` with errors ``e``."""
        w = self.moments.w
        j1 = np.einsum("dk,dk->", e, e) if w is None else np.einsum("dk,dk,k->", e, e, w)
        return float(j1), lsq.band_quadratic(self.gram, p)

    def baseline(self) -> dict[str, float]:
        """J of the least-squares and the smoothing fit, for the manifest."""
        j_ls, j_s = self.costs(self.p_ls, self.e_ls), self.costs(self.p_s, self.e_s)
        return {
            "least_squares_J1": j_ls[0],
            "least_squares_J2": j_ls[1],
            "least_squares_J": j_ls[0] + self.lam * j_ls[1],
            "smoothing_J1": j_s[0],
            "smoothing_J2": j_s[1],
            "smoothing_J": j_s[0] + self.lam * j_s[1],
        }

    def unconstrained(self, n_rows: int) -> ConstrainedFit:
        """P_s as the answer: λ = 0, or the smoothing fit already meets every row."""
        note = (
            "λ = 0: the least-squares fit is the optimum"
            if self.lam == 0
            else "the unconstrained smoothing fit already meets every constraint; no solve needed"
        )
        return self.result(self.p_s, self.e_s, None, [note], n_rows=n_rows)

    def constrained(
        self,
        p: FloatArray,
        e: FloatArray | None,
        sol: Solution,
        rounds: list[dict[str, float]],
        *,
        n_rows: int,
        strategy: str,
        solver: str,
    ) -> ConstrainedFit:
        """The fit at control points ``p`` (errors ``e``, None: not computed yet) after the solves ``rounds``."""
        sol = dataclasses.replace(
            sol, iterations=int(sum(r["iterations"] for r in rounds)), solve_time=sum(r["seconds"] for r in rounds)
        )
        notes = []
        if sol.status is Status.INACCURATE:
            notes.append(f"{solver} reported {sol.status_text}; accepted only because verification passed")
        e = e if e is not None else self.errors(p)
        return self.result(p, e, sol, notes, n_rows=n_rows, strategy=strategy, rounds=tuple(rounds))

    def result(
        self,
        p: FloatArray,
        e: FloatArray,
        solution: Solution | None,
        notes: list[str],
        *,
        n_rows: int,
        strategy: str = "full",
        rounds: tuple[dict[str, float], ...] = (),
    ) -> ConstrainedFit:
        """The fit with control points ``p`` (errors ``e``)."""
        j1, j2 = self.costs(p, e)
        return ConstrainedFit(
            spline=bs.BSpline(knots=self.knots, coef=p),
            N=self.n,
            lam=self.lam,
            J1=j1,
            J2=j2,
            solution=solution,
            n_constraint_rows=n_rows,
            notes=tuple(notes),
            baseline=self.baseline(),
            strategy=strategy,
            rounds=rounds,
        )


class _Backend:
    """The solver on the deviation Z from P_s (scaled by ``scale``), for the rows of a subset of samples."""

    def __init__(self, start: _Start, u: FloatArray, solver: Any, options: Mapping[str, Any] | None, scale: float):
        d = start.p_s.shape[1]
        p_quad = sp.kron(lsq.band_matrix(lsq.interior_band(start.band_s)), sp.identity(d), format="csc") * (
            2.0 * scale * scale
        )
        self.p_quad = sp.csc_matrix(p_quad / float(p_quad.diagonal().max()))
        self.start, self.u, self.solver, self.options, self.scale = start, u, solver, options, scale
        self.tol = float(getattr(solver.capabilities, "accuracy", 1e-7)) * scale
        self.warm = bool(getattr(solver.capabilities, "warm_start", False))
        # The least-squares fit meets every row (the N search chose N so): the point a warm start falls back towards
        self.x_inside = ((start.p_ls - start.p_s)[1:-1] / scale).ravel()

    def solve_on(
        self, sub: tuple[ConeBlock, ...], samples: IntArray, x0: FloatArray
    ) -> tuple[Solution, FloatArray, int]:
        """The solution, its control points and the rows it was held to."""
        start, n, solver = self.start, self.start.n, self.solver
        first, vals = bs.uniform_basis_values(n + 1, self.u[samples])
        rows = BasisRows(first=first - 1, vals=vals, n_int=n - 1)
        a, b, cones = assemble(sub, rows, start.e_s[:, samples].T, self.scale)
        problem = ConicProblem(P=self.p_quad, c=np.zeros(self.p_quad.shape[0]), A=a, b=b, cones=cones)
        if self.warm:
            x0 = feasible_start(problem, x0, self.x_inside)
        try:
            sol = solver.solve(problem, x0=x0, options=dict(self.options or {}))
        except (SolverError, UsageError):  # a bad --solver-option is the user's to fix (exit 2), not a backend bug
            raise
        except Exception as exc:  # a backend bug must still name the backend
            raise SolverError(f"solver {solver.name!r} raised {type(exc).__name__}: {exc}") from exc
        if sol.status not in (Status.SOLVED, Status.INACCURATE) or sol.x is None:
            raise SolverError(
                f"solver {solver.name!r} stopped with status {sol.status_text!r} ({sol.status.value}) "
                f"after {sol.iterations} iterations on N={n}, {problem.n_var} unknowns, "
                f"{a.shape[0]} constraint rows; try another --solver or a larger ρ"
            )
        p = start.p_s.copy()
        p[1:-1] += self.scale * np.asarray(sol.x).reshape(n - 1, start.p_s.shape[1])
        return sol, p, a.shape[0]


@dataclass(frozen=True, slots=True, kw_only=True)
class _Picking:
    """How the first working set is chosen (the arguments of :func:`solve_constrained`, in units of q)."""

    strategy: str
    cuts: bool  # second-order cones go to the backend as tangent planes
    fan: float
    prune_above: float | None
    row_prune_above: float | None  # rows are pruned too for an active-set backend (``WorkingSet.prune``)
    near: float
    stride_per_ctrl: float
    n_samples: int

    @classmethod
    def of(
        cls,
        strategy: str,
        blocks: tuple[ConeBlock, ...],
        solver: Any,
        *,
        fan: float | None,
        prune_above: float | None,
        tol: float,
        near: float,
        stride_per_ctrl: float,
        n_samples: int,
    ) -> _Picking:
        """The picking for ``solver``: tangent-plane cuts where it lacks the cones of ``blocks``."""
        caps = getattr(solver, "capabilities", None)
        cuts = plan_cones(
            frozenset(b.kind for b in blocks),
            frozenset(getattr(caps, "cones", CONE_KINDS)),
            solver=getattr(solver, "name", "solver"),
        ).cuts
        warm = bool(getattr(caps, "warm_start", False))
        # An active-set backend pays for every cut it holds, and the cuts around an active one keep slacks far
        # below ``prune_above`` (their planes meet near the point): so its cuts go once their slack exceeds what
        # it resolves (60 s tight ball: 178 rows in the last round, not 1450; 20 % less CPU).
        cut_prune = min(prune_above, tol) if warm and prune_above is not None else prune_above
        return cls(
            strategy=strategy,
            cuts=bool(cuts),
            fan=0.5 if fan is None else fan,  # fewer rounds: 60 s tight ball, 10 rounds, not 21
            prune_above=cut_prune,
            row_prune_above=prune_above if warm else None,
            near=near,
            stride_per_ctrl=stride_per_ctrl,
            n_samples=n_samples,
        )


def _initial_sets(
    blocks: tuple[ConeBlock, ...],
    start: _Start,
    es_b: list[FloatArray],
    margins_s: list[FloatArray],
    how: _Picking,
    groups: list[int],
) -> tuple[list[WorkingSet | CutSet], int]:
    """The first working set of every block, and the spacing of the samples added to it."""
    # A backend without second-order cones gets each cone as tangent planes (cuts),
    # added where the solution leaves the exact cone: an outer approximation that
    # never cuts off a feasible point, tightened until every sample meets the cone.
    sets: list[WorkingSet | CutSet] = []
    if how.strategy == "full":
        for blk, es in zip(blocks, es_b, strict=True):
            if how.cuts and blk.kind == "soc":
                ws: WorkingSet | CutSet = CutSet(blk, how.fan, how.prune_above)
                ws.add(np.ones(blk.samples.shape[0], bool), es, -math.inf)
            else:
                ws = WorkingSet.everything(blk)
            sets.append(ws)
        return sets, 1
    # Start from what the smoothing fit violates, what is nearly active in the
    # least-squares fit, and a sparse sample of the rest (so the first solve is
    # already close); then add whatever the solution still violates and re-solve.
    # The sparse sample is one sample per four control points: a denser one makes
    # every interior-point solve bigger (at 60 s, 2 per control point cost Clarabel
    # 88 ms on cylinders against 51 ms) and saves at most one round.
    # Non-negative rows are chosen one by one (an inscribed polytope has dozens
    # per sample and few are ever near active); cones sample by sample.
    # Violations come in runs of neighbouring samples, whose constraints are
    # nearly the same: take the worst sample of each run and every
    # ``spacing``-th one, not all of them (a long demo smoothed with the
    # paper's λ violates tens of thousands of samples at P_s).
    n, n_samples = start.n, how.n_samples
    stride = np.zeros(n_samples, bool)
    stride[:: max(1, int(n_samples // max(1, how.stride_per_ctrl * n)))] = True
    spacing = max(1, n_samples // max(1, 2 * n))
    els_b = gather_errors(blocks, start.e_ls, groups)
    for blk, m_s, es, els in zip(blocks, margins_s, es_b, els_b, strict=True):
        if how.cuts and blk.kind == "soc":
            ws = CutSet(blk, how.fan, how.prune_above)
        else:
            ws = WorkingSet(blk, how.row_prune_above)
        ws.add(pick(m_s, 0.0, spacing), es, 0.0)
        ws.add(pick(blk.margin_cols(els), how.near, spacing), els, how.near)
        ws.add(stride[blk.samples], es, -math.inf)
        sets.append(ws)
    return sets, spacing


def _round(samples: int, rows_used: int, sol: Solution) -> dict[str, float]:
    return {
        "samples": float(samples),
        "rows": float(rows_used),
        "iterations": float(sol.iterations),
        "seconds": sol.solve_time,
    }


def _refine_rounds(
    backend: _Backend,
    blocks: tuple[ConeBlock, ...],
    sets: list[WorkingSet | CutSet],
    groups: list[int],
    x0: FloatArray,
    spacing: int,
    cuts: bool,
    max_rounds: int,
) -> tuple[Solution, FloatArray, FloatArray | None, list[dict[str, float]]]:
    """Solve, add what the solution violates, solve again until nothing is; then the full problem if need be.

    Returns the last solution, its control points, their errors (None when the full
    problem was solved last) and one row per solve.
    """
    start, tol = backend.start, backend.tol
    rounds: list[dict[str, float]] = []
    worst = math.inf
    for _ in range(max_rounds):
        sub, samples = restrict(blocks, sets)
        sol, p, rows_used = backend.solve_on(sub, samples, x0)
        e = start.errors(p)
        added, worst = 0, math.inf
        for blk, ws, eb in zip(blocks, sets, gather_errors(blocks, e, groups), strict=True):
            mg = blk.margin_cols(eb)
            worst = min(worst, float(mg.min(initial=math.inf)))
            added += ws.refine(mg, eb, -tol, spacing)
        rounds.append({**_round(len(samples), rows_used, sol), "violated_after": float(added)})
        if cuts:
            rounds[-1]["worst_margin"] = worst if math.isfinite(worst) else 0.0
        if not added:
            return sol, p, e, rounds
        x0 = np.asarray(sol.x)
    if cuts:
        raise SolverError(
            f"solver {backend.solver.name!r}: the tangent-plane cuts for the second-order cones did not converge in "
            f"{max_rounds} rounds on N={start.n} (worst margin {worst:.3g}, tolerance {tol:.3g}); use a solver with "
            f"second-order cones (clarabel) or --cones inscribed"
        )
    sub, samples = restrict(blocks, [WorkingSet.everything(blk) for blk in blocks])
    sol, p, rows_used = backend.solve_on(sub, samples, x0)
    rounds.append(_round(len(backend.u), rows_used, sol))
    return sol, p, None, rounds
