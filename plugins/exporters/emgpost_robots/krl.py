"""KUKA KRL (KSS 8.x): ``<name>.src`` + ``<name>.dat``.

Positions are in millimetres, orientation as A, B, C in degrees with
R = Rz(A)·Ry(B)·Rx(C) (scipy ``as_euler("ZYX")``, RoboDK's KUKA convention),
all in the frame the demonstration was recorded in. The points live in the
``.dat`` as ``E6POS``.

The first motion is a PTP to a well-defined configuration. With options
``status`` (S, 0..7) and ``turn`` (T, 0..63) the first point carries them
(``{X …,C …,S 6,T 27}``) and ``PTP XP1`` reaches exactly that configuration.
Without them the program starts with a BCO move to where the robot stands,
``PTP $AXIS_ACT``, and ``PTP XP1`` then keeps the robot's current
configuration (a Cartesian demonstration does not say which one the
operator's arm had). The CP motions after it take no S/T.

Motion (option ``motion``):

- ``"spl"`` (default): a ``SPLINE … ENDSPLINE`` block of ``SPL`` points after
  a ``PTP`` to the first one. SPL passes through every point; the via points
  are chosen so that the chord-length cubic through them (a model of KUKA's
  planner, which is not published) stays within the tolerance.
- ``"lin"``: ``LIN … C_DIS`` with ``$APO.CDIS`` per point from the tolerance
  (classic motion planner, accepted by every KSS; the blend model is exact).
- ``"ptp-axis"`` (needs ``--robot``): ``PTP`` to ``E6AXIS`` points of the
  certified joint path, exact stops, certified by FK (:mod:`emgpost_robots.jointprog`).

Other options: ``tool`` (TOOL_DATA index, 1..16, default 1), ``base``
(BASE_DATA index 1..32, or 0 = $NULLFRAME, the robot base: default),
``status``/``turn`` and the common ones of :mod:`emgpost.export.robot`.
"""

from __future__ import annotations

import re
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from emgpost import lazy
from emgpost import options as face
from emgpost.errors import ExportError, UsageError
from emgpost.export import robot as common
from emgpost.export.exporter import Program, ProgramExporter, program_capabilities
from emgpost.export.language import KRL
from emgpost.export.robot import floor_to, fmt
from emgpost.types import ExportOption, FloatArray
from emgpost_robots import jointprog

if TYPE_CHECKING:  # annotations only: the trajectory machinery is imported by the job, not when exporters register
    import numpy as np

    from emgpost.export.paths import Model, ProgramPath
    from emgpost.trajectory import Trajectory
else:  # on first use: registration (`emgpost plugins`, `emgpost backends`) imports no numpy
    np = lazy.module("numpy")


