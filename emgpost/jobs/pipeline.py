"""One job, end to end: read → σ → ρ → cone rows → N search → constrained solve
→ independent verification → exporters → manifest.

Each problem of the job (``emgpost.problem.FitSpec``: the position or the
joints, and the orientation when the input has quaternions) goes through the
same stages; the results are typed (``emgpost.results``) and
``emgpost.jobs.manifest`` writes them out. Outputs are staged and moved in
whole only after verification passed and every exporter finished, the
manifest last (``emgpost.jobs.outputs``); a failed job leaves nothing behind.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from typing import TYPE_CHECKING, Any

import numpy as np

from emgpost import lazy, orientation
from emgpost.bounds import ToleranceBound
from emgpost.errors import EmgpostError, InfeasibleError, InputError, PluginError
from emgpost.job import (
    DEFAULT_SMOOTHING,
    PROGRAM_SHARE,
    Job,
    JobOptions,
    JobResult,
    smoothing_lambda,
    smoothing_mu,
)
from emgpost.jobs import inputs, manifest, outputs, plausible, warm
from emgpost.jobs.options import check_demo, check_job
from emgpost.jobs.plugins import Host
from emgpost.problem import FitSpec
from emgpost.results import (
    InputSummary,
    JobRecord,
    Metrics,
    Refit,
    Smoothing,
    Timings,
)
from emgpost.robots import RobotDescription
from emgpost.semg import stage as sigma_stage
from emgpost.spline import BSpline
from emgpost.trajectory import TimeLaw, Trajectory
from emgpost.types import Demonstration, FloatArray, ToleranceProfile

if TYPE_CHECKING:  # the robot stage's modules (kinematics, tool paths): imported by a job with a robot only
    from emgpost.engine import search as fit
    from emgpost.engine import timelaw
    from emgpost.engine.kinematics import Chain
    from emgpost.jobs import fitting
else:  # the fit's modules (scipy.sparse) on first use: after the read, in the imports stage (emgpost.jobs.warm)
    fit = lazy.module("emgpost.engine.search")
    fitting = lazy.module("emgpost.jobs.fitting")
    timelaw = lazy.module("emgpost.engine.timelaw")  # a job with --time-law only

log = logging.getLogger("emgpost")

# The option checks (all before the read, the input-dependent sizes right after it) are in emgpost.jobs.options.


def read_demo(job: Job, host: Host) -> tuple[Demonstration, str, list[str]]:
    """The demonstration, the reader's name, and the notes of what looked implausible but was let through."""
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
            if path.is_dir():
                raise InputError(
                    f"{path}: a folder, not a recording (nor a rosbag2 folder with metadata.yaml); `emgpost run` "
                    f"takes one file: to convert every recording in it, use emgpost batch {path} --out OUT"
                )
            sheet = path.suffix.lower() in SPREADSHEETS
            raise InputError(
                f"{path}: no installed reader takes this input ({kinds or 'no readers installed'}); "
                + ("save the sheet as CSV (t, x, y, z, sigma columns)" if sheet else "name one with --reader")
            )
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
    # A unit mistake first (ms, mm, percent): it would otherwise surface as a size refusal or a misleading fit error.
    notes = plausible.check(job.input, job.options, demo)
    check_demo(job.options, demo, host)
    return demo, reader.name, notes


def program_share(opts: JobOptions, host: Host) -> float:
    """β when a requested exporter writes a controller path, else 0 (the fit keeps the whole tolerance)."""
    programs = [
        n for n in opts.exporters if getattr(host.registry.get("exporter", n).capabilities, "controller_path", False)
    ]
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


SPREADSHEETS = (".xlsx", ".xls", ".ods", ".numbers")


def _run(job: Job, host: Host, say: Callable[[str], None]) -> JobResult:
    # The input's hash and the environment's versions go in the manifest but do not
    # depend on the fit: a worker thread works them out meanwhile (hashlib and file
    # reads release the GIL), about 25 ms off a one-minute demo.
    inputs.check_input(job.input)  # before anything opens it: a FIFO or a device would block the hash thread for ever
    background = ThreadPoolExecutor(max_workers=1, thread_name_prefix="emgpost-manifest")
    try:
        return _run_job(
            job, host, say, background.submit(manifest.sha256_of, job.input), background.submit(manifest.environment)
        )
    finally:
        background.shutdown(wait=False, cancel_futures=True)


