"""The command line's common options: every command takes -v, -vv and -q, and they change what is logged."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from emgpost.app import cli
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


@pytest.mark.parametrize(
    ("args", "kind", "file", "line"),
    [
        (["run", "{tmp}/nosuch.csv", "--out", "{tmp}/o"], "InputError", "{tmp}/nosuch.csv", None),
        (["run", "{tmp}/semi.csv", "--out", "{tmp}/o"], "InputError", "{tmp}/semi.csv", 2),
        (["run", "{tmp}/semi.csv", "--out", "{tmp}/o", "-e", "krll"], "BackendNotFound", None, None),
        (["batch", "{tmp}", "--out", "{tmp}/b", "--bogus"], "NoSuchOption", None, None),
    ],
)
def test_json_errors_are_one_object_on_stdout(
    args: list[str], kind: str, file: str | None, line: int | None, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "semi.csv").write_text("t;x;y;z\n0;0,1;0;0\n")
    given = [a.replace("{tmp}", str(tmp_path)) for a in args]
    rc = cli.main([*given, "--json"])
    out, err = capsys.readouterr()
    (record,) = [json.loads(x) for x in out.splitlines()]  # one object, and nothing else on stdout
    assert rc == 2 and record["exit_code"] == 2 and record["type"] == kind
    assert record["file"] == (file.replace("{tmp}", str(tmp_path)) if file else None)
    assert record.get("line") == line
    assert err.strip() == f"Error: {record['error']}"  # the same line a person reads
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("columns", [80, 100, 160])
def test_backends_is_a_table_that_fits_the_terminal(
    columns: int, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setenv("COLUMNS", str(columns))
    assert cli.main(["backends"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert max(map(len, lines)) <= columns
    header = lines[0].split()
    assert header == ["kind", "name", "from", "capabilities"]
    text = " ".join(" ".join(line.split()) for line in lines)
    for name in ("csv", "clarabel", "piqp", "proxsuite", "krl", "panda"):  # nothing cut off by the wrapping
        assert f" {name} " in text


@pytest.mark.parametrize(
    ("flags", "search", "rounds"), [([], False, False), (["-v"], True, False), (["-vv"], True, True)]
)
def test_verbosity_adds_the_search_and_solver_details_on_a_pipe(
    flags: list[str], search: bool, rounds: bool, tmp_path: Path
) -> None:
    import subprocess
    import sys

    from ..conftest import EXAMPLE

    res = subprocess.run(
        [sys.executable, "-m", "emgpost", "run", str(EXAMPLE), "--out", str(tmp_path / "o"), "-c", "ball", *flags],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert res.returncode == 0, res.stderr
    assert ("N tried (worst margin mm):" in res.stderr) is search
    assert ("working-set solve:" in res.stderr) is search
    assert ("round 1:" in res.stderr) is rounds