def abc_degrees(quat: FloatArray) -> FloatArray:
    """KUKA A, B, C [deg] from quaternions (x, y, z, w), (k, 3)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # gimbal lock at B = ±90°: scipy still returns a valid triple
        from scipy.spatial.transform import Rotation  # at export, not when the plugin registers

        return Rotation.from_quat(quat).as_euler("ZYX", degrees=True)


def e6pos(p_mm: FloatArray, abc: FloatArray, st: tuple[int, int] | None = None) -> str:
    """``{X …,Y …,Z …,A …,B …,C …}``, with ``,S …,T …`` when a configuration is given."""
    return (
        f"{{X {fmt(p_mm[0], 3)},Y {fmt(p_mm[1], 3)},Z {fmt(p_mm[2], 3)},"
        f"A {fmt(abc[0], 4)},B {fmt(abc[1], 4)},C {fmt(abc[2], 4)}"
        + ("" if st is None else f",S {st[0]},T {st[1]}")
        + "}"
    )


# the ranges of the integer options, declared (ExporterCapabilities.options) and checked at export from these
TOOL = (1, 16)  # TOOL_DATA[1..16]
BASE = (0, 32)  # BASE_DATA[1..32]; 0: $NULLFRAME
STATUS = (0, 7)  # S: three bits
TURN = (0, 63)  # T: six bits, one per axis


def _status_turn(options: Mapping[str, Any]) -> tuple[int, int] | None:
    if ("status" in options) != ("turn" in options):
        raise UsageError(
            "krl: give options status (S, 0..7) and turn (T, 0..63) together: the first point's configuration"
        )
    if "status" not in options:
        return None
    return _int_option(options, "status", 0, *STATUS), _int_option(options, "turn", 0, *TURN)


def _int_option(options: Mapping[str, Any], key: str, default: int, lo: int, hi: int) -> int:
    v = options.get(key, default)
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
        raise UsageError(f"krl: option {key} must be an integer in {lo}..{hi}, got {v!r}")
    return v


NUM = r"-?\d+(?:\.\d+)?"
_E6POS = lazy.pattern(
    rf"DECL E6POS (XP\d+)=\{{X ({NUM}),Y ({NUM}),Z ({NUM}),A ({NUM}),B ({NUM}),C ({NUM})(?:,S \d+,T \d+)?\}}"
)
ASSUMPTIONS = {
    "spl": "SPLINE blocks pass through every point; between points the path is modelled as the chord-length natural "
    "cubic through the block's points (KUKA's planner is not published: verify on KUKA.OfficeLite); a block ends "
    "with an exact stop",
    "lin": "LIN segments are straight; with C_DIS the approximate positioning leaves the segment at most $APO.CDIS "
    "before the point and joins the next one at most $APO.CDIS after it, inside the triangle of those two "
    "points and the corner",
}


def parse(texts: Mapping[str, str], index: Any) -> ProgramPath:
    """The path of an emgpost ``.src``/``.dat`` pair, from the numbers as printed (m, quaternions x y z w)."""
    from emgpost.export.paths import ProgramPath  # at export (read-back), not when the plugin registers

    src = next(v for k, v in texts.items() if k.endswith(".src"))
    dat = next(v for k, v in texts.items() if k.endswith(".dat"))
    pts: dict[str, FloatArray] = {}
    for pm in _E6POS.finditer(dat):
        pts[pm.group(1)] = np.array([float(x) for x in pm.groups()[1:]])
    order: list[str] = []
    blend: list[float] = []
    stops: list[bool] = []
    cdis = 0.0
    model: Model = "blended-lines"
    for line in src.split("\r\n"):
        if m := re.fullmatch(rf"\$APO\.CDIS = ({NUM})", line):
            cdis = float(m.group(1)) * 1e-3
        elif line == "SPLINE":
            model = "interpolating"
        elif line == "ENDSPLINE":
            if stops:
                stops[-1] = True
        elif m := re.fullmatch(r"(PTP|LIN|SPL) (XP\d+)( C_DIS)?", line):
            order.append(m.group(2))
            blend.append(cdis if m.group(3) else 0.0)
            stops.append(False)
    if not order or any(n not in pts for n in order):
        raise ExportError("krl: the written program could not be read back (points missing from the .dat)")
    arr = np.array([pts[n] for n in order])
    from scipy.spatial.transform import Rotation

    return ProgramPath(
        model=model,
        points=arr[:, :3] * 1e-3,
        index=np.asarray(index),
        quat=Rotation.from_euler("ZYX", arr[:, 3:], degrees=True).as_quat(),
        blend=np.array(blend) if model == "blended-lines" else None,
        stops=np.array(stops) if model == "interpolating" else None,
    )


class Krl(ProgramExporter):
    """KUKA KRL ``.src`` + ``.dat``."""

    name = "krl"
    language = KRL
    capabilities = program_capabilities(
        "krl",
        "<name>.src",
        "<name>.dat",
        options=(
            *common.program_declarations(24),
            ExportOption(
                "motion",
                face.choice("spl", "lin", "ptp-axis"),
                "SPLINE/SPL (default), LIN with C_DIS, or PTP to E6AXIS",
            ),
            ExportOption("tool", face.integer(*TOOL), "TOOL_DATA index (default 1)"),
            ExportOption("base", face.integer(*BASE), "BASE_DATA index, 0 = $NULLFRAME (default)"),
            ExportOption("status", face.integer(*STATUS), "S of the first point (with turn)"),
            ExportOption("turn", face.integer(*TURN), "T of the first point (with status)"),
        ),
        description="KUKA KRL program (SPLINE/SPL or LIN C_DIS; mm, A B C deg; or PTP to E6AXIS with a robot)",
    )

    def write_other(
        self, trajectory: Trajectory, out_dir: Path, options: Mapping[str, Any], opts: common.ProgramOptions
    ) -> list[Path] | None:
        """motion=ptp-axis: ``PTP`` to ``E6AXIS`` points of the certified joint path."""
        return jointprog.write(trajectory, out_dir, opts, "krl") if _motion(options) == "ptp-axis" else None

    def read_options(self, trajectory: Trajectory, options: Mapping[str, Any], opts: common.ProgramOptions) -> Any:
        motion = _motion(options)
        settings = KrlSettings(
            motion=motion,
            tool=_int_option(options, "tool", 1, *TOOL),
            base=_int_option(options, "base", 0, *BASE),
            st=_status_turn(options),
        )
        if opts.follow_demo and motion != "lin":
            raise UsageError(
                "krl: speed=demo needs motion=lin (a $VEL.CP per LIN); inside a SPLINE block the per-segment "
                "velocity takes WITH $VEL syntax that differs between KSS versions, so emgpost does not write it"
            )
        return settings

    def path_model(self, settings: KrlSettings) -> str:
        return "interpolating" if settings.motion == "spl" else "linear"

    def assumptions_of(self, program: Program) -> str:
        return ASSUMPTIONS[program.settings.motion]

    def extra(self, program: Program) -> dict[str, Any]:
        return {"motion": program.settings.motion}

    def parse(self, texts: Mapping[str, str], program: Program) -> ProgramPath:
        return parse(texts, program.index)

    def write(self, program: Program) -> dict[str, str]:
        """``<name>.src`` and ``<name>.dat``."""
        s: KrlSettings = program.settings
        vp, name = program.via(), program.name
        assert program.quat is not None
        abc = abc_degrees(program.quat)
        mm = program.points * 1e3
        head = program.header(
            title="KUKA KRL (KSS 8.x)",
            units="positions mm, A B C degrees (R = Rz(A) Ry(B) Rx(C)), $VEL.CP m/s, $APO.CDIS mm",
            model=MODEL_TEXT[s.motion],
            lines=(
                f"frames: $TOOL = TOOL_DATA[{s.tool}], $BASE = "
                f"{'$NULLFRAME (robot base)' if s.base == 0 else f'BASE_DATA[{s.base}]'}",
                f"first move: PTP XP1 with S {s.st[0]}, T {s.st[1]} (options status, turn)"
                if s.st is not None
                else "first move: BCO run to the current axis position (PTP $AXIS_ACT), then PTP XP1 keeps the robot's "
                "current configuration (XP1 has no S/T; give options status= and turn= to fix one)",
            ),
        )
        comments = program.comments(head)
        names = [f"XP{i + 1}" for i in range(program.kept)]
        dat = ["&ACCESS RVP", "&REL 1", f"DEFDAT {name} PUBLIC", *comments]
        dat += [f"DECL E6POS {n}={e6pos(mm[i], abc[i], s.st if i == 0 else None)}" for i, n in enumerate(names)]
        dat.append("ENDDAT")
        src = ["&ACCESS RVP", "&REL 1", f"DEF {name}( )", *comments]
        src += [";FOLD INI", "BAS (#INITMOV,0 )", ";ENDFOLD (INI)"]
        src += [f"$BASE = {'$NULLFRAME' if s.base == 0 else f'BASE_DATA[{s.base}]'}", f"$TOOL = TOOL_DATA[{s.tool}]"]
        src += [
            f"$VEL.CP = {fmt(program.opts.speed, 4)}",
            *(["PTP $AXIS_ACT"] if s.st is None else []),
            f"PTP {names[0]}",
        ]
        src += _spline_moves(vp, names) if s.motion == "spl" else _lin_moves(program, names)
        src.append("END")
        return {f"{name}.src": "\r\n".join(src) + "\r\n", f"{name}.dat": "\r\n".join(dat) + "\r\n"}


@dataclass(frozen=True, slots=True)
class KrlSettings:
    """The KRL options of one program."""

    motion: str
    tool: int
    base: int
    st: tuple[int, int] | None


MODEL_TEXT = {
    "spl": "SPLINE blocks of SPL points (pass through every point; a block ends with an exact stop where the path "
    "turns by more than 90 deg; checked against a chord-length cubic through each block's points, "
    "KUKA's planner is not published: verify on KUKA.OfficeLite)",
    "lin": "LIN with C_DIS: straight segments, corners rounded within $APO.CDIS of each point",
}


def _motion(options: Mapping[str, Any]) -> str:
    motion = options.get("motion", "spl")
    if motion not in ("spl", "lin", "ptp-axis"):
        raise UsageError(f"krl: option motion must be spl, lin or ptp-axis, got {motion!r}")
    return str(motion)


def _spline_moves(vp: Any, names: list[str]) -> list[str]:
    """One SPLINE block per stretch between sharp turns: a block ends with an exact stop at its last point."""
    src = ["SPLINE"]
    for i in range(1, vp.kept):
        src.append(f"SPL {names[i]}")
        if i < vp.kept - 1 and vp.stop[i]:
            src += ["ENDSPLINE", "SPLINE"]
    src.append("ENDSPLINE")
    return src


def _lin_moves(program: Program, names: list[str]) -> list[str]:
    """``LIN … C_DIS`` with ``$APO.CDIS`` per point (and ``$VEL.CP`` per segment with speed=demo)."""
    vp, src = program.via(), []
    speeds = program.speeds()
    for i in range(1, vp.kept):
        if program.opts.follow_demo:
            src.append(f"$VEL.CP = {fmt(float(speeds[i]), 4)}")
        cdis = floor_to(float(vp.blend[i]) * 1e3, 1)
        if i < vp.kept - 1 and cdis > 0:
            src += [f"$APO.CDIS = {fmt(cdis, 1)}", f"LIN {names[i]} C_DIS"]
        else:
            src.append(f"LIN {names[i]}")  # exact stop: the last point, or no room for a blend
    return src
