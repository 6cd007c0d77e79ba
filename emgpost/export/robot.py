"""Options, orientation and header shared by the robot-program exporters.

Options (export options of each exporter, merged over ``"*"``; unknown keys
are ignored because ``"*"`` carries options meant for other exporters):

- ``name``: program/module name (default: from the input file name);
- ``speed``: path speed in m/s (default 0.1, at most 2.0), or ``"demo"``: each
  segment at the demonstration's average speed over it (chord / time between
  its via samples), clipped to [0.001, 2.0] m/s; the path is the same;
- ``approximation``: ``"tolerance"`` (default: blend radius/zone from ρ),
  ``"none"`` (stop at every point) or a number of metres capping every blend;
  never larger than the tolerance, whatever is asked;
- ``chord_share``: share of ρ given to the straight chords (default 0.5; the
  rest is what the corner blends may use);
- ``orientation``: ``"auto"`` (default: the fitted orientation, else the
  demonstration's quaternion at the nearest sample, else tool-down),
  ``"demo"`` (the taught orientation is required: an error for a
  position-only demonstration), ``"down"`` (tool z pointing down) or
  ``[qx, qy, qz, qw]``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from emgpost import lazy
from emgpost import options as face
from emgpost.errors import UsageError
from emgpost.export import escape
from emgpost.export.files import identifier
from emgpost.orientation import make_continuous
from emgpost.robots import ROBOT_HINT
from emgpost.types import ExportOption, FloatArray, IntArray

if TYPE_CHECKING:  # the program machinery (via points, path checks) is imported when a program is written
    import numpy as np

    from emgpost.export.viapoints import ViaPoints
    from emgpost.trajectory import Trajectory
else:  # on first use: registration (`emgpost plugins`, `emgpost backends`) imports no numpy
    np = lazy.module("numpy")


def write_certified(*args: Any, **kwargs: Any) -> list[Path]:
    """:func:`emgpost.export.program.write_certified`, imported on first use (not when the exporters register)."""
    from emgpost.export.program import write_certified as write

    return write(*args, **kwargs)


RESOLUTION = 1e-6  # m: every program here prints positions to 1 µm (0.001 mm, or 6 decimals of metres)

TOOL_DOWN = (1.0, 0.0, 0.0, 0.0)  # x, y, z, w: 180° about x, tool z along -z of the base
CHORD_SHARE = 0.5  # share of each sample's slack the straight chords may use; blends get the rest
MAX_SPEED = 2.0  # m/s: above any collaborative or industrial teach-mode path speed
MIN_SPEED = 0.001  # m/s: speed=demo never asks for less (a pause in the demonstration is not a crawl)


@dataclass(frozen=True, slots=True, kw_only=True)
class ProgramOptions:
    """Validated options common to every program exporter."""

    name: str
    speed: float  # m/s
    blend_cap: float | None  # m; None = from the tolerance only, 0 = exact stop at every point
    chord_share: float
    orientation: str | FloatArray  # "auto" | "demo" | "down" | (4,) quaternion x y z w
    max_points: int | None = None  # point budget: more needed is an error, never a looser path
    name_from: str | None = None  # the input name (job/file) the program name was generated from, when it differs
    follow_demo: bool = False  # speed=demo: each segment at the demonstration's own speed there (within the limits)


def fmt(value: float, decimals: int) -> str:
    """Fixed-point without a negative zero (RAPID and some diff tools trip over ``-0.000``)."""
    text = f"{value:.{decimals}f}"
    return text[1:] if text.startswith("-") and float(text) == 0.0 else text


def fmt_rows(values: FloatArray, decimals: int) -> list[str]:
    """Rows of fixed-point numbers joined by commas, as ``fmt`` prints each (no negative zero), for long streams."""
    a = np.round(np.asarray(values, dtype=np.float64), decimals) + 0.0  # -0.0 + 0.0 is +0.0
    line = ",".join([f"%.{decimals}f"] * a.shape[1])
    return [line % tuple(r) for r in a.tolist()]


def floor_to(value: float, decimals: int) -> float:
    """Round a blend distance down: printing must never make it looser than computed."""
    scale = 10.0**decimals
    return math.floor(value * scale + 1e-9) / scale


def _number(options: Mapping[str, Any], key: str, default: float, who: str, lo: float, hi: float, unit: str) -> float:
    value = options.get(key, default)
    if (
        isinstance(value, bool)
        or not isinstance(value, int | float)
        or not math.isfinite(value)
        or not lo < value <= hi
    ):
        raise UsageError(f"{who}: option {key} must be a number in ({lo:g}, {hi:g}] {unit}, got {value!r}")
    return float(value)


MAX_RATE = 100_000.0  # Hz: a sampled export's rate, beyond any controller (a typo must not make a gigabyte file)


def sample_rate(rate: object, who: str) -> float:
    """A sampled export's option rate [Hz], checked: a number in (0, MAX_RATE]."""
    if (
        isinstance(rate, bool)
        or not isinstance(rate, int | float)
        or not math.isfinite(rate)
        or not 0 < rate <= MAX_RATE
    ):
        raise UsageError(f"{who}: rate must be a positive number of Hz (at most {MAX_RATE:g}), got {rate!r}")
    return float(rate)


