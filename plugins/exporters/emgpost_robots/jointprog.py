"""Joint-space programs of the certified joint path: KRL ``PTP`` to ``E6AXIS`` points
(``krl.motion=ptp-axis``) and RAPID ``MoveAbsJ`` to ``jointtarget``\\ s (``rapid.motion=absj``).

Both need a robot (``--robot``): the points are the certified joint path at via samples of the
demonstration. Each move is a synchronous joint move with an exact stop (KRL ``PTP`` without
``C_PTP``, RAPID ``fine``): every axis starts and ends together, so between two points the joints
move along the straight line joining them. The program is certified by FK of that joint-space
line at every demonstrated sample (its image: the point of the line at the sample's path
parameter), from the joint values as printed and parsed back, against the sample's own
tolerance: the same per-sample rows as the Cartesian programs.

The joint values are the robot model's (its URDF's) joint positions in degrees: they are the
controller's axis angles only where the model's zero pose and joint directions are the
controller's (the ROS-Industrial convention for ABB and KUKA arms; the first-party ``irb120`` is
written so), which the program header says.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from emgpost import lazy
from emgpost.errors import ExportError, UsageError
from emgpost.export import escape
from emgpost.export import robot as common
from emgpost.export.language import KRL, RAPID
from emgpost.types import FloatArray

if TYPE_CHECKING:
    import numpy as np

    from emgpost.export.paths import ProgramPath
    from emgpost.trajectory import Trajectory
else:  # on first use: registration (`emgpost plugins`, `emgpost backends`) imports no numpy
    np = lazy.module("numpy")

DECIMALS = 4  # degrees printed: 1e-4 deg = 1.7 µrad, about 2 µm at a metre of reach
ASSUMPTIONS = (
    "synchronous joint moves with an exact stop at each point (KRL PTP without C_PTP, RAPID MoveAbsJ fine): between "
    "two points the joints move along the straight line joining them; each demonstrated sample is checked at the FK "
    "of that line at its path parameter; the joint values are the robot model's, equal to the controller's axis "
    "angles where the model's zero pose and directions are the controller's"
)


def robot_of(traj: Trajectory, who: str) -> Any:
    """The trajectory's certified joint path of a 6-axis robot, or UsageError naming what is missing."""
    robot: Any = getattr(traj, "robot", None)
    if robot is None or robot.fk is None or len(robot.joints) != 6:
        raise UsageError(
            f"{who}: a joint-space program is the certified joint path of a 6-axis robot: give one with --robot "
            "(irb120, ur5, ...) or --robot-urdf"
            + ("" if robot is None else f" ({robot.robot} has {len(robot.joints)} joints)")
        )
    return robot


def _images(traj: Trajectory, robot: Any, kept: FloatArray, q_kept: FloatArray) -> ProgramPath:
    """FK of the joint-space polyline through ``q_kept`` (at the samples ``kept``) at every demonstrated sample."""
    from emgpost.export.paths import ProgramPath  # at export (read-back), not when the plugin registers

    u = np.asarray(traj.u)
    uk = u[kept]
    q = np.column_stack([np.interp(u, uk, q_kept[:, j]) for j in range(q_kept.shape[1])])
    pos, quat = robot.fk(q)
    return ProgramPath(
        model="polyline", points=np.asarray(pos), index=np.asarray(kept), u=u, quat=np.asarray(quat, dtype=np.float64)
    )


