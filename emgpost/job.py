"""A job: its options, the job itself and what it produced (the types of the plugin contract's job hooks).

Defaults are the paper's experiment 1 (sec. V-A); units are SI (metres, radians, seconds).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from emgpost.errors import UsageError
from emgpost.options import Rule, opt


def _mains_load(v: Any) -> float | None:
    return None if v == "none" else float(v)


def _mains_dump(v: float | None) -> int | float | str:
    return "none" if v is None else int(v) if float(v).is_integer() else v


def _window(text: str) -> list[float]:
    a, sep, b = text.partition(":")
    try:
        if not sep:
            raise ValueError
        return [float(a), float(b)]
    except ValueError:
        raise UsageError(f"--mvc-window must look like START:END in seconds, e.g. 2:30, got {text!r}") from None


@dataclass(frozen=True, slots=True, kw_only=True)
class SigmaOptions:
    """How σ is made from raw sEMG (ignored when the input has a σ column)."""

    calibration: str = opt(
        "robust",
        kind="choice",
        flag="--calibration",
        choices=("robust", "max"),
        help="e_max from the MVC: a high percentile of the squeeze plateaus, or the paper's maximum (eq. 2).",
    )
    e_max: float | None = opt(
        None,
        kind="number",
        flag="--e-max",
        unit="mV",
        lo=0.0,
        lo_open=True,
        help="Known e_max [mV, summed RMS envelope] instead of an MVC recording.",
    )
    mvc_window: tuple[float, float] | None = opt(
        None,
        kind="numbers",
        flag="--mvc-window",
        metavar="START:END",
        unit="s",
        schema={"minItems": 2, "maxItems": 2},
        parse=_window,
        help="The MVC squeezes are this time window [s] of the EMG recording.",
    )
    mains_hz: float | None = opt(
        50.0,
        kind="choice",
        flag="--mains",
        key="mains",
        choices=(50, 60, "none"),
        unit="Hz",
        load=_mains_load,
        dump=_mains_dump,
        parse=lambda t: t if t == "none" else int(t),
        help="Powerline notch [Hz]: 50, 60 in the Americas, or none.",
    )
    causal: bool = opt(
        False,
        kind="flag",
        flag="--causal-emg",
        help="Causal sEMG chain (as a live loop sees it) instead of zero-phase.",
    )
    channels: int | None = opt(
        8,
        kind="integer",
        flag="--emg-channels",
        lo=0.0,
        load=lambda v: int(v) or None,
        dump=lambda v: v or 0,
        help="Expected sEMG channel count (0: any).",
    )
    expected_squeezes: int = opt(3, kind="integer", lo=1.0, hi=1000.0, help="Squeezes in the MVC recording.")


PAPER_LAMBDA = 1e-5  # the paper's λ on u ∈ [0, 1]: what --lambda 1e-5 gives on any demo
# The default smoothing, duration- and rate-invariant (docs/math.md, "The smoothing
# parameter"): λ = μ Σw / T⁴ with μ in s⁴. μ = 2.16e-3 s⁴ is the paper's λ = 1e-5 on a
# 60 s demonstration at 1 kHz (Σw = 60 001 samples): 1e-5 · 60⁴ / 60 001 = 2.15996e-3.
DEFAULT_SMOOTHING = 2.16e-3
SMOOTHING_FORMULA = "lambda = mu * sum(w) / T^4, T = t_n - t_0 [s], mu [s^4]; J2 is over u in [0, 1]"


def smoothing_lambda(mu: float, weight_sum: float, duration: float) -> float:
    """λ on u ∈ [0, 1] for the duration-invariant μ [s⁴]: λ = μ Σw / T⁴."""
    return mu * weight_sum / duration**4


def smoothing_mu(lam: float, weight_sum: float, duration: float) -> float:
    """The μ [s⁴] that a λ on u ∈ [0, 1] amounts to for this demonstration (inverse of smoothing_lambda)."""
    return lam * duration**4 / weight_sum


CERTIFICATE_SUFFIX = ".certificate.json"  # a program exporter's check of its own file (emgpost.export)
PROGRAM_SHARE = 0.1  # default β when a program exporter is asked for (docs/exporters.md, "Budget")


@dataclass(frozen=True, slots=True, kw_only=True)
class JobOptions:
    """Everything a job can be told; defaults are the paper's experiment 1.

    Each field's ``opt(...)`` is its one description: the flag of run, batch and watch, the job-file
    key and schema, the bounds (docs/limits.md) and the help all come from it (emgpost.options).
    """

    reader: str | None = opt(
        None, kind="text", flag="--reader", help="Reader plugin name (default: chosen by the file)."
    )
    mapper: str = opt("linear", kind="text", flag="--mapper", help="Stiffness-to-tolerance mapper.")
    constraints: str | None = opt(
        None,
        kind="text",
        flag="--constraints",
        short="-c",
        help="Constraint set: box, ball, cylinder, ... (default: cylinder for 3-D, else box).",
    )
    solver: str | None = opt(
        None,
        kind="text",
        flag="--solver",
        short="-s",
        help="Solver backend (default: one that takes the cones natively).",
    )
    lam: float | None = opt(
        None,
        kind="number",
        flag="--lambda",
        key="lambda",
        lo=0.0,
        hi=1e12,
        help="The paper's fixed λ of eq. (5) on u in [0, 1] (paper: 1e-5). Exclusive with smoothing.",
    )
    smoothing: float | None = opt(
        None,
        kind="number",
        flag="--smoothing",
        metavar="MU",
        unit="s⁴",
        lo=0.0,
        hi=1e12,
        help="Duration-invariant μ [s⁴]: λ = μ·n/T⁴ for n samples over T s "
        "(default 2.16e-3: λ = 1e-5 at 60 s, 1 kHz). Exclusive with lambda.",
    )
    rho_min: float = opt(
        0.005,
        kind="number",
        flag="--rho-min",
        unit="m",
        lo=0.0,
        hi=100.0,
        lo_open=True,
        help="Tolerance at full stiffness σ = 1 [m].",
    )
    rho_max: float = opt(
        0.025,
        kind="number",
        flag="--rho-max",
        unit="m",
        lo=0.0,
        hi=100.0,
        lo_open=True,
        help="Tolerance when relaxed σ = 0 [m].",
    )
    # at least emgpost.engine.search.MIN_N; after the read also at most the number of samples
    n_start: int | None = opt(
        None,
        kind="integer",
        flag="--n-start",
        lo=3.0,
        hi=10_000_000.0,
        help="First N tried (N+1 control points; default 3).",
    )
    n_ratio: float | None = opt(
        None, kind="number", flag="--n-ratio", lo=1.0, hi=1e9, help="Start at N = ceil(samples / ratio)."
    )
    search: str = opt(
        "minimal",
        kind="choice",
        flag="--search",
        choices=("minimal", "fast", "linear"),
        help="N search: the paper's (smallest feasible) N found quickly, doubling+bisection (may give a larger N), "
        "or the paper's N+1 steps.",
    )
    strategy: str = opt(
        "working-set",
        kind="choice",
        flag="--strategy",
        choices=("working-set", "full"),
        help="Hand the solver a working set of samples (re-solving until every sample holds) or every row at once.",
    )
    cones: str = opt(
        "exact",
        kind="choice",
        flag="--cones",
        choices=("exact", "inscribed"),
        help="Second-order cones on a QP-only solver: exact (tangent-plane cuts until every sample meets the "
        "true cone) or inscribed (a polytope inside each cone: conservative, more control points).",
    )
    facets: int | None = opt(
        None,
        kind="integer",
        flag="--facets",
        lo=3.0,
        hi=4096.0,
        help="Facets of the inscribed polytope with cones inscribed (default 16 in 2-D, 48 in 3-D); "
        "samples × facets × 4 float64 values must fit the memory limit.",
    )
    exact: bool = opt(
        False,
        kind="flag",
        flag="--exact",
        help="Refuse any approximation of the cones (so cones inscribed is refused).",
    )
    safety: float = opt(
        1e-6,
        kind="number",
        unit="m",
        lo=0.0,
        hi=0.01,
        help="Rows are shrunk by this [m, or rad] so solver tolerance cannot leak out.",
    )
    exporters: tuple[str, ...] = opt(
        ("spline-json", "samples-csv"),
        kind="names",
        flag="--export",
        short="-e",
        help="Exporters, comma-separated or repeated.",
    )
    program_share: float | None = opt(
        None,
        kind="number",
        flag="--program-share",
        metavar="BETA",
        lo=0.0,
        hi=1.0,
        hi_open=True,
        help="With a program exporter (krl, rapid, urscript, ...): the fit keeps (1 - BETA) of each "
        "tolerance and the program's controller path gets the rest (default 0.1).",
    )
    export_options: dict[str, Any] = opt(
        kind="exporter-tables",
        factory=dict,
        flag="--export-option",
        metavar="EXPORTER.KEY=VALUE",
        help="Exporter options per exporter name ('*' for all), e.g. krl.motion=lin or "
        "fmu2.timing=demo. No key may name a program to run (cc, compiler, exe, ...): "
        "set $CC in the environment instead.",
    )
    constraint_options: dict[str, Any] = opt(
        kind="table",
        factory=dict,
        flag="--constraint-option",
        metavar="KEY=VALUE",
        help="Constraint-set option, e.g. stop_speed=0.01.",
    )
    solver_options: dict[str, Any] = opt(
        kind="table",
        factory=dict,
        flag="--solver-option",
        metavar="KEY=VALUE",
        help="Backend setting, e.g. max_iter=500.",
    )
    reader_options: dict[str, Any] = opt(
        kind="table",
        factory=dict,
        flag="--reader-option",
        metavar="KEY=VALUE",
        help="Reader option, e.g. pose_topic=/robot/pose.",
    )
    mapper_options: dict[str, Any] = opt(
        kind="table", factory=dict, flag="--mapper-option", metavar="KEY=VALUE", help="Mapper option, e.g. gamma=2."
    )
    emg: SigmaOptions = opt(SigmaOptions(), kind="group", help="How σ is made from raw sEMG.")
    axis_scale: tuple[float, ...] | None = opt(
        None,
        kind="numbers",
        flag="--axis-scale",
        metavar="SX,SY,SZ",
        lo=0.0,
        hi=1000.0,
        lo_open=True,
        help="Box constraints: per-axis tolerance = ρ × factor, e.g. 1,1,0.5.",
    )
    allow_loosen: bool = opt(
        False,
        kind="flag",
        flag="--allow-loosen",
        help="Accept axis_scale / epsilon_scale / delta_scale factors > 1, which widen a tolerance past ρ_max.",
    )
    allow_implausible: bool = opt(
        False,
        kind="flag",
        flag="--allow-implausible",
        help="Run a demonstration that looks like a unit mistake (below 5 Hz, over 20 m, ρ_min wider than the path, "
        "every σ outside [0, 1]; docs/limits.md).",
    )
    orientation: bool = opt(
        True,
        kind="flag",
        flag="--no-orientation",
        negate=True,
        help="Do not fit the orientation, even when the input has quaternions (job-file key orientation = false); "
        "by default it is fitted.",
    )
    # Not the paper's 0.1°, 1°: 0.1° is below the peak orientation noise of real 25-100 Hz pose
    # recordings (docs/math.md, "The orientation tolerance").
    orientation_rho_min: float = opt(
        math.radians(0.5),
        kind="pair",
        flag="--orientation-tol-deg",
        key="orientation_tol_deg",
        pair="orientation_rho_max",
        scale=math.degrees(1.0),
        unit="°",
        metavar="MIN,MAX",
        lo=0.0,
        hi=180.0,
        lo_open=True,
        help="Orientation tolerance at σ = 1 and σ = 0 [degrees] (the paper: 0.1°, 1°; why not: docs/math.md).",
    )
    orientation_rho_max: float = opt(
        math.radians(2.5),
        kind="number",
        part_of="orientation_tol_deg",
        help="rad, orientation tolerance at σ = 0 (orientation_tol_deg).",
    )
    joint_rho_min: float = opt(
        0.005,
        kind="pair",
        flag="--joint-tol",
        key="joint_tol",
        pair="joint_rho_max",
        unit="rad",
        metavar="MIN,MAX",
        lo=0.0,
        hi=2 * math.pi,
        lo_open=True,
        help="Joint demonstrations: tolerance at σ = 1 and σ = 0 [rad].",
    )
    joint_rho_max: float = opt(
        0.02, kind="number", part_of="joint_tol", help="rad, joint tolerance at σ = 0 (joint_tol)."
    )
    time_law: str = opt(
        "demo",
        kind="choice",
        flag="--time-law",
        choices=("demo", "constant-speed", "time-optimal"),
        help="Timing along the path: the demonstration's, constant speed, or time-optimal under limits.",
    )
    speed: float = opt(
        0.1,
        kind="number",
        flag="--speed",
        unit="m/s",
        lo=0.0,
        hi=1e3,
        lo_open=True,
        help="constant-speed: path speed [m/s, rad/s for joints].",
    )
    accel: float = opt(
        0.5,
        kind="number",
        flag="--accel",
        unit="m/s²",
        lo=0.0,
        hi=1e4,
        lo_open=True,
        help="constant-speed: ramp acceleration [m/s²].",
    )
    vmax: tuple[float, ...] = opt(
        (0.25,),
        kind="numbers",
        flag="--vmax",
        metavar="V[,V..]",
        scalar_ok=True,
        lo=0.0,
        hi=1e4,
        lo_open=True,
        help="time-optimal: velocity limit, one for every axis or one per axis [m/s or rad/s].",
    )
    amax: tuple[float, ...] = opt(
        (1.0,),
        kind="numbers",
        flag="--amax",
        metavar="A[,A..]",
        scalar_ok=True,
        lo=0.0,
        hi=1e5,
        lo_open=True,
        help="time-optimal: acceleration limit, one or per axis [m/s² or rad/s²].",
    )

    # The robot certificate (emgpost.robots; needs the emgpost[robots] extra): reach, joint limits, joint speeds,
    # singularities of the path on the robot that runs it.
    robot: str | None = opt(
        None,
        kind="text",
        flag="--robot",
        metavar="NAME",
        help="Certify the path on this robot model (panda, ur3, ur5, ur10, ...; `emgpost backends` lists them).",
    )
    robot_urdf: str | None = opt(
        None,
        kind="text",
        flag="--robot-urdf",
        metavar="FILE",
        help="Certify on the robot of this URDF file instead of a named model (needs --tool-frame).",
    )
    tool_frame: str | None = opt(
        None, kind="text", flag="--tool-frame", metavar="NAME", help="The URDF frame that follows the path."
    )
    base_frame: str | None = opt(
        None,
        kind="text",
        flag="--base-frame",
        metavar="NAME",
        help="The URDF frame the robot's poses are given in (default: the URDF's root).",
    )
    robot_base: tuple[float, ...] | None = opt(
        None,
        kind="numbers",
        flag="--robot-base",
        metavar="X,Y,Z[,R,P,Y]",
        unit="m, rad",
        lo=-1e3,
        hi=1e3,
        schema={"minItems": 3, "maxItems": 6},
        help="Where the demonstration's frame is in the robot's base frame: x, y, z [m] and roll, pitch, yaw [rad] "
        "(default: the same frame, as on a recording from the robot itself).",
    )
    joint_vmax: tuple[float, ...] | None = opt(
        None,
        kind="numbers",
        flag="--joint-vmax",
        metavar="V[,V..]",
        scalar_ok=True,
        unit="rad/s",
        lo=0.0,
        hi=1e3,
        lo_open=True,
        help="Lower the model's joint speed limits: one value or one per joint [rad/s, m/s] (never raises them).",
    )
    joint_amax: tuple[float, ...] | None = opt(
        None,
        kind="numbers",
        flag="--joint-amax",
        metavar="A[,A..]",
        scalar_ok=True,
        unit="rad/s²",
        lo=0.0,
        hi=1e5,
        lo_open=True,
        help="Lower (or, where none is published, set) the joint acceleration limits: one or per joint [rad/s²].",
    )
    joint_time_law: bool = opt(
        True,
        kind="flag",
        flag="--no-joint-time-law",
        negate=True,
        help="Do not plan the time-optimal law under the robot's joint limits, only the Cartesian ones, and let "
        "the certificate check the joints (job-file key joint_time_law = false); by default it is planned under "
        "the joint limits too.",
    )
    allow_uncertified: bool = opt(
        False,
        kind="flag",
        flag="--allow-uncertified",
        help="Write the outputs even when the robot certificate fails (every program header says so).",
    )
    # batch and watch only: `run` writes report.html when asked (--report, i.e. -e report). Kept out of the
    # manifest's options, which record what the fit and the exporters were told (the exporters list names report).
    report: bool = opt(
        True,
        kind="flag",
        help="Write report.html beside the outputs (batch and watch; default true).",
    )


def _ordered_tolerances(lo: float, hi: float) -> bool:
    return math.isfinite(lo) and math.isfinite(hi) and 0 < lo <= hi


# The rules between JobOptions fields, beside them as data; emgpost.options.check_rules checks them, once, on the
# options a job runs with (job file, --set and flags merged), after each field's own bounds.
RULES: tuple[Rule, ...] = (
    Rule(
        ("rho_min", "rho_max"),
        lambda lo, hi: lo <= hi,
        "--rho-min ({rho_min} m) is larger than --rho-max ({rho_max} m); swap them",
    ),
    Rule(
        ("lam", "smoothing"),
        lambda lam, mu: lam is None or mu is None,
        "give either --lambda (the paper's λ) or --smoothing (duration-invariant μ), not both",
    ),
    Rule(
        ("orientation_rho_min", "orientation_rho_max"),
        _ordered_tolerances,
        "--orientation-tol-deg MIN,MAX must satisfy 0 < MIN <= MAX, got {orientation_rho_min:g},{orientation_rho_max:g}",
    ),
    Rule(
        ("joint_rho_min", "joint_rho_max"),
        _ordered_tolerances,
        "--joint-tol MIN,MAX must satisfy 0 < MIN <= MAX, got {joint_rho_min:g},{joint_rho_max:g}",
    ),
    Rule(
        ("exact", "cones"),
        lambda exact, cones: not (exact and cones == "inscribed"),
        "--exact refuses the inscribed-polytope approximation that --cones inscribed asks for; drop one of them",
    ),
)


@dataclass(frozen=True, slots=True, kw_only=True)
class Job:
    """An input, where its results go, and how to make them."""

    input: Path
    out: Path
    options: JobOptions = JobOptions()
    force: bool = False  # replace an --out folder that emgpost did not write


# What a job produced is typed in emgpost.results and emgpost.trajectory (JobResult holds the trajectory);
# JobResult is re-exported here, next to Job, where the lifecycle hooks name it.
from emgpost.trajectory import JobResult as JobResult  # noqa: E402
