"""The robot stage of a job: the fitted path on the robot that runs it (``--robot`` / ``--robot-urdf``).

:func:`prepare` runs before the input is read (a wrong name, a URDF that
does not parse, a missing frame or the missing extra stop the job at once);
:func:`certify` runs after the time law: inverse kinematics of the fitted
Cartesian path (or the fitted joint path itself, on a JointState demo) at
every demonstrated sample and on a 1 kHz grid of robot time, and the
certificate of reach, joint limits, joint speed and acceleration under the
job's time law, manipulability and the smallest singular value. A failed
certificate stops the job (exit 2: the path and the robot are the input's)
unless ``--allow-uncertified``.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from emgpost.engine import kinematics, robot
from emgpost.engine.kinematics import Chain
from emgpost.errors import InputError, UsageError
from emgpost.job import JobOptions
from emgpost.jobs import robotprog, toolpath
from emgpost.orientation import quaternion_from_local
from emgpost.robots import SERIES_POINTS, JointPath, RobotDescription
from emgpost.trajectory import Trajectory
from emgpost.types import FloatArray, IntArray

if TYPE_CHECKING:  # scipy.interpolate is imported by the robot stage when it runs, not with the pipeline
    from scipy.interpolate import CubicSpline

RATE_HZ = 1000.0  # the grid the speeds and accelerations are checked on


def wanted(opts: JobOptions) -> bool:
    """Whether the job names a robot."""
    return bool(opts.robot or opts.robot_urdf)


def describe(opts: JobOptions, host: Any) -> RobotDescription:
    """The robot the options name: a registered model (its frames overridable) or a URDF file."""
    if opts.robot and opts.robot_urdf:
        raise UsageError("give --robot NAME or --robot-urdf FILE, not both")
    if opts.robot_base is not None and len(opts.robot_base) not in (3, 6):
        raise UsageError(
            f"--robot-base takes x,y,z or x,y,z,roll,pitch,yaw [m, rad], got {len(opts.robot_base)} values"
        )
    if opts.robot:
        desc: RobotDescription = host.registry.get("robot", opts.robot).describe()
    else:
        assert opts.robot_urdf is not None
        if not opts.tool_frame:
            raise UsageError(
                f"--robot-urdf {opts.robot_urdf} needs --tool-frame NAME: the URDF link that follows the path"
            )
        path = Path(opts.robot_urdf)
        desc = RobotDescription(name=path.stem, urdf=path, tool_frame=opts.tool_frame, source=f"URDF {path}")
    if opts.robot and opts.tool_frame:
        desc = dataclasses.replace(desc, tool_frame=opts.tool_frame)
    if opts.base_frame:
        desc = dataclasses.replace(desc, base_frame=opts.base_frame)
    return desc


def prepare(opts: JobOptions, host: Any) -> tuple[RobotDescription, Chain] | None:
    """The robot's chain, or None without one; InputError/UsageError (exit 2) for anything wrong with it."""
    if not wanted(opts):
        return None
    kinematics.pinocchio()  # the missing extra first: one line that says what to install
    desc = describe(opts, host)
    return desc, kinematics.load(desc, base=opts.robot_base, vmax=opts.joint_vmax, amax=opts.joint_amax)


def _grid(duration: float) -> FloatArray:
    n = max(2, int(math.floor(duration * RATE_HZ + 1e-9)) + 1)
    t = np.arange(n) / RATE_HZ
    return t if t[-1] >= duration - 1e-12 else np.append(t, duration)


def _rotations(traj: Trajectory, u: FloatArray) -> FloatArray | None:
    if traj.orientation is None or traj.q_ref is None:
        return None
    return kinematics.quat_matrix(quaternion_from_local(traj.q_ref, traj.orientation(u)))


def _joint_columns(chain: Chain, traj: Trajectory) -> list[int]:
    axes = list(traj.axes)
    missing = [j for j in chain.joints if j not in axes]
    if missing:
        src = traj.demo.source or "the input"
        raise InputError(
            f"{src}: no column for the robot's joint(s) {', '.join(missing)} (the demonstration has {', '.join(axes)}); "
            "record every joint of the arm, or certify on the robot whose joints these are"
        )
    return [axes.index(j) for j in chain.joints]


Solved = tuple[FloatArray, "CubicSpline"]  # IK at every demonstrated sample, and its interpolant q(u)


