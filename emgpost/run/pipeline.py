"""One job, end to end: read → σ → ρ → cone rows → N search → constrained solve
→ independent verification → exporters → manifest.

Outputs are written into a staging directory next to the output directory
and moved in only after verification passed and every exporter finished, the
manifest last; a failed job leaves nothing behind.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import logging
import math
import os
import shutil
import tempfile
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from emgpost import atomic, bounds, orientation, problem
from emgpost.fit import search as fit
from emgpost.run import manifest
from emgpost.fit import metrics
from emgpost.run import progress
from emgpost.semg import stage as stiffness
from emgpost.fit import timelaw
from emgpost.errors import CapabilityError, EmgpostError, InputError, PluginError, UsageError
from emgpost.export import program as export_program
from emgpost.run.plugins import Host
from emgpost.trajectory import JobRecord, Trajectory
from emgpost.types import ConstraintRows, Demonstration, ToleranceProfile
from emgpost.fit.verify import verify
from emgpost.job import (CERTIFICATE_SUFFIX, DEFAULT_SMOOTHING, PAPER_LAMBDA, PROGRAM_SHARE, SMOOTHING_FORMULA, Job, JobOptions, JobResult, smoothing_lambda, smoothing_mu)

log = logging.getLogger("emgpost")

# Bounds on the numeric job options (README, "Options"; docs/limits.md). A value
# outside them is a usage error (exit 2) naming the option, before anything is
# read or allocated; the sizes that depend on the input (sampled exports,
# inscribed polytopes) are estimated once the input is read and refused above
# MEMORY_LIMIT bytes. $EMGPOST_MEMORY_LIMIT_GB raises or lowers the limit.
MEMORY_LIMIT_GB = 2.0
MAX_RATE_HZ = 100_000.0  # sampled exports
MAX_FACETS = 4096  # inscribed polytope facets
MAX_N_START = 10_000_000  # before the read; after it, at most the number of samples
MAX_AXES = 64  # entries of --vmax/--amax/--axis-scale
EXPORT_FLOATS_PER_SAMPLE = 64  # bytes/8 a sampled export holds per output sample (measured ~60: spline-json + samples-csv arrays and text)
FACET_FLOATS = 4  # float64 values per (sample, facet) row of an inscribed polytope (G row entries and h)
_BOUNDS: dict[str, tuple[str, float, float, bool]] = {
    # JobOptions field: (option as the user names it, low, high, low is exclusive)
    "rho_min": ("--rho-min (rho_min)", 0.0, 100.0, True),
    "rho_max": ("--rho-max (rho_max)", 0.0, 100.0, True),
    "lam": ("--lambda (lambda)", 0.0, 1e12, False),
    "smoothing": ("--smoothing (smoothing)", 0.0, 1e12, False),
    "n_ratio": ("--n-ratio (n_ratio)", 1.0, 1e9, False),
    "safety": ("--safety (safety)", 0.0, 0.01, False),
    "speed": ("--speed (speed)", 0.0, 1e3, True),
    "accel": ("--accel (accel)", 0.0, 1e4, True),
}


def memory_limit() -> float:
    """Bytes a job may plan to hold for one array family (default 2 GB)."""
    raw = os.environ.get("EMGPOST_MEMORY_LIMIT_GB", "")
    try:
        gb = float(raw) if raw.strip() else MEMORY_LIMIT_GB
    except ValueError:
        raise UsageError(f"$EMGPOST_MEMORY_LIMIT_GB must be a number of gigabytes, got {raw!r}") from None
    if not (math.isfinite(gb) and gb > 0):
        raise UsageError(f"$EMGPOST_MEMORY_LIMIT_GB must be a positive number of gigabytes, got {raw!r}")
    return gb * 1e9


def _number(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise UsageError(f"{name} must be a number, got {value!r}")
    return float(value)


def _in_bounds(name: str, value: Any, lo: float, hi: float, lo_open: bool, unit: str = "") -> float:
    x = _number(name, value)
    if not math.isfinite(x):
        raise UsageError(f"{name} must be a finite number, got {value}")
    if (x <= lo if lo_open else x < lo) or x > hi:
        raise UsageError(f"{name} must be in {'(' if lo_open else '['}{lo:g}, {hi:g}]{unit}, got {value}")
    return x


def _export_rates(opts: JobOptions) -> list[tuple[str, float]]:
    """(option name, value) of every ``rate`` in the export options, checked finite, positive and <= MAX_RATE_HZ."""
    out = []
    for exporter, table in (opts.export_options or {}).items():
        if not isinstance(table, dict) or table.get("rate") is None:
            continue
        name = "--rate (rate)" if exporter == "*" else f"export option {exporter}.rate"
        try:
            out.append((name, _in_bounds(name, table["rate"], 0.0, MAX_RATE_HZ, True, " Hz")))
        except UsageError:
            raise UsageError(f"{name}: rate must be a positive number of Hz (finite, at most {MAX_RATE_HZ:g}); "
                             f"got {table['rate']!r}") from None
    return out


def _output_duration(opts: JobOptions, demo: Demonstration) -> tuple[float, str]:
    """An estimate of the trajectory's duration (s) under its time law, and what it is."""
    duration = max(float(demo.duration), 0.0)
    if opts.time_law == "demo" or demo.n < 2:
        return duration, "demonstration"
    q = np.asarray(demo.q, dtype=np.float64)
    length = float(np.sum(np.linalg.norm(np.diff(q, axis=0), axis=1)))  # the fit stays within ρ of this path
    if opts.time_law == "constant-speed":
        return length / opts.speed + opts.speed / opts.accel, "constant-speed trajectory (estimate)"
    return max(length / min(opts.vmax), 2.0 * math.sqrt(length / min(opts.amax))), "time-optimal trajectory (estimate)"


