"""The plugin host: loading, validation, broken plugins, control, listing, hooks."""

from __future__ import annotations

import importlib.metadata as md
import inspect
import json
import sys
import types
from pathlib import Path

import pytest

from emgpost import hookimpl, hookspecs
from emgpost.app import cli
from emgpost.jobs import pipeline, plugins
from emgpost.types import SolverCapabilities

from ..conftest import EXAMPLE

FIRST_PARTY = {"csv", "mappers", "constraints", "clarabel", "piqp", "proxsuite", "spline"}


def test_first_party_plugins_load_through_entry_points(host: plugins.Host) -> None:
    infos = host.registry.plugins
    assert set(infos) >= FIRST_PARTY
    for name in FIRST_PARTY:
        assert infos[name].status == "loaded" and not infos[name].errors
        assert infos[name].distribution == "emgpost" and infos[name].version
    assert {"box", "ball", "cylinder"} <= set(host.registry.constraint_sets)
    assert {"clarabel", "piqp", "proxsuite"} <= set(host.registry.solvers)
    assert host.registry.origin[("solver", "piqp")] == "piqp"


# -- broken plugins, through fake entry points -------------------------------------


class _NoSolve:
    name = "nosolve"
    capabilities = SolverCapabilities(cones=frozenset({"nonneg"}))


def _module(name: str, **attrs: object) -> types.ModuleType:
    mod = types.ModuleType(name)
    for k, v in attrs.items():
        setattr(mod, k, v)
    return mod


@pytest.fixture
def fake_entry_points(monkeypatch: pytest.MonkeyPatch):
    """Install the real entry points plus deliberately broken ones."""

    @hookimpl
    def register_solvers(register):
        register(_NoSolve())

    @hookimpl
    def register_constraint_sets(register):
        from emgpost_constraints import Box

        register(Box())  # "box" is already registered by the first-party plugin

    @hookimpl
    def register_solverz(register):
        pass

    @hookimpl
    def register_exporters(register):
        raise RuntimeError("boom")

    mods = {
        "fake_invalid": _module("fake_invalid", register_solvers=register_solvers),
        "fake_duplicate": _module("fake_duplicate", register_constraint_sets=register_constraint_sets),
        "fake_typo": _module("fake_typo", register_solverz=register_solverz),
        "fake_raises": _module("fake_raises", register_exporters=register_exporters),
    }
    for name, mod in mods.items():
        monkeypatch.setitem(sys.modules, name, mod)
    real = list(md.entry_points(group=plugins.GROUP))
    fakes = [md.EntryPoint(name=n.removeprefix("fake_"), value=n, group=plugins.GROUP) for n in mods]
    fakes.append(md.EntryPoint(name="missing", value="emgpost_no_such_module_xyz", group=plugins.GROUP))

    def select(group: str) -> list[md.EntryPoint]:
        assert group == plugins.GROUP
        return real + fakes

    monkeypatch.setattr(plugins.entrypoints, "select", select)
    return fakes


def test_broken_plugins_are_reported_and_the_rest_work(fake_entry_points: object) -> None:
    host = plugins.load(environ={})
    p = host.registry.plugins
    assert p["missing"].status == "failed" and "could not import emgpost_no_such_module_xyz" in p["missing"].errors[0]
    assert "does not implement SolverBackend (missing: solve)" in p["invalid"].errors[0]
    assert "constraint set 'box' is already registered by plugin 'constraints'" in p["duplicate"].errors[0]
    assert "unknown hook(s) register_solverz" in p["typo"].errors[0]
    assert "register_exporters raised RuntimeError: boom" in p["raises"].errors[0]
    assert {f.name for f in host.registry.failures()} == {"missing", "invalid", "duplicate", "typo", "raises"}
    assert "nosolve" not in host.registry.solvers
    assert {n for n, i in p.items() if i.status == "loaded"} >= FIRST_PARTY
    assert host.registry.origin[("constraint", "box")] == "constraints"