def solve(chain: Chain, traj: Trajectory) -> Solved | None:
    """IK of the fitted Cartesian path at every demonstrated sample, along the path from the home (None: joints)."""
    if traj.kind != "cartesian" or len(traj.axes) != 3:
        return None
    u = np.asarray(traj.u)
    return robot.along(chain, u, robot.Targets(np.asarray(traj.spline(u)), _rotations(traj, u)), chain.home)


def retime(
    chain: Chain, traj: Trajectory, opts: JobOptions, say: Callable[[str], None], solved: Solved | None
) -> Trajectory:
    """With --time-law time-optimal: the law planned under the robot's joint limits too (the path unchanged)."""
    if opts.time_law != "time-optimal" or solved is None or not opts.joint_time_law:
        return traj
    from emgpost.engine import jointlaw

    interp = solved[1]
    law = jointlaw.time_optimal(
        traj.spline,
        lambda u, order: np.asarray(interp(u, nu=order)),
        np.asarray(opts.vmax, dtype=np.float64),
        np.asarray(opts.amax, dtype=np.float64),
        chain.vmax,
        chain.amax,
        chain.joints,
    )
    w = law.info["worst_joint"]
    say(
        f"time law time-optimal with {chain.name}'s joint limits: {law.duration:.3f} s (Cartesian limits alone: "
        f"{traj.time_law.duration:.3f} s); fastest joint {w['joint']} at {100 * law.info['joint_velocity_ratio']:.1f} % "
        "of its limit"
    )
    return dataclasses.replace(traj, law=law, t1=traj.t0 + law.duration)


@dataclasses.dataclass(frozen=True, eq=False)
class _OnGrid:
    """The joint path on the certificate's time grid: joints, figures, the path at any time, and what the
    demonstration's own samples reached (Cartesian only)."""

    q: FloatArray
    reached: robot.Reached  # residuals, manipulability and the smallest singular value at each grid point
    scan: robot.Scan  # limit margins, speed and acceleration ratios, reduced per point
    at: Callable[[FloatArray], FloatArray]
    demo_res: tuple[FloatArray, FloatArray | None] | None = None
    check_points: Any = None


def certify(
    desc: RobotDescription,
    chain: Chain,
    traj: Trajectory,
    opts: JobOptions,
    say: Callable[[str], None],
    solved: Solved | None = None,
    host: Any = None,
) -> JointPath:
    """The certified joint path of ``traj`` on ``chain``; InputError naming the first failing sample unless allowed.

    On a joint demonstration (and given the plugin ``host``, whose mapper and constraint set make the Cartesian
    tolerance) the path also carries its tool poses for the Cartesian programs (``JointPath.cartesian``).
    """
    start = time.perf_counter()
    law = traj.time_law
    tg = _grid(law.duration)
    ug, _, _ = law(tg)
    orientation = traj.kind == "cartesian" and traj.orientation is not None
    keep = np.unique(np.linspace(0, len(tg) - 1, min(len(tg), SERIES_POINTS)).round().astype(np.int64))
    if traj.kind == "joint":
        on = _joint_grid(chain, traj, tg, keep)
    elif traj.kind == "cartesian" and len(traj.axes) == 3:
        on = _cartesian_grid(chain, traj, opts, tg, ug, solved, orientation, keep)
    else:
        raise InputError(
            f"{traj.demo.source or 'the input'}: a robot certificate takes a 3-D Cartesian or a joint demonstration, "
            f"this one is {traj.kind} with axes {', '.join(traj.axes)}"
        )
    cert = _certificate(desc, chain, traj, opts, tg, ug, on, orientation)
    cert["time_s"] = round(time.perf_counter() - start, 4)
    series = {
        "t": traj.t0 + tg[keep],
        "q": on.q[keep],
        "speed_ratio": on.scan.speed_rows if on.scan.speed_rows is not None else np.zeros((0, chain.dof)),
        "manipulability": on.reached.manipulability[keep],
        "sigma_min": on.reached.sigma_min[keep],
        "lower": chain.lower,
        "upper": chain.upper,
    }
    path = JointPath(
        robot=chain.name,
        joints=chain.joints,
        units=chain.units,
        at=on.at,
        certificate=cert,
        check_points=on.check_points,
        series=series,
        fk=lambda q: _fk_pose(chain, q),
    )
    if traj.kind == "joint" and host is not None:
        cols = _joint_columns(chain, traj)
        t_law = np.interp(np.asarray(traj.u), ug, tg)
        # made on the first call and kept: a job's Cartesian programs share it
        make = functools.partial(toolpath.tool_trajectory, chain, traj, cols, opts, host, path, t_law)
        path = dataclasses.replace(path, cartesian=functools.cache(make))
    if cert["passed"]:
        say(f"robot {chain.name}: certified ({_summary(cert)})")
        return path
    failure = cert["first_failure"]
    if not opts.allow_uncertified:
        raise InputError(
            f"robot {chain.name}: the path is not certified: {failure['what']}; no file was written. Place the "
            "demonstration in the robot's reach with --robot-base x,y,z, slow the time law, or pass "
            "--allow-uncertified to write it anyway"
        )
    say(f"warning: robot {chain.name}: NOT certified ({failure['what']}); written anyway (--allow-uncertified)")
    return path