def require_cartesian(traj: Trajectory, who: str, hint: str = "") -> None:
    """Robot programs here are Cartesian: a joint demonstration cannot be expressed."""
    if traj.kind != "cartesian":
        raise UsageError(
            f"{who} writes Cartesian tool poses, but this is a {traj.kind} demonstration "
            f"(axes {', '.join(traj.axes)}); {hint or 'use ros2-mcap / ros2-bag (JointTrajectory) or spline-json for joint paths'}"
        )
    if tuple(traj.axes[:3]) != ("x", "y", "z") or len(traj.axes) != 3:
        raise UsageError(f"{who} needs x, y, z positions in metres; this demonstration has axes {', '.join(traj.axes)}")


def tool_path(traj: Trajectory, who: str, hint: str = "") -> Trajectory:
    """The trajectory as Cartesian tool poses: itself, or on a joint demonstration with a robot (``--robot``) the
    tool path FK of its certified joint path gives (``JointPath.cartesian``); UsageError for anything else."""
    robot = getattr(traj, "robot", None)
    if traj.kind == "joint" and robot is not None and robot.cartesian is not None:
        view: Trajectory = robot.cartesian()
        require_cartesian(view, who)
        return view
    if traj.kind == "joint":
        require_cartesian(
            traj, who, f"{ROBOT_HINT}; {hint or 'or use ros2-mcap / ros2-bag (JointTrajectory) or spline-json'}"
        )
    require_cartesian(traj, who, hint)
    return traj


# The exporter options program_options reads: an exporter built on it declares these plus its own
# (ExporterCapabilities.options: program_declarations), so a misspelt key or a value out of bounds is refused
# before the read.
PROGRAM_OPTIONS = ("name", "speed", "chord_share", "approximation", "orientation", "max_points")
MAX_BLEND_CAP = 100.0  # m: approximation as a number; the largest --rho-max (a cap is never looser than the tolerance)
MAX_POINTS = 10_000_000  # max_points: more than any demonstration's samples (via points are a subset of them)


def program_declarations(max_name: int) -> tuple[ExportOption, ...]:
    """The declarations of :data:`PROGRAM_OPTIONS`, with a program name of at most ``max_name`` characters."""
    return (
        ExportOption("name", face.identifier(max_name), "program name (default: from the input's name)"),
        ExportOption(
            "speed",
            face.any_of(face.choice("demo"), face.number(0.0, MAX_SPEED, lo_open=True)),
            "path speed [m/s] (default 0.1), or demo: each segment at the demonstration's speed",
        ),
        ExportOption(
            "chord_share",
            face.number(0.0, 1.0, lo_open=True),
            f"share of the tolerance for the chords (default {CHORD_SHARE:g})",
        ),
        ExportOption(
            "approximation",
            face.any_of(face.choice("tolerance", "none"), face.number(0.0, MAX_BLEND_CAP)),
            "blends from the tolerance (default), none (exact stops) or a cap [m]",
        ),
        ExportOption(
            "orientation",
            face.any_of(face.choice("auto", "demo", "down"), face.numbers(*[face.number(-1.0, 1.0)] * 4)),
            "auto (default), demo, down or a unit quaternion [qx, qy, qz, qw]",
        ),
        ExportOption("max_points", face.integer(2, MAX_POINTS), "the most points the program may have"),
    )