def test_broken_plugin_does_not_stop_the_cli(
    fake_entry_points: object, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    cli.reset_host()
    assert cli.main(["plugins", "--json"]) == 0
    listed = {p["name"]: p for p in json.loads(capsys.readouterr().out)}
    assert listed["missing"]["status"] == "failed" and listed["csv"]["status"] == "loaded"
    assert cli.main(["run", str(EXAMPLE), "-o", str(tmp_path / "o"), "-c", "box", "-s", "piqp", "-q"]) == 0
    err = capsys.readouterr().err
    assert "warning: plugin 'missing'" in err and "Traceback" not in err
    assert (tmp_path / "o" / "manifest.json").exists()
    cli.reset_host()


def test_plugin_control_from_the_environment() -> None:
    only = plugins.load(environ={"EMGPOST_PLUGINS": "csv,piqp"})
    assert set(only.registry.solvers) == {"piqp"} and set(only.registry.readers) == {"csv"}
    assert only.registry.plugins["clarabel"].status == "not-selected"
    blocked = plugins.load(environ={"EMGPOST_BLOCK_PLUGINS": "proxsuite"})
    assert "proxsuite" not in blocked.registry.solvers and blocked.registry.plugins["proxsuite"].status == "blocked"
    none = plugins.load(environ={"EMGPOST_DISABLE_PLUGIN_AUTOLOAD": "1"})
    assert not any(none.registry.objects.values())
    explicit = plugins.load(environ={"EMGPOST_DISABLE_PLUGIN_AUTOLOAD": "1", "EMGPOST_PLUGINS": "clarabel"})
    assert set(explicit.registry.solvers) == {"clarabel"}


def test_explicit_registry_without_entry_points() -> None:
    import emgpost_clarabel
    import emgpost_csv

    host = plugins.load(entry_points=False, environ={}, modules=[emgpost_csv, emgpost_clarabel])
    assert set(host.registry.solvers) == {"clarabel"} and set(host.registry.readers) == {"csv"}


# -- listing ------------------------------------------------------------------------


def test_cli_lists_plugins_and_backends(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["backends", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    items = doc["backends"]
    defaults = {(d["constraints"], d["exact"]): d for d in doc["defaults"]}
    assert defaults[("box", False)]["solver"] == "piqp" and "natively" in defaults[("box", False)]["why"]
    assert defaults[("cylinder", False)]["solver"] == "clarabel"
    by = {(i["kind"], i["name"]): i for i in items}
    assert by[("solver", "clarabel")]["capabilities"]["cones"] == ["nonneg", "soc", "zero"]
    assert by[("solver", "proxsuite")]["capabilities"]["warm_start"] is True
    assert by[("constraint", "cylinder")]["capabilities"]["emits"] == ["nonneg", "soc"]
    assert by[("reader", "csv")]["distribution"] == "emgpost"
    assert cli.main(["backends"]) == 0
    text = capsys.readouterr().out
    assert "cones=nonneg,soc,zero" in text and "piqp" in text and "default solver per constraint set" in text
    assert cli.main(["plugins"]) == 0
    text = capsys.readouterr().out
    assert "constraint:cylinder" in text and "loaded" in text


# -- hooks ----------------------------------------------------------------------------


def test_every_hook_is_documented_and_tested() -> None:
    source = Path(__file__).read_text() + Path(__file__).with_name("test_pipeline.py").read_text()
    for name, fn in inspect.getmembers(hookspecs, inspect.isfunction):
        if not hasattr(fn, "emgpost_spec"):
            continue
        assert fn.__doc__ and len(fn.__doc__) > 40, name
        tested = f"def test_hook_{name}" in source or (
            name in plugins.REGISTRATION_HOOKS and "def test_hook_registration" in source
        )
        assert tested, f"hook {name} has no test_hook_{name}"


def test_hook_register_commands(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    import click

    class Cmd:
        @hookimpl
        def register_commands(self, cli):
            @cli.command(name="hello-test")
            def hello() -> None:
                click.echo("hello from a plugin")

    h = cli.host()
    h.pm.register(Cmd(), name="test-cmd")
    try:
        assert cli.main(["hello-test"]) == 0
        assert "hello from a plugin" in capsys.readouterr().out
    finally:
        h.pm.unregister(name="test-cmd")
        cli.cli.commands.pop("hello-test", None)


def box_job_with(host: plugins.Host, policy: object, src: Path, out: Path) -> pipeline.JobResult:
    """A box-constraint job on ``src`` with the hook implementations of ``policy`` registered for it alone."""
    host.pm.register(policy, name="test-policy")
    try:
        job = pipeline.Job(input=src, out=out, options=pipeline.JobOptions(constraints="box"))
        return pipeline.run(job, host, progress=lambda _m: None)
    finally:
        host.pm.unregister(name="test-policy")


def test_hook_select_solver(host: plugins.Host, tmp_path: Path) -> None:
    class Policy:
        @hookimpl
        def select_solver(self, cones, solvers, options):
            return solvers["proxsuite"]

    res = box_job_with(host, Policy(), EXAMPLE, tmp_path / "o")
    assert res.manifest["solver"]["name"] == "proxsuite"


def test_hook_select_reader(host: plugins.Host, tmp_path: Path) -> None:
    from emgpost_csv import CsvReader

    seen = []

    class Policy:
        @hookimpl
        def select_reader(self, path, readers, options):
            seen.append(path)
            return CsvReader()

    renamed = tmp_path / "demo.dat"
    renamed.write_bytes(EXAMPLE.read_bytes())
    res = box_job_with(host, Policy(), renamed, tmp_path / "o")
    assert seen == [renamed] and res.manifest["input"]["reader"] == "csv"


class _Recorder:
    def __init__(self) -> None:
        self.events: list[tuple[str, object]] = []

    @hookimpl
    def job_started(self, job):
        self.events.append(("started", job.input))

    @hookimpl
    def job_finished(self, job, result):
        self.events.append(("finished", result.manifest["search"]["N"]))

    @hookimpl
    def job_failed(self, job, error):
        self.events.append(("failed", type(error).__name__))


def test_hook_job_started(host: plugins.Host, tmp_path: Path) -> None:
    test_hook_job_finished(host, tmp_path)


def test_hook_job_finished(host: plugins.Host, tmp_path: Path) -> None:
    rec = _Recorder()
    host.pm.register(rec, name="test-recorder")
    try:
        pipeline.run(
            pipeline.Job(input=EXAMPLE, out=tmp_path / "o", options=pipeline.JobOptions(constraints="box")),
            host,
            progress=lambda _m: None,
        )
    finally:
        host.pm.unregister(name="test-recorder")
    assert rec.events[0] == ("started", EXAMPLE) and rec.events[1][0] == "finished" and rec.events[1][1] >= 3


def test_hook_job_failed(host: plugins.Host, tmp_path: Path) -> None:
    rec = _Recorder()
    host.pm.register(rec, name="test-recorder")
    try:
        with pytest.raises(Exception, match="--rho-min"):
            pipeline.run(
                pipeline.Job(input=EXAMPLE, out=tmp_path / "o", options=pipeline.JobOptions(rho_min=0.05)),
                host,
                progress=lambda _m: None,
            )
    finally:
        host.pm.unregister(name="test-recorder")
    assert [e[0] for e in rec.events] == ["started", "failed"] and rec.events[1][1] == "UsageError"
    assert not (tmp_path / "o").exists()


def _registration_examples() -> dict[str, tuple[str, object]]:
    import dataclasses

    import emgpost_robotmodels
    from emgpost_clarabel import ClarabelSolver
    from emgpost_constraints import Box
    from emgpost_csv import CsvReader
    from emgpost_mappers import LinearMapper
    from emgpost_spline import SplineJson

    def renamed(obj: object, name: str) -> object:
        clone = type(type(obj).__name__ + "Copy", (type(obj),), {"name": name})
        return clone()

    return {
        "register_readers": ("reader", renamed(CsvReader(), "csv2")),
        "register_stiffness_mappers": ("mapper", renamed(LinearMapper(), "linear2")),
        "register_constraint_sets": ("constraint", renamed(Box(), "box2")),
        "register_solvers": ("solver", renamed(ClarabelSolver(), "clarabel2")),
        "register_exporters": ("exporter", renamed(SplineJson(), "spline-json2")),
        "register_robots": ("robot", dataclasses.replace(emgpost_robotmodels.MODELS[0], name="panda2")),
    }


@pytest.mark.parametrize("hook", sorted(plugins.REGISTRATION_HOOKS))
def test_hook_registration(hook: str) -> None:
    """Each register_* hook: a plugin's object lands in the registry under its name, with its origin."""
    kind, obj = _registration_examples()[hook]

    def impl(register):
        register(obj)

    impl.__name__ = hook
    mod = _module(f"test_{hook}", **{hook: hookimpl(impl)})
    host = plugins.load(entry_points=False, environ={}, modules=[mod])
    assert host.registry.objects[kind][obj.name] is obj
    assert host.registry.origin[(kind, obj.name)] == f"test_{hook}"
    assert host.registry.plugins[f"test_{hook}"].provides == [f"{kind}:{obj.name}"]


@pytest.mark.parametrize("kind,article", [("exporter", "an exporter"), ("reader", "a reader"), ("solver", "a solver")])
def test_registration_error_reads_as_english(kind: str, article: str) -> None:
    from emgpost.errors import PluginError
    from emgpost.jobs import plugins

    class Nameless:
        name = "Not A Name"

    with pytest.raises(PluginError, match=f"^registered {article} without a valid name"):
        plugins.checked_name(kind, Nameless())


def test_a_pattern_compiled_on_first_use_matches_as_the_compiled_one() -> None:
    """The program exporters' read-back patterns (emgpost.lazy.pattern) find what re.compile's find."""
    import re

    from emgpost import lazy

    source, text = r"(?P<name>pEmg\d+) := \[(-?[\d.]+)\]( fine)?", "pemg1 := [-1.5] FINE\npEmg22 := [3]\nzR1 := [2]"
    for flags in (0, re.I | re.M):
        got, want = lazy.pattern(source, flags), re.compile(source, flags)
        assert [m.groups() for m in got.finditer(text)] == [m.groups() for m in want.finditer(text)]
        assert (got.pattern, got.flags, got.groups) == (want.pattern, want.flags, want.groups)
        assert bool(got.match(text)) == bool(want.match(text)) == bool(flags)
    assert len([*lazy.pattern(source, re.I).finditer(text)]) == 2
