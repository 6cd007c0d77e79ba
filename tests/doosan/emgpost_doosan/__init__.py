"""emgpost-doosan: Doosan DRL ``movel`` programs, written on emgpost's program base.

The base (``emgpost.export.ProgramExporter``) checks the options, plans the via points, writes the header,
escapes every input text and certifies the file; this package writes only DRL's points and moves, and
reads them back.
"""

from __future__ import annotations

import re
import warnings
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from emgpost import hookimpl
from emgpost.errors import ExportError
from emgpost.export import (
    Language,
    Program,
    ProgramExporter,
    ProgramPath,
    floor_to,
    fmt,
    program_capabilities,
    program_declarations,
)

# DRL is Python: its keywords, and the motion and pose calls a program named after them would shadow
KEYWORDS = {"False", "None", "True", "and", "as", "def", "elif", "else", "for", "if", "import", "in", "is", "not", "or"}
CALLS = {"pass", "return", "while", "movel", "movej", "posx", "posj", "set_velx", "set_accx"}
DRL = Language(name="drl", comment="# ", case_sensitive=True, max_identifier=40, reserved=frozenset(KEYWORDS | CALLS))
MOVE = re.compile(r"^movel\(posx\(([^)]*)\), radius=([\d.]+)\)$", re.MULTILINE)


def _rotation() -> Any:
    from scipy.spatial.transform import Rotation  # at export, not when the plugin registers

    warnings.filterwarnings("ignore", "Gimbal lock")  # tool down is Z-Y-Z's gimbal lock: the rotation is still exact
    return Rotation


class DrlExporter(ProgramExporter):
    """``<name>.drl``: one ``movel(posx(...), radius=r)`` per via point."""

    name = "doosan-drl"
    language = DRL
    assumptions = "movel segments are straight; a radius r blend stays within r of the point, inside the corner"
    capabilities = program_capabilities(
        "doosan-drl",
        "<name>.drl",
        options=program_declarations(40),
        description="Doosan DRL program (movel, posx mm and Z-Y-Z deg, blend radius mm)",
    )

    def write(self, program: Program) -> dict[str, str]:
        head = program.header(
            title="Doosan DRL",
            units="posx mm and Z-Y-Z Euler deg, velocity mm/s, radius mm",
            model="movel: straight segments, corners blended within the radius of each point",
        )
        lines = [*program.comments(head), f"set_velx({fmt(program.opts.speed * 1e3, 1)}, 30)"]
        blend, last = program.via().blend, program.kept - 1
        for i, (p, a) in enumerate(
            zip(program.points * 1e3, _rotation().from_quat(program.quat).as_euler("ZYZ", degrees=True), strict=True)
        ):
            r = floor_to(float(blend[i]) * 1e3, 3) if 0 < i < last else 0.0
            pose = ", ".join([*(fmt(v, 3) for v in p), *(fmt(v, 4) for v in a)])
            lines.append(f"movel(posx({pose}), radius={fmt(r, 3)})")
        return {f"{program.name}.drl": "\n".join(lines) + "\n"}

    def parse(self, texts: Mapping[str, str], program: Program) -> ProgramPath:
        moves = MOVE.findall(next(iter(texts.values())))
        if len(moves) != program.kept:
            raise ExportError(f"doosan-drl: read back {len(moves)} moves of the {program.kept} written")
        v = np.array([[float(x) for x in pose.split(",")] for pose, _ in moves])
        blend = np.array([float(r) for _, r in moves]) * 1e-3
        quat = _rotation().from_euler("ZYZ", v[:, 3:], degrees=True).as_quat()
        return ProgramPath(model="blended-lines", points=v[:, :3] * 1e-3, index=program.index, blend=blend, quat=quat)


@hookimpl
def register_exporters(register: Callable[[Any], None]) -> None:
    """The DRL exporter."""
    register(DrlExporter())