def _joint_grid(chain: Chain, traj: Trajectory, tg: FloatArray, keep: IntArray) -> _OnGrid:
    """A joint demonstration: the fitted joints themselves, in the chain's order (their rates the spline's own)."""
    cols = _joint_columns(chain, traj)
    qg = np.asarray(traj.position(traj.t0 + tg))[:, cols]
    rates = (
        (
            b,
            np.asarray(traj.velocity(traj.t0 + tg[b]))[:, cols],
            np.asarray(traj.acceleration(traj.t0 + tg[b]))[:, cols],
        )
        for b in robot.blocks(len(tg))
    )

    def at(t: FloatArray) -> FloatArray:
        return np.asarray(traj.position(np.asarray(t, dtype=np.float64)))[:, cols]

    return _OnGrid(q=qg, reached=robot.reached(chain, qg, None), scan=robot.scan(chain, qg, rates, keep), at=at)


def _cartesian_grid(
    chain: Chain,
    traj: Trajectory,
    opts: JobOptions,
    tg: FloatArray,
    ug: FloatArray,
    solved: Solved | None,
    orientation: bool,
    keep: IntArray,
) -> _OnGrid:
    """A Cartesian demonstration: inverse kinematics along the demonstration, then on the grid from there."""
    law = traj.time_law
    u = np.asarray(traj.u)
    targets = robot.Targets(np.asarray(traj.spline(u)), _rotations(traj, u))
    q_demo, interp = solved if solved is not None else robot.along(chain, u, targets, chain.home)
    demo_at = robot.reached(chain, q_demo, targets)
    grid_targets = robot.Targets(np.asarray(traj.spline(ug)), _rotations(traj, ug))
    grid_at = robot.converge(chain, interp(ug), grid_targets)
    qg = grid_at.q
    from scipy.interpolate import CubicSpline

    sc = robot.scan(chain, qg, robot.rate_blocks(qg, tg), keep)
    seeds: list[CubicSpline] = []  # the grid's interpolant, made when a joint path is asked for (joints.csv)
    check_points = robotprog.program_check(
        chain, opts, np.asarray(traj.demo.t), q_demo, orientation, np.interp(u, ug, tg)
    )

    def at(t: FloatArray) -> FloatArray:
        rel = np.clip(np.asarray(t, dtype=np.float64) - traj.t0, 0.0, law.duration)
        uu = law(rel)[0]
        if not seeds:
            seeds.append(CubicSpline(tg, qg, axis=0))
        return robot.converge(chain, seeds[0](rel), robot.Targets(np.asarray(traj.spline(uu)), _rotations(traj, uu))).q

    return _OnGrid(
        q=qg,
        reached=grid_at,
        scan=sc,
        at=at,
        demo_res=(demo_at.residual_m, demo_at.residual_rad),
        check_points=check_points,
    )


