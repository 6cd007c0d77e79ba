"""The program-exporter base: the skeleton every robot-program exporter shares, written once.

A program exporter subclasses :class:`ProgramExporter`, sets ``name``, ``capabilities`` (from
:func:`program_capabilities`) and ``language`` (:class:`emgpost.export.language.Language`), and writes only what is its language's own:

- ``write(program)``: the files' texts, from ``program.points`` (m), ``program.quat`` (x y z w),
  ``program.vp`` (blends, stops), ``program.header(...)`` and ``program.comments(...)``;
- ``parse(texts, program)``: the read-back parser, from the texts as written to a
  :class:`~emgpost.export.paths.ProgramPath` of the numbers as printed.

From the base it gets, in :meth:`ProgramExporter.export`: the output folder checked, a Cartesian
x, y, z trajectory required (on a joint demonstration with ``--robot``: the tool path FK of its certified
joint path gives, ``tool_path``), the common options checked (``name``, ``speed``, ``approximation``,
``chord_share``, ``orientation``, ``max_points``: :data:`emgpost.export.robot.PROGRAM_OPTIONS`,
declared by :func:`emgpost.export.robot.program_declarations`), a program name that is an identifier
of its language and not a reserved word (generated from the input's name by default), the via points
held to the job's constraints, the orientation at each, the header lines (units stated), and the
certificate: the files are written, read back with ``parse``, every demonstrated sample is checked on
that path, and on a violation the files are removed and ``ExportError`` raised. Each step is a method
an exporter may override (its own options in ``read_options``, another path model in ``path_model``,
a second kind of program in ``write_other``).

The heavy program machinery (via points, path checks) is imported when a program is written, not when
the exporter is registered.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

from emgpost import lazy
from emgpost.export import files
from emgpost.export import robot as common
from emgpost.export.language import Language
from emgpost.types import ExporterCapabilities, ExportOption, FloatArray, IntArray

if TYPE_CHECKING:
    import numpy as np

    from emgpost.export.paths import ProgramPath
    from emgpost.export.viapoints import ViaPoints
    from emgpost.trajectory import Trajectory
else:  # on first use: registration (`emgpost plugins`, `emgpost backends`) imports no numpy
    np = lazy.module("numpy")

__all__ = ["Program", "ProgramExporter", "program_capabilities"]


def program_capabilities(
    exporter: str,
    *files: str,
    options: tuple[str | ExportOption, ...],
    description: str,
    kinds: tuple[str, ...] = ("cartesian",),
) -> ExporterCapabilities:
    """What a program exporter declares: its ``files`` (patterns, ``<name>`` the program name) and then its
    certificate ``<name>.<exporter>.certificate.json``, from a demonstration with the axes x, y, z (of ``kinds``),
    on a path the controller interpolates itself (``controller_path``: the job keeps it a share of the tolerance)."""
    return ExporterCapabilities(
        outputs=(*files, f"<name>.{exporter}.certificate.json"),
        kinds=kinds,
        axes=("x", "y", "z"),
        options=options,
        description=description,
        controller_path=True,
    )


@dataclass(frozen=True, slots=True, kw_only=True)
class Program:
    """One program as the base planned it: what ``write`` prints and ``parse`` reads back."""

    exporter: str
    language: Language
    trajectory: Trajectory
    options: Mapping[str, Any]  # the exporter's options as given
    opts: common.ProgramOptions  # the common ones, checked
    settings: Any  # what the exporter's read_options returned
    points: FloatArray  # (k, d) what is printed, in order: m for a Cartesian program
    quat: FloatArray | None  # (k, 4) x y z w at each point, or None
    index: IntArray  # the demonstrated sample of each point (empty for a stream)
    orientation_note: str
    vp: ViaPoints | None = None  # the via points (blends, stops), None for a stream

    @property
    def name(self) -> str:
        """The program name: an identifier of the language, not a reserved word."""
        return self.opts.name

    @property
    def certificate(self) -> str:
        """The certificate's file name, ``<name>.<exporter>.certificate.json``."""
        return f"{self.name}.{self.exporter}.certificate.json"

    @property
    def kept(self) -> int:
        """How many points the program has."""
        return len(self.points)

    def via(self) -> ViaPoints:
        """The via points (a program planned from them; a stream has none)."""
        assert self.vp is not None, f"{self.exporter}: a stream has no via points"
        return self.vp

    def speeds(self) -> FloatArray:
        """Path speed [m/s] of the segment into each point (entry 0 unused): constant, or speed=demo's."""
        vp = self.via()
        return common.segment_speeds(self.trajectory, self.opts, vp.points, vp.index).speed

    def header(self, *, title: str, units: str, model: str, lines: tuple[str, ...] = ()) -> list[str]:
        """The lines a program starts with (without the comment marker): :func:`emgpost.export.robot.header`,
        then the exporter's own ``lines``."""
        head = common.header(
            self.trajectory,
            self.via(),
            self.opts,
            language=title,
            units=units,
            certificate=self.certificate,
            ori_note=self.orientation_note,
            model=model,
        )
        return [*head, *lines]

    def comments(self, lines: list[str], indent: str = "") -> list[str]:
        """Each line as a comment of the language: input text reaches a program only through here."""
        return [self.language.comment_line(line, indent) for line in lines]

    def moved(self, k: int | slice, offset: FloatArray) -> Program:
        """The same program with point(s) ``k`` moved by ``offset``: a misprint the certificate must catch."""
        points = np.array(self.points, dtype=np.float64, copy=True)
        points[k] += offset
        return dataclasses.replace(self, points=points)