def _stiffness(demo: Demonstration, opts: JobOptions, say: Callable[[str], None]) -> sigma_stage.PoseSigma:
    """σ of every pose sample, and what the job should tell about it."""
    sig = sigma_stage.compute(demo, opts.emg)
    rep = sig.report
    bad = rep.intervals_of("out-of-range")
    if bad:
        say(f"note: {bad} stiffness values outside [0, 1] were treated as unknown (tolerance ρ_min there)")
    if rep.emg is not None:
        say(
            f"σ from {len(rep.emg.channels)}-channel sEMG, e_max {rep.emg.calibration.e_max:.4g} "
            f"({rep.emg.calibration_source}); "
            f"median σ {rep.sigma_median or float('nan'):.3f}, {rep.unknown_samples} samples unknown"
        )
    for note in rep.notes:
        say(note if note.startswith("warning: ") else f"note: {note}")
    return sig


def _time_law(spline: BSpline, demo: Demonstration, opts: JobOptions) -> TimeLaw | None:
    if opts.time_law == "demo":
        return None
    try:
        if opts.time_law == "constant-speed":
            return timelaw.constant_speed(spline, opts.speed, opts.accel, demo_time=(float(demo.t[0]), demo.duration))
        return timelaw.time_optimal(spline, opts.vmax, opts.amax, demo_time=(float(demo.t[0]), demo.duration))
    except InfeasibleError as exc:  # a property of this input (a cusp, limits too small): say which input
        raise type(exc)(f"{demo.source or 'the input'}: --time-law {exc}") from None


class _Clock:
    """The seconds each stage took, in the order they ran (the manifest's timing_s)."""

    def __init__(self) -> None:
        self.stages: dict[str, float] = {}
        self._stamp = time.perf_counter()

    def lap(self, name: str) -> None:
        now = time.perf_counter()
        self.stages[name] = now - self._stamp
        self._stamp = now


@dataclasses.dataclass(frozen=True)
class _Problem:
    """What every fit of the job shares: the demonstration's parameters, weights, λ and the program share."""

    u: FloatArray
    w: FloatArray
    lam: float
    share: float
    opts: JobOptions
    host: Host

    def fit(
        self,
        spec: FitSpec,
        tolerance: ToleranceProfile,
        factor: float,
        say: Callable[[str], None],
        lap: Callable[[str], None],
    ) -> fitting.Fitted:
        """The N search, constrained solve and verification of ``spec`` with its tolerances scaled by ``factor``."""
        scaled = fitting.scaled(tolerance, factor * (1.0 - self.share))
        return fitting.fit_problem(spec, self.u, self.w, scaled, self.lam, self.opts, self.host, say, lap)


@dataclasses.dataclass(frozen=True, eq=False)
class Fits:
    """What the fitting half of a job made, for the trajectory, the manifest and the refits."""

    demo: Demonstration
    reader: str
    sig: sigma_stage.PoseSigma
    main: FitSpec
    tolerance: ToleranceProfile
    smoothing: Smoothing
    bound: ToleranceBound
    problem: _Problem
    pos: fitting.Fitted
    ori: fitting.Fitted | None
    ori_parts: dict[str, Any]
    ori_info: dict[str, Any]
    law: TimeLaw | None


def _run_job(
    job: Job, host: Host, say: Callable[[str], None], input_sha: Future[str], env: Future[dict[str, Any]]
) -> JobResult:
    check_job(job, host)
    outputs.check_out(job)
    return write(compute(job, host, say, input_sha=input_sha.result, env=env.result), host, say)


@dataclasses.dataclass(frozen=True, eq=False)
class Computed:
    """A job's fits, trajectory, metrics and manifest, before anything is written (``write`` writes them)."""

    job: Job
    fits: Fits
    trajectory: Trajectory
    metrics: Metrics
    input: InputSummary
    doc: dict[str, Any]
    stages: dict[str, float]
    env: dict[str, Any]