def program_options(
    traj: Trajectory, options: Mapping[str, Any], who: str, *, max_name: int = 24, language: escape.Lang = None
) -> ProgramOptions:
    """Parse and check the common options (:data:`PROGRAM_OPTIONS`); the program name is an identifier of
    ``language`` (an :class:`emgpost.export.language.Language`) and none of its reserved words.

    Without ``language`` the built-in language of that name is used, if there is one (``krl``, ``rapid``,
    ``urscript*``): an exporter on :class:`emgpost.export.exporter.ProgramExporter` always names its own.
    """
    job = str(traj.info.get("job", "emgpost"))
    lang = language or ("urscript" if who.startswith("urscript") else who if who in escape.RESERVED else None)
    name = identifier(options.get("name"), what=who, max_len=max_name, default=job, lang=lang)
    name_from = job if options.get("name") is None and name != job else None
    law = getattr(traj, "time_law", None)
    # a constant-speed time law already says how fast the operator wants the path run
    default_speed = float(law.info.get("speed", 0.1)) if law is not None and law.name == "constant-speed" else 0.1
    follow_demo = options.get("speed") == "demo"
    speed = _number(
        {} if follow_demo else options,
        "speed",
        min(default_speed, MAX_SPEED),
        who,
        0.0,
        MAX_SPEED,
        "m/s (or speed=demo)",
    )
    chord = _number(options, "chord_share", CHORD_SHARE, who, 0.0, 1.0, "(fraction of the tolerance)")
    cap = _blend_cap(options.get("approximation", "tolerance"), who)
    orientation = _orientation(traj, options.get("orientation", "auto"), who)
    budget = options.get("max_points")
    if budget is not None and (
        isinstance(budget, bool) or not isinstance(budget, int) or not 2 <= budget <= MAX_POINTS
    ):
        raise UsageError(
            f"{who}: option max_points must be an integer in 2..{MAX_POINTS} (the most points the program may have), "
            f"got {budget!r}"
        )
    return ProgramOptions(
        name=name,
        speed=speed,
        blend_cap=cap,
        chord_share=chord,
        orientation=orientation,
        max_points=budget,
        name_from=name_from,
        follow_demo=follow_demo,
    )


def _blend_cap(approx: Any, who: str) -> float | None:
    """Option approximation: None (from the tolerance), 0 (exact stops) or a cap [m]."""
    if approx == "tolerance":
        return None
    if approx == "none":
        return 0.0
    if (
        isinstance(approx, int | float)
        and not isinstance(approx, bool)
        and math.isfinite(approx)
        and 0 <= approx <= MAX_BLEND_CAP
    ):
        return float(approx)
    raise UsageError(
        f"{who}: option approximation must be 'tolerance', 'none' or a blend radius in [0, {MAX_BLEND_CAP:g}] "
        f"metres, got {approx!r}"
    )


def _orientation(traj: Trajectory, ori: Any, who: str) -> str | FloatArray:
    """Option orientation: auto, demo (the taught one required), down, or a unit quaternion (normalised)."""
    if isinstance(ori, str):
        if ori not in ("auto", "demo", "down"):
            raise UsageError(f"{who}: option orientation must be auto, demo, down or [qx, qy, qz, qw]; got {ori!r}")
        if ori == "demo" and traj.demo.quat is None:
            raise UsageError(
                f"{who}: orientation=demo asks for the taught orientation, but {traj.info.get('source', 'the demonstration')} "
                "has positions only (no qx, qy, qz, qw); use orientation=down or give a quaternion"
            )
        return ori
    q = np.asarray(ori, dtype=np.float64) if isinstance(ori, list | tuple) else np.array([np.nan])
    if (
        q.shape != (4,)
        or not np.all(np.isfinite(q))
        or not np.all(np.abs(q) <= 1.0)
        or abs(np.linalg.norm(q) - 1.0) > 1e-6
    ):
        raise UsageError(
            f"{who}: option orientation as a quaternion needs 4 numbers [qx, qy, qz, qw] of norm 1, got {ori!r}"
        )
    normalised: FloatArray = q / np.linalg.norm(q)
    return normalised


