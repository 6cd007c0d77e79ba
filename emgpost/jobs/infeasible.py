"""What an infeasible N search says: the problem, the file, the worst margin in the problem's unit, the
option that loosens it and a value of it that would have been feasible.

No N the search tried meets the tolerance: a property of the input and its options (exit 2), not a failure.
The value is the smallest uniform factor s on the problem's tolerance (both ends of its option) with which
the least-squares fit at one of the N tried meets every row (``emgpost.engine.search.tolerance_factor``),
rounded up to three digits and checked on the constraint set's own rows at that tolerance. It makes that
fit feasible, so a run with it succeeds; a smaller value may too, at an N the search did not try.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from emgpost import contracts, problem
from emgpost.engine import search as fit
from emgpost.errors import InfeasibleFitError
from emgpost.problem import FitSpec
from emgpost.types import ConeBlock, ConstraintRows, FloatArray, ToleranceProfile


@dataclass(frozen=True, slots=True)
class Knob:
    """An option pair that sets a tolerance at σ = 1 and σ = 0, and how its values are written."""

    flags: tuple[str, str]  # the MIN and MAX options (the same flag twice for a MIN,MAX pair)
    keys: str  # job-file key(s)
    unit: str  # the option's unit
    scale: float  # option unit per unit of q
    top: float  # the largest value the option takes, in its own unit

    @property
    def name(self) -> str:
        return self.flags[0] if self.flags[0] == self.flags[1] else "/".join(self.flags)

    def values(self, lo: float, hi: float) -> str:
        if self.flags[0] == self.flags[1]:
            return f"{self.flags[0]} {lo:g},{hi:g}"
        return f"{self.flags[0]} {lo:g} {self.flags[1]} {hi:g}"


METRES = Knob(("--rho-min", "--rho-max"), "rho_min, rho_max", "m", 1.0, 100.0)
DEGREES = Knob(("--orientation-tol-deg",) * 2, "orientation_tol_deg", "°", math.degrees(1.0), 180.0)
RADIANS = Knob(("--joint-tol",) * 2, "joint_tol", "rad", 1.0, 2 * math.pi)


def knobs(spec: FitSpec) -> list[tuple[Knob, float, float]]:
    """The options behind ``spec``'s tolerance, each with the (ρ_min, ρ_max) it set [units of q]."""
    if spec.problem == "orientation":
        return [(DEGREES, spec.rho_min, spec.rho_max)]
    if spec.units == "m":  # the position, or joints that are all prismatic
        return [(METRES, spec.rho_min, spec.rho_max)]
    out = [(RADIANS, spec.rho_min, spec.rho_max)]
    if spec.prismatic_rho is not None:  # prismatic joints among revolute ones keep --rho-min/--rho-max
        out.append((METRES, *spec.prismatic_rho))
    return out


def margin_text(spec: FitSpec, margin: float) -> str:
    """A margin [units of q] in the problem's unit: mm, °, rad (joints in both units: rad and m as they come)."""
    if spec.problem == "orientation":
        return f"{math.degrees(margin):.3g}°"
    if spec.units == "m":
        return f"{margin * 1e3:.3g} mm"
    return f"{margin:.3g} {'rad' if spec.prismatic_rho is None else 'rad (prismatic joints: m)'}"


def _up(x: float, digits: int = 3) -> float:
    """``x`` rounded up to ``digits`` significant digits (a suggested tolerance never falls below the need)."""
    step = 10.0 ** (math.floor(math.log10(x)) - digits + 1)
    return float(f"{math.ceil(x / step * (1 - 1e-12)) * step:.{digits}g}")