class ProgramExporter:
    """The base of a robot-program exporter (module docstring): subclass it, write ``write`` and ``parse``."""

    name: str
    capabilities: ExporterCapabilities
    language: ClassVar[Language]
    #: what the certificate says the path model assumes of the controller
    assumptions: ClassVar[str] = ""
    #: the hint of the error for a demonstration that is not Cartesian x, y, z
    cartesian_hint: ClassVar[str] = ""

    def export(self, trajectory: Trajectory, out_dir: Path, options: Mapping[str, Any]) -> list[Path]:
        """Check, plan, write, read back and certify (the steps below); the paths written, certificate last."""
        files.check_out_dir(out_dir, self.name)
        trajectory = self.tool_path(trajectory, options)
        opts = self.common_options(trajectory, options)
        other = self.write_other(trajectory, out_dir, options, opts)
        if other is not None:
            return other
        program = self.plan(trajectory, options, opts)
        return self.certify(program, out_dir, self.write(program))

    # ---------------------------------------------------------------- the steps, each one a method to override

    def tool_path(self, trajectory: Trajectory, options: Mapping[str, Any]) -> Trajectory:
        """The trajectory the program writes: itself, or on a joint demonstration with a robot the tool path FK
        of its certified joint path gives (:func:`emgpost.export.robot.tool_path`); UsageError without a robot."""
        return common.tool_path(trajectory, self.name, self.cartesian_hint)

    def check(self, trajectory: Trajectory) -> None:
        """Refuse what the language cannot express (default: anything but a Cartesian x, y, z demonstration)."""
        common.require_cartesian(trajectory, self.name, self.cartesian_hint)

    def common_options(self, trajectory: Trajectory, options: Mapping[str, Any]) -> common.ProgramOptions:
        """The trajectory checked and the common options read, the program name an identifier of the language."""
        self.check(trajectory)
        return common.program_options(
            trajectory, options, self.name, max_name=self.language.max_identifier, language=self.language
        )

    def read_options(self, trajectory: Trajectory, options: Mapping[str, Any], opts: common.ProgramOptions) -> Any:
        """The exporter's own options, checked (default: none); handed to every later step as ``settings``."""
        return None

    def write_other(
        self, trajectory: Trajectory, out_dir: Path, options: Mapping[str, Any], opts: common.ProgramOptions
    ) -> list[Path] | None:
        """Write a program of another kind (a joint-space one) and return its paths, or None (default)."""
        return None

    def path_model(self, settings: Any) -> str:
        """``"linear"`` (blended lines, default) or ``"interpolating"`` (a spline through the points)."""
        return "linear"

    def orientations(
        self, trajectory: Trajectory, vp: ViaPoints, opts: common.ProgramOptions
    ) -> tuple[FloatArray | None, str]:
        """The orientation at each via point and the header line saying where it came from."""
        return common.orientations(trajectory, vp.index, opts)

    def plan(self, trajectory: Trajectory, options: Mapping[str, Any], opts: common.ProgramOptions) -> Program:
        """The program to write: the via points held to the job's constraints and their orientations."""
        settings = self.read_options(trajectory, options, opts)
        vp = common.via_points(trajectory, opts, self.path_model(settings))
        quat, note = self.orientations(trajectory, vp, opts)
        return self.program(trajectory, options, opts, settings, vp.points, quat, note, vp=vp)

    def program(
        self,
        trajectory: Trajectory,
        options: Mapping[str, Any],
        opts: common.ProgramOptions,
        settings: Any,
        points: FloatArray,
        quat: FloatArray | None,
        orientation_note: str,
        *,
        vp: ViaPoints | None = None,
    ) -> Program:
        """A :class:`Program` of this exporter (``plan`` makes one of via points; a stream makes its own)."""
        return Program(
            exporter=self.name,
            language=self.language,
            trajectory=trajectory,
            options=options,
            opts=opts,
            settings=settings,
            points=points,
            quat=quat,
            index=vp.index if vp is not None else np.zeros(0, np.int64),
            orientation_note=orientation_note,
            vp=vp,
        )

    def write(self, program: Program) -> dict[str, str]:
        """The files' texts by name: the language's point and motion syntax. Every exporter writes this."""
        raise NotImplementedError(f"{type(self).__name__}.write")

    def parse(self, texts: Mapping[str, str], program: Program) -> ProgramPath:
        """The path of the files as written, from the numbers as printed. Every exporter writes this."""
        raise NotImplementedError(f"{type(self).__name__}.parse")

    def assumptions_of(self, program: Program) -> str:
        """What the certificate says the path model assumes (default: ``assumptions``)."""
        return self.assumptions

    def check_orientation(self, program: Program) -> bool:
        """Whether the certificate checks the orientation too (default: when the via points carry one)."""
        return program.via().path.quat is not None

    def extra(self, program: Program) -> dict[str, Any]:
        """Entries the certificate records besides the checks (default: none; a generated name is added)."""
        return {}

    def certify(self, program: Program, out_dir: Path, texts: Mapping[str, str]) -> list[Path]:
        """Write the texts, read them back with ``parse``, check every sample, write the certificate beside them."""
        return common.write_certified(
            program.trajectory,
            out_dir,
            texts,
            self.name,
            program.name,
            parse=lambda back: self.parse(back, program),
            assumptions=self.assumptions_of(program),
            check_orientation=self.check_orientation(program),
            extra={**self.extra(program), **common.name_record(program.opts)},
        )