def _check_sizes(opts: JobOptions, demo: Demonstration) -> None:
    """Refuse options whose arrays for this input would pass the memory limit (exit 2, with the estimate)."""
    limit = memory_limit()

    def refuse(name: str, need: float, what: str, fix: str) -> None:
        raise UsageError(
            f"{name}: {what} would need about {need / 1e9:.3g} GB, more than the {limit / 1e9:g} GB limit "
            f"(set $EMGPOST_MEMORY_LIMIT_GB to change it); {fix}"
        )

    if opts.n_start is not None and opts.n_start > demo.n:
        raise UsageError(f"--n-start (n_start) must be at most the number of samples ({demo.n}), got {opts.n_start}")
    duration, span = _output_duration(opts, demo)
    rates = _export_rates(opts)
    if not rates and opts.time_law != "demo" and demo.duration > 0:  # sampled exports default to the demonstration's rate
        rates = [(f"--time-law {opts.time_law} (--speed/--accel/--vmax/--amax)", (demo.n - 1) / float(demo.duration))]
    for name, rate in rates:
        need = duration * rate * EXPORT_FLOATS_PER_SAMPLE * 8.0
        if need > limit:
            most = limit / (max(duration, 1e-9) * EXPORT_FLOATS_PER_SAMPLE * 8.0)
            fix = (f"use a rate of at most {most:.4g} Hz" if name.startswith(("--rate", "export option"))
                   else "use faster limits or --rate to sample less often")
            refuse(name, need, f"{rate:g} Hz over the {duration:.4g} s {span} ({duration * rate:.3g} samples)", fix)
    if opts.facets is not None:
        need = float(demo.n) * opts.facets * FACET_FLOATS * 8.0
        if need > limit:
            most = max(3, int(limit / (max(demo.n, 1) * FACET_FLOATS * 8.0)))
            refuse("--facets (facets)", need, f"{opts.facets} facets for {demo.n} samples", f"use at most {most} facets")


def _check_options(opts: JobOptions, host: Host) -> None:
    for name, value in (("--rho-min", opts.rho_min), ("--rho-max", opts.rho_max)):
        if not (math.isfinite(_number(name, value)) and value > 0):
            raise UsageError(f"{name} (rho_min/rho_max) must be a positive length in metres, got {value}")
    if opts.rho_min > opts.rho_max:
        raise UsageError(f"--rho-min ({opts.rho_min} m) is larger than --rho-max ({opts.rho_max} m); swap them")
    if opts.lam is not None and not (math.isfinite(_number("--lambda", opts.lam)) and opts.lam >= 0):
        raise UsageError(f"λ (--lambda) must be >= 0, got {opts.lam}")
    if opts.smoothing is not None:
        if opts.lam is not None:
            raise UsageError("give either --lambda (the paper's λ) or --smoothing (duration-invariant μ), not both")
        if not (math.isfinite(_number("--smoothing", opts.smoothing)) and opts.smoothing >= 0):
            raise UsageError(f"--smoothing must be >= 0, got {opts.smoothing}")
    if opts.n_start is not None:
        n = _number("--n-start (n_start)", opts.n_start)
        if n < fit.MIN_N:
            raise UsageError(f"--n-start must be at least {fit.MIN_N}, got {opts.n_start}")
        if n != int(n) or n > MAX_N_START:
            raise UsageError(f"--n-start (n_start) must be an integer in [{fit.MIN_N}, {MAX_N_START}] "
                             f"(and at most the number of samples), got {opts.n_start}")
    if opts.n_ratio is not None and not _number("--n-ratio", opts.n_ratio) >= 1:
        raise UsageError(f"--n-ratio must be >= 1 sample per control point, got {opts.n_ratio}")
    if not _number("--safety", opts.safety) >= 0:
        raise UsageError(f"safety distance must be >= 0, got {opts.safety}")
    for name, value, what in (("--speed", opts.speed, "path speed"), ("--accel", opts.accel, "acceleration")):
        if not (math.isfinite(_number(name, value)) and value > 0):
            raise UsageError(f"{name} must be a positive {what}, got {value}")
    for field_name, (name, lo, hi, lo_open) in _BOUNDS.items():  # finite, and the upper bounds
        value = getattr(opts, field_name)
        if value is not None:
            _in_bounds(name, value, lo, hi, lo_open)
    if opts.time_law not in timelaw.LAWS:
        raise UsageError(f"unknown time law {opts.time_law!r}; valid: {', '.join(timelaw.LAWS)}")
    for name, lo, hi, k, top in (("--orientation-tol-deg", opts.orientation_rho_min, opts.orientation_rho_max, math.degrees(1), math.pi),
                                 ("--joint-tol", opts.joint_rho_min, opts.joint_rho_max, 1.0, 2 * math.pi)):
        lo, hi = _number(name, lo), _number(name, hi)
        if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo <= hi):
            raise UsageError(f"{name} MIN,MAX must satisfy 0 < MIN <= MAX, got {lo * k:g},{hi * k:g}")
        if hi > top:
            raise UsageError(f"{name} MAX must be at most {top * k:g}, got {hi * k:g}")
    for name, lim, top in (("--vmax", opts.vmax, 1e4), ("--amax", opts.amax, 1e5)):
        if not lim or len(lim) > MAX_AXES or not all(
                not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v) and v > 0 for v in lim):
            raise UsageError(f"{name} must be positive limits (one value, or one per axis), got {list(lim)[:MAX_AXES]}")
        if max(lim) > top:
            raise UsageError(f"{name} limits must be at most {top:g}, got {max(lim):g}")
    if opts.axis_scale is not None and (len(opts.axis_scale) > MAX_AXES or not all(
            not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v) and 0 < v <= 1e3 for v in opts.axis_scale)):
        raise UsageError(f"--axis-scale must be positive factors of at most 1000, one per axis, got {list(opts.axis_scale)[:MAX_AXES]}")
    if opts.strategy not in ("working-set", "full"):
        raise UsageError(f"unknown solve strategy {opts.strategy!r}; valid: working-set, full")
    if opts.search not in ("fast", "linear"):
        raise UsageError(f"unknown N search {opts.search!r}; valid: fast, linear")
    if opts.cones not in ("exact", "inscribed"):
        raise UsageError(f"unknown --cones {opts.cones!r}; valid: exact (tangent-plane cuts on QP-only solvers), inscribed (polytopes)")
    if opts.exact and opts.cones == "inscribed":
        raise UsageError("--exact refuses the inscribed-polytope approximation that --cones inscribed asks for; drop one of them")
    if opts.facets is not None:
        f = _number("--facets (facets)", opts.facets)
        if f < 3:
            raise UsageError(f"--facets must be at least 3, got {opts.facets}")
        if f != int(f) or f > MAX_FACETS:
            raise UsageError(f"--facets (facets) must be an integer in [3, {MAX_FACETS}], got {opts.facets}")
    if opts.program_share is not None and not (math.isfinite(_number("--program-share", opts.program_share))
                                               and 0 <= opts.program_share < 1):
        raise UsageError(f"--program-share must be a share of the tolerance in [0, 1), got {opts.program_share}")
    _export_rates(opts)
    memory_limit()
    reg = host.registry
    if opts.reader:
        reg.get("reader", opts.reader)
    reg.get("mapper", opts.mapper)
    if opts.constraints:
        reg.get("constraint", opts.constraints)
    if opts.solver:
        reg.get("solver", opts.solver)
    for name in opts.exporters:
        reg.get("exporter", name)


