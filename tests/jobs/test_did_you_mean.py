"""One "did you mean" for every name a user types: plugins, reader and solver options, job-file keys, robots."""

from __future__ import annotations

from pathlib import Path

import pytest

from emgpost.app import cli
from emgpost.errors import close_names, did_you_mean

from ..conftest import EXAMPLE


@pytest.mark.parametrize(
    ("typed", "choices", "meant"),
    [
        ("export", ["report", "exporters", "rho_min"], ["exporters"]),  # the beginning of a key beats a look-alike
        ("krll", ["krl", "rapid", "urscript"], ["krl"]),
        ("cylnder", ["cylinder", "box", "ball"], ["cylinder"]),
        ("zzz", ["krl", "rapid"], []),
        ("ex", ["exporters", "exact"], []),  # two letters begin too much to be a guess
    ],
)
def test_close_names(typed: str, choices: list[str], meant: list[str]) -> None:
    assert close_names(typed, choices) == meant
    assert did_you_mean(typed, choices) == (f" (did you mean {meant[0]!r}?)" if meant else "")


def test_a_job_file_names_every_unknown_key_at_once(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    job = tmp_path / "job.toml"
    job.write_text('export = ["krl"]\nrho_mn = 0.001\n[emg]\nmain = 3\n')
    assert cli.main(["run", str(EXAMPLE), "--config", str(job), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and not (tmp_path / "o").exists()
    for part in (
        "unknown key 'export' (did you mean 'exporters'?)",
        "unknown key 'rho_mn' (did you mean 'rho_min'?)",
        "unknown key 'emg.main' in [emg] (did you mean 'mains'?)",
        "valid keys in [emg]: ",
    ):
        assert part in err, err


@pytest.mark.parametrize(
    ("args", "meant"),
    [
        (["-e", "krll"], "did you mean 'krl'?"),
        (["-c", "cylnder"], "did you mean 'cylinder'?"),
        (["--solver", "clarabl"], "did you mean 'clarabel'?"),
        (["--reader-option", "emgg=x.csv"], "did you mean 'emg'?"),
        (["--robot", "pand"], "did you mean 'panda'?"),
    ],
)
def test_every_name_on_the_command_line_gets_its_guess(
    args: list[str], meant: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert cli.main(["run", str(EXAMPLE), "--out", str(tmp_path / "o"), "-q", *args]) == 2
    err = capsys.readouterr().err
    assert meant in err and len(err.strip().splitlines()) == 1, err
