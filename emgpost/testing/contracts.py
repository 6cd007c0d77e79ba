"""Contract test classes: one per plugin kind, each ``test_*`` method one promise of ``emgpost.contracts``.

Subclass one in a plugin's test module and set the object under test as a
class attribute (``reader``, ``mapper``, ``constraint_set``, ``solver``,
``exporter``, ``robot``). The classes use the fixtures of the ``emgpost.testing``
pytest plugin (``reference_demo``, ``reference_trajectory``), which pytest
loads for every project that has emgpost installed; they are re-exported
by ``emgpost.testing``, so ``from emgpost.testing import ExporterContract``
is the import to use.
"""

from __future__ import annotations

import csv
import fnmatch
import io
import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pytest

from emgpost import contracts, events
from emgpost.errors import EmgpostError, InputError
from emgpost.job import CERTIFICATE_SUFFIX
from emgpost.types import (
    CONE_KINDS,
    ConeSpec,
    ConicProblem,
    Demonstration,
    Status,
    ToleranceProfile,
)

__all__ = [
    "PARSERS",
    "ConstraintSetContract",
    "ExporterContract",
    "MapperContract",
    "ReaderContract",
    "SolverContract",
    "output_pattern_matches",
]

# What a ROS 2 exporter may put in meta["t0_ns"]: a stamp before 2038 in ns (int32 seconds of builtin_interfaces/Time).
_LATEST_STAMP_NS = (2**31 - 100_000) * 10**9


def check_registered(obj: Any, kind: str) -> None:
    """Assert what every plugin of ``kind`` needs: a name, its kind's capabilities type, its protocol."""
    protocol, caps = contracts.KINDS[kind]
    assert isinstance(obj.name, str) and obj.name, "needs a non-empty name"
    assert isinstance(obj.capabilities, caps), f"capabilities must be a {caps.__name__}"
    assert isinstance(obj, protocol), f"does not implement {protocol.__name__}"


# --------------------------------------------------------------------------- readers