def _fk_pose(chain: Chain, q: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Tool positions and quaternions (x, y, z, w) of joint positions ``q``, in the demonstration's frame."""
    from scipy.spatial.transform import Rotation

    p, r, _ = kinematics.fk(chain, np.asarray(q, dtype=np.float64), jacobian=False)
    return p, Rotation.from_matrix(r).as_quat()


def _summary(cert: dict[str, Any]) -> str:
    s = cert["joint_speed_ratio_max"]
    m = cert["joint_limit_margin_min"]
    return (
        f"IK residual {cert['ik_residual_max_m'] * 1e3:.2g} mm, limit margin {m['value']:.3g} ({m['joint']}), "
        f"speed {100 * s['value']:.0f} % of the limit ({s['joint']}), smallest singular value {cert['sigma_min']['value']:.3g}"
    )


@dataclasses.dataclass(frozen=True, eq=False)
class _Times:
    """The certificate's grid in time: absolute times, and the demonstration sample nearest a grid point."""

    t_abs: FloatArray
    u_demo: FloatArray
    ug: FloatArray

    def sample_of(self, i: int) -> int:
        return int(np.clip(np.searchsorted(self.u_demo, self.ug[i]), 0, len(self.u_demo) - 1))

    def where(self, i: int) -> str:
        return f"at t = {self.t_abs[i]:.3f} s (sample {self.sample_of(i)})"


def _residuals(fig: robot.Reached) -> tuple[FloatArray, FloatArray]:
    res_m = fig.residual_m
    return res_m, fig.residual_rad if fig.residual_rad is not None else np.zeros_like(res_m)


def _certificate(
    desc: RobotDescription,
    chain: Chain,
    traj: Trajectory,
    opts: JobOptions,
    tg: FloatArray,
    ug: FloatArray,
    on: _OnGrid,
    orientation: bool,
) -> dict[str, Any]:
    fig, demo_res = on.reached, on.demo_res
    times = _Times(traj.t0 + tg, np.asarray(traj.u), ug)
    failures = _failures(chain, traj, tg, times, on)
    res_m, res_r = _residuals(fig)
    worst_res_m = float(res_m.max())
    worst_res_r = float(res_r.max()) if orientation else None
    if demo_res is not None:
        worst_res_m = max(worst_res_m, float(demo_res[0].max()))
        if demo_res[1] is not None and worst_res_r is not None:
            worst_res_r = max(worst_res_r, float(demo_res[1].max()))
    t_abs = times.t_abs
    i_sig = int(np.argmin(fig.sigma_min))
    i_man = int(np.argmin(fig.manipulability))
    return {
        "robot": chain.name,
        "source": desc.source,
        "urdf": str(chain.urdf),
        "urdf_sha256": chain.sha256,
        "tool_frame": chain.tool_frame,
        "base_frame": chain.base_frame,
        "robot_base": list(opts.robot_base) if opts.robot_base else None,
        "joints": list(chain.joints),
        "units": list(chain.units),
        "limits": {
            "lower": chain.lower.tolist(),
            "upper": chain.upper.tolist(),
            "velocity": chain.vmax.tolist(),
            "acceleration": None if chain.amax is None else [None if not math.isfinite(a) else a for a in chain.amax],
        },
        "path": "joint" if traj.kind == "joint" else ("position and orientation" if orientation else "position"),
        "time_law": traj.time_law.name,
        "rate_hz": RATE_HZ,
        "points_checked": len(tg),
        "samples_checked": 0 if demo_res is None else len(demo_res[0]),
        "ik_residual_max_m": worst_res_m,
        "ik_residual_max_rad": worst_res_r,
        **_worst_joints(chain, on.scan, t_abs),
        "manipulability_min": {"value": float(fig.manipulability[i_man]), "t": float(t_abs[i_man])},
        "sigma_min": {"value": float(fig.sigma_min[i_sig]), "t": float(t_abs[i_sig])},
        "thresholds": {"ik_residual": robot.RESIDUAL_M, "sigma_min": robot.SINGULAR_MIN},
        "passed": not failures,
        "first_failure": failures[0][1] if failures else None,
        "failures": [f for _, f in failures],  # the first failing sample of each figure that fails, in time order
        "allow_uncertified": bool(opts.allow_uncertified),
    }


def _worst_joints(chain: Chain, sc: robot.Scan, t_abs: FloatArray) -> dict[str, Any]:
    """The certificate's smallest joint-limit margin and largest speed and acceleration ratios, with joint and time."""

    def entry(w: robot.Worst, smallest: bool) -> dict[str, Any]:
        i, k = w.worst(smallest=smallest)
        return {"value": float(w.value[i]), "joint": chain.joints[k], "t": float(t_abs[i])}

    return {
        "joint_limit_margin_min": entry(sc.margin, True),
        "joint_speed_ratio_max": entry(sc.speed, False),
        "joint_accel_ratio_max": None if sc.accel is None else entry(sc.accel, False),
    }


def _failures(
    chain: Chain,
    traj: Trajectory,
    tg: FloatArray,
    times: _Times,
    on: _OnGrid,
) -> list[tuple[float, dict[str, Any]]]:
    """The first failing sample of each figure that fails, in time order (reach, joint limits, speed,
    acceleration, singularity)."""
    fig, demo_res = on.reached, on.demo_res
    failures = [] if demo_res is None else _demo_reach(traj, tg, times, demo_res)
    t_abs, sample_of, where = times.t_abs, times.sample_of, times.where
    res_m, res_r = _residuals(fig)

    def first(mask: Any, make: Callable[[int], dict[str, Any]]) -> None:
        hits = np.flatnonzero(mask)
        if hits.size:
            failures.append((float(t_abs[hits[0]]), make(int(hits[0]))))

    first(
        (res_m > robot.RESIDUAL_M) | (res_r > robot.RESIDUAL_M),
        lambda i: {
            "figure": "reach",
            "t": float(t_abs[i]),
            "sample": sample_of(i),
            "joint": None,
            "value": float(res_m[i]),
            "what": f"{where(i)} the pose is outside the workspace: the closest the tool gets is {res_m[i] * 1e3:.3g} mm away",
        },
    )
    for mask, make in _joint_checks(chain, on.scan, times):
        first(mask, make)
    first(
        fig.sigma_min < robot.SINGULAR_MIN,
        lambda i: {
            "figure": "singularity",
            "t": float(t_abs[i]),
            "sample": sample_of(i),
            "joint": None,
            "value": float(fig.sigma_min[i]),
            "what": f"{where(i)} the arm is at a singularity: the Jacobian's smallest singular value is "
            f"{fig.sigma_min[i]:.3g} (< {robot.SINGULAR_MIN:g})",
        },
    )
    failures.sort(key=lambda f: f[0])
    return failures


def _demo_reach(
    traj: Trajectory, tg: FloatArray, times: _Times, demo_res: tuple[FloatArray, FloatArray | None]
) -> list[tuple[float, dict[str, Any]]]:
    """The first demonstration sample the tool cannot reach, if any (its time placed on the grid's clock)."""
    u_demo, t_demo = times.u_demo, np.asarray(traj.demo.t)
    bad = (demo_res[0] > robot.RESIDUAL_M) | (
        demo_res[1] > robot.RESIDUAL_M if demo_res[1] is not None else np.zeros(len(demo_res[0]), bool)
    )
    hits = np.flatnonzero(bad)
    if not hits.size:
        return []
    j = int(hits[0])
    return [
        (
            float(traj.t0 + np.interp(u_demo[j], times.ug, tg)),
            {
                "figure": "reach",
                "t": float(t_demo[j]),
                "sample": j,
                "joint": None,
                "value": float(demo_res[0][j]),
                "what": f"at sample {j} (t = {t_demo[j]:.3f} s) the pose is outside the workspace: the closest "
                f"the tool gets is {demo_res[0][j] * 1e3:.3g} mm"
                + (f" and {math.degrees(demo_res[1][j]):.3g}°" if demo_res[1] is not None else "")
                + " away",
            },
        )
    ]


def _joint_checks(chain: Chain, sc: robot.Scan, times: _Times) -> list[tuple[Any, Callable[[int], dict[str, Any]]]]:
    """(mask of failing grid points, the failure's record) of the joint limits, speeds and accelerations."""

    def joint_fail(w: robot.Worst, figure: str, text: Callable[[int, int], str]) -> Callable[[int], dict[str, Any]]:
        def make(i: int) -> dict[str, Any]:
            j = int(w.joint[i])
            return {
                "figure": figure,
                "t": float(times.t_abs[i]),
                "sample": times.sample_of(i),
                "joint": chain.joints[j],
                "value": float(w.value[i]),
                "what": f"{times.where(i)} {text(i, j)}",
            }

        return make

    margin, speed = sc.margin, sc.speed
    checks: list[tuple[Any, Callable[[int], dict[str, Any]]]] = [
        (
            margin.value < 0,
            joint_fail(
                margin,
                "joint limit",
                lambda i, j: (
                    f"joint {j + 1} ({chain.joints[j]}) is {-margin.value[i]:.4g} {chain.units[j]} beyond its limit "
                    f"[{chain.lower[j]:.4g}, {chain.upper[j]:.4g}]"
                ),
            ),
        ),
        (
            speed.value > 1.0,
            joint_fail(
                speed,
                "joint speed",
                lambda i, j: (
                    f"joint {j + 1} ({chain.joints[j]}) moves at {speed.value[i] * chain.vmax[j]:.4g} "
                    f"{chain.units[j]}/s, {speed.value[i]:.3g} x its limit {chain.vmax[j]:.4g}"
                ),
            ),
        ),
    ]
    accel = sc.accel
    if accel is not None:
        checks.append(
            (
                accel.value > 1.0,
                joint_fail(
                    accel,
                    "joint acceleration",
                    lambda i, j: f"joint {j + 1} ({chain.joints[j]}) accelerates at {accel.value[i]:.3g} x its limit",
                ),
            )
        )
    return checks
