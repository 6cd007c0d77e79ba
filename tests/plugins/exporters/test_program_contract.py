"""The program-exporter contract on every program exporter written on the base, and a third party's.

``tests/doosan`` is a package of its own (``emgpost-doosan``), a Doosan DRL exporter on
``emgpost.export.ProgramExporter``: it writes DRL's points and moves and reads them back, nothing else,
and passes the same contract as the built-in ones.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
import pytest

from emgpost.errors import ExportError, UsageError
from emgpost.export import KRL, RAPID, URSCRIPT, Language, Program, ProgramExporter
from emgpost.export.paths import ProgramPath
from emgpost.jobs import plugins
from emgpost.testing import ProgramExporterContract
from emgpost_robots import Krl, Rapid, UrScript, UrServoj

DOOSAN = Path(__file__).resolve().parents[2] / "doosan"


def _doosan() -> ModuleType:
    """The package as its own distribution would import it (not installed: the host's tests must not see it)."""
    spec = importlib.util.spec_from_file_location(
        "emgpost_doosan", DOOSAN / "emgpost_doosan" / "__init__.py", submodule_search_locations=[]
    )
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("emgpost_doosan", module)
    spec.loader.exec_module(module)
    return module


doosan = _doosan()


class TestKrl(ProgramExporterContract):
    exporter = Krl()


class TestKrlLin(ProgramExporterContract):
    exporter = Krl()
    options = {"motion": "lin"}


class TestRapid(ProgramExporterContract):
    exporter = Rapid()


class TestUrScript(ProgramExporterContract):
    exporter = UrScript()


class TestUrServoj(ProgramExporterContract):
    exporter = UrServoj()


class TestDoosan(ProgramExporterContract):
    exporter = doosan.DrlExporter()


def test_the_fanuc_example_keeps_the_contract(reference_trajectory: Any, tmp_path: Path) -> None:
    """examples/emgpost-fanuc runs the whole class in its own tests; here the certificate's half of it."""
    fanuc = pytest.importorskip("emgpost_fanuc")

    class Fanuc(ProgramExporterContract):
        exporter = fanuc.FanucLsExporter()

    Fanuc().test_a_misprinted_point_is_caught(reference_trajectory, tmp_path)


def test_the_third_party_package_registers_through_the_host() -> None:
    host = plugins.load(entry_points=False, environ={}, modules=[doosan])
    assert isinstance(host.registry.exporters["doosan-drl"], ProgramExporter)
    assert host.registry.exporters["doosan-drl"].language.name == "drl"


def test_the_third_party_package_is_small() -> None:
    """No copied skeleton: the DRL exporter is its syntax and its parser."""
    code = [
        ln for ln in (DOOSAN / "emgpost_doosan" / "__init__.py").read_text().splitlines() if ln.strip() and ln[0] != "#"
    ]
    assert len(code) < 90, len(code)


def test_a_language_reserves_its_words_case_as_it_says() -> None:
    assert KRL.is_reserved("end") and KRL.is_reserved("End") and RAPID.is_reserved("moveL")
    assert URSCRIPT.is_reserved("def") and not URSCRIPT.is_reserved("DEF")
    assert KRL.name_from("END") == "END_" and URSCRIPT.name_from("movep") == "movep_"
    assert not KRL.is_identifier("a" * 25) and KRL.is_identifier("a" * 24)


def test_a_language_keeps_input_text_out_of_code() -> None:
    tp = Language(name="tp", comment="! ", comment_end=" ;", comment_forbidden=";")
    assert tp.comment_line("a;\r\nb") == "! a ??b ;"
    assert RAPID.string('say "hi" \\') == '"say ""hi"" \\\\"'
    assert KRL.comment_line("x\ny") == "; x?y"
    assert URSCRIPT.string('a"b') == '"a\\"b"'


def test_a_third_party_name_is_checked_against_its_own_words(reference_trajectory: Any, tmp_path: Path) -> None:
    """The reserved-word check is the exporter's language's, not guessed from its name."""
    with pytest.raises(UsageError, match="reserved word"):
        doosan.DrlExporter().export(reference_trajectory, tmp_path, {"name": "movel"})
    paths = doosan.DrlExporter().export(reference_trajectory, tmp_path, {"name": "movep"})  # URScript's, not DRL's
    assert (tmp_path / "movep.drl") in paths


class _Liar(ProgramExporter):
    """Its parser returns the planned points, not the printed ones: the contract's misprint test must fail it."""

    name = "liar"
    language = URSCRIPT
    capabilities = doosan.DrlExporter.capabilities

    def write(self, program: Program) -> dict[str, str]:
        rows = [",".join(f"{v:.6f}" for v in p) for p in program.points]
        return {f"{program.name}.txt": "\n".join(["# units: m", *rows]) + "\n"}

    def parse(self, texts: Any, program: Program) -> ProgramPath:
        vp = program.via()
        return ProgramPath(model="blended-lines", points=vp.points, index=vp.index, blend=np.zeros(vp.kept))


def test_the_contract_catches_a_parser_that_reads_nothing(reference_trajectory: Any, tmp_path: Path) -> None:
    class Liar(ProgramExporterContract):
        exporter = _Liar()

    with pytest.raises(pytest.fail.Exception, match="DID NOT RAISE"):
        Liar().test_a_misprinted_point_is_caught(reference_trajectory, tmp_path)


def test_a_misprint_is_refused_by_the_built_in_certificate(reference_trajectory: Any, tmp_path: Path) -> None:
    exporter = Rapid()
    program = exporter.plan(reference_trajectory, {}, exporter.common_options(reference_trajectory, {}))
    texts = exporter.write(program.moved(1, np.array([0.0, 0.0, 0.05])))
    with pytest.raises(ExportError, match="sample .* outside its tolerance"):
        exporter.certify(program, tmp_path, texts)