def _smallest_feasible(
    spec: FitSpec,
    pairs: list[tuple[Knob, float, float]],
    known: fit.Loosening,
    tolerance: ToleranceProfile,
    cset: contracts.ConstraintSet,
    u: FloatArray,
    w: FloatArray,
    solver_rows: Callable[[tuple[ConeBlock, ...]], tuple[ConeBlock, ...]],
) -> str:
    """`` : ρ_min = … are the smallest values that make the least-squares fit at N=… feasible``, checked on the
    set's own rows at that tolerance; or why no value up to the bound does; or nothing."""
    if known.N is None or known.factor is None:
        return ""
    demo, factor = spec.demo, known.factor
    for _ in range(5):
        new = [(k, _up(lo * k.scale * factor), _up(hi * k.scale * factor)) for k, lo, hi in pairs]
        over = [k for k, _, hi in new if hi > k.top]
        if over:
            return f" (no value up to {over[0].top:g} {over[0].unit} makes the fit at an N tried feasible)"
        sure = min(
            v / (ref * k.scale)
            for (k, lo, hi), (_, a, b) in zip(pairs, new, strict=True)
            for v, ref in ((a, lo), (b, hi))
        )
        grown = ToleranceProfile(
            rho=tolerance.rho * sure,
            rho_axis=None if tolerance.rho_axis is None else tolerance.rho_axis * sure,
            mapper=tolerance.mapper,
            notes=tolerance.notes,
        )
        check = cset.rows(demo, u, grown, spec.constraint_options)
        if fit.least_squares_margin(u, demo.q, w, solver_rows(check.blocks), known.N) >= 0:
            said = " and ".join(k.values(a, b) for k, a, b in new)
            are = "is the smallest value that makes" if len(new) == 1 else "are the smallest values that make"
            return f": {said} {are} the least-squares fit at N={known.N} feasible"
        factor *= 1.01
    return ""


def explain(
    spec: FitSpec,
    exc: InfeasibleFitError,
    u: FloatArray,
    w: FloatArray,
    tolerance: ToleranceProfile,
    rows: ConstraintRows,
    plan: problem.ConePlan,
    cset: contracts.ConstraintSet,
) -> InfeasibleFitError:
    """The search's failure, said for one problem (``tolerance`` and ``rows`` are those the search was given)."""
    demo = spec.demo
    where = demo.source.name if demo.source else "the input"
    what = "joint" if spec.problem == "joints" else spec.problem
    tried = exc.tried
    pairs = knobs(spec)
    now = " and ".join(k.values(lo * k.scale, hi * k.scale) for k, lo, hi in pairs)
    top = max(n for n, _ in tried)
    head = (
        f"{where}: the {what} fit is infeasible: no N the search tried ({len(tried)} values from "
        f"{min(n for n, _ in tried)} to {top}{'' if top == exc.n_max else f', of up to {exc.n_max}'}) gives a "
        f"least-squares fit within {now}"
    )

    def solver_rows(blocks: tuple[ConeBlock, ...]) -> tuple[ConeBlock, ...]:
        return plan.apply(problem.shrink(blocks, spec.safety))[0]

    def rows_at(s: float) -> tuple[ConeBlock, ...]:
        # h of every first-party set is proportional to ρ and G independent of it; the value found is
        # checked below on the set's own rows at that tolerance.
        return solver_rows(
            tuple(
                ConeBlock(kind=b.kind, label=b.label, samples=b.samples, G=b.G, h=np.asarray(b.h) * s)
                for b in rows.blocks
            )
        )

    solvable = [(n, m) for n, m in tried if math.isfinite(m)]
    # The linear search may have tried every N: the best few and the densest few are what the factor needs.
    candidates = {n for n, _ in sorted(solvable, key=lambda it: -it[1])[:8]} | {n for n, _ in solvable[-8:]}
    known = fit.tolerance_factor(u, demo.q, w, rows_at, tuple(sorted(candidates)))
    if not known.margins:
        return InfeasibleFitError(
            f"{head}: the fit is singular at every N tried (too few samples per knot span); "
            "check the input's timestamps for gaps and bursts",
            tried=tried,
            n_max=exc.n_max,
        )
    best_n, best_m = max(known.margins.items(), key=lambda it: it[1])
    value = _smallest_feasible(spec, pairs, known, tolerance, cset, u, w, solver_rows)
    why = (
        f"the tolerance is not above the safety distance every row is shrunk by ({spec.safety:g} {spec.units})"
        if float(np.min(tolerance.rho if tolerance.rho_axis is None else tolerance.rho_axis)) <= spec.safety
        else "the tolerance is below the noise of the recording"
    )
    loosen = " and ".join(f"{k.name} (job file: {k.keys})" for k, _, _ in pairs)
    return InfeasibleFitError(
        f"{head} (best: N={best_n}, worst margin {margin_text(spec, best_m)}); {why}: loosen {loosen}{value}; "
        "or check the input for jumps",
        tried=tried,
        n_max=exc.n_max,
    )
