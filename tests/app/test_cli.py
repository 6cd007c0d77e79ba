"""The command line's common options: every command takes -v, -vv and -q, and they change what is logged."""

from __future__ import annotations

from pathlib import Path

import pytest

from emgpost.testing.bagfixtures import write_demo
from emgpost.testing.synth import experiment1_demo


def _commands() -> list[list[str]]:
    import click

    from emgpost.app import cli

    cli.main(["--help"])  # registers plugin commands and the verbosity options, as every invocation does
    out = []

    def walk(group: click.Group, path: list[str]) -> None:
        for name, cmd in group.commands.items():
            out.append([*path, name])
            if isinstance(cmd, click.Group):
                walk(cmd, [*path, name])

    walk(cli.cli, [])
    return out


def test_every_command_takes_verbose_and_quiet(capsys: pytest.CaptureFixture[str]) -> None:
    from emgpost.app import cli

    cmds = _commands()
    assert {"run", "batch", "watch", "plugins", "backends", "config"} <= {c[0] for c in cmds}
    for cmd in cmds:
        for flag in ("-v", "-vv", "-q", "--verbose", "--quiet"):
            assert cli.main([*cmd, flag, "--help"]) == 0, (cmd, flag, capsys.readouterr())
    capsys.readouterr()


def test_verbosity_changes_what_is_logged(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A bag with no σ: -q hides the note lines of the stiffness stage and the progress; -v adds emgpost's INFO messages."""
    import logging

    from emgpost.app import cli

    bag = write_demo(experiment1_demo(duration=3.0, rate=50.0, seed=1), tmp_path / "n.bag", "ros1", sigma_type="none")
    args = ["run", str(bag), "--reader-option", "constant_sigma=0.5"]
    assert cli.main([*args, "--out", str(tmp_path / "a"), "-q"]) == 0
    quiet = capsys.readouterr()
    assert quiet.err == "" and "(verified)" in quiet.out
    logging.getLogger("emgpost.test").info("an info line")  # nothing shown at the default level
    assert capsys.readouterr().err == ""
    assert cli.main(["plugins", "-v"]) == 0
    assert logging.getLogger("emgpost").getEffectiveLevel() == logging.INFO
    assert cli.main(["plugins", "-vv"]) == 0 and logging.getLogger("emgpost").getEffectiveLevel() == logging.DEBUG
    assert cli.main(["plugins"]) == 0 and logging.getLogger("emgpost").getEffectiveLevel() == logging.WARNING
    capsys.readouterr()