def _read(job: Job, host: Host) -> tuple[Demonstration, str]:
    path = job.input
    if not path.exists():
        raise InputError(f"{path}: no such file or directory")
    reg = host.registry
    if job.options.reader:
        reader = reg.get("reader", job.options.reader)
    else:
        reader = host.hook.select_reader(path=path, readers=dict(reg.readers), options=job.options.reader_options)
        if reader is None:
            kinds = "; ".join(f"{n}: {', '.join(r.capabilities.suffixes)}" for n, r in sorted(reg.readers.items()))
            raise InputError(f"{path}: no installed reader takes this input ({kinds or 'no readers installed'}); name one with --reader")
    # File-valued reader options name files inside the input's own folder (every reader, not only ours).
    from emgpost import companions as recording

    for key in recording.FILE_OPTIONS:
        if job.options.reader_options.get(key) not in (None, ""):
            recording.option_file(path, job.options.reader_options[key], key, must_exist=False)
    try:
        demo = reader.read(path, job.options.reader_options)
    except EmgpostError:
        raise
    except ValueError as exc:  # a Demonstration invariant: the reader produced inconsistent arrays
        raise InputError(f"{path}: {exc}") from exc
    if not isinstance(demo, Demonstration):
        raise PluginError(f"reader {reader.name!r} returned {type(demo).__name__}, not a Demonstration")
    _check_sizes(job.options, demo)
    return demo, reader.name


def _tolerance(sig: stiffness.Stiffness, demo: Demonstration, opts: JobOptions, host: Host) -> ToleranceProfile:
    mapper = host.registry.get("mapper", opts.mapper)
    mopts = dict(opts.mapper_options)
    ac = mopts.get("antichatter")
    if isinstance(ac, dict) and "t" not in ac:
        mopts["antichatter"] = {**ac, "t": np.asarray(demo.t)}  # rate limits need the pose clock
    rho = np.asarray(mapper.map(sig.sigma, opts.rho_min, opts.rho_max, mopts), dtype=np.float64)
    if rho.shape != sig.sigma.shape or not np.all(np.isfinite(rho)):
        raise PluginError(f"mapper {mapper.name!r} returned {rho.shape} values (expected {sig.sigma.shape}, all finite)")
    slack = 1e-12 * opts.rho_max
    if rho.min() < opts.rho_min - slack or rho.max() > opts.rho_max + slack:
        raise PluginError(f"mapper {mapper.name!r} returned ρ outside [ρ_min, ρ_max] = [{opts.rho_min}, {opts.rho_max}]")
    rho = np.clip(rho, opts.rho_min, opts.rho_max)
    notes: tuple[str, ...] = ()
    if not sig.known.all():
        # Missing data never loosens a tolerance.
        rho[~sig.known] = opts.rho_min
        notes = (f"{int((~sig.known).sum())} samples with unknown stiffness use the tightest tolerance ρ_min",)
    rho_axis = None
    if opts.axis_scale is not None:
        scale = np.asarray(opts.axis_scale, dtype=np.float64)
        if scale.shape != (demo.dim,) or not np.all(np.isfinite(scale)) or np.any(scale <= 0):
            raise UsageError(
                f"--axis-scale needs {demo.dim} positive factors (one per axis {', '.join(demo.axes)}), got {list(opts.axis_scale)}"
            )
        rho_axis = rho[:, None] * scale[None, :]
    return ToleranceProfile(rho=rho, rho_axis=rho_axis, mapper=mapper.name, notes=notes)