def compute(
    job: Job,
    host: Host,
    say: Callable[[str], None],
    *,
    input_sha: Callable[[], str],
    env: Callable[[], dict[str, Any]],
    demo: Demonstration | None = None,
) -> Computed:
    """Everything of a job but its outputs: read (or take ``demo``) → σ → fits → time law → robot → metrics → manifest."""
    opts = job.options
    arm = _prepare_robot(opts, host)  # before the read: a wrong robot, URDF or frame stops the job at once
    clock = _Clock()
    f = _fit_all(job, host, say, clock, demo)
    traj = _trajectory(job, f)
    if arm is not None:
        traj = _robot_stage(arm, traj, opts, say, host)
        clock.lap("robot")
    outputs.update(say, None, "metrics before and after")
    measured = Metrics.measure(traj)
    clock.lap("metrics")
    d = f.demo
    inp = InputSummary(
        path=job.input,
        sha256=input_sha(),
        reader=f.reader,
        samples=d.n,
        duration=d.duration,
        axes=tuple(d.axes),
        kind=d.kind,
    )
    # the same N either way; the margins the search reports for infeasible N differ by rounding
    stages, environment = dict(clock.stages), {**env(), "search_fit_loop": fitting.search_fit_loop()}
    doc = _document(opts, f, traj, measured, inp, stages, environment)
    return Computed(
        job=job, fits=f, trajectory=traj, metrics=measured, input=inp, doc=doc, stages=stages, env=environment
    )


def restate(c: Computed, job: Job) -> Computed:
    """``c`` for another job of the same fit (other exporters, another folder): its manifest states that job."""
    doc = _document(job.options, c.fits, c.trajectory, c.metrics, c.input, c.stages, c.env)
    return dataclasses.replace(c, job=job, doc=doc)


def _document(
    opts: JobOptions,
    f: Fits,
    traj: Trajectory,
    measured: Metrics,
    inp: InputSummary,
    stages: dict[str, float],
    env: dict[str, Any],
) -> dict[str, Any]:
    """manifest.json of a job, before its outputs and certificates are added."""
    doc = manifest.document(
        inp=inp,
        reader_notes=f.demo.meta,
        options=opts,
        smoothing=f.smoothing,
        stiffness=f.sig.report.as_manifest(),
        tolerance=f.tolerance,
        tolerance_units=fitting.tolerance_record(f.main, f.tolerance),
        bound=f.bound,
        position=f.pos.result,
        orientation=f.ori.result if f.ori else None,
        orientation_info=f.ori_info,
        program_share=f.problem.share,
        time_law=traj.time_law,
        duration=traj.duration,
        results=measured,
        timings=Timings(stages=dict(stages)),
        env=env,
    )
    if traj.robot is not None:
        doc["robot"] = traj.robot.certificate
    return doc


def write(c: Computed, host: Host, say: Callable[[str], None]) -> JobResult:
    """The exporters' outputs and the manifest of ``c``, into ``c.job.out``, all or nothing."""
    f, doc = c.fits, dict(c.doc)
    written = outputs.write(c.job, host, c.trajectory, doc, say, _recorder(f, c.metrics, doc))
    stages = {k: v for k, v in doc["timing_s"].items() if k != "total"}  # the total is Timings.total
    return JobResult(
        input=c.input,
        position=f.pos.result,
        orientation=f.ori.result if f.ori else None,
        smoothing=f.smoothing,
        metrics=c.metrics,
        timings=Timings(stages=stages),
        outputs=written,
        trajectory=c.trajectory,
        manifest=doc,
    )


def _fit_all(job: Job, host: Host, say: Callable[[str], None], clock: _Clock, given: Demonstration | None) -> Fits:
    """Read (or take ``given``) → σ → the fit's imports → tolerance → the position fit → the orientation fit → the
    time law."""
    opts = job.options
    demo, reader_name, sig = _read_and_sigma(job, host, say, clock.lap, given)
    warm.import_all()
    clock.lap("imports")  # on their own line: the stages' figures below are their own work
    cname = opts.constraints or ("cylinder" if demo.kind == "cartesian" and demo.dim == 3 else "box")
    main = fitting.axes_spec(demo, opts, cname)
    tolerance = fitting.tolerance_of(sig, main, opts, host)
    u = fit.sample_parameters(demo.t)
    w = np.ones(demo.n)
    smoothing = _smoothing(job, demo, w)
    bound = fitting.tolerance_bound(main, tolerance, opts, host)
    share = program_share(opts, host)
    if share > 0:
        say(
            f"program exporters: the fit keeps {100 * (1 - share):g} % of every tolerance, their paths get the rest (--program-share)"
        )
    problem = _Problem(u=u, w=w, lam=smoothing.lam, share=share, opts=opts, host=host)
    pos = problem.fit(main, tolerance, 1.0, say, clock.lap)
    ori, ori_parts, ori_info = _fit_orientation(job, demo, sig, problem, say, clock.lap)
    law = _time_law(pos.spline, demo, opts)
    if law is not None:
        clock.lap("time_law")
        say(f"time law {law.name}: {law.duration:.3f} s (demonstration {demo.duration:.3f} s)")
    return Fits(
        demo=demo,
        reader=reader_name,
        sig=sig,
        main=main,
        tolerance=tolerance,
        smoothing=smoothing,
        bound=bound,
        problem=problem,
        pos=pos,
        ori=ori,
        ori_parts=ori_parts,
        ori_info=ori_info,
        law=law,
    )


