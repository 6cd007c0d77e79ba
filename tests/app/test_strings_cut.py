"""A long string from an input is cut, marked as cut, in every output and message."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from emgpost.app import cli, service
from emgpost.export.escape import MAX_RUN, MAX_TEXT, cut, cut_runs, cut_strings
from emgpost.job import JobOptions
from emgpost.jobs import config
from emgpost.jobs.plugins import Host

from ..conftest import EXAMPLE

BIG = 10_000_000


def _csv_with(tmp_path: Path, name: str, how: str) -> Path:
    lines = EXAMPLE.read_text().splitlines()
    head = next(i for i, line in enumerate(lines) if line and not line.startswith("#"))
    if how == "extra":  # an extra column with a 10 MB name: read, and named in the manifest
        lines[head] += "," + "q" * BIG
        lines[head + 1 :] = [f"{line},0" if line and not line.startswith("#") else line for line in lines[head + 1 :]]
    else:  # the x column misnamed with 10 MB: the error quotes it
        lines[head] = lines[head].replace("x", "X" + "q" * BIG, 1)
    p = tmp_path / name
    p.write_text("\n".join(lines) + "\n")
    return p


def test_cut_marks_what_it_cut() -> None:
    assert cut("abc") == "abc"
    c = cut("x" * 10_000)
    assert len(c) == MAX_TEXT and c.endswith("…[cut: 10000 characters]")
    assert cut_runs("file.csv: bad " + "y" * 5000 + " rename it").startswith("file.csv: bad ")
    assert cut_runs("file.csv: bad " + "y" * 5000 + " rename it").endswith(" rename it")
    assert len(cut_runs("a " + "y" * 5000)) == 2 + MAX_RUN
    assert cut_strings({"k" * 5000: ["v" * 5000, 1]}) == {cut("k" * 5000): [cut("v" * 5000), 1]}


def test_a_10_mb_column_name_stays_out_of_the_manifest(tmp_path: Path) -> None:
    src = _csv_with(tmp_path, "extra.csv", "extra")
    assert cli.main(["run", str(src), "--out", str(tmp_path / "o"), "-q", "-e", "spline-json"]) == 0
    for f in (tmp_path / "o").iterdir():
        assert f.stat().st_size < 200_000, f
    text = (tmp_path / "o" / "manifest.json").read_text()
    assert f"[cut: {BIG} characters]" in text
    json.loads(text)


def test_a_10_mb_name_in_an_error_is_cut_and_the_line_keeps_the_file_and_the_fix(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    src = _csv_with(tmp_path, "named.csv", "missing")
    assert cli.main(["run", str(src), "--out", str(tmp_path / "o"), "-q"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and len(err[0]) < 8 * MAX_RUN, len(err[0])
    assert "named.csv" in err[0] and "characters]" in err[0] and "[cut: 1000000" in err[0]


def test_the_watch_log_and_error_file_stay_small(tmp_path: Path, host: Host) -> None:
    inbox, outbox, log = tmp_path / "in", tmp_path / "out", tmp_path / "log.jsonl"
    inbox.mkdir()
    _csv_with(inbox, "named.csv", "missing")
    cfg = config.JobConfig(options=JobOptions(exporters=("spline-json",), report=False))
    with log.open("w") as fh:
        s = service.Service(inbox, outbox, cfg, host, settle=0.0, log=fh)
        try:
            s.poll_once()
            s.poll_once()
        finally:
            s.close()
    assert log.stat().st_size < 50_000
    failed = [json.loads(line) for line in log.read_text().splitlines() if '"failed"' in line]
    assert failed and "[cut:" in failed[0]["error"]["message"]
    assert (inbox / "failed" / "named.csv.error.json").stat().st_size < 50_000
