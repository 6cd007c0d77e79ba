"""One fitting problem of a job, stage by stage: ρ from σ → constraint rows → solver and cone plan →
N search → constrained solve → independent verification.

A job runs it for each of its problems (``emgpost.problem.FitSpec``): the demonstration's own axes
(position or joints) and, when the input has quaternions, the orientation. What comes out is typed
(``emgpost.results.ProblemResult``); the pipeline (``emgpost.jobs.pipeline``) puts the problems together.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from emgpost import bounds, contracts, problem
from emgpost.engine import search as fit
from emgpost.engine import solve
from emgpost.engine.verify import verify
from emgpost.errors import CapabilityError, InfeasibleFitError, PluginError, UsageError
from emgpost.job import JobOptions
from emgpost.jobs import outputs, progress
from emgpost.jobs.plugins import Host
from emgpost.problem import FitSpec
from emgpost.results import Constraints, Fit, ProblemResult, Search, Verification
from emgpost.semg import stage as sigma_stage
from emgpost.spline import BSpline
from emgpost.types import ConeBlock, ConstraintRows, Demonstration, FloatArray, Status, ToleranceProfile

log = logging.getLogger("emgpost")


def axes_spec(demo: Demonstration, opts: JobOptions, cname: str) -> FitSpec:
    """The demonstration's own axes: its position, or its joints (whose tolerances are --joint-tol)."""
    joints = demo.kind == "joint"
    units = joint_units(demo) if joints else ()
    metres = not joints or (bool(units) and all(u == "m" for u in units))  # a gripper alone is a length too
    mixed = joints and not metres and "m" in units
    if mixed and cname != "box":
        prismatic = ", ".join(a for a, u in zip(demo.axes, units, strict=True) if u == "m")
        raise UsageError(
            f"{demo.source}: the joints mix radians and metres (prismatic {prismatic}); only per-axis "
            f"constraints hold each joint to a tolerance in its own unit: use -c box"
        )
    return FitSpec(
        problem="joints" if joints else "position",
        demo=demo,
        constraints=cname,
        constraint_options=opts.constraint_options,
        rho_min=opts.rho_min if metres else opts.joint_rho_min,
        rho_max=opts.rho_max if metres else opts.joint_rho_max,
        axis_scale=opts.axis_scale,
        safety=opts.safety,
        axis_units=units,
        prismatic_rho=(opts.rho_min, opts.rho_max) if mixed else None,
    )


def joint_units(demo: Demonstration) -> tuple[str, ...]:
    """Each joint's unit from the reader (``meta["axis_units"]``: "rad" or "m"); radians when it says nothing."""
    given = demo.meta.get("axis_units")
    if isinstance(given, (list, tuple)) and len(given) == demo.dim and all(u in ("rad", "m") for u in given):
        return tuple(str(u) for u in given)
    return ("rad",) * demo.dim


def tolerance_record(spec: FitSpec, tolerance: ToleranceProfile) -> dict[str, object]:
    """The manifest's account of the tolerance the main problem used, each figure in its own unit."""
    unit = spec.units
    out: dict[str, object] = {"units": unit, "rho_min": spec.rho_min, "rho_max": spec.rho_max}
    if unit == "m":
        out.update(rho_min_m=spec.rho_min, rho_max_m=spec.rho_max, option="--rho-min/--rho-max")
    else:
        out.update(rho_min_rad=spec.rho_min, rho_max_rad=spec.rho_max, option="--joint-tol")
    if spec.problem == "joints":
        per = tolerance.per_axis(spec.demo.dim)
        units = spec.axis_units or (unit,) * spec.demo.dim
        prismatic = set(spec.prismatic)
        out["axes"] = [
            {
                "axis": name,
                "unit": units[k],
                "kind": "prismatic" if units[k] == "m" else "revolute",
                "rho_min": spec.prismatic_rho[0] if k in prismatic and spec.prismatic_rho else spec.rho_min,
                "rho_max": spec.prismatic_rho[1] if k in prismatic and spec.prismatic_rho else spec.rho_max,
                "rho_used_min": float(per[:, k].min()),
                "rho_used_max": float(per[:, k].max()),
            }
            for k, name in enumerate(spec.demo.axes)
        ]
        if prismatic and spec.prismatic_rho:
            out.update(rho_min_m=spec.prismatic_rho[0], rho_max_m=spec.prismatic_rho[1])
            out["units"] = "rad (prismatic joints: m)"
            out["option"] = "--joint-tol (prismatic joints: --rho-min/--rho-max)"
    return out