def _trajectory(job: Job, f: Fits) -> Trajectory:
    """The trajectory handed to the exporters: the fitted splines, the time law, and what they were held to."""
    demo, law, bound, problem = f.demo, f.law, f.bound, f.problem
    info = {
        "source": job.input.name,
        "emgpost_version": manifest.version_of("emgpost") or "unknown",
        "job": job.input.stem,
        "tolerance_meaning": bound.description,
        "straight_line_bound_max_m": bound.bound_max,
        "largest_tolerance_used_m": bound.largest_max,
    }
    return Trajectory(
        spline=f.pos.spline,
        t0=float(demo.t[0]),
        t1=float(demo.t[0]) + (law.duration if law else demo.duration),
        axes=demo.axes,
        units=f.main.units,
        kind=demo.kind,
        demo=demo,
        tolerance=f.tolerance,
        u=problem.u,
        info=info,
        law=law,
        constraints=fitting.program_rows(f.pos, f.tolerance, problem.u, problem.share, problem.host),
        safety=job.options.safety,
        program_share=problem.share,
        **f.ori_parts,
        sigma=np.where(f.sig.known, f.sig.sigma, np.nan),  # from a column, a topic or the sEMG chain alike
    )


def _recorder(f: Fits, measured: Metrics, doc: dict[str, Any]) -> Callable[[outputs.Certificates], JobRecord]:
    """What the exporters' job_record hook is given, once the certificates are known."""
    pos, main, tolerance = f.pos, f.main, f.tolerance
    notes = (
        *pos.result.constraints.notes,
        *tolerance.notes,
        *f.sig.report.notes,
        *pos.result.fit.approximations,
        *pos.result.fit.notes,
    )

    def refit(factor: float) -> Refit:
        """The job's own fit (N search, constrained solve, verification) with every tolerance scaled by ``factor``."""
        return _refit(f.problem.fit(main, tolerance, factor, lambda _m: None, lambda _n: None), factor)

    def record(certificates: outputs.Certificates) -> JobRecord:
        return JobRecord(
            position=pos.result,
            orientation=f.ori.result if f.ori else None,
            metrics=measured,
            smoothing=f.smoothing,
            rho_range=(main.rho_min, main.rho_max),
            certificates=certificates,
            notes=notes,
            refit=refit,
            manifest=manifest.with_certificates(doc, certificates),
        )

    return record


def _read_and_sigma(
    job: Job, host: Host, say: Callable[[str], None], lap: Callable[[str], None], given: Demonstration | None
) -> tuple[Demonstration, str, sigma_stage.PoseSigma]:
    """The demonstration (without its raw sEMG once σ is known), the reader's name, and σ."""
    outputs.update(say, None, f"reading {job.input.name}")
    if given is None:
        demo, reader_name, implausible = read_demo(job, host)
    else:  # arrays from Python (emgpost.engine): the checks a reader's demonstration gets, without a file
        demo, reader_name = given, str(given.meta.get("reader", "python"))
        implausible = plausible.check(job.input, job.options, demo)
        check_demo(job.options, demo, host)
    for note in implausible:
        say(note)
    lap("read")
    say(f"read {demo.n} samples over {demo.duration:.2f} s from {job.input.name} ({reader_name})")
    for notice in demo.meta.get("notices") or ():  # what a reader wants seen, e.g. two clocks far apart
        say(f"note: {notice}")
    outputs.update(say, None, "stiffness σ" + (" from the sEMG" if demo.emg is not None else ""))
    sig = _stiffness(demo, job.options, say)
    if (
        demo.emg is not None or demo.mvc is not None
    ):  # σ is all the rest needs: 77 MB of raw 8-channel sEMG on 10 min at 1 kHz
        demo = dataclasses.replace(demo, emg=None, mvc=None)
    lap("stiffness")
    return demo, reader_name, sig