def plan(traj: Trajectory, robot: Any, *, orientation: bool) -> tuple[FloatArray, FloatArray]:
    """Via samples and their joint positions [rad, rounded as printed]: every k-th sample, k halved until every
    demonstrated sample's image on the joint-space polyline keeps inside its tolerance."""
    from emgpost.export import paths
    from emgpost.export import program as export_program

    cons = export_program.sample_constraints(traj)
    ocons = export_program.orientation_constraints(traj) if orientation else None
    u = np.asarray(traj.u)
    t = np.asarray(traj.demo.t)
    law = traj.time_law
    # the joint path at each demonstrated sample: the certified path at the robot time of the sample's u
    t_robot = traj.t0 + np.interp(u, law.u, law.t) if law.name != "demo" else t
    q_all = np.radians(np.round(np.degrees(np.asarray(robot.at(t_robot))), DECIMALS))
    pos = np.asarray(traj.spline(u))
    n = len(u)
    step = max(1, n // 64)
    while True:
        kept = np.unique(np.concatenate([np.arange(0, n, step), [n - 1]]))
        chk = paths.check(_images(traj, robot, kept, q_all[kept]), cons, pos, u, ocons)
        if chk.passed and chk.worst >= 1e-6 or step == 1:
            return kept, q_all[kept]
        step = max(1, step // 2)


def degrees_rows(q: FloatArray) -> list[list[str]]:
    """Joint values [rad] as printed: degrees with DECIMALS decimals, no negative zero."""
    d = np.round(np.degrees(np.asarray(q, dtype=np.float64)), DECIMALS) + 0.0
    return [[f"{v:.{DECIMALS}f}" for v in row] for row in d]


_NUM = r"-?\d+(?:\.\d+)?"
_E6AXIS = lazy.pattern(
    rf"DECL E6AXIS (XA\d+)=\{{A1 ({_NUM}),A2 ({_NUM}),A3 ({_NUM}),A4 ({_NUM}),A5 ({_NUM}),A6 ({_NUM})"
)
_JT = lazy.pattern(rf"CONST jointtarget (jEmg\d+) := \[\[({_NUM}),({_NUM}),({_NUM}),({_NUM}),({_NUM}),({_NUM})\]")


def krl_axis_texts(name: str, head: list[str], rows: list[list[str]]) -> dict[str, str]:
    """``<name>.src`` and ``<name>.dat`` with one ``PTP XAi`` per point to an ``E6AXIS``."""
    comments = [KRL.comment_line(h) for h in head]
    names = [f"XA{i + 1}" for i in range(len(rows))]
    dat = ["&ACCESS RVP", "&REL 1", f"DEFDAT {name} PUBLIC", *comments]
    dat += [
        f"DECL E6AXIS {n}={{A1 {r[0]},A2 {r[1]},A3 {r[2]},A4 {r[3]},A5 {r[4]},A6 {r[5]},E1 0.0,E2 0.0,E3 0.0,E4 0.0,"
        "E5 0.0,E6 0.0}"
        for n, r in zip(names, rows, strict=True)
    ]
    dat.append("ENDDAT")
    src = ["&ACCESS RVP", "&REL 1", f"DEF {name}( )", *comments, ";FOLD INI", "BAS (#INITMOV,0 )", ";ENDFOLD (INI)"]
    src += ["PTP $AXIS_ACT", *(f"PTP {n}" for n in names), "END"]
    return {f"{name}.src": "\r\n".join(src) + "\r\n", f"{name}.dat": "\r\n".join(dat) + "\r\n"}


def rapid_absj_texts(name: str, head: list[str], rows: list[list[str]], *, proc: str, tool: str) -> dict[str, str]:
    """``<name>.mod`` with one ``MoveAbsJ jEmgi, v, fine, tool`` per point to a ``jointtarget``."""
    lines = [
        f"MODULE {name}",
        *(RAPID.comment_line(h, "    ") for h in head),
        "    CONST speeddata vEmgAbsJ := [100,30,5000,1000];",
    ]
    lines += [
        f"    CONST jointtarget jEmg{i + 1} := [[{','.join(r)}],[9E+09,9E+09,9E+09,9E+09,9E+09,9E+09]];"
        for i, r in enumerate(rows)
    ]
    lines += ["", f"    PROC {proc}()"]
    lines += [f"        MoveAbsJ jEmg{i + 1}, vEmgAbsJ, fine, {tool};" for i in range(len(rows))]
    lines += ["    ENDPROC", "ENDMODULE"]
    return {f"{name}.mod": "\n".join(lines) + "\n"}


@dataclass(frozen=True, slots=True)
class Syntax:
    """A language's joint-space program: the motion option that asks for it, its header and its texts."""

    motion: str
    title: tuple[str, str, str]  # the language, the units and the moves, as the header says them
    texts: Callable[..., dict[str, str]]  # (name, header, rows of degrees, **the exporter's names) -> files


SYNTAX = {
    "krl": Syntax("ptp-axis", ("KUKA KRL (KSS 8.x)", "A1..A6 degrees", "PTP to E6AXIS"), krl_axis_texts),
    "rapid": Syntax("absj", ("ABB RAPID", "joints degrees, speed mm/s", "MoveAbsJ fine"), rapid_absj_texts),
}


def parse(texts: Mapping[str, str], traj: Trajectory, robot: Any, kept: FloatArray, language: str) -> ProgramPath:
    """The joint values as printed, back from the file, and the images of their joint-space polyline."""
    if language == "krl":
        dat = next(v for k, v in texts.items() if k.endswith(".dat"))
        found = {m.group(1): [float(x) for x in m.groups()[1:]] for m in _E6AXIS.finditer(dat)}
        src = next(v for k, v in texts.items() if k.endswith(".src"))
        order = re.findall(r"^PTP (XA\d+)\r?$", src, flags=re.M)
    else:
        mod = next(iter(texts.values()))
        found = {m.group(1): [float(x) for x in m.groups()[1:]] for m in _JT.finditer(mod)}
        order = re.findall(r"^\s*MoveAbsJ (jEmg\d+),", mod, flags=re.M)
    if len(order) != len(kept) or any(o not in found for o in order):
        raise ExportError(
            f"{language}: the written program could not be read back ({len(order)} moves, {len(kept)} written)"
        )
    q = np.radians(np.array([found[o] for o in order]))
    return _images(traj, robot, kept, q)


def header(traj: Trajectory, robot: Any, kept: int, language: str, units: str, moves: str) -> list[str]:
    """The header of a joint-space program (without the comment marker)."""
    lines = [
        f"{language} program written by emgpost {traj.info.get('emgpost_version', 'unknown')}",
        f"demonstration: {traj.info.get('source', '?')} ({traj.demo.n} samples, {traj.duration:.3f} s, kind {traj.kind})",
        f"units: {units}; joints of {robot.robot}: {', '.join(robot.joints)}",
        f"{moves}: {kept} points of the certified joint path, checked by FK at every demonstrated sample",
        "path model: synchronous joint moves, exact stop at each point: the joints move on the line between points",
        "joint values: the robot model's (its URDF), the controller's axis angles where their zero and directions agree",
        robot.header_line(),
    ]
    return [escape.printable(line) for line in lines]


def write(traj: Trajectory, out_dir: Path, opts: common.ProgramOptions, who: str, **names: str) -> list[Path]:
    """Plan, write (``SYNTAX[who]``; ``names`` the exporter's own, e.g. RAPID's proc and tool), read back and
    certify a joint-space program."""
    syntax = SYNTAX[who]
    robot = robot_of(traj, who)
    fitted = traj.orientation is not None and opts.orientation in ("auto", "demo")
    kept, q = plan(traj, robot, orientation=fitted)
    head = header(traj, robot, len(kept), *syntax.title)
    return common.write_certified(
        traj,
        out_dir,
        syntax.texts(opts.name, head, degrees_rows(q), **names),
        who,
        opts.name,
        parse=lambda t: parse(t, traj, robot, kept, who),
        assumptions=ASSUMPTIONS,
        check_orientation=fitted,
        extra={"motion": syntax.motion, "space": "joint", "joint_points": len(kept), **common.name_record(opts)},
    )