@dataclass(frozen=True)
class SegmentSpeeds:
    """Path speed [m/s] of each segment (into via point i, i >= 1; entry 0 unused) and what was clipped."""

    speed: FloatArray
    clipped_low: int
    clipped_high: int

    def note(self) -> str:
        return (
            f"speed: each segment at the demonstration's average speed over it (speed=demo), "
            f"{float(self.speed[1:].min()):.4g}..{float(self.speed[1:].max()):.4g} m/s"
            + (f"; {self.clipped_low} raised to {MIN_SPEED:g} m/s" if self.clipped_low else "")
            + (f"; {self.clipped_high} lowered to {MAX_SPEED:g} m/s" if self.clipped_high else "")
        )


def segment_speeds(traj: Trajectory, opts: ProgramOptions, points: FloatArray, index: IntArray) -> SegmentSpeeds:
    """Per-segment speeds: the constant ``speed``, or with speed=demo the chord over the demonstration's time between
    the two via samples, clipped to [MIN_SPEED, MAX_SPEED] (the path is the same either way; only the timing differs)."""
    k = len(points)
    if not opts.follow_demo:
        return SegmentSpeeds(np.full(k, opts.speed), 0, 0)
    t = np.asarray(traj.demo.t, dtype=np.float64)[np.asarray(index, dtype=np.int64)]
    length = np.linalg.norm(np.diff(np.asarray(points), axis=0), axis=1)
    dt = np.maximum(np.diff(t), 1e-9)
    raw = length / dt
    v = np.clip(raw, MIN_SPEED, MAX_SPEED)
    return SegmentSpeeds(
        np.concatenate([[v[0] if k > 1 else opts.speed], v]), int(np.sum(raw < MIN_SPEED)), int(np.sum(raw > MAX_SPEED))
    )


def u_of_t(traj: Trajectory, t: FloatArray) -> FloatArray:
    """Path parameter at robot times ``t`` under the trajectory's time law (demo timing if it has none)."""
    law = getattr(traj, "time_law", None)
    if law is not None:
        return np.asarray(law(np.asarray(t, dtype=np.float64) - traj.t0)[0])
    return np.clip((np.asarray(t, dtype=np.float64) - traj.t0) / traj.duration, 0.0, 1.0)


def fitted_orientation(traj: Trajectory, u: FloatArray) -> FloatArray | None:
    """The fitted orientation (x, y, z, w) at path parameters ``u``, or None when the trajectory has none.

    Read through ``getattr`` so the exporters work with trajectories with and
    without the orientation fit.
    """
    spline, ref = getattr(traj, "orientation", None), getattr(traj, "q_ref", None)
    if spline is None or ref is None:
        return None
    from emgpost.export.margins import by_chunks
    from emgpost.orientation import quaternion_from_local

    ref = np.asarray(ref)
    # a chunk of samples at a time, in cache: per sample, so the same bits (a 10 min demo is 600 000 of them)
    return by_chunks(lambda u: np.asarray(quaternion_from_local(ref, spline(u))), np.asarray(u, dtype=np.float64))


def orientation_tolerance(traj: Trajectory) -> FloatArray | None:
    """Per-sample orientation tolerance [rad] of a fitted orientation, if any."""
    tol = getattr(traj, "orientation_tolerance", None)
    return None if tol is None or getattr(traj, "orientation", None) is None else np.asarray(tol, dtype=np.float64)