class ReaderContract:
    """Set ``reader`` and implement the ``sample_input`` fixture (a valid file of your format).

    ``clocked`` says whether the format carries a clock: ``True`` requires
    ``meta["t0_ns"]`` (the first sample's stamp, an int in ns), ``False``
    forbids inventing one, ``None`` (default) checks it only when present.
    """

    reader: ClassVar[Any]
    clocked: ClassVar[bool | None] = None

    @pytest.fixture
    def sample_input(self, tmp_path: Path) -> Path:  # pragma: no cover - the subclass provides it
        raise NotImplementedError("override the sample_input fixture with a path to a valid input")

    def test_declares_itself(self) -> None:
        check_registered(self.reader, "reader")
        suffixes = self.reader.capabilities.suffixes
        assert suffixes or self.reader.capabilities.directories, "declare the suffixes (or directories) it reads"
        assert all(s.startswith(".") for s in suffixes), f"suffixes start with a dot, got {suffixes}"

    def test_reads_a_valid_demonstration(self, sample_input: Path) -> None:
        assert self.reader.can_read(sample_input), f"can_read({sample_input.name}) is False for a valid input"
        demo = self.reader.read(sample_input, {})
        assert isinstance(demo, Demonstration), f"read returned {type(demo).__name__}, not a Demonstration"
        assert demo.n >= 4, "a cubic B-spline needs at least 4 samples: refuse shorter inputs with an InputError"
        assert np.all(np.isfinite(demo.t)) and np.all(np.diff(demo.t) > 0), (
            "time must be finite and strictly increasing"
        )
        assert np.all(np.isfinite(demo.q)), "positions must be finite"
        assert demo.kind in ("cartesian", "joint") and len(demo.axes) == demo.dim
        assert demo.q.flags.writeable is False and demo.t.flags.writeable is False
        if demo.sigma is not None:  # NaN is "unknown"; a known σ is in [0, 1]
            known = demo.sigma[np.isfinite(demo.sigma)]
            assert not np.isinf(demo.sigma).any() and np.all((known >= 0) & (known <= 1)), (
                "σ in [0, 1], NaN where unknown"
            )
        if demo.quat is not None:
            assert np.allclose(np.linalg.norm(demo.quat, axis=1), 1.0, atol=1e-6), "quaternions must be unit"
        assert demo.source is None or Path(demo.source) == sample_input, f"source is {demo.source}, not the file read"
        assert isinstance(demo.meta, dict)

    def test_reports_only_what_it_declares(self, sample_input: Path) -> None:
        """Progress (emgpost.events) in the units of ``capabilities.reports`` only, never going back or past its total."""
        declared = set(self.reader.capabilities.reports)
        assert declared <= set(events.UNITS), f"capabilities.reports: units are {events.UNITS}, got {sorted(declared)}"
        got: list[events.Progress] = []
        with events.listening(got.append):
            self.reader.read(sample_input, {})
        units = {p.unit for p in got}
        assert units <= declared, f"reports {sorted(units - declared)}: declare them in capabilities.reports"
        for unit, total in {(p.unit, p.total) for p in got}:
            done = [p.done for p in got if (p.unit, p.total) == (unit, total)]
            assert done == sorted(done), f"{unit} reported going back: {done}"
            assert total is None or done[-1] <= total, f"{done[-1]} {unit} reported of {total}"

    def test_stamped_on_its_clock(self, sample_input: Path) -> None:
        """``meta["t0_ns"]``: the first sample's stamp in integer ns, for inputs that have a clock."""
        meta = self.reader.read(sample_input, {}).meta
        if self.clocked is False:
            assert "t0_ns" not in meta, "an input without a clock must not invent meta['t0_ns']"
            return
        if "t0_ns" not in meta:
            assert not self.clocked, "a clocked input records its first stamp as meta['t0_ns'] (int, ns)"
            pytest.skip(f"{self.reader.name}: this input has no clock (set clocked = True or False to say so)")
        t0 = meta["t0_ns"]
        assert isinstance(t0, int | np.integer) and not isinstance(t0, bool), (
            f"meta['t0_ns'] must be an int, got {t0!r}"
        )
        assert 0 <= int(t0) < _LATEST_STAMP_NS, f"meta['t0_ns'] = {t0} is not a stamp in ns since 1970 (before 2038)"

    def test_garbage_is_an_input_error(self, tmp_path: Path, sample_input: Path) -> None:
        bad = tmp_path / ("garbage" + sample_input.suffix)
        bad.write_bytes(b"\x00\xffnot a recording\n" * 3)
        with pytest.raises(EmgpostError) as info:
            self.reader.read(bad, {})
        assert str(bad.name) in str(info.value), "the error must name the file"

    def test_missing_file_is_an_input_error(self, tmp_path: Path, sample_input: Path) -> None:
        missing = tmp_path / ("missing" + sample_input.suffix)
        with pytest.raises(InputError) as info:
            self.reader.read(missing, {})
        assert missing.name in str(info.value), "the error must name the file"


# --------------------------------------------------------------------------- mappers


class MapperContract:
    """Set ``mapper``; options default to ``{}`` (override ``options``)."""

    mapper: ClassVar[Any]
    options: ClassVar[dict[str, Any]] = {}

    def test_declares_itself(self) -> None:
        check_registered(self.mapper, "mapper")
        assert self.mapper.capabilities.monotone, "a mapper must be monotone non-increasing in σ"

    def test_endpoints_and_monotone(self) -> None:
        sigma = np.linspace(0.0, 1.0, 2001)
        rho = np.asarray(self.mapper.map(sigma, 0.005, 0.025, dict(self.options)))
        assert rho.shape == sigma.shape and np.all(np.isfinite(rho))
        assert math.isclose(rho[0], 0.025, rel_tol=1e-9) and math.isclose(rho[-1], 0.005, rel_tol=1e-9)
        assert np.all(np.diff(rho) <= 1e-15), "a stiffer hand must never get a looser tolerance"

    def test_random_pairs_and_clipping(self) -> None:
        rng = np.random.default_rng(0)
        a, b = rng.uniform(0, 1, 5000), rng.uniform(0, 1, 5000)
        ra = np.asarray(self.mapper.map(np.minimum(a, b), 0.002, 0.03, dict(self.options)))
        rb = np.asarray(self.mapper.map(np.maximum(a, b), 0.002, 0.03, dict(self.options)))
        assert np.all(rb <= ra + 1e-15)
        out = np.asarray(self.mapper.map(np.array([-1.0, 2.0]), 0.002, 0.03, dict(self.options)))
        assert np.allclose(out, [0.03, 0.002])


# --------------------------------------------------------------------------- constraint sets


