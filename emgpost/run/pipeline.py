"""One job, end to end: read → σ → ρ → cone rows → N search → constrained solve
→ independent verification → exporters → manifest.

Each problem of the job (``emgpost.problem.FitSpec``: the position or the
joints, and the orientation when the input has quaternions) goes through the
same stages; the results are typed (``emgpost.results``) and
``emgpost.run.manifest`` writes them out. Outputs are staged and moved in
whole only after verification passed and every exporter finished, the
manifest last (``emgpost.run.outputs``); a failed job leaves nothing behind.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import math
import os
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from emgpost import orientation
from emgpost.errors import EmgpostError, InputError, PluginError, UsageError
from emgpost.fit import search as fit
from emgpost.fit import timelaw
from emgpost.job import (
    DEFAULT_SMOOTHING,
    PROGRAM_SHARE,
    Job,
    JobOptions,
    JobResult,
    smoothing_lambda,
    smoothing_mu,
)
from emgpost.job import (
    PAPER_LAMBDA as PAPER_LAMBDA,  # re-exported: the tests and the bench name it pipeline.PAPER_LAMBDA
)
from emgpost.results import (
    InputSummary,
    JobRecord,
    Metrics,
    Refit,
    Smoothing,
    Timings,
)
from emgpost.run import fitting, manifest, outputs
from emgpost.run.plugins import Host
from emgpost.semg import stage as stiffness
from emgpost.spline import BSpline
from emgpost.trajectory import TimeLaw, Trajectory
from emgpost.types import Demonstration, FloatArray, ToleranceProfile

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


def _program_share(opts: JobOptions, host: Host) -> float:
    """β when a requested exporter writes a controller path, else 0 (the fit keeps the whole tolerance)."""
    programs = [n for n in opts.exporters if getattr(host.registry.get("exporter", n).capabilities, "controller_path", False)]
    if not programs:
        return 0.0
    return PROGRAM_SHARE if opts.program_share is None else float(opts.program_share)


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


def _stiffness(demo: Demonstration, opts: JobOptions, say: Callable[[str], None]) -> stiffness.Stiffness:
    """σ of every pose sample, and what the job should tell about it."""
    sig = stiffness.compute(demo, opts.emg)
    bad = sum(iv["samples"] for iv in sig.report.get("unknown_intervals", []) if iv["reason"] == "out-of-range")
    if bad:
        say(f"note: {bad} stiffness values outside [0, 1] were treated as unknown (tolerance ρ_min there)")
    if sig.report["source"] == "sEMG chain":
        cal = sig.report["calibration"]
        say(f"σ from {len(sig.report['channels'])}-channel sEMG, e_max {cal['e_max']:.4g} ({cal['source']}); "
            f"median σ {sig.report['sigma_median'] or float('nan'):.3f}, {sig.report['unknown_samples']} samples unknown")
    for note in sig.report.get("notes", []):
        say(note if note.startswith("warning: ") else f"note: {note}")
    return sig


def _time_law(spline: BSpline, demo: Demonstration, opts: JobOptions) -> TimeLaw | None:
    if opts.time_law == "demo":
        return None
    if opts.time_law == "constant-speed":
        return timelaw.constant_speed(spline, opts.speed, opts.accel, demo_time=(float(demo.t[0]), demo.duration))
    return timelaw.time_optimal(spline, opts.vmax, opts.amax, demo_time=(float(demo.t[0]), demo.duration))


def _run_job(job: Job, host: Host, say: Callable[[str], None], input_sha: Future[str], env: Future[dict[str, Any]]) -> JobResult:
    opts = job.options
    clock: dict[str, float] = {}
    _check_options(opts, host)
    outputs.check_out(job)
    stamp = time.perf_counter()

    def lap(name: str) -> None:
        nonlocal stamp
        now = time.perf_counter()
        clock[name] = now - stamp
        stamp = now

    outputs.update(say, None, f"reading {job.input.name}")
    demo, reader_name = _read(job, host)
    lap("read")
    say(f"read {demo.n} samples over {demo.duration:.2f} s from {job.input.name} ({reader_name})")
    outputs.update(say, None, "stiffness σ" + (" from the sEMG" if demo.emg is not None else ""))
    sig = _stiffness(demo, opts, say)
    if demo.emg is not None or demo.mvc is not None:  # σ is all the rest needs: 77 MB of raw 8-channel sEMG on 10 min at 1 kHz
        demo = dataclasses.replace(demo, emg=None, mvc=None)
    lap("stiffness")
    cname = opts.constraints or ("cylinder" if demo.kind == "cartesian" and demo.dim == 3 else "box")
    main = fitting.axes_spec(demo, opts, cname)
    tolerance = fitting.tolerance_of(sig, main, opts, host)
    u = fit.sample_parameters(demo.t)
    w = np.ones(demo.n)
    mu = opts.smoothing if opts.smoothing is not None else DEFAULT_SMOOTHING
    lam = opts.lam if opts.lam is not None else smoothing_lambda(mu, float(w.sum()), demo.duration)
    smoothing = Smoothing(lam=lam, mu=smoothing_mu(lam, float(w.sum()), demo.duration), weight_sum=float(w.sum()), duration=demo.duration,
                          source="lambda" if opts.lam is not None else ("smoothing" if opts.smoothing is not None else "default"))
    bound = fitting.tolerance_bound(main, tolerance, opts, host)
    share = _program_share(opts, host)
    if share > 0:
        say(f"program exporters: the fit keeps {100 * (1 - share):g} % of every tolerance, their paths get the rest (--program-share)")
    pos = fitting.fit_problem(main, u, w, fitting.scaled(tolerance, 1.0 - share), lam, opts, host, say, lap)
    exact_rows = fitting.program_rows(pos, tolerance, u, share, host)

    ori: fitting.Fitted | None = None  # the orientation, a problem of its own (its FitSpec)
    ori_parts: dict[str, Any] = {}  # the trajectory's orientation fields
    ori_info: dict[str, Any] = {"fitted": False} if demo.quat is None else {"fitted": False, "reason": "--no-orientation"}
    if demo.quat is not None and opts.orientation:
        rpy, q_ref, info = orientation.local_rpy(demo.quat, demo.t, str(job.input))
        ospec = fitting.orientation_spec(demo, rpy, sig.sigma, opts)
        otol = fitting.tolerance_of(sig, ospec, opts, host)
        ori = fitting.fit_problem(ospec, u, w, fitting.scaled(otol, 1.0 - share), lam, opts, host, say, lap)
        ori_info = {**info, "constraints": ospec.constraints, "rho_min_rad": ospec.rho_min, "rho_max_rad": ospec.rho_max}
        ori_parts = _orientation_parts(ori, otol, q_ref, u, share, host)

    law = _time_law(pos.spline, demo, opts)
    if law is not None:
        lap("time_law")
        say(f"time law {law.name}: {law.duration:.3f} s (demonstration {demo.duration:.3f} s)")

    info = {"source": job.input.name, "emgpost_version": manifest.version_of("emgpost") or "unknown", "job": job.input.stem,
            "tolerance_meaning": bound.description, "straight_line_bound_max_m": bound.bound_max,
            "largest_tolerance_used_m": bound.largest_max}
    traj = Trajectory(
        spline=pos.spline, t0=float(demo.t[0]), t1=float(demo.t[0]) + (law.duration if law else demo.duration),
        axes=demo.axes, units=main.units, kind=demo.kind, demo=demo, tolerance=tolerance,
        u=u, info=info, law=law, constraints=exact_rows, safety=opts.safety, program_share=share,
        **ori_parts,
        sigma=np.where(sig.known, sig.sigma, np.nan),  # from a column, a topic or the sEMG chain alike
    )
    outputs.update(say, None, "metrics before and after")
    measured = Metrics.measure(traj)
    lap("metrics")
    inp = InputSummary(path=job.input, sha256=input_sha.result(), reader=reader_name, samples=demo.n, duration=demo.duration,
                       axes=tuple(demo.axes), kind=demo.kind)
    doc = manifest.document(
        inp=inp, reader_notes=demo.meta, options=opts, smoothing=smoothing, stiffness=sig.report, tolerance=tolerance, bound=bound,
        position=pos.result, orientation=ori.result if ori else None, orientation_info=ori_info, program_share=share,
        time_law=traj.time_law, duration=traj.duration, results=measured, timings=Timings(stages=dict(clock)), env=env.result(),
    )
    notes = (*pos.result.constraints.notes, *tolerance.notes, *sig.report.get("notes", []), *pos.result.fit.approximations,
             *pos.result.fit.notes)

    def refit(factor: float) -> Refit:
        """The job's own fit (N search, constrained solve, verification) with every tolerance scaled by ``factor``."""
        f = fitting.fit_problem(main, u, w, fitting.scaled(tolerance, factor * (1.0 - share)), lam, opts, host, lambda _m: None, lambda _n: None).result
        return Refit(rho_scale=factor, N=f.search.N, J1=f.fit.J1, J2=f.fit.J2, J=f.fit.J, worst_margin=f.verification.worst_margin,
                     solver=f.fit.solver)

    def record(certificates: outputs.Certificates) -> JobRecord:
        return JobRecord(position=pos.result, orientation=ori.result if ori else None, metrics=measured, smoothing=smoothing,
                         rho_range=(main.rho_min, main.rho_max), certificates=certificates, notes=notes, refit=refit,
                         manifest=manifest.with_certificates(doc, certificates))

    written = outputs.write(job, host, traj, doc, say, record)
    stages = {k: v for k, v in doc["timing_s"].items() if k != "total"}  # the total is Timings.total
    return JobResult(input=inp, position=pos.result, orientation=ori.result if ori else None, smoothing=smoothing, metrics=measured,
                     timings=Timings(stages=stages), outputs=written, trajectory=traj, manifest=doc)


def _orientation_parts(ori: fitting.Fitted, tolerance: ToleranceProfile, q_ref: FloatArray, u: FloatArray, share: float,
                       host: Host) -> dict[str, Any]:
    """The trajectory's orientation fields: the fitted local RPY, its reference, tolerance, target and exact rows."""
    return {"orientation": ori.spline, "q_ref": q_ref, "orientation_tolerance": tolerance.rho,
            "orientation_target": ori.spec.demo.q,
            "orientation_constraints": fitting.program_rows(ori, tolerance, u, share, host)}


_jsonable = manifest.jsonable  # emgpost.run.config writes a job's options the way the manifest does
