"""The entry points and versions read without importlib.metadata are importlib.metadata's, in its order."""

from __future__ import annotations

import importlib.metadata as md
import sys
import zipfile
from pathlib import Path

import pytest

from emgpost import contracts
from emgpost.jobs import entrypoints, plugins


def _rows(eps: list[object]) -> list[tuple[str, str, str, str | None]]:
    def where(ep: object) -> str | None:
        dist = getattr(ep, "dist", None)
        path = getattr(dist, "_path", None)
        return None if path is None else str(Path(path).resolve())

    return [(ep.name, ep.value, ep.group, where(ep)) for ep in eps]  # type: ignore[attr-defined]


@pytest.mark.parametrize("group", [plugins.GROUP, "console_scripts", "pytest11", "no-such-group"])
def test_a_group_reads_as_importlib_metadata_reads_it(group: str) -> None:
    assert _rows(entrypoints.select(group)) == _rows(list(md.entry_points(group=group)))


def test_versions_are_importlib_metadata_versions() -> None:
    for name in ("emgpost", "click", "numpy", "emgpost-fanuc", "EMGPOST_FANUC"):
        assert entrypoints.version(name) == md.version(name), name
    with pytest.raises(md.PackageNotFoundError):
        entrypoints.version("emgpost-no-such-distribution")


def _dist(folder: Path, name: str, version: str, eps: str) -> Path:
    info = folder / f"{name.replace('-', '_')}-{version}.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: {version}\n\nabout\n", "utf-8")
    (info / "entry_points.txt").write_text(eps, encoding="utf-8")
    return info