def orientation_spec(demo: Demonstration, rpy: FloatArray, sigma: FloatArray, opts: JobOptions) -> FitSpec:
    """The local roll-pitch-yaw (emgpost.orientation.local_rpy), held by a box of --orientation-tol-deg."""
    target = Demonstration(
        t=demo.t, q=rpy, axes=("roll", "pitch", "yaw"), kind="orientation", sigma=sigma, source=demo.source
    )
    # The safety shrink is in radians here: a thousandth of the positional one (1e-6 m -> 1e-9 rad).
    return FitSpec(
        problem="orientation",
        demo=target,
        constraints="box",
        rho_min=opts.orientation_rho_min,
        rho_max=opts.orientation_rho_max,
        safety=opts.safety * 1e-3,
    )


def tolerance_of(sig: sigma_stage.PoseSigma, spec: FitSpec, opts: JobOptions, host: Host) -> ToleranceProfile:
    """ρ of every sample for ``spec`` from the job's mapper: within [ρ_min, ρ_max], ρ_min where σ is unknown."""
    mapper = host.registry.get("mapper", opts.mapper)
    rho_min, rho_max, demo = spec.rho_min, spec.rho_max, spec.demo
    with_times = host.registry.mapper_takes_times.get(opts.mapper)  # found once, at registration
    rho = np.asarray(
        contracts.map_tolerance(
            mapper, sig.sigma, rho_min, rho_max, dict(opts.mapper_options), np.asarray(demo.t), with_times=with_times
        ),
        dtype=np.float64,
    )
    if rho.shape != sig.sigma.shape or not np.all(np.isfinite(rho)):
        raise PluginError(
            f"mapper {mapper.name!r} returned {rho.shape} values (expected {sig.sigma.shape}, all finite)"
        )
    slack = 1e-12 * rho_max
    if rho.min() < rho_min - slack or rho.max() > rho_max + slack:
        raise PluginError(f"mapper {mapper.name!r} returned ρ outside [ρ_min, ρ_max] = [{rho_min}, {rho_max}]")
    rho = np.clip(rho, rho_min, rho_max)
    notes: tuple[str, ...] = ()
    if not sig.known.all():
        # Missing data never loosens a tolerance.
        rho[~sig.known] = rho_min
        notes = (f"{int((~sig.known).sum())} samples with unknown stiffness use the tightest tolerance ρ_min",)
    rho_axis = None
    if spec.prismatic and spec.prismatic_rho is not None:
        # a prismatic joint's tolerance is a length: the same σ through the same mapper onto [ρ_min, ρ_max] in m
        p_min, p_max = spec.prismatic_rho
        rho_p = np.asarray(
            contracts.map_tolerance(
                mapper, sig.sigma, p_min, p_max, dict(opts.mapper_options), np.asarray(demo.t), with_times=with_times
            ),
            dtype=np.float64,
        ).clip(p_min, p_max)
        rho_p[~sig.known] = p_min
        rho_axis = np.repeat(rho[:, None], demo.dim, axis=1)
        rho_axis[:, list(spec.prismatic)] = rho_p[:, None]
        notes = (
            *notes,
            f"prismatic joints {', '.join(demo.axes[k] for k in spec.prismatic)} are held to "
            f"[{p_min:g}, {p_max:g}] m (--rho-min/--rho-max), the others to [{rho_min:g}, {rho_max:g}] rad (--joint-tol)",
        )
    if spec.axis_scale is not None:
        scale = np.asarray(spec.axis_scale, dtype=np.float64)
        if scale.shape != (demo.dim,) or not np.all(np.isfinite(scale)) or np.any(scale <= 0):
            raise UsageError(
                f"--axis-scale needs {demo.dim} positive factors (one per axis {', '.join(demo.axes)}), got {list(spec.axis_scale)}"
            )
        rho_axis = (rho[:, None] if rho_axis is None else rho_axis) * scale[None, :]
    return ToleranceProfile(rho=rho, rho_axis=rho_axis, mapper=mapper.name, notes=notes)


def scaled(tol: ToleranceProfile, factor: float) -> ToleranceProfile:
    if factor == 1.0:
        return tol
    return ToleranceProfile(
        rho=tol.rho * factor,
        rho_axis=None if tol.rho_axis is None else tol.rho_axis * factor,
        mapper=tol.mapper,
        notes=(*tol.notes, f"fit held to {factor:g} of each tolerance (program share)"),
    )