def _program_share(opts: JobOptions, host: Host) -> float:
    """β when a requested exporter writes a controller path, else 0 (the fit keeps the whole tolerance)."""
    programs = [n for n in opts.exporters if getattr(host.registry.get("exporter", n).capabilities, "controller_path", False)]
    if not programs:
        return 0.0
    return PROGRAM_SHARE if opts.program_share is None else float(opts.program_share)


def _scaled(tol: ToleranceProfile, factor: float) -> ToleranceProfile:
    if factor == 1.0:
        return tol
    return ToleranceProfile(rho=tol.rho * factor, rho_axis=None if tol.rho_axis is None else tol.rho_axis * factor,
                            mapper=tol.mapper, notes=(*tol.notes, f"fit held to {factor:g} of each tolerance (program share)"))


def _bound(cname: str, demo: Demonstration, tolerance: ToleranceProfile, opts: JobOptions, host: Host) -> bounds.ToleranceBound:
    """The straight-line meaning of the tolerance; widening past ρ_max needs ``allow_loosen``."""
    cset = host.registry.get("constraint", cname)
    bound = bounds.straight_line_bound(cname, tolerance, opts.constraint_options, dim=demo.dim, constraint_set=cset)
    rho_max = opts.joint_rho_max if demo.kind == "joint" else opts.rho_max
    top = bound.largest_max
    above = top is not None and top > rho_max * (1 + 1e-9)
    if (bound.loosened or above) and not opts.allow_loosen:
        what = (f"{' and '.join(bound.loosened)} loosens the {cname} tolerance past ρ" if bound.loosened
                else f"the {cname} tolerance goes past ρ")
        used = f"largest tolerance used {top:.6g}, ρ_max = {rho_max:g}" if top is not None else f"ρ_max = {rho_max:g}"
        raise UsageError(f"{what} ({used}); pass --allow-loosen (job file: allow_loosen = true) to accept it, or use factors <= 1")
    return bound


def run(job: Job, host: Host, *, progress: Callable[[str], None] | None = None) -> JobResult:
    """Run one job; on any error nothing is written to ``job.out`` and ``job_failed`` is called."""
    say = progress or log.info
    host.hook.job_started(job=job)
    try:
        result = _run(job, host, say)
    except BaseException as exc:
        with contextlib.suppress(Exception):
            host.hook.job_failed(job=job, error=exc)
        raise
    host.hook.job_finished(job=job, result=result)
    return result


@dataclass(frozen=True, eq=False, slots=True)
class _FitResult:
    """One fitted problem (the position, or the orientation of a 6-D demonstration)."""

    search: fit.SearchReport
    constrained: fit.ConstrainedFit
    check: Any  # emgpost.fit.verify.Verification
    solver: Any
    rows: ConstraintRows
    approximations: list[str]
    cone_handling: str = "native second-order cones"

    def summary(self) -> dict[str, Any]:
        sol = self.constrained.solution
        return {
            "N": self.search.N, "search_solves": self.search.solves, "solver": self.solver.name,
            "status": sol.status.value if sol else "not-needed", "iterations": sol.iterations if sol else 0,
            "J1": self.constrained.J1, "J2": self.constrained.J2, "verification": self.check.as_dict(),
            "approximation": self.approximations, "cone_handling": self.cone_handling,
        }