def orientations_at(traj: Trajectory, u: FloatArray, opts: ProgramOptions) -> tuple[FloatArray, str]:
    """Quaternion (x, y, z, w) at path parameters ``u`` and a header line saying where it came from.

    In order: a constant given as option; the fitted orientation; the
    demonstration's quaternion at the nearest sample (in u: unsmoothed, used as
    is); tool-down for a position-only demonstration.
    """
    u = np.asarray(u, dtype=np.float64)
    quat = traj.demo.quat
    fitted = fitted_orientation(traj, u) if opts.orientation in ("auto", "demo") else None
    if isinstance(opts.orientation, np.ndarray):
        q = np.repeat(opts.orientation[None], len(u), axis=0)
        note = f"orientation: constant, given as option (x y z w = {_q(opts.orientation)})"
    elif fitted is not None:
        q = fitted
        note = "orientation: taught and fitted (emgpost orientation spline)"
    elif opts.orientation in ("auto", "demo") and quat is not None:
        su = np.asarray(traj.u)
        k = np.clip(np.searchsorted(su, u), 1, len(su) - 1)
        k = np.where(np.abs(su[k - 1] - u) <= np.abs(su[k] - u), k - 1, k)
        q = np.asarray(quat, dtype=np.float64)[k]
        q = q / np.linalg.norm(q, axis=1, keepdims=True)
        note = "orientation: taught, the demonstration's quaternion at the nearest sample (not smoothed)"
    else:
        down = np.array(TOOL_DOWN)
        q = np.repeat(down[None], len(u), axis=0)
        note = f"orientation: NOT TAUGHT (position-only demonstration); constant tool-down, x y z w = {_q(down)}"
    # one hemisphere along the path: the same rotations, but no sign flips in plots and round trips
    q, _ = make_continuous(np.array(q))
    return q, note


def orientations(traj: Trajectory, index: IntArray, opts: ProgramOptions) -> tuple[FloatArray, str]:
    """``orientations_at`` the demonstration samples ``index`` (the via points)."""
    return orientations_at(traj, np.asarray(traj.u)[np.asarray(index)], opts)


def orientations_at_times(traj: Trajectory, t: FloatArray, opts: ProgramOptions) -> tuple[FloatArray, str]:
    """``orientations_at`` robot times ``t`` (streams and sampled exports)."""
    return orientations_at(traj, u_of_t(traj, t), opts)


def via_points(traj: Trajectory, opts: ProgramOptions, model: str) -> ViaPoints:
    """The via-point reduction with the exporter's options, held to the job's constraints against the demonstration.

    ``model`` is "linear" (blended lines) or "interpolating". With a fitted
    orientation (and orientation auto/demo) the controller's slerp along each
    chord is held to the orientation's own rows too.
    """
    quat = fitted_orientation(traj, traj.u) if opts.orientation in ("auto", "demo") else None
    from emgpost.export import program

    vp = program.plan(
        traj,
        model="blended-lines" if model == "linear" else model,
        chord_share=opts.chord_share,
        blend_cap=opts.blend_cap,
        resolution=RESOLUTION,
        quat=quat,
    )
    if opts.max_points is not None and vp.kept > opts.max_points:
        raise UsageError(
            f"{opts.name}: keeping every demonstrated sample inside its tolerance needs {vp.kept} points, more than the "
            f"budget max_points = {opts.max_points} ({vp.model} path model over {traj.demo.n} samples); raise max_points, "
            "give the program more of the tolerance (--program-share), or loosen the tolerance (--rho-min/--rho-max)"
        )
    return vp


def _q(q: FloatArray) -> str:
    return " ".join(f"{v:g}" for v in q)


