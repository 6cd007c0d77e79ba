"""ABB RAPID (RobotWare 6/7): ``<name>.mod``.

``robtarget`` positions in millimetres and quaternions [q1, q2, q3, q4] =
[w, x, y, z] (scalar first, normalised, 6 decimals), in the work object
given by option ``wobj`` (default ``wobj0``, the robot base). Configuration
is unknown, so the chain runs under ``ConfL \\Off`` with cf values 0.

Every ``MoveL`` takes a declared zone whose ``pzone_tcp`` is the blend
radius the via-point reduction allows at that point, rounded *down* to
0.1 mm (a predefined zone such as z0 = 0.3 mm could be looser than asked);
where no blend fits, and at the last point, the zone is ``fine``. The other
zone fields follow the predefined zones' proportions (z10 = [FALSE, 10, 15,
15, 1.5, 15, 1.5]).

The motion is one named routine, ``PROC <proc>()`` (option ``proc``, default
``<name>Path``), never ``main``: a cell's own ``main`` calls it, so loading the
module next to it clashes with nothing.

Options: ``tool`` (tooldata name, default ``tool0``: the flange), ``wobj``,
``proc`` and the common ones of :mod:`emgpost.export.robot`.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from emgpost import lazy
from emgpost import options as face
from emgpost.errors import ExportError, UsageError
from emgpost.export import escape
from emgpost.export import robot as common
from emgpost.export.exporter import Program, ProgramExporter, program_capabilities
from emgpost.export.language import RAPID
from emgpost.export.robot import floor_to, fmt
from emgpost.types import ExportOption
from emgpost_robots import jointprog

if TYPE_CHECKING:  # annotations only: the trajectory machinery is imported by the job, not when exporters register
    import numpy as np

    from emgpost.export.paths import ProgramPath
    from emgpost.trajectory import Trajectory
else:  # on first use: registration (`emgpost plugins`, `emgpost backends`) imports no numpy
    np = lazy.module("numpy")

EAX = "[9E+09,9E+09,9E+09,9E+09,9E+09,9E+09]"  # no external axes


RAPID_NAME = "^[A-Za-z][A-Za-z0-9_]{0,31}$"  # a RAPID identifier: a letter, then at most 31 letters, digits or _


def _ident(options: Mapping[str, Any], key: str, default: str) -> str:
    v = options.get(key, default)
    if (
        not isinstance(v, str)
        or not re.fullmatch(RAPID_NAME, v)
        or (v != default and not escape.is_identifier(v, max_len=32, lang="rapid"))
    ):
        raise UsageError(
            f"rapid: option {key} must be a RAPID identifier (letter, then letters/digits/_; <= 32; not a RAPID "
            f"keyword or a name the module uses), got {v!r}"
        )
    return v


_GENERATED = lazy.pattern(r"(?i)(vEmg\d*|pEmg\d+|zR[0-9_]+)")  # the module's own data names


def _proc(options: Mapping[str, Any], module: str, taken: tuple[str, ...]) -> str:
    """The routine's name: option ``proc`` or ``<module>Path`` (cut to RAPID's 32 characters)."""
    proc = _ident(options, "proc", module[:28] + "Path")
    if proc.lower() in {n.lower() for n in (module, *taken)} or _GENERATED.fullmatch(proc):
        raise UsageError(
            f"rapid: option proc={proc!r} is a name the module already uses (module {module}, its data "
            f"vEmg, pEmg<i>, zR<mm>, the tool and work object); choose another routine name"
        )
    return proc


def zone_name(mm: float) -> str:
    """``zR12_3`` for 12.3 mm."""
    return "zR" + fmt(mm, 1).replace(".", "_")


def zone_value(mm: float) -> str:
    """zonedata aggregate with the predefined zones' proportions."""
    f = mm * 1.5
    return f"[FALSE,{fmt(mm, 1)},{fmt(f, 2)},{fmt(f, 2)},{fmt(mm * 0.15, 3)},{fmt(f, 2)},{fmt(mm * 0.15, 3)}]"


def robtarget(p_mm: np.ndarray, q_xyzw: np.ndarray) -> str:
    """``[[x,y,z],[q1,q2,q3,q4],[0,0,0,0],[9E+09,...]]``."""
    q = q_xyzw / np.linalg.norm(q_xyzw)
    w, x, y, z = q[3], q[0], q[1], q[2]
    pos = ",".join(fmt(v, 3) for v in p_mm)
    rot = ",".join(fmt(v, 6) for v in (w, x, y, z))
    return f"[[{pos}],[{rot}],[0,0,0,0],{EAX}]"


ASSUMPTIONS = (
    "MoveL segments are straight; a zone leaves the segment at most pzone_tcp before the point and joins the next one "
    "at most pzone_tcp after it, inside the triangle of those two points and the corner (a controller that shrinks "
    "the zone, as RAPID does when segments are short, stays inside it); fine = exact stop"
)
_NUM = r"-?\d+(?:\.\d+)?(?:E[+-]?\d+)?"
_ROBT = lazy.pattern(
    rf"CONST robtarget (pEmg\d+) := \[\[({_NUM}),({_NUM}),({_NUM})\],\[({_NUM}),({_NUM}),({_NUM}),({_NUM})\]"
)
_ZONE = lazy.pattern(rf"CONST zonedata (zR[0-9_]+) := \[FALSE,({_NUM}),")
_MOVE = lazy.pattern(r"^\s*Move([LJ]) (pEmg\d+), \w+, (\w+), ")