def _fit(
    label: str, demo: Demonstration, u: np.ndarray, w: np.ndarray, tolerance: ToleranceProfile, cname: str, lam: float,
    opts: JobOptions, host: Host, say: Callable[[str], None], lap: Callable[[str], None],
) -> _FitResult:
    """Constraint rows → solver choice → N search → constrained solve → verification, for one problem."""
    cset = host.registry.get("constraint", cname)
    if cset.capabilities.dims is not None and demo.dim not in cset.capabilities.dims:
        raise UsageError(
            f"constraint set {cname!r} supports {cset.capabilities.dims}-D data, the {label} has {demo.dim} axes; use box or ball"
        )
    rows: ConstraintRows = cset.rows(demo, u, tolerance, opts.constraint_options)
    if not rows.cones <= cset.capabilities.emits:
        raise PluginError(f"constraint set {cname!r} emitted cones {sorted(rows.cones)} but declares {sorted(cset.capabilities.emits)}")
    lap(f"{label}_constraints" if label != "position" else "constraints")
    if opts.solver:
        solver = host.registry.get("solver", opts.solver)
    else:
        solver = host.hook.select_solver(cones=rows.cones, solvers=dict(host.registry.solvers), options={"exact": opts.exact, "cones": opts.cones})
        if solver is None:
            raise CapabilityError(
                f"no installed solver takes the {sorted(rows.cones)} cones of {cname!r}"
                + (" exactly (--exact)" if opts.exact else "")
                + f"; installed: {', '.join(sorted(host.registry.solvers)) or 'none'}"
            )
    solver_rows = problem.shrink(rows.blocks, opts.safety * (1.0 if label == "position" else 1e-3))
    approximations: list[str] = []
    missing = rows.cones - solver.capabilities.cones
    if missing - {"soc"}:
        raise CapabilityError(f"solver {solver.name!r} cannot take {sorted(missing)} cones emitted by {cname!r}")
    # The N search always checks the rows the solve must meet: the exact cones, unless
    # --cones inscribed replaces them by polytopes for a QP-only backend (an N feasible
    # for the ball need not be for its polytope).
    cone_handling = "native second-order cones" if "soc" in rows.cones else "no second-order cones"
    if "soc" in missing:
        if opts.cones == "inscribed":
            solver_rows, approximations = problem.inscribe(solver_rows, opts.facets)
            cone_handling = "inscribed polytope (conservative: N and J above the exact cones')"
            for note in approximations:
                say(f"approximation: {note}")
        else:
            cone_handling = "tangent-plane cuts (exact cones: added where the solution leaves a cone, until none does)"
    n_start = opts.n_start or (max(fit.MIN_N, math.ceil(demo.n / opts.n_ratio)) if opts.n_ratio else fit.MIN_N)
    say(f"{label}: searching N ({opts.search}) from N = {n_start} against {sum(len(b.samples) for b in rows.blocks)} constrained samples")
    tried: list[tuple[int, float]] = []

    def searched(n: int, margin: float) -> None:
        tried.append((n, margin))
        _update(say, progress.search_fraction(tried), f"{label}: searching N ({opts.search}): {len(tried)} solves, N = {n} "
                f"{'feasible' if margin >= 0 else 'infeasible'}")

    search = fit.search_n(u, demo.q, w, solver_rows, n_start=n_start, method=opts.search, progress=searched)  # type: ignore[arg-type]
    lap(f"{label}_search" if label != "position" else "search")
    say(f"{label}: N = {search.N} ({search.N + 1} control points) after {search.solves} least-squares solves")
    scale = float(np.median(tolerance.rho))
    _update(say, None, f"{label}: solving with {solver.name} at N = {search.N} (λ = {lam:.3g})")
    constrained = fit.solve_constrained(
        u, demo.q, w, solver_rows, search.N, lam, solver, scale=scale, options=opts.solver_options, strategy=opts.strategy,
    )
    lap(f"{label}_solve" if label != "position" else "solve")
    sol = constrained.solution
    if sol is not None:
        say(f"{label}: {solver.name}: {sol.status_text} in {sol.iterations} iterations, {sol.solve_time:.3f} s")
    _update(say, None, f"{label}: verifying {demo.n} samples")
    check = verify(constrained.spline, u, demo.t, demo.q, rows.blocks, tolerance=solver.capabilities.accuracy * scale)
    lap(f"{label}_verify" if label != "position" else "verify")
    unit = "mm" if demo.kind == "cartesian" else "mrad"
    say(f"{label}: verified {check.samples_checked} samples: worst margin {check.worst_margin * 1e3:.4f} {unit}")
    return _FitResult(search=search, constrained=constrained, check=check, solver=solver, rows=rows, approximations=approximations,
                      cone_handling=cone_handling)


def _update(say: Callable[[str], None], fraction: float | None, text: str | None = None) -> None:
    """Tell a progress line (emgpost.run.progress.Line) how far the current stage is; plain callbacks take no fractions."""
    update = getattr(say, "update", None)
    if update is not None:
        update(fraction, text)


def _check_input(path: Path) -> None:
    """A regular file or a folder (rosbag2), after symlinks; FIFOs, devices and sockets are refused unopened."""
    import stat

    from emgpost.run.inputs import kind_of

    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        raise InputError(f"{path}: no such file or directory") from None
    except OSError as exc:
        raise InputError(f"{path}: cannot be read: {exc.strerror or exc}") from None
    if not (stat.S_ISREG(mode) or stat.S_ISDIR(mode)):
        raise InputError(f"{path}: is a {kind_of(mode)}, not a file; emgpost reads regular files and rosbag2 folders "
                         "(copy the recording into a file first)")


def _run(job: Job, host: Host, say: Callable[[str], None]) -> JobResult:
    # The input's hash and the environment's versions go in the manifest but do not
    # depend on the fit: a worker thread works them out meanwhile (hashlib and file
    # reads release the GIL), about 25 ms off a one-minute demo.
    _check_input(job.input)  # before anything opens it: a FIFO or a device would block the hash thread for ever
    background = ThreadPoolExecutor(max_workers=1, thread_name_prefix="emgpost-manifest")
    try:
        return _run_job(job, host, say, background.submit(manifest.sha256_of, job.input), background.submit(manifest.environment))
    finally:
        background.shutdown(wait=False, cancel_futures=True)