class ConstraintSetContract:
    """Set ``constraint_set``; runs on ``reference_demo`` (3-D) with a varying tolerance."""

    constraint_set: ClassVar[Any]
    options: ClassVar[dict[str, Any]] = {}

    def _demo(self, reference_demo: Demonstration) -> Demonstration:
        dims = self.constraint_set.capabilities.dims
        if dims is not None and reference_demo.dim not in dims:
            pytest.skip(
                f"{self.constraint_set.name} takes d in {dims}; the reference demonstration is {reference_demo.dim}-D"
            )
        return reference_demo

    @staticmethod
    def _tolerance(demo: Demonstration) -> ToleranceProfile:
        """ρ from 25 mm (relaxed) to 5 mm (stiff), linear in the reference demonstration's σ."""
        assert demo.sigma is not None
        return ToleranceProfile(rho=0.025 - 0.02 * demo.sigma)

    def test_declares_itself(self) -> None:
        check_registered(self.constraint_set, "constraint")
        assert self.constraint_set.capabilities.emits and self.constraint_set.capabilities.emits <= CONE_KINDS

    def test_rows_match_the_declaration(self, reference_demo: Demonstration) -> None:
        from emgpost.engine.search import sample_parameters

        demo = self._demo(reference_demo)
        rows = self.constraint_set.rows(demo, sample_parameters(demo.t), self._tolerance(demo), dict(self.options))
        assert rows.cones <= self.constraint_set.capabilities.emits, "emitted cones not declared"
        covered = np.zeros(demo.n, bool)
        for blk in rows.blocks:
            assert blk.G.shape[2] == demo.dim
            assert np.all((blk.samples >= 1) & (blk.samples <= demo.n - 2)), "interior samples only"
            covered[blk.samples] = True
        assert covered[1:-1].all(), "every interior sample needs rows"
        zero = np.zeros((demo.n, demo.dim))
        for blk in rows.blocks:  # the demonstration itself (e = 0) is strictly inside
            assert np.all(blk.margin(zero) > 0)
        far = np.full((demo.n, demo.dim), 0.1)  # 10 cm off everywhere is outside
        assert min(float(b.margin(far).min()) for b in rows.blocks if len(b.samples)) < 0

    def test_straight_line_bound_holds(self, reference_demo: Demonstration) -> None:
        """Optional ``straight_line_bound``: an error longer than the stated bound is outside the rows."""
        from emgpost.bounds import ToleranceBound
        from emgpost.engine.search import sample_parameters

        method = getattr(self.constraint_set, "straight_line_bound", None)
        if not callable(method):
            pytest.skip("the constraint set states no straight-line bound (optional)")
        demo = self._demo(reference_demo)
        tol = self._tolerance(demo)
        bound = method(tol, demo.dim, dict(self.options))
        assert isinstance(bound, ToleranceBound) and bound.description
        if bound.bound is None:
            return
        assert bound.bound.shape == tol.rho.shape
        rows = self.constraint_set.rows(demo, sample_parameters(demo.t), tol, dict(self.options))
        rng = np.random.default_rng(7)
        for _ in range(8):
            v = rng.normal(size=(demo.n, demo.dim))
            e = v / np.linalg.norm(v, axis=1)[:, None] * bound.bound[:, None] * (1 + 1e-6)
            worst = np.full(demo.n, np.inf)
            for blk in rows.blocks:
                if len(blk.samples):
                    np.minimum.at(worst, blk.samples, blk.margin(e))
            assert np.all(worst[1:-1] < 0), "a point beyond the stated straight-line bound meets the rows"


# --------------------------------------------------------------------------- solvers