def test_the_first_distribution_of_a_name_on_sys_path_wins(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    text = "# a comment\n[emgpost]\n one = pkg_one : thing.attr \n\n[other]\nx = y\n"
    _dist(tmp_path / "a", "emgpost-probe", "2.0", text)
    _dist(tmp_path / "b", "emgpost_probe", "1.0", "[emgpost]\nold = pkg_old\n")
    monkeypatch.setattr(sys, "path", [str(tmp_path / "a"), str(tmp_path / "b"), *sys.path])
    got = [(e.name, e.value) for e in entrypoints.select(plugins.GROUP) if e.name in ("one", "old")]
    assert got == [("one", "pkg_one : thing.attr")]
    assert _rows(entrypoints.select(plugins.GROUP)) == _rows(list(md.entry_points(group=plugins.GROUP)))
    assert entrypoints.version("emgpost.probe") == md.version("emgpost.probe") == "2.0"


def test_a_zip_on_sys_path_is_left_to_importlib_metadata(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    archive = tmp_path / "plugins.zip"
    with zipfile.ZipFile(archive, "w") as zf:
        zf.writestr("zipped_probe-3.0.dist-info/METADATA", "Metadata-Version: 2.1\nName: zipped-probe\nVersion: 3.0\n")
        zf.writestr("zipped_probe-3.0.dist-info/entry_points.txt", "[emgpost]\nzipped = zipped_probe\n")
    monkeypatch.setattr(sys, "path", [*sys.path, str(archive)])
    assert ("zipped", "zipped_probe") in [(e.name, e.value) for e in entrypoints.select(plugins.GROUP)]
    assert entrypoints.version("zipped-probe") == "3.0"


def test_an_entry_point_loads_its_module_or_attribute() -> None:
    ep = entrypoints.EntryPoint(name="x", value="emgpost.jobs.plugins:Registry.get", group=plugins.GROUP)
    assert ep.load() is plugins.Registry.get
    assert entrypoints.EntryPoint(name="y", value="emgpost.jobs.plugins", group=plugins.GROUP).load() is plugins


def test_the_registry_has_one_table_per_kind_in_the_contracts_order() -> None:
    assert list(plugins.Registry().objects) == list(contracts.KINDS)


def test_the_manager_finds_the_hooks_pluggy_finds_on_every_plugin_module() -> None:
    """Its quick answer for a module's unmarked attributes changes nothing pluggy would find."""
    import types

    import pluggy

    from emgpost import hookimpl, lazy

    @hookimpl(specname="register_solvers")
    def named_otherwise(register: object) -> None:
        pass

    extra = types.ModuleType("emgpost_probe_hooks")
    extra.named_otherwise = named_otherwise  # type: ignore[attr-defined]
    extra.as_static = staticmethod(hookimpl(lambda register: None))  # type: ignore[attr-defined]
    extra.plain = lambda register: None  # type: ignore[attr-defined]
    extra.stub = lazy.module("emgpost_no_such_module_probe")  # type: ignore[attr-defined]  # touched, it would raise
    ours, theirs = plugins.Manager(plugins.GROUP), pluggy.PluginManager(plugins.GROUP)
    modules = [ep.load() for ep in entrypoints.select(plugins.GROUP)] + [extra]
    for mod in modules:
        for name in dir(mod):
            assert ours.parse_hookimpl_opts(mod, name) == theirs.parse_hookimpl_opts(mod, name), (mod, name)
    assert ours.parse_hookimpl_opts(extra, "named_otherwise") is not None
    assert ours.parse_hookimpl_opts(extra, "stub") is None and "emgpost_no_such_module_probe" not in sys.modules


def test_first_party_commands_lists_the_host_plugins_that_add_commands() -> None:
    """The command list skips the host's own plugins but those listed: the list must be the truth."""
    manager = plugins.Manager(plugins.GROUP)
    found = set()
    for ep in entrypoints.select(plugins.GROUP):
        if ep.dist is not None and plugins._name_version(ep.dist)[0] == plugins.HOST_DISTRIBUTION:
            module = ep.load()
            if any(
                (manager.parse_hookimpl_opts(module, n) or {}).get("specname", n) == "register_commands"
                for n in dir(module)
            ):
                found.add(ep.name)
    assert found == set(plugins.FIRST_PARTY_COMMANDS)


def test_a_third_party_command_is_listed_and_runs(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import types

    import click

    from emgpost import hookimpl
    from emgpost.app import cli

    @hookimpl
    def register_commands(cli: click.Group) -> None:
        @cli.command(name="hello-ep-test")
        def hello() -> None:
            """Say hello from a plugin found by its entry point."""
            click.echo("hello from an entry point")

    module = types.ModuleType("emgpost_probe_commands")
    module.register_commands = register_commands  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "emgpost_probe_commands", module)
    real = entrypoints.select(plugins.GROUP)
    probe = entrypoints.EntryPoint(name="probe-commands", value="emgpost_probe_commands", group=plugins.GROUP)
    monkeypatch.setattr(plugins.entrypoints, "select", lambda group: [*real, probe])
    cli.reset_host()
    try:
        assert cli.main(["--help"]) == 0
        assert "hello-ep-test" in capsys.readouterr().out
        assert cli.main(["hello-ep-test"]) == 0
        assert "hello from an entry point" in capsys.readouterr().out
    finally:
        cli.cli.commands.pop("hello-ep-test", None)
        cli.reset_host()


def test_sys_path_is_walked_once_until_a_distribution_comes_or_goes(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The host's entry points and the manifest's versions share one listing; an install or removal is seen."""
    monkeypatch.setattr(sys, "path", [str(tmp_path), *sys.path])
    first = entrypoints._walk()
    assert entrypoints.version("emgpost") == md.version("emgpost")
    assert entrypoints._walk() is first  # the same listing, not walked again
    with pytest.raises(md.PackageNotFoundError):
        entrypoints.version("emgpost-late-probe")
    info = _dist(tmp_path, "emgpost-late-probe", "4.0", "[emgpost]\nlate = late_probe\n")
    assert entrypoints.version("emgpost-late-probe") == md.version("emgpost-late-probe") == "4.0"
    assert ("late", "late_probe") in [(e.name, e.value) for e in entrypoints.select(plugins.GROUP)]
    for f in info.iterdir():
        f.unlink()
    info.rmdir()
    with pytest.raises(md.PackageNotFoundError):
        entrypoints.version("emgpost-late-probe")