def _smoothing(job: Job, demo: Demonstration, w: FloatArray) -> Smoothing:
    """λ and μ of the fit, from --lambda, --smoothing or the default."""
    opts = job.options
    if not 1e-75 < demo.duration < 1e75:  # λ = μ n / T⁴ and its inverse need T⁴ as a float (both ends: exit 1 before)
        raise InputError(
            f"{job.input}: the {demo.n} samples span {demo.duration:.4g} s, which no fit can take (T^4 of the "
            "smoothing is out of floating-point range); check the t column for a jump or a wrong unit"
        )
    mu = opts.smoothing if opts.smoothing is not None else DEFAULT_SMOOTHING
    lam = opts.lam if opts.lam is not None else smoothing_lambda(mu, float(w.sum()), demo.duration)
    return Smoothing(
        lam=lam,
        mu=smoothing_mu(lam, float(w.sum()), demo.duration),
        weight_sum=float(w.sum()),
        duration=demo.duration,
        source="lambda" if opts.lam is not None else ("smoothing" if opts.smoothing is not None else "default"),
    )


def _fit_orientation(
    job: Job,
    demo: Demonstration,
    sig: sigma_stage.PoseSigma,
    problem: _Problem,
    say: Callable[[str], None],
    lap: Callable[[str], None],
) -> tuple[fitting.Fitted | None, dict[str, Any], dict[str, Any]]:
    """The orientation, a problem of its own (its FitSpec): the fit, the trajectory's fields and the manifest's."""
    opts = job.options
    if demo.quat is None:
        return None, {}, {"fitted": False}
    if not opts.orientation:
        return None, {}, {"fitted": False, "reason": "--no-orientation"}
    rpy, q_ref, info = orientation.local_rpy(demo.quat, demo.t, str(job.input))
    ospec = fitting.orientation_spec(demo, rpy, sig.sigma, opts)
    otol = fitting.tolerance_of(sig, ospec, opts, problem.host)
    ori = problem.fit(ospec, otol, 1.0, say, lap)
    ori_info = {
        **info,
        "constraints": ospec.constraints,
        "rho_min_rad": ospec.rho_min,
        "rho_max_rad": ospec.rho_max,
    }
    return ori, _orientation_parts(ori, otol, q_ref, problem.u, problem.share, problem.host), ori_info


def _prepare_robot(opts: JobOptions, host: Host) -> tuple[RobotDescription, Chain] | None:
    if not (opts.robot or opts.robot_urdf):
        return None
    from emgpost.jobs import robot as robot_stage

    return robot_stage.prepare(opts, host)


def _robot_stage(
    arm: tuple[RobotDescription, Chain],
    traj: Trajectory,
    opts: JobOptions,
    say: Callable[[str], None],
    host: Host,
) -> Trajectory:
    """The trajectory on the robot: joint solution, retimed to the joint limits if asked, and its certificate."""
    from emgpost.jobs import robot as robot_stage

    desc, chain = arm
    outputs.update(say, None, f"robot certificate on {chain.name}")
    solved = robot_stage.solve(chain, traj)
    traj = robot_stage.retime(chain, traj, opts, say, solved)  # time-optimal: the joint limits too
    return dataclasses.replace(traj, robot=robot_stage.certify(desc, chain, traj, opts, say, solved, host))


def _refit(f: fitting.Fitted, factor: float) -> Refit:
    r = f.result
    return Refit(
        rho_scale=factor,
        N=r.search.N,
        J1=r.fit.J1,
        J2=r.fit.J2,
        J=r.fit.J,
        worst_margin=r.verification.worst_margin,
        solver=r.fit.solver,
    )


def _orientation_parts(
    ori: fitting.Fitted, tolerance: ToleranceProfile, q_ref: FloatArray, u: FloatArray, share: float, host: Host
) -> dict[str, Any]:
    """The trajectory's orientation fields: the fitted local RPY, its reference, tolerance, target and exact rows."""
    return {
        "orientation": ori.spline,
        "q_ref": q_ref,
        "orientation_tolerance": tolerance.rho,
        "orientation_target": ori.spec.demo.q,
        "orientation_constraints": fitting.program_rows(ori, tolerance, u, share, host),
    }
