"""KUKA KRL (KSS 8.x): ``<name>.src`` + ``<name>.dat``.

Positions are in millimetres, orientation as A, B, C in degrees with
R = Rz(A)·Ry(B)·Rx(C) (scipy ``as_euler("ZYX")``, RoboDK's KUKA convention),
all in the frame the demonstration was recorded in. The points live in the
``.dat`` as ``E6POS`` without S/T (the controller keeps the current
configuration; teach the first point if the robot has several solutions).

Motion (option ``motion``):

- ``"spl"`` (default): a ``SPLINE … ENDSPLINE`` block of ``SPL`` points after
  a ``PTP`` to the first one. SPL passes through every point; the via points
  are chosen so that the chord-length cubic through them (a model of KUKA's
  planner, which is not published) stays within the tolerance.
- ``"lin"``: ``LIN … C_DIS`` with ``$APO.CDIS`` per point from the tolerance
  (classic motion planner, accepted by every KSS; the blend model is exact).

Other options: ``tool`` (TOOL_DATA index, 1..16, default 1), ``base``
(BASE_DATA index 1..32, or 0 = $NULLFRAME, the robot base: default) and the
common ones of :mod:`emgpost_robots.common`.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from scipy.spatial.transform import Rotation

from emgpost.errors import UsageError
from emgpost.trajectory import Trajectory
from emgpost.types import ExporterCapabilities, FloatArray
from emgpost_robots import common, files
from emgpost_robots.common import floor_to, fmt


def abc_degrees(quat: FloatArray) -> FloatArray:
    """KUKA A, B, C [deg] from quaternions (x, y, z, w), (k, 3)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # gimbal lock at B = ±90°: scipy still returns a valid triple
        return Rotation.from_quat(quat).as_euler("ZYX", degrees=True)


def e6pos(p_mm: FloatArray, abc: FloatArray) -> str:
    """``{X …,Y …,Z …,A …,B …,C …}``."""
    return (
        f"{{X {fmt(p_mm[0], 3)},Y {fmt(p_mm[1], 3)},Z {fmt(p_mm[2], 3)},"
        f"A {fmt(abc[0], 4)},B {fmt(abc[1], 4)},C {fmt(abc[2], 4)}}}"
    )


def _int_option(options: Mapping[str, Any], key: str, default: int, lo: int, hi: int) -> int:
    v = options.get(key, default)
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
        raise UsageError(f"krl: option {key} must be an integer in {lo}..{hi}, got {v!r}")
    return v


class Krl:
    """KUKA KRL ``.src`` + ``.dat``."""

    name = "krl"
    capabilities = ExporterCapabilities(
        outputs=("<name>.src", "<name>.dat"), kinds=("cartesian",),
        description="KUKA KRL program (SPLINE/SPL or LIN C_DIS; mm, A B C deg)",
    )

    def export(self, trajectory: Trajectory, out_dir: Path, options: Mapping[str, Any]) -> list[Path]:
        """Write ``<name>.src`` and ``<name>.dat``."""
        files.check_out_dir(out_dir, self.name)
        common.require_cartesian(trajectory, self.name)
        opts = common.program_options(trajectory, options, self.name, max_name=24)
        motion = options.get("motion", "spl")
        if motion not in ("spl", "lin"):
            raise UsageError(f"krl: option motion must be spl or lin, got {motion!r}")
        tool = _int_option(options, "tool", 1, 1, 16)
        base = _int_option(options, "base", 0, 0, 32)
        model = "interpolating" if motion == "spl" else "linear"
        vp = common.via_points(trajectory, opts, model)
        quat, ori_note = common.orientations(trajectory, vp.index, opts)
        abc = abc_degrees(quat)
        mm = vp.points * 1e3
        model_text = (
            "SPLINE blocks of SPL points (pass through every point; a block ends with an exact stop where the path "
            "turns by more than 90 deg; checked against a chord-length cubic through each block's points, "
            "KUKA's planner is not published: verify on KUKA.OfficeLite)"
            if motion == "spl" else
            "LIN with C_DIS: straight segments, corners rounded within $APO.CDIS of each point"
        )
        head = common.header(
            trajectory, vp, opts, language="KUKA KRL (KSS 8.x)",
            units="positions mm, A B C degrees (R = Rz(A) Ry(B) Rx(C)), $VEL.CP m/s, $APO.CDIS mm",
            ori_note=ori_note, model=model_text,
        )
        head.append(f"frames: $TOOL = TOOL_DATA[{tool}], $BASE = {'$NULLFRAME (robot base)' if base == 0 else f'BASE_DATA[{base}]'}")
        comments = [f"; {line}" for line in head]
        names = [f"XP{i + 1}" for i in range(vp.kept)]
        dat = ["&ACCESS RVP", "&REL 1", f"DEFDAT {opts.name} PUBLIC", *comments]
        dat += [f"DECL E6POS {n}={e6pos(mm[i], abc[i])}" for i, n in enumerate(names)]
        dat.append("ENDDAT")
        src = ["&ACCESS RVP", "&REL 1", f"DEF {opts.name}( )", *comments]
        src += [";FOLD INI", "BAS (#INITMOV,0 )", ";ENDFOLD (INI)"]
        src += [f"$BASE = {'$NULLFRAME' if base == 0 else f'BASE_DATA[{base}]'}", f"$TOOL = TOOL_DATA[{tool}]"]
        src += [f"$VEL.CP = {fmt(opts.speed, 4)}", f"PTP {names[0]}"]
        if motion == "spl":
            # one SPLINE block per stretch between sharp turns: a block ends with an exact stop at its last point
            src.append("SPLINE")
            for i in range(1, vp.kept):
                src.append(f"SPL {names[i]}")
                if i < vp.kept - 1 and vp.stop is not None and vp.stop[i]:
                    src += ["ENDSPLINE", "SPLINE"]
            src.append("ENDSPLINE")
        else:
            for i in range(1, vp.kept):
                cdis = floor_to(float(vp.blend[i]) * 1e3, 1)
                if i < vp.kept - 1 and cdis > 0:
                    src += [f"$APO.CDIS = {fmt(cdis, 1)}", f"LIN {names[i]} C_DIS"]
                else:
                    src.append(f"LIN {names[i]}")  # exact stop: the last point, or no room for a blend
        src.append("END")
        out = {f"{opts.name}.src": "\r\n".join(src) + "\r\n", f"{opts.name}.dat": "\r\n".join(dat) + "\r\n"}
        return files.write_all(out_dir, out, self.name)