def header(
    traj: Trajectory,
    vp: ViaPoints,
    opts: ProgramOptions,
    *,
    language: str,
    units: str,
    ori_note: str,
    model: str,
    certificate: str = "",
) -> list[str]:
    """The lines every program starts with (without the comment marker); free text reduced to one printable line."""
    rep = vp.report()
    rho = np.asarray(traj.tolerance.rho)
    src = traj.info.get("source", "?")
    share = float(getattr(traj, "program_share", 0.0) or 0.0)
    unit = "mm" if traj.kind == "cartesian" else "mrad"
    lines = [
        f"{language} program written by emgpost {traj.info.get('emgpost_version', 'unknown')}",
        f"demonstration: {src} ({traj.demo.n} samples, {traj.duration:.3f} s, kind "
        + ("joint, written as its tool path" if "tool_path" in traj.info else traj.kind)
        + ")",
        f"units: {units}",
        f"via points: {rep['kept']} of {rep['samples']} samples; every demonstrated sample is checked against its own "
        f"tolerance on the controller path of this file as printed ({certificate or 'the certificate'} beside it, and the manifest)",
        f"tolerance rho: {rho.min() * 1e3:.3f} .. {rho.max() * 1e3:.3f} {unit}; "
        + str(traj.info.get("tolerance_meaning", "straight-line bound: see the manifest")),
        _largest(traj, unit),
        _share_line(traj, share) + f"; largest blend {rep['max_blend_m'] * 1e3:.3f} mm",
        f"path model: {model}",
        ori_note
        + (
            "; the controller's interpolation of it is checked against the orientation tolerance too"
            if vp.path.quat is not None
            else ""
        ),
        segment_speeds(traj, opts, vp.points, vp.index).note()
        if opts.follow_demo
        else f"speed: {opts.speed:g} m/s constant along the path (the demonstration's timing is not reproduced; speed=demo "
        "follows it segment by segment)",
    ]
    if opts.name_from is not None:
        lines.append(name_note(opts))
    lines += tool_path_lines(traj)
    if traj.robot is not None:
        lines.append(traj.robot.header_line())
    return [printable(line) for line in lines]


def _share_line(traj: Trajectory, share: float) -> str:
    if "tool_path" in traj.info:
        return (
            f"program share: the joint fit kept {100 * (1 - share):g} % of each joint tolerance; this path may use what "
            "FK of that fit leaves of each position and orientation tolerance"
        )
    return f"program share: the fit kept {100 * (1 - share):g} % of each tolerance, this path may use the rest"


def tool_path_lines(traj: Trajectory) -> list[str]:
    """What a program of a joint demonstration's tool path (``--robot``) says it holds, for its header."""
    record = traj.info.get("tool_path")
    if not isinstance(record, dict):
        return []
    pos, ori = record["position"], record.get("orientation")
    held = (
        f"position within --rho-min/--rho-max ({pos['rho_min_m'] * 1e3:g}..{pos['rho_max_m'] * 1e3:g} mm by stiffness, "
        f"{pos['constraints']})"
        + (
            f", orientation within --orientation-tol-deg ({ori['rho_min_deg']:g}..{ori['rho_max_deg']:g} deg)"
            if isinstance(ori, dict)
            else ""
        )
    )
    return [
        f"tool path: {record['from']}; every demonstrated sample is held to {record['held_against']}: {held}",
        "joint images: IK of each sample's image from the fitted joints, reported against --joint-tol in the "
        "certificate, not held (a Cartesian program leaves the joints to the controller's IK)",
    ]


def name_record(opts: ProgramOptions) -> dict[str, Any]:
    """Certificate entry recording a generated program name and the input name it stands for (empty when none was generated)."""
    return (
        {} if opts.name_from is None else {"generated_names": {"program": {"name": opts.name, "input": opts.name_from}}}
    )


def name_note(opts: ProgramOptions) -> str:
    """The header line saying which input name a generated program name stands for."""
    return escape.printable(f"program name {opts.name} generated from the input name {opts.name_from!r}", 200)


def _largest(traj: Trajectory, unit: str) -> str:
    line = traj.info.get("straight_line_bound_max_m")
    used = traj.info.get("largest_tolerance_used_m")
    parts = []
    if isinstance(used, int | float):
        parts.append(f"largest tolerance used after any scale {used * 1e3:.3f} {unit}")
    if isinstance(line, int | float):
        parts.append(f"largest straight-line deviation allowed {line * 1e3:.3f} {unit}")
    return "; ".join(parts) or "straight-line bound not stated by this constraint set"


def printable(text: str) -> str:
    """One line of printable ASCII: no line breaks, carriage returns or control characters reach a program.

    The one implementation is :func:`emgpost.export.escape.printable`.
    """
    return escape.printable(text)