def tolerance_bound(spec: FitSpec, tolerance: ToleranceProfile, opts: JobOptions, host: Host) -> bounds.ToleranceBound:
    """The straight-line meaning of the tolerance; widening past ρ_max needs ``allow_loosen``."""
    cname = spec.constraints
    cset = host.registry.get("constraint", cname)
    prismatic = spec.prismatic
    if prismatic and tolerance.rho_axis is not None:
        # no straight line across radians and metres: the bound (and what loosens it) is that of the revolute joints
        keep = [k for k in range(spec.demo.dim) if k not in prismatic]
        revolute = ToleranceProfile(rho=tolerance.rho, rho_axis=tolerance.rho_axis[:, keep], mapper=tolerance.mapper)
        bound = bounds.straight_line_bound(cname, revolute, spec.constraint_options, dim=len(keep), constraint_set=cset)
        names = ", ".join(spec.demo.axes[k] for k in prismatic)
        bound = dataclasses.replace(
            bound,
            description=f"{bound.description} over the {len(keep)} revolute joints [rad]; "
            f"the prismatic joints ({names}) are held per axis to their own tolerance [m]",
        )
    else:
        bound = bounds.straight_line_bound(
            cname, tolerance, spec.constraint_options, dim=spec.demo.dim, constraint_set=cset
        )
    top = bound.largest_max
    above = top is not None and top > spec.rho_max * (1 + 1e-9)
    if (bound.loosened or above) and not opts.allow_loosen:
        what = (
            f"{' and '.join(bound.loosened)} loosens the {cname} tolerance past ρ"
            if bound.loosened
            else f"the {cname} tolerance goes past ρ"
        )
        used = (
            f"largest tolerance used {top:.6g}, ρ_max = {spec.rho_max:g}"
            if top is not None
            else f"ρ_max = {spec.rho_max:g}"
        )
        raise UsageError(
            f"{what} ({used}); pass --allow-loosen (job file: allow_loosen = true) to accept it, or use factors <= 1"
        )
    return bound


@dataclass(frozen=True, eq=False, slots=True)
class Fitted:
    """One fitted problem: its typed result, the spline, and the rows it was checked against."""

    spec: FitSpec
    result: ProblemResult
    spline: BSpline
    rows: ConstraintRows


def fit_problem(
    spec: FitSpec,
    u: FloatArray,
    w: FloatArray,
    tolerance: ToleranceProfile,
    lam: float,
    opts: JobOptions,
    host: Host,
    say: Callable[[str], None],
    lap: Callable[[str], None],
) -> Fitted:
    """Constraint rows → solver choice → cone plan → N search → constrained solve → verification, for one problem."""
    label = _label(spec)
    cset, rows = _constraint_rows(spec, u, tolerance, host)
    lap(spec.stage("constraints"))
    solver = _solver(opts, host, rows, spec.constraints)
    # The N search always checks the rows the solve must meet: the exact cones, unless
    # --cones inscribed replaces them by polytopes for a QP-only backend (an N feasible
    # for the ball need not be for its polytope).
    plan = problem.plan_cones(
        rows.cones,
        solver.capabilities.cones,
        cones=opts.cones,
        facets=opts.facets,
        exact=opts.exact,
        solver=solver.name,
        source=spec.constraints,
    )
    solver_rows, approximations = plan.apply(problem.shrink(rows.blocks, spec.safety))
    for note in approximations:
        say(f"approximation: {note}")
    try:
        found = _search_n(spec, u, w, solver_rows, rows, opts, say)
    except InfeasibleFitError as exc:
        from emgpost.jobs import infeasible  # what an infeasible fit needs to explain itself, imported then

        raise infeasible.explain(spec, exc, u, w, tolerance, rows, plan, cset) from None
    lap(spec.stage("search"))
    say(f"{label}: N = {found.N} ({found.N + 1} control points) after {found.solves} least-squares solves")
    given = _Given(spec=spec, u=u, w=w, tolerance=tolerance, lam=lam, opts=opts, say=say, lap=lap)
    constrained, check = _solve_and_verify(given, solver, solver_rows, rows, found.N)
    _tell(label, found.tried, found.minimal, constrained, spec.margin_unit)
    result = ProblemResult(
        problem=spec.problem,
        # the search's own report, and what the job adds to it
        search=Search(**dataclasses.asdict(found), n_start=found.tried[0][0], lam=lam, strategy=constrained.strategy),
        fit=_fit_record(constrained, lam, solver, host, opts, plan.description, approximations),
        verification=check,
        constraints=Constraints(
            name=spec.constraints,
            cones=frozenset(rows.cones),
            rows_per_block={b.label: int(len(b.samples)) for b in rows.blocks},
            notes=tuple(rows.notes),
            meta=dict(rows.meta),
            safety=spec.safety,
        ),
    )
    return Fitted(spec=spec, result=result, spline=constrained.spline, rows=rows)


