"""Fanuc TP program in ASCII ``.LS``: ``/MN`` motion lines and ``/POS`` points.

Via points and blends come from emgpost's own reduction
(:mod:`emgpost.export`), held to the job's constraint at every demonstrated
sample. Corners are rounded with ``CR<mm>`` (corner region, a distance: the
path leaves a segment at most that far before the point and joins the next
one at most that far after it), not ``CNT``, whose rounding depends on the
speed and cannot be bounded from the program alone. After writing, the
program is read back, its path rebuilt from the printed numbers and every
sample checked (``<name>.fanuc-ls.certificate.json``). Units: mm, deg, mm/sec.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

from emgpost import lazy
from emgpost import options as face
from emgpost.errors import ExportError, UsageError
from emgpost.export import Language, Program, ProgramExporter, program_capabilities
from emgpost.export.files import identifier
from emgpost.export.robot import ProgramOptions
from emgpost.orientation import quat_to_rpy, quaternion_from_local, rpy_to_quat
from emgpost.types import ExportOption, FloatArray

if TYPE_CHECKING:
    import numpy as np

    from emgpost.export.paths import ProgramPath
    from emgpost.trajectory import Trajectory
else:  # on first use: registration (`emgpost plugins`, `emgpost backends`) imports no numpy
    np = lazy.module("numpy")

DOWN_WPR = (180.0, 0.0, 0.0)  # tool z down, when the demonstration taught no orientation
ASSUMPTIONS = (
    "L segments are straight; CR<r> leaves a segment at most r mm before the point and joins the next one at most "
    "r mm after it, inside the triangle of those two points and the corner; FINE = exact stop"
)
# patterns compiled on first use (re caches them), not when the plugin registers: half of this module's import
_POS = (
    r"X =\s*(-?[\d.]+)\s+mm,\s*Y =\s*(-?[\d.]+)\s+mm,\s*Z =\s*(-?[\d.]+)\s+mm,\s*"
    r"W =\s*(-?[\d.]+) deg,\s*P =\s*(-?[\d.]+) deg,\s*R =\s*(-?[\d.]+) deg"
)
_TERM = r":\s+[JL] P\[\d+\] \S+ (FINE|CR(\d+(?:\.\d+)?)) ;"


def parse(text: str, index: Any) -> ProgramPath:
    """The path of a fanuc-ls program from its printed numbers (m, quaternions x y z w)."""
    from emgpost.export.paths import ProgramPath  # at export (read-back), not when the plugin registers

    pos = np.array(re.findall(_POS, text), dtype=float)
    terms = re.findall(_TERM, text)
    if len(pos) != len(terms) or not len(pos):
        raise ExportError("fanuc-ls: the written program could not be read back")
    blend = np.array([0.0 if t == "FINE" else float(r) * 1e-3 for t, r in terms])
    quat = rpy_to_quat(np.radians(pos[:, 3:]))
    return ProgramPath(model="blended-lines", points=pos[:, :3] * 1e-3, index=np.asarray(index), blend=blend, quat=quat)


# Frame numbers, as a controller with its default frame counts takes them: UFRAME_NUM 0..9 (0 = the world frame, 1..9
# user frames; the count is $SCR.$MAXNUMUFRAM, see industrialmonitordirect.com, "FANUC robot frame selection:
# UFRAME_NUM and UTOOL_NUM commands") and UTOOL_NUM 1..10 (tool frames; $SCR.$MAXNUMUTOOL, 10 on R-30iA/B). A cell
# configured for more frames edits the two lines of the program. Speed: mm/sec, at most 2000 (2 m/s, the limit of
# emgpost's own program exporters).
UFRAME = (0, 9)
UTOOL = (1, 10)
MAX_SPEED = 2000.0  # mm/sec
OPTIONS = (
    ExportOption("program", face.identifier(36), "program name, upper-cased (default: from the input's name)"),
    ExportOption("speed", face.number(0.0, MAX_SPEED, lo_open=True), "path speed [mm/sec] (default 100)"),
    ExportOption("chord", face.number(0.0, 1.0, lo_open=True), "share of the tolerance for the chords (0.5)"),
    ExportOption("uframe", face.integer(*UFRAME), "UFRAME_NUM, 0 = world (default 0)"),
    ExportOption("utool", face.integer(*UTOOL), "UTOOL_NUM (default 1)"),
)


#: Fanuc TP, as emgpost's program base needs it: a comment is ``! text ;`` (a ``;`` in it would end the line's
#: instruction), a program name at most 36 characters and none of the instructions' words.
FANUC_TP = Language(
    name="fanuc-tp",
    comment="! ",
    comment_end=" ;",
    comment_forbidden=";",
    reserved=frozenset({"ABORT", "CALL", "ELSE", "END", "IF", "JMP", "LBL", "PAUSE", "SELECT", "WAIT"}),
    max_identifier=36,
)


def _int(value: Any, key: str, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise UsageError(f"fanuc-ls: {key} must be an integer in {lo}..{hi}, got {value!r}")
    return value


class FanucLsExporter(ProgramExporter):
    """``<name>.LS`` with one ``L P[i] <speed>mm/sec CR<r>`` line per via point."""

    name = "fanuc-ls"
    language = FANUC_TP
    assumptions = ASSUMPTIONS
    capabilities = program_capabilities(
        "fanuc-ls",
        "<name>.LS",
        options=OPTIONS,
        description="Fanuc TP ASCII program (mm, deg)",
    )

    def check(self, trajectory: Trajectory) -> None:
        if trajectory.kind != "cartesian" or trajectory.spline.coef.shape[1] != 3:
            raise ExportError(
                "fanuc-ls writes Cartesian 3-D paths; this trajectory is "
                f"{trajectory.kind} with {trajectory.spline.coef.shape[1]} axes"
            )

    def common_options(self, trajectory: Trajectory, options: Mapping[str, Any]) -> ProgramOptions:
        """Fanuc's own options (program, speed in mm/sec, chord), as the common ones the base plans with."""
        self.check(trajectory)
        # the program name is also the file name: an explicit one must be an identifier, the default is made one
        prog = identifier(
            options.get("program"),
            what=self.name,
            max_len=self.language.max_identifier,
            default=str(trajectory.info.get("job", "EMGPOST")),
            lang=self.language,
        ).upper()
        speed, chord = options.get("speed", 100.0), options.get("chord", 0.5)
        if not all(isinstance(v, int | float) and not isinstance(v, bool) for v in (speed, chord)):
            raise UsageError(f"fanuc-ls: speed and chord must be numbers, got {speed!r}, {chord!r}")
        speed, chord = float(speed), float(chord)
        if not (math.isfinite(speed) and 0 < speed <= MAX_SPEED) or not 0 < chord <= 1:
            raise UsageError(
                f"fanuc-ls: speed must be in (0, {MAX_SPEED:g}] mm/sec and 0 < chord <= 1, got {speed}, {chord}"
            )
        return ProgramOptions(name=prog, speed=speed * 1e-3, blend_cap=None, chord_share=chord, orientation="auto")

    def read_options(self, trajectory: Trajectory, options: Mapping[str, Any], opts: ProgramOptions) -> Any:
        return _int(options.get("uframe", 0), "uframe", *UFRAME), _int(options.get("utool", 1), "utool", *UTOOL)

    def orientations(self, trajectory: Trajectory, vp: Any, opts: ProgramOptions) -> tuple[FloatArray | None, str]:
        """The fitted orientation (None: the program points the tool down)."""
        if trajectory.orientation is None or trajectory.q_ref is None:
            return None, "orientation: tool down (W P R = 180 0 0)"
        return quaternion_from_local(trajectory.q_ref, trajectory.orientation(trajectory.u[vp.index])), "fitted"

    def parse(self, texts: Mapping[str, str], program: Program) -> ProgramPath:
        return parse(next(iter(texts.values())), program.index)

    def write(self, program: Program) -> dict[str, str]:
        uframe, utool = program.settings
        vp, prog, kept = program.via(), program.name, program.kept
        pos = program.points * 1000.0  # m -> mm
        quat = program.quat
        wpr = np.degrees(quat_to_rpy(quat)) if quat is not None else np.tile(DOWN_WPR, (kept, 1))
        speed = program.opts.speed * 1e3
        mn = [
            *program.comments([f"emgpost {program.trajectory.info.get('emgpost_version', '')}"]),
            "! units: mm, deg, mm/sec ; CR from the tolerance ;",
            f"! {kept} via points of {program.trajectory.demo.n} samples ;",
            f"UFRAME_NUM={uframe} ;",
            f"UTOOL_NUM={utool} ;",
            "J P[1] 20% FINE ;",
        ]
        for i in range(1, kept):
            cr = math.floor(float(vp.blend[i]) * 1e4) / 10  # mm, rounded down to 0.1
            term = "FINE" if i == kept - 1 or cr <= 0 else f"CR{cr:.1f}"
            mn.append(f"L P[{i + 1}] {speed:g}mm/sec {term} ;")
        lines = [
            f"/PROG  {prog}",
            "/ATTR",
            "OWNER\t\t= MNEDITOR;",
            f'COMMENT\t\t= "emgpost {kept} pts";',
            "PROTECT\t\t= READ_WRITE;",
            "DEFAULT_GROUP\t= 1,*,*,*,*;",
            "/MN",
        ]
        lines += [f"{k + 1:4d}:  {ln}" for k, ln in enumerate(mn)]
        lines.append("/POS")
        for i, (p, a) in enumerate(zip(pos, wpr, strict=True)):
            lines += [
                f"P[{i + 1}]{{",
                "   GP1:",
                f"\tUF : {uframe}, UT : {utool},\t\tCONFIG : 'N U T, 0, 0, 0',",
                f"\tX = {p[0]:10.3f}  mm,\tY = {p[1]:10.3f}  mm,\tZ = {p[2]:10.3f}  mm,",
                f"\tW = {a[0]:10.4f} deg,\tP = {a[1]:10.4f} deg,\tR = {a[2]:10.4f} deg",
                "};",
            ]
        lines.append("/END")
        return {f"{prog}.LS": "\n".join(lines) + "\n"}

    def check_orientation(self, program: Program) -> bool:
        return program.quat is not None