def _run_job(job: Job, host: Host, say: Callable[[str], None], input_sha: Future[str], env: Future[dict[str, Any]]) -> JobResult:
    opts = job.options
    clock: dict[str, float] = {}
    _check_options(opts, host)
    _check_out(job)
    stamp = time.perf_counter()

    def lap(name: str) -> None:
        nonlocal stamp
        now = time.perf_counter()
        clock[name] = now - stamp
        stamp = now

    _update(say, None, f"reading {job.input.name}")
    demo, reader_name = _read(job, host)
    lap("read")
    say(f"read {demo.n} samples over {demo.duration:.2f} s from {job.input.name} ({reader_name})")
    _update(say, None, "stiffness σ" + (" from the sEMG" if demo.emg is not None else ""))
    sig = stiffness.compute(demo, opts.emg)
    if demo.emg is not None or demo.mvc is not None:  # σ is all the rest needs: 77 MB of raw 8-channel sEMG on 10 min at 1 kHz
        demo = dataclasses.replace(demo, emg=None, mvc=None)
    lap("stiffness")
    bad = sum(iv["samples"] for iv in sig.report.get("unknown_intervals", []) if iv["reason"] == "out-of-range")
    if bad:
        say(f"note: {bad} stiffness values outside [0, 1] were treated as unknown (tolerance ρ_min there)")
    if sig.report["source"] == "sEMG chain":
        cal = sig.report["calibration"]
        say(f"σ from {len(sig.report['channels'])}-channel sEMG, e_max {cal['e_max']:.4g} ({cal['source']}); "
            f"median σ {sig.report['sigma_median'] or float('nan'):.3f}, {sig.report['unknown_samples']} samples unknown")
    for note in sig.report.get("notes", []):
        say(note if note.startswith("warning: ") else f"note: {note}")
    if demo.kind == "joint":
        tolerance = _tolerance(sig, demo, dataclasses.replace(opts, rho_min=opts.joint_rho_min, rho_max=opts.joint_rho_max), host)
    else:
        tolerance = _tolerance(sig, demo, opts, host)
    u = fit.sample_parameters(demo.t)
    w = np.ones(demo.n)
    mu = opts.smoothing if opts.smoothing is not None else DEFAULT_SMOOTHING
    lam = opts.lam if opts.lam is not None else smoothing_lambda(mu, float(w.sum()), demo.duration)
    cname = opts.constraints or ("cylinder" if demo.kind == "cartesian" and demo.dim == 3 else "box")
    bound = _bound(cname, demo, tolerance, opts, host)
    share = _program_share(opts, host)
    if share > 0:
        say(f"program exporters: the fit keeps {100 * (1 - share):g} % of every tolerance, their paths get the rest (--program-share)")
    pos = _fit("position", demo, u, w, _scaled(tolerance, 1.0 - share), cname, lam, opts, host, say, lap)
    # Programs are held to the job's exact rows at the full tolerance, against the demonstrated samples.
    exact_rows = pos.rows.blocks if share == 0 else host.registry.get("constraint", cname).rows(
        demo, u, tolerance, opts.constraint_options).blocks
    search, constrained, check, solver, rows, approximations = pos.search, pos.constrained, pos.check, pos.solver, pos.rows, pos.approximations
    scale = float(np.median(tolerance.rho))
    sol = constrained.solution

    ori: _FitResult | None = None
    ori_exact: tuple[Any, ...] = ()
    ori_doc: dict[str, Any] = {"fitted": False}
    if demo.quat is not None and opts.orientation:
        rpy, q_ref, ori_info = orientation.local_rpy(demo.quat, demo.t, str(job.input))
        odemo = Demonstration(t=demo.t, q=rpy, axes=("roll", "pitch", "yaw"), kind="joint", sigma=sig.sigma, source=demo.source)
        otol = _tolerance(sig, odemo, dataclasses.replace(opts, rho_min=opts.orientation_rho_min, rho_max=opts.orientation_rho_max,
                                                          axis_scale=None), host)
        ori = _fit("orientation", odemo, u, w, _scaled(otol, 1.0 - share), "box", lam, dataclasses.replace(opts, constraint_options={}),
                   host, say, lap)
        ori_exact = ori.rows.blocks if share == 0 else host.registry.get("constraint", "box").rows(odemo, u, otol, {}).blocks
        ori_doc = {
            "fitted": True, **ori_info, "constraints": "box", "rho_min_rad": opts.orientation_rho_min,
            "rho_max_rad": opts.orientation_rho_max, **ori.summary(),
        }
    elif demo.quat is not None:
        ori_doc = {"fitted": False, "reason": "--no-orientation"}

    law = None
    if opts.time_law != "demo":
        if opts.time_law == "constant-speed":
            law = timelaw.constant_speed(constrained.spline, opts.speed, opts.accel, demo_time=(float(demo.t[0]), demo.duration))
        else:
            law = timelaw.time_optimal(constrained.spline, opts.vmax, opts.amax, demo_time=(float(demo.t[0]), demo.duration))
        lap("time_law")
        say(f"time law {law.name}: {law.duration:.3f} s (demonstration {demo.duration:.3f} s)")

    info = {"source": job.input.name, "emgpost_version": manifest.version_of("emgpost") or "unknown", "job": job.input.stem,
            "tolerance_meaning": bound.description, "straight_line_bound_max_m": bound.bound_max,
            "largest_tolerance_used_m": bound.largest_max}
    traj = Trajectory(
        spline=constrained.spline, t0=float(demo.t[0]), t1=float(demo.t[0]) + (law.duration if law else demo.duration),
        axes=demo.axes, units="m" if demo.kind == "cartesian" else "rad", kind=demo.kind, demo=demo, tolerance=tolerance,
        u=u, info=info, law=law, orientation=ori.constrained.spline if ori else None,
        q_ref=q_ref if ori else None, orientation_tolerance=otol.rho if ori else None,
        constraints=exact_rows, safety=opts.safety, orientation_constraints=ori_exact if ori else (),
        orientation_target=rpy if ori else None, program_share=share,
        sigma=np.where(sig.known, sig.sigma, np.nan),  # from a column, a topic or the sEMG chain alike
    )
    rate = (demo.n - 1) / demo.duration
    _update(say, None, "metrics before and after")
    ts = traj.times(rate)
    before = metrics.demonstration(demo.t, demo.q, demo.axes)
    after = metrics.profile(ts, traj.position(ts), traj.velocity(ts), traj.acceleration(ts), traj.jerk(ts), demo.axes)
    lap("metrics")
    doc: dict[str, Any] = {
        "$schema": manifest.SCHEMA_ID,
        "emgpost_version": info["emgpost_version"],
        "created_unix": time.time(),
        "input": {
            "path": str(job.input), "name": job.input.name, "sha256": input_sha.result(),
            "reader": reader_name, "samples": demo.n, "duration_s": demo.duration, "axes": list(demo.axes),
            "kind": demo.kind, "reader_notes": _jsonable(demo.meta),
        },
        "options": _jsonable(dataclasses.asdict(opts)),
        "smoothing": {
            "lambda": lam,
            "mu_s4": smoothing_mu(lam, float(w.sum()), demo.duration),
            "source": "lambda" if opts.lam is not None else ("smoothing" if opts.smoothing is not None else "default"),
            "default_mu_s4": DEFAULT_SMOOTHING,
            "conversion": SMOOTHING_FORMULA,
            "weight_sum": float(w.sum()), "duration_s": demo.duration,
        },
        "stiffness": sig.report,
        "tolerance": {
            "notes": list(tolerance.notes),
            "mapper": tolerance.mapper, "rho_min_m": opts.rho_min, "rho_max_m": opts.rho_max,
            "rho_used_min": float(tolerance.rho.min()), "rho_used_max": float(tolerance.rho.max()),
            "rho_median": scale,
            **bound.as_dict(), "allow_loosen": opts.allow_loosen,
        },
        "constraints": {
            "set": cname, "cones": sorted(rows.cones), "rows_per_block": {b.label: int(len(b.samples)) for b in rows.blocks},
            "notes": list(rows.notes), "meta": _jsonable(rows.meta), "safety_shrink": opts.safety,
        },
        "search": {
            "method": search.method, "N": search.N, "control_points": search.N + 1, "n_start": search.tried[0][0],
            "solves": search.solves, "coarse_solves": search.coarse_solves, "seconds": search.seconds, "tried": [[n, m if math.isfinite(m) else "singular"] for n, m in search.tried],
        },
        "solver": {
            "name": solver.name,
            "capabilities": {"cones": sorted(solver.capabilities.cones), "warm_start": solver.capabilities.warm_start},
            "plugin": host.registry.origin.get(("solver", solver.name)),
            "status": sol.status.value if sol else "not-needed",
            "status_text": sol.status_text if sol else "",
            "iterations": sol.iterations if sol else 0,
            "solve_time_s": sol.solve_time if sol else 0.0,
            "warm_started": sol.warm_started if sol else False,
            "constraint_rows": constrained.n_constraint_rows,
            "strategy": constrained.strategy,
            "rounds": list(constrained.rounds),
            "approximation": approximations,
            "cones": opts.cones,
            "cone_handling": pos.cone_handling,
            "notes": list(constrained.notes),
        },
        "cost": {"J1": constrained.J1, "J2": constrained.J2, "J": constrained.J, "lambda": lam, **constrained.baseline},
        "verification": check.as_dict(),
        "programs": {
            "program_share": share, "fit_tolerance_scale": 1.0 - share,
            "rule": "every program's controller path, re-read from the written file, keeps every demonstrated sample "
                    "inside its own constraint; the fit was held to (1 - program_share) of each tolerance",
            "certificates": {},
        },
        "orientation": ori_doc,
        "time_law": {"name": traj.time_law.name, "duration_s": traj.duration, **_jsonable(traj.time_law.info)},
        "metrics": {
            "units": traj.units, "sampled_at_hz": rate,
            "before": before, "after": after, "change": metrics.reduction(before, after),
        },
        "timing_s": clock,
        "environment": env.result(),
        "outputs": [],
    }

    def refit(factor: float) -> dict[str, Any]:
        """The job's own fit (N search, constrained solve, verification) with every tolerance scaled by ``factor``."""
        f = _fit("position", demo, u, w, _scaled(tolerance, factor * (1.0 - share)), cname, lam, opts, host,
                 lambda _m: None, lambda _n: None)
        return {"rho_scale": factor, "N": f.search.N, "J1": f.constrained.J1, "J2": f.constrained.J2, "J": f.constrained.J,
                "worst_margin": f.check.worst_margin, "solver": f.solver.name}

    def record() -> JobRecord:
        return JobRecord(manifest=doc, margins=check.per_sample, orientation_margins=ori.check.per_sample if ori else (),
                         refit=refit)

    outputs = _write_outputs(job, host, traj, doc, say, record)
    return JobResult(manifest=doc, outputs=outputs, trajectory=traj)


