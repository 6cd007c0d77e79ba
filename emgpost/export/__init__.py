"""Shared code of the program exporters, public for third-party exporters.

- :mod:`emgpost.export.exporter`: the program-exporter base (``ProgramExporter``, ``Program``): a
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
``program_declarations``, and ``fmt`` / ``floor_to``: numbers as a program prints them, without a negative
zero, and a blend rounded down): the names below are imported on first use.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # for the type checker; at run time each name is imported on first use
    from emgpost.export.exporter import Program, ProgramExporter
    from emgpost.export.language import KRL, LANGUAGES, RAPID, URSCRIPT, Language
    from emgpost.export.paths import ProgramPath
    from emgpost.export.robot import ProgramOptions, floor_to, fmt, program_declarations

# name -> the module that defines it, imported on first access (a plugin registering pays for what it uses)
_LAZY = {
    "KRL": "emgpost.export.language",
    "LANGUAGES": "emgpost.export.language",
    "Language": "emgpost.export.language",
    "RAPID": "emgpost.export.language",
    "URSCRIPT": "emgpost.export.language",
    "Program": "emgpost.export.exporter",
    "ProgramExporter": "emgpost.export.exporter",
    "ProgramOptions": "emgpost.export.robot",
    "ProgramPath": "emgpost.export.paths",
    "floor_to": "emgpost.export.robot",
    "fmt": "emgpost.export.robot",
    "program_declarations": "emgpost.export.robot",
}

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
    "program_declarations",
]


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_LAZY})