def parse(texts: Mapping[str, str], index: Any) -> ProgramPath:
    """The path of an emgpost ``.mod``, from the numbers as printed (m, quaternions x y z w)."""
    from emgpost.export.paths import ProgramPath  # at export (read-back), not when the plugin registers

    mod = next(iter(texts.values()))
    targets = {m.group(1): np.array([float(x) for x in m.groups()[1:]]) for m in _ROBT.finditer(mod)}
    zones = {m.group(1): float(m.group(2)) * 1e-3 for m in _ZONE.finditer(mod)}
    order, blend = [], []
    for line in mod.split("\n"):
        if m := _MOVE.match(line):
            order.append(m.group(2))
            blend.append(0.0 if m.group(3) == "fine" else zones[m.group(3)])
    if not order or any(n not in targets for n in order):
        raise ExportError("rapid: the written module could not be read back (targets missing)")
    arr = np.array([targets[n] for n in order])
    quat = np.column_stack([arr[:, 4:7], arr[:, 3]])  # [w, x, y, z] -> x y z w
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    return ProgramPath(
        model="blended-lines", points=arr[:, :3] * 1e-3, index=np.asarray(index), blend=np.array(blend), quat=quat
    )


class Rapid(ProgramExporter):
    """ABB RAPID module."""

    name = "rapid"
    language = RAPID
    assumptions = ASSUMPTIONS
    capabilities = program_capabilities(
        "rapid",
        "<name>.mod",
        options=(
            *common.program_declarations(32),
            ExportOption("tool", face.identifier(32), "tooldata name (default tool0)"),
            ExportOption("wobj", face.identifier(32), "wobjdata name (default wobj0)"),
            ExportOption("proc", face.identifier(32), "routine name (default <name>Path)"),
            ExportOption("motion", face.choice("linear", "absj"), "MoveL (default) or MoveAbsJ to the robot's joints"),
        ),
        description="ABB RAPID module (MoveL, zonedata from the tolerance; mm, quaternions; or MoveAbsJ with a robot)",
    )

    def read_options(self, trajectory: Trajectory, options: Mapping[str, Any], opts: common.ProgramOptions) -> Any:
        tool, wobj = _ident(options, "tool", "tool0"), _ident(options, "wobj", "wobj0")
        proc = _proc(options, opts.name, (tool, wobj))
        motion = options.get("motion", "linear")
        if motion not in ("linear", "absj"):
            raise UsageError(f"rapid: option motion must be linear (MoveL) or absj (MoveAbsJ), got {motion!r}")
        return RapidSettings(tool=tool, wobj=wobj, proc=proc, motion=motion)

    def write_other(
        self, trajectory: Trajectory, out_dir: Path, options: Mapping[str, Any], opts: common.ProgramOptions
    ) -> list[Path] | None:
        """motion=absj: ``MoveAbsJ`` to ``jointtarget``\\ s of the certified joint path."""
        s = self.read_options(trajectory, options, opts)
        return (
            jointprog.write(trajectory, out_dir, opts, "rapid", proc=s.proc, tool=s.tool)
            if s.motion == "absj"
            else None
        )

    def parse(self, texts: Mapping[str, str], program: Program) -> ProgramPath:
        return parse(texts, program.index)

    def write(self, program: Program) -> dict[str, str]:
        """``<name>.mod``."""
        s: RapidSettings = program.settings
        vp = program.via()
        assert program.quat is not None
        head = program.header(
            title="ABB RAPID",
            units="positions mm, orientation quaternion [w, x, y, z], speed mm/s, zones mm",
            model="MoveL: straight segments, corners rounded within pzone_tcp of each point (rounded down to 0.1 mm)",
            lines=(
                f"frames: tool {s.tool}, work object {s.wobj}; configuration unknown (ConfL \\Off)",
                f"run: call {s.proc}; from the cell's own main (this module has no main)",
            ),
        )
        zones: list[str] = []
        for i in range(vp.kept):
            mm = floor_to(float(vp.blend[i]) * 1e3, 1)
            zones.append("fine" if i == vp.kept - 1 or mm <= 0 else zone_name(mm))
        lines = [f"MODULE {program.name}", *program.comments(head, "    ")]
        speed_names = _speed_data(program, lines)
        for z in sorted({z for z in zones if z != "fine"}, key=lambda s: float(s[2:].replace("_", "."))):
            lines.append(f"    CONST zonedata {z} := {zone_value(float(z[2:].replace('_', '.')))};")
        for i in range(vp.kept):
            lines.append(f"    CONST robtarget pEmg{i + 1} := {robtarget(program.points[i] * 1e3, program.quat[i])};")
        lines += ["", f"    PROC {s.proc}()", "        ConfL \\Off;"]
        lines.append(f"        MoveJ pEmg1, v100, fine, {s.tool}\\WObj:={s.wobj};")
        for i in range(1, vp.kept):
            lines.append(f"        MoveL pEmg{i + 1}, {speed_names[i]}, {zones[i]}, {s.tool}\\WObj:={s.wobj};")
        lines += ["        ConfL \\On;", "    ENDPROC", "ENDMODULE"]
        return {f"{program.name}.mod": "\n".join(lines) + "\n"}


@dataclass(frozen=True, slots=True)
class RapidSettings:
    """The RAPID options of one module."""

    tool: str
    wobj: str
    proc: str
    motion: str


def _speed_data(program: Program, lines: list[str]) -> list[str]:
    """Declare the speeddata (one per distinct segment speed, to 1 mm/s, with speed=demo) and name each segment's."""
    speeds = program.speeds()
    if program.opts.follow_demo:
        mm_s = [max(1, int(round(float(v) * 1e3))) for v in speeds]
        for v in sorted(set(mm_s[1:])):
            lines.append(f"    CONST speeddata vEmg{v} := [{v},500,5000,1000];")
        return [f"vEmg{v}" for v in mm_s]
    lines.append(f"    CONST speeddata vEmg := [{fmt(program.opts.speed * 1e3, 1)},500,5000,1000];")
    return ["vEmg"] * program.kept