_written_by_emgpost = manifest.written_by_emgpost


def _check_out(job: Job) -> None:
    """--out is new, empty, or emgpost's own earlier output (replaced whole); anything else needs ``force``."""
    out = job.out
    if out.is_symlink() or (out.exists() and not out.is_dir()):
        raise UsageError(f"output {out} exists and is not a directory; choose another --out")
    if not out.exists():
        return
    src, dst = job.input.resolve(), out.resolve()
    if src == dst or dst in src.parents:
        raise UsageError(f"the input {job.input} is inside the output folder {out}, which a job replaces whole; choose another --out")
    try:
        entries = next(iter(out.iterdir()), None)
    except OSError as exc:
        raise UsageError(f"cannot read the output folder {out}: {exc.strerror or exc}; choose another --out") from None
    if entries is not None and not job.force and not _written_by_emgpost(out):
        raise UsageError(
            f"output folder {out} is not empty and holds no emgpost manifest.json, so emgpost did not write it; a job "
            "replaces its --out folder whole: choose another --out, or pass --force to replace it"
        )


def _exchange(a: Path, b: Path) -> bool:
    """Swap two directories in one step (Linux renameat2 RENAME_EXCHANGE); False where that is not available."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return False
    AT_FDCWD, RENAME_EXCHANGE = -100, 2
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    return fn(AT_FDCWD, os.fsencode(a), AT_FDCWD, os.fsencode(b), RENAME_EXCHANGE) == 0


def _install(staging: Path, out: Path) -> None:
    """Put the finished staging folder at ``out``: nothing of an earlier job there remains."""
    if not out.exists():
        os.rename(staging, out)
        return
    if _exchange(staging, out):  # staging now holds the earlier output; the caller removes it
        return
    old = out.with_name(f".{out.name}.{os.getpid()}.{time.monotonic_ns()}.old")
    os.rename(out, old)
    try:
        os.rename(staging, out)
    except OSError:
        os.rename(old, out)
        raise
    shutil.rmtree(old, ignore_errors=True)


def _write_outputs(job: Job, host: Host, traj: Trajectory, doc: dict[str, Any], say: Callable[[str], None],
                   record: Callable[[], JobRecord] | None = None) -> tuple[Path, ...]:
    out = job.out
    _check_out(job)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        staging = Path(atomic.mkdtemp(prefix=f".{out.name}.", suffix=".staging", dir=out.parent))
    except OSError as exc:
        raise UsageError(f"cannot write the output directory {out}: {exc.strerror or exc}; choose another --out") from None
    t_export = time.perf_counter()
    try:
        written: list[Path] = []
        # Exporters that read the job (the report) run last, so they see every program certificate.
        reads_job = {n: bool(getattr(host.registry.get("exporter", n).capabilities, "reads_job", False)) for n in job.options.exporters}
        for name in sorted(job.options.exporters, key=lambda n: reads_job[n]):
            exporter = host.registry.get("exporter", name)
            opts = {**job.options.export_options.get("*", {}), **job.options.export_options.get(name, {})}
            _update(say, None, f"exporting {name}")
            token = export_program.PROGRESS.set(lambda m, name=name: _export_said(say, f"{name}: {m}"))
            try:
                seen = dataclasses.replace(traj, job=record()) if reads_job[name] and record is not None else traj
                paths = exporter.export(seen, staging, opts)
            finally:
                export_program.PROGRESS.reset(token)
            written.extend(Path(p) for p in paths)
            for p in paths:
                if Path(p).name.endswith(CERTIFICATE_SUFFIX):
                    doc["programs"]["certificates"][name] = json.loads(Path(p).read_text())
            say(f"exported {name}: {', '.join(Path(p).name for p in paths)}")
        finals = [out / p.relative_to(staging) for p in written] + [out / "manifest.json"]
        src = job.input.resolve()
        for f in finals:
            if f.resolve() == src:
                raise UsageError(f"output {f} would overwrite the input; choose another --out")
        doc["outputs"] = [
            {"path": str(p.relative_to(staging)), "sha256": manifest.sha256_of(p), "bytes": p.stat().st_size} for p in written
        ]
        doc["timing_s"]["export"] = time.perf_counter() - t_export
        doc["timing_s"]["total"] = sum(doc["timing_s"].values())
        atomic.write_text(staging / "manifest.json", json.dumps(doc, indent=1, default=_default) + "\n")
        _check_out(job)  # again: the folder may have changed during the job
        _install(staging, out)
        return (*finals,)
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def _export_said(say: Callable[[str], None], text: str) -> None:
    """An exporter's progress: a stage message, or (``K of M …``) how far it is, drawn on a terminal only."""
    f = progress.fraction_of(text)
    if f is None:
        say(text)
    else:
        _update(say, f, text)


def _default(obj: Any) -> Any:
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating):
        return float(obj)
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    return str(obj)


def _jsonable(obj: Any) -> Any:
    return json.loads(json.dumps(obj, default=_default))
