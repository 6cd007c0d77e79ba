"""Shared code of the program exporters, public for third-party exporters.

- :mod:`emgpost.export.exporter`: the program-exporter base (``ProgramExporter``, ``Program``, and
  ``program_capabilities``, what every program exporter declares): a
  program exporter writes its language's point and motion syntax and its read-back parser, and gets
  the options, the via points, the header, the escaping and the certificate from the base;
- :mod:`emgpost.export.language`: a robot language as a value (``Language``: identifier rule,
  reserved words, comment and string syntax, line-length limit) and the built-in ``KRL``, ``RAPID``,
  ``URSCRIPT``;
- :mod:`emgpost.export.margins`: every demonstrated sample's own exact
  constraint, evaluated at any point (``SampleConstraints``);
- :mod:`emgpost.export.paths`: controller path models (blended lines,
  interpolating cubic, servo polyline) and the check of every sample against
  them (``ProgramPath``, ``check``, ``Certificate``);
- :mod:`emgpost.export.viapoints`: the via-point reduction;
- :mod:`emgpost.export.program`: the one call an exporter makes, from a
  ``Trajectory`` to points, blends and orientations, and the certificate of
  the written file;
- :mod:`emgpost.export.gformat`: ``'%.Pg'`` text of a whole float table
  (``format_table``, P <= 17) in numpy, the bytes Python's ``%`` writes.

``from emgpost.export import Language, ProgramExporter`` works too (and ``ProgramPath``, ``ProgramOptions``,
``program_capabilities``, ``program_declarations``, and ``fmt`` / ``floor_to``: numbers as a program prints them, without a negative
zero, and a blend rounded down): the names below are imported on first use.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from emgpost import lazy

if TYPE_CHECKING:  # for the type checker; at run time each name is imported on first use
    from emgpost.export.exporter import Program, ProgramExporter, program_capabilities
    from emgpost.export.language import KRL, LANGUAGES, RAPID, URSCRIPT, Language
    from emgpost.export.paths import ProgramPath
    from emgpost.export.robot import ProgramOptions, floor_to, fmt, program_declarations

__all__ = [
    "KRL",
    "LANGUAGES",
    "RAPID",
    "URSCRIPT",
    "Language",
    "Program",
    "ProgramExporter",
    "ProgramOptions",
    "ProgramPath",
    "floor_to",
    "fmt",
    "program_capabilities",
    "program_declarations",
]


# each name above from the first of these that has it, imported on first access (a plugin registering pays for
# what it uses)
__getattr__, __dir__ = lazy.exports(
    globals(), ("emgpost.export.language", "emgpost.export.robot", "emgpost.export.exporter", "emgpost.export.paths")
)