class SolverContract:
    """Set ``solver``; checks known optima, the declared cones and the failure statuses."""

    solver: ClassVar[Any]

    def _qp(self) -> ConicProblem:
        import scipy.sparse as sp

        return ConicProblem(
            P=sp.csc_matrix(np.eye(2)),
            c=np.zeros(2),
            A=sp.csc_matrix([[-1.0, 0.0], [-1.0, -1.0]]),
            b=np.array([-1.0, -3.0]),
            cones=(ConeSpec(kind="nonneg", dim=2),),
        )

    def test_declares_itself(self) -> None:
        check_registered(self.solver, "solver")
        caps = self.solver.capabilities
        assert "nonneg" in caps.cones and caps.cones <= CONE_KINDS
        assert 0 < caps.accuracy < 1e-3, f"accuracy is the feasibility it promises, got {caps.accuracy}"

    def test_known_qp_optimum(self) -> None:
        sol = self.solver.solve(self._qp(), x0=None, options={})
        assert sol.status is Status.SOLVED and sol.backend == self.solver.name
        assert np.allclose(sol.x, [1.5, 1.5], atol=1e-6)
        assert isinstance(sol.status_text, str) and sol.iterations >= 0 and sol.solve_time >= 0

    def test_equality_rows_if_declared(self) -> None:
        if "zero" not in self.solver.capabilities.cones:
            pytest.skip(f"{self.solver.name}: no zero cone (equality rows) declared")
        import scipy.sparse as sp

        prob = ConicProblem(
            P=sp.csc_matrix(np.eye(2)),
            c=np.zeros(2),
            A=sp.csc_matrix([[1.0, 1.0], [-1.0, 0.0]]),
            b=np.array([2.0, -0.5]),
            cones=(ConeSpec(kind="zero", dim=1), ConeSpec(kind="nonneg", dim=1)),
        )
        sol = self.solver.solve(prob, x0=None, options={})
        assert sol.status is Status.SOLVED and np.allclose(sol.x, [1.0, 1.0], atol=1e-6)

    def test_second_order_cone_if_declared(self) -> None:
        if "soc" not in self.solver.capabilities.cones:
            pytest.skip(f"{self.solver.name}: no second-order cones declared")
        import scipy.sparse as sp

        prob = ConicProblem(
            P=sp.csc_matrix(np.eye(2)),
            c=np.array([-3.0, -4.0]),
            A=sp.csc_matrix(np.vstack([np.zeros((1, 2)), np.eye(2)])),
            b=np.array([1.0, 0.0, 0.0]),
            cones=(ConeSpec(kind="soc", dim=3),),
        )
        sol = self.solver.solve(prob, x0=None, options={})
        assert sol.status is Status.SOLVED and np.allclose(sol.x, [0.6, 0.8], atol=1e-6)

    def test_infeasible_is_not_solved(self) -> None:
        import scipy.sparse as sp

        prob = ConicProblem(
            P=sp.csc_matrix(np.eye(2)),
            c=np.zeros(2),
            A=sp.csc_matrix([[-1.0, 0.0], [1.0, 0.0]]),
            b=np.array([-1.0, -1.0]),
            cones=(ConeSpec(kind="nonneg", dim=2),),
        )
        sol = self.solver.solve(prob, x0=None, options={})
        assert sol.status is not Status.SOLVED and sol.x is None

    def test_warm_start_flag_matches_capabilities(self) -> None:
        sol = self.solver.solve(self._qp(), x0=np.array([2.0, 2.0]), options={})
        assert sol.warm_started is self.solver.capabilities.warm_start


# --------------------------------------------------------------------------- exporters


def _text(path: Path) -> str:
    return path.read_bytes().decode("utf-8")


def _json(path: Path) -> object:
    return json.loads(_text(path))


def _csv(path: Path) -> object:
    """A header and at least one row, every row as wide as the header (``#`` lines before the header are comments)."""
    lines = _text(path).splitlines()
    while lines and lines[0].startswith("#"):
        lines.pop(0)
    rows = list(csv.reader(io.StringIO("\n".join(lines))))
    assert len(rows) >= 2, f"{path.name}: a header and at least one row expected"
    widths = {len(r) for r in rows}
    assert widths == {len(rows[0])}, f"{path.name}: rows of {sorted(widths)} cells under a header of {len(rows[0])}"
    return rows


def _yaml(path: Path) -> object:
    from ruamel.yaml import YAML  # rosbags' own YAML library, installed with emgpost

    doc = YAML(typ="safe", pure=True).load(_text(path))
    assert doc is not None, f"{path.name}: empty YAML document"
    return doc


def _mcap(path: Path) -> object:
    from mcap.reader import make_reader

    with path.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        first = next(iter(reader.iter_messages()), None)
    assert summary is not None and first is not None, f"{path.name}: an MCAP file with a summary and messages expected"
    return summary