def search_fit_loop() -> str:
    """Where the N search's fits ran: "compiled" (emgpost/engine/prefixkernel.c) or "numpy" (built without it)."""
    return fit.fit_loop()


def _tell(label: str, tried: Sequence[tuple[int, float]], minimal: bool, constrained: Any, unit: str) -> None:
    """-v: the N search and the solve in detail; -vv: every working-set round (emgpost's logger; off by default)."""
    if not log.isEnabledFor(logging.INFO):
        return
    shown = [*tried[:8], *([(-1, math.nan)] if len(tried) > 16 else []), *tried[max(8, len(tried) - 8) :]]
    steps = ", ".join("…" if n < 0 else f"{n} ({m * 1e3:+.4g})" for n, m in shown)
    log.info("%s: N tried (worst margin %s): %s; minimal: %s", label, unit, steps, "yes" if minimal else "no")
    rounds = list(constrained.rounds)
    rows = sum(int(r.get("rows", 0)) for r in rounds)
    log.info(
        "%s: %s solve: %d round(s), %d rows handed to the solver in all, %.3f s in the solver",
        label,
        constrained.strategy,
        len(rounds),
        rows,
        sum(float(r.get("seconds", 0.0)) for r in rounds),
    )
    for i, r in enumerate(rounds, 1):
        log.debug(
            "%s: round %d: %d samples, %d rows, %d iterations, %.4f s, %d violated after",
            label,
            i,
            int(r.get("samples", 0)),
            int(r.get("rows", 0)),
            int(r.get("iterations", 0)),
            float(r.get("seconds", 0.0)),
            int(r.get("violated_after", 0)),
        )


@dataclass(frozen=True, eq=False, slots=True, kw_only=True)
class _Given:
    """What :func:`fit_problem` was given that its solve-and-verify step uses too."""

    spec: FitSpec
    u: FloatArray
    w: FloatArray
    tolerance: ToleranceProfile
    lam: float
    opts: JobOptions
    say: Callable[[str], None]
    lap: Callable[[str], None]


def _solve_and_verify(
    given: _Given, solver: contracts.SolverBackend, solver_rows: Any, rows: ConstraintRows, n: int
) -> tuple[solve.ConstrainedFit, Verification]:
    """The constrained solve at N = ``n``, then the independent verification against the exact rows."""
    spec, say = given.spec, given.say
    demo, label = spec.demo, _label(spec)
    scale = float(np.median(given.tolerance.rho))
    outputs.update(say, None, f"{label}: solving with {solver.name} at N = {n} (λ = {given.lam:.3g})")
    constrained = solve.solve_constrained(
        given.u,
        demo.q,
        given.w,
        solver_rows,
        n,
        given.lam,
        solver,
        scale=scale,
        options=given.opts.solver_options,
        strategy=given.opts.strategy,
    )
    given.lap(spec.stage("solve"))
    sol = constrained.solution
    if sol is not None:
        said = "solved" if sol.status is Status.SOLVED else f"{sol.status_text} ({sol.status.value}: checked next)"
        say(f"{label}: {solver.name}: {said} in {sol.iterations} iterations, {sol.solve_time:.3f} s")
    outputs.update(say, None, f"{label}: verifying {demo.n} samples")
    check = verify(
        constrained.spline, given.u, demo.t, demo.q, rows.blocks, tolerance=solver.capabilities.accuracy * scale
    )
    given.lap(spec.stage("verify"))
    accepted = sol is not None and sol.status is not Status.SOLVED and check.passed
    say(
        f"{label}: verified {check.samples_checked} samples: worst margin {check.worst_margin * 1e3:.4f} {spec.margin_unit}"
        + (f"; {sol.status_text if sol else ''} accepted: verified at every sample" if accepted else "")
    )
    return constrained, check


def _label(spec: FitSpec) -> str:
    """What the messages have always called the problem: "position" for the demonstration's own axes."""
    return "position" if spec.main else spec.problem


def _constraint_rows(
    spec: FitSpec, u: FloatArray, tolerance: ToleranceProfile, host: Host
) -> tuple[contracts.ConstraintSet, ConstraintRows]:
    """The constraint set's rows for ``spec``, checked against what the set declares."""
    demo, cname = spec.demo, spec.constraints
    cset = host.registry.get("constraint", cname)
    if cset.capabilities.dims is not None and demo.dim not in cset.capabilities.dims:
        raise UsageError(
            f"constraint set {cname!r} supports {cset.capabilities.dims}-D data, the {_label(spec)} has {demo.dim} axes; use box or ball"
        )
    rows: ConstraintRows = cset.rows(demo, u, tolerance, spec.constraint_options)
    if not rows.cones <= cset.capabilities.emits:
        raise PluginError(
            f"constraint set {cname!r} emitted cones {sorted(rows.cones)} but declares {sorted(cset.capabilities.emits)}"
        )
    return cset, rows


