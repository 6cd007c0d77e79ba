"""The job-file key ``report``: unset means the command's default (run: no, batch and watch: yes); set, every
command does what it says, and ``config check`` shows it only where a file sets it."""

from __future__ import annotations

from pathlib import Path

import pytest

from emgpost.app import cli

from ..conftest import EXAMPLE, short_csv


@pytest.mark.parametrize(("text", "written"), [("", False), ("report = true\n", True), ("report = false\n", False)])
def test_run_follows_the_job_files_report(text: str, written: bool, tmp_path: Path) -> None:
    job = tmp_path / "job.toml"
    job.write_text(text)
    out = tmp_path / "o"
    assert cli.main(["run", str(EXAMPLE), "--config", str(job), "--out", str(out), "-q"]) == 0
    assert (out / "report.html").is_file() is written


@pytest.mark.parametrize(("text", "written"), [("", True), ("report = true\n", True), ("report = false\n", False)])
def test_batch_follows_the_job_files_report(text: str, written: bool, tmp_path: Path) -> None:
    src = tmp_path / "in"
    src.mkdir()
    short_csv(src / "a.csv", 3)
    job = tmp_path / "job.toml"
    job.write_text(text)
    assert cli.main(["batch", str(src), "--config", str(job), "--out", str(tmp_path / "out"), "-j", "1"]) == 0
    assert (tmp_path / "out" / "a" / "report.html").is_file() is written


def test_config_check_shows_report_only_where_a_file_sets_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    plain, explicit = tmp_path / "plain.toml", tmp_path / "explicit.toml"
    plain.write_text("rho_min = 0.001\n")
    explicit.write_text("report = false\n")
    assert cli.main(["config", "check", str(plain)]) == 0
    assert not [line for line in capsys.readouterr().out.splitlines() if line.strip().startswith("report")]
    assert cli.main(["config", "check", str(explicit)]) == 0
    assert "report = false" in capsys.readouterr().out