def _sqlite(path: Path) -> object:
    import sqlite3

    con = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    try:
        ok = con.execute("PRAGMA integrity_check").fetchone()[0]
        tables = [r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type = 'table'")]
    finally:
        con.close()
    assert ok == "ok" and tables, f"{path.name}: sqlite integrity {ok!r}, tables {tables}"
    return tables


def _zip(path: Path) -> object:
    import zipfile

    with zipfile.ZipFile(path) as z:
        assert z.testzip() is None, f"{path.name}: a corrupt member"
        names = z.namelist()
        if path.suffix == ".fmu":
            import xml.etree.ElementTree as ET

            assert "modelDescription.xml" in names, f"{path.name}: an FMU holds modelDescription.xml"
            ET.fromstring(z.read("modelDescription.xml"))
    return names


def _xml(path: Path) -> object:
    import xml.etree.ElementTree as ET

    return ET.fromstring(path.read_bytes())


def _html(path: Path) -> object:
    from html.parser import HTMLParser

    text = _text(path)
    low = text.lower()
    assert "<html" in low and "</html>" in low, f"{path.name}: an HTML document with <html> … </html> expected"
    parser = HTMLParser()
    parser.feed(text)
    parser.close()
    return text


def _rosbag2(folder: Path) -> object:
    """A rosbag2 folder (``metadata.yaml`` and its storage files) opens with rosbags and holds messages."""
    from rosbags.rosbag2 import Reader

    with Reader(folder) as bag:
        count = bag.message_count
        assert count > 0 and bag.connections, f"{folder.name}: a rosbag2 bag without messages"
        first = next(iter(bag.messages()), None)
    assert first is not None, f"{folder.name}: no message reads back"
    return count


#: How ``ExporterContract.parse_back`` reads a file back, by suffix (lower case). A file of any other
#: suffix only has to be non-empty; a plugin with its own format overrides ``parse_back``.
PARSERS: dict[str, Callable[[Path], object]] = {
    ".json": _json,
    ".csv": _csv,
    ".yaml": _yaml,
    ".yml": _yaml,
    ".mcap": _mcap,
    ".db3": _sqlite,
    ".fmu": _zip,
    ".zip": _zip,
    ".xml": _xml,
    ".svg": _xml,
    ".html": _html,
    ".htm": _html,
    # robot programs are text (the escaping layer keeps them printable ASCII, emgpost.export.escape)
    ".src": _text,
    ".dat": _text,
    ".mod": _text,
    ".script": _text,
    ".ls": _text,
    ".ngc": _text,
    ".txt": _text,
}


def output_pattern_matches(relative: str, pattern: str) -> bool:
    """Whether an output path (relative to the output folder, ``/``-separated) is one ``ExporterCapabilities.outputs`` declares.

    ``<name>`` in a pattern stands for the program or job name the exporter
    chose; ``*`` and ``?`` are shell wildcards.
    """
    return fnmatch.fnmatchcase(relative, pattern.replace("<name>", "*"))


class ExporterContract:
    """Set ``exporter``; exports the reference trajectory of each kind it takes into ``tmp_path`` and reads every file back.

    Override ``parse_back(path)`` to read your own format back (the default
    uses ``PARSERS`` by suffix and requires a non-empty file otherwise).
    """

    exporter: ClassVar[Any]
    options: ClassVar[dict[str, Any]] = {}

    def parse_back(self, path: Path) -> object:
        """Read one written file back; raise (or fail an assertion) when it does not parse."""
        parser = PARSERS.get(path.suffix.lower())
        return None if parser is None else parser(path)

    @pytest.fixture(params=["cartesian", "joint"])
    def trajectory(self, request: pytest.FixtureRequest) -> Any:
        """The reference trajectory of each kind the exporter declares (``reference_trajectory``, ``reference_joint_trajectory``)."""
        if request.param not in self.exporter.capabilities.kinds:
            pytest.skip(f"{self.exporter.name} takes {', '.join(self.exporter.capabilities.kinds)} trajectories")
        return request.getfixturevalue(
            "reference_trajectory" if request.param == "cartesian" else "reference_joint_trajectory"
        )

    def _export(self, trajectory: Any, out: Path) -> list[Path]:
        if trajectory.kind not in self.exporter.capabilities.kinds:
            pytest.skip(f"{self.exporter.name} takes {self.exporter.capabilities.kinds}")
        return [Path(p) for p in self.exporter.export(trajectory, out, dict(self.options))]

    def test_declares_itself(self) -> None:
        check_registered(self.exporter, "exporter")
        caps = self.exporter.capabilities
        assert caps.outputs, "declare the files it writes (ExporterCapabilities.outputs, e.g. '<name>.LS')"
        assert set(caps.kinds) <= {"cartesian", "joint"} and caps.kinds
        if caps.controller_path:
            assert any(p.endswith(f".{self.exporter.name}{CERTIFICATE_SUFFIX}") for p in caps.outputs), (
                f"a controller-path exporter declares its certificate '<name>.{self.exporter.name}{CERTIFICATE_SUFFIX}'"
            )

    def test_declared_options_are_bounded(self) -> None:
        """Every ``ExportOption`` has a bounded schema (numbers: finite minimum and maximum; strings: maxLength),
        and the contract's own ``options`` are values the declarations accept."""
        from emgpost import options as face
        from emgpost.types import ExportOption

        declared = self.exporter.capabilities.options or ()
        for o in declared:
            if isinstance(o, ExportOption):
                assert not face.unbounded(o.schema, o.key), face.unbounded(o.schema, o.key)
        keys = {getattr(o, "key", o) for o in declared}
        from emgpost.jobs import options as checks

        class _One:
            objects: ClassVar[dict[str, Any]] = {"exporter": {self.exporter.name: self.exporter}}

        if declared:
            assert set(self.options) <= keys, f"options not declared: {sorted(set(self.options) - keys)}"
            checks.check_export_options({self.exporter.name: dict(self.options)}, [self.exporter.name], _One())

    def test_writes_whole_files_it_declares(self, trajectory: Any, tmp_path: Path) -> None:
        paths = self._export(trajectory, tmp_path)
        assert paths, "an exporter returns the paths it wrote"
        for p in paths:
            assert p.is_file() and tmp_path in p.parents and p.stat().st_size > 0, (
                f"{p} is not a non-empty file in the output"
            )
        leftovers = [p.name for p in tmp_path.rglob("*") if p.name.endswith(".part") or p.name.startswith(".")]
        assert not leftovers, f"temporary files left behind: {leftovers}"
        written = {p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*") if p.is_file()}
        returned = {p.relative_to(tmp_path).as_posix() for p in paths}
        assert written == returned, (
            f"written but not returned: {sorted(written - returned)}; returned but not written: {sorted(returned - written)}"
        )
        patterns = self.exporter.capabilities.outputs
        undeclared = sorted(r for r in returned if not any(output_pattern_matches(r, pat) for pat in patterns))
        assert not undeclared, f"{undeclared} match none of the declared outputs {patterns}"

    def test_files_parse_back(self, trajectory: Any, tmp_path: Path) -> None:
        paths = self._export(trajectory, tmp_path)
        bags = [p.parent for p in paths if p.name == "metadata.yaml"]  # a rosbag2 folder reads back as a whole too
        for p, read in [*((p, self.parse_back) for p in paths), *((b, _rosbag2) for b in bags)]:
            try:
                read(p)
            except AssertionError:
                raise
            except Exception as exc:
                raise AssertionError(f"{p.name} does not read back: {type(exc).__name__}: {exc}") from exc

    def test_program_certificate_passed(self, trajectory: Any, tmp_path: Path) -> None:
        """A controller-path exporter certifies its file: ``<name>.<exporter>.certificate.json`` says it passed."""
        if not self.exporter.capabilities.controller_path:
            pytest.skip(f"{self.exporter.name} writes no controller path")
        paths = self._export(trajectory, tmp_path)
        certs = [p for p in paths if p.name.endswith(f".{self.exporter.name}{CERTIFICATE_SUFFIX}")]
        assert len(certs) == 1, (
            f"one certificate '<name>.{self.exporter.name}{CERTIFICATE_SUFFIX}' expected, got {[p.name for p in paths]}"
        )
        doc = json.loads(certs[0].read_text(encoding="utf-8"))
        assert doc.get("passed") is True, f"{certs[0].name} says passed = {doc.get('passed')!r}"
        assert doc.get("exporter") == self.exporter.name, f"{certs[0].name} is of exporter {doc.get('exporter')!r}"
        assert doc["worst_margin"] >= 0, f"{certs[0].name}: worst margin {doc['worst_margin']} < 0 yet passed"
        assert doc["samples_checked"] == trajectory.demo.n, "a certificate checks every demonstrated sample"
        programs = {p.name for p in paths} - {certs[0].name}
        assert doc["files"] and set(doc["files"]) <= programs, (
            f"the certificate names {doc['files']}, written: {sorted(programs)}"
        )