def _solver(opts: JobOptions, host: Host, rows: ConstraintRows, cname: str) -> contracts.SolverBackend:
    """--solver, or the one select_solver picks for the rows' cones."""
    if opts.solver:
        named: contracts.SolverBackend = host.registry.get("solver", opts.solver)
        return named
    chosen: contracts.SolverBackend | None = host.hook.select_solver(
        cones=rows.cones, solvers=dict(host.registry.solvers), options={"exact": opts.exact, "cones": opts.cones}
    )
    if chosen is None:
        raise CapabilityError(
            f"no installed solver takes the {sorted(rows.cones)} cones of {cname!r}"
            + (" exactly (--exact)" if opts.exact else "")
            + f"; installed: {', '.join(sorted(host.registry.solvers)) or 'none'}"
        )
    return chosen


def _search_n(
    spec: FitSpec,
    u: FloatArray,
    w: FloatArray,
    solver_rows: Any,
    rows: ConstraintRows,
    opts: JobOptions,
    say: Callable[[str], None],
) -> fit.SearchReport:
    """The smallest feasible N (--search), with a progress line per solve."""
    demo, label = spec.demo, _label(spec)
    n_start = opts.n_start or (max(fit.MIN_N, math.ceil(demo.n / opts.n_ratio)) if opts.n_ratio else fit.MIN_N)
    say(
        f"{label}: searching N ({opts.search}) from N = {n_start} against {sum(len(b.samples) for b in rows.blocks)} constrained samples"
    )
    tried: list[tuple[int, float]] = []

    def searched(n: int, margin: float) -> None:
        tried.append((n, margin))
        outputs.update(
            say,
            progress.search_fraction(tried) if opts.search == "fast" else _scan_fraction(tried, n_start),
            f"{label}: searching N ({opts.search}): {len(tried)} solves, N = {n} "
            f"{'feasible' if margin >= 0 else 'infeasible'}",
        )

    return fit.search_n(u, demo.q, w, solver_rows, n_start=n_start, method=opts.search, progress=searched)  # type: ignore[arg-type]


def _scan_fraction(tried: list[tuple[int, float]], n_start: int) -> float | None:
    """How far an upward scan (``minimal``, ``linear``) is to the smallest feasible N tried so far (None: none yet)."""
    feasible = [n for n, m in tried if m >= 0]
    if not feasible:
        return None
    return min(1.0, (tried[-1][0] - n_start + 1) / (min(feasible) - n_start + 1))


def _fit_record(
    constrained: solve.ConstrainedFit,
    lam: float,
    solver: contracts.SolverBackend,
    host: Host,
    opts: JobOptions,
    cone_handling: str,
    approximations: Sequence[str],
) -> Fit:
    """The typed record of the constrained solve (the manifest's fit section)."""
    sol = constrained.solution
    return Fit(
        J1=constrained.J1,
        J2=constrained.J2,
        lam=lam,
        solver=solver.name,
        solver_plugin=host.registry.origin.get(("solver", solver.name)),
        solver_cones=frozenset(solver.capabilities.cones),
        warm_start=bool(solver.capabilities.warm_start),
        status=sol.status.value if sol else "not-needed",
        status_text=sol.status_text if sol else "",
        iterations=sol.iterations if sol else 0,
        solve_time=sol.solve_time if sol else 0.0,
        warm_started=sol.warm_started if sol else False,
        constraint_rows=constrained.n_constraint_rows,
        strategy=constrained.strategy,
        rounds=constrained.rounds,
        cones=opts.cones,
        cone_handling=cone_handling,
        approximations=tuple(approximations),
        notes=constrained.notes,
        baseline=dict(constrained.baseline),
    )


def program_rows(
    fitted: Fitted, tolerance: ToleranceProfile, u: FloatArray, share: float, host: Host
) -> tuple[ConeBlock, ...]:
    """What programs are held to: the exact rows at the full ``tolerance``, against the demonstrated samples.

    The fit's own rows when it kept the whole tolerance (no program share), else the constraint set's rows again.
    """
    if share == 0:
        return fitted.rows.blocks
    spec = fitted.spec
    cset = host.registry.get("constraint", spec.constraints)
    return tuple(cset.rows(spec.demo, u, tolerance, spec.constraint_options).blocks)
