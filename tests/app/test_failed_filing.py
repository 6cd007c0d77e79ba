"""A failed input is filed in failed/ with an error.json that names where the input now is."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from emgpost import atomic
from emgpost.app import inbox


def test_error_json_names_the_input_where_it_now_lies(tmp_path: Path) -> None:
    processing, failed = tmp_path / "processing", tmp_path / "failed"
    processing.mkdir()
    failed.mkdir()
    bad, emg = processing / "bad.csv", processing / "bad.emg.csv"
    bad.write_text("t,x\n0,0\n")
    emg.write_text("t,emg0\n0,0\n")
    doc = {"type": "InputError", "message": f"{bad}, line 1: missing column(s) y; companion {emg}", "plugin": "csv"}
    target = inbox.file_failed([bad, emg], failed, doc, None)
    assert target == failed / "bad.csv" and target.read_text() == "t,x\n0,0\n" and (failed / "bad.emg.csv").is_file()
    err = json.loads((failed / "bad.csv.error.json").read_text())
    assert err["file"] == str(failed / "bad.csv")
    assert err["message"] == f"{failed / 'bad.csv'}, line 1: missing column(s) y; companion {failed / 'bad.emg.csv'}"
    assert str(processing) not in json.dumps(err)
    assert not list(processing.iterdir())


def test_a_vanished_input_files_nothing(tmp_path: Path) -> None:
    (tmp_path / "failed").mkdir()
    gone = tmp_path / "processing" / "gone.csv"
    assert inbox.file_failed([gone], tmp_path / "failed", {"message": str(gone)}, None) is None
    assert not list((tmp_path / "failed").iterdir())


def _neighbour_takes_the_temporary(monkeypatch: pytest.MonkeyPatch, times: int) -> list[Path]:
    """atomic.write_text as it fails when a neighbour deletes its temporary before the rename, ``times`` times."""
    real, calls = atomic.write_text, []

    def write_text(path: Path, text: str) -> None:
        calls.append(path)
        if len(calls) <= times:
            raise FileNotFoundError(2, "No such file or directory", f"{path}.part")
        real(path, text)

    monkeypatch.setattr(atomic, "write_text", write_text)
    return calls


@pytest.mark.parametrize("times", [1, 4])
def test_error_json_is_written_again_when_a_neighbour_takes_its_temporary(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, times: int
) -> None:
    (tmp_path / "processing").mkdir()
    bad = tmp_path / "processing" / "bad.csv"
    bad.write_text("t,x\n")
    calls = _neighbour_takes_the_temporary(monkeypatch, times)
    target = inbox.file_failed([bad], tmp_path / "failed", {"message": "bad"}, None)
    assert target == tmp_path / "failed" / "bad.csv" and len(calls) == times + 1
    assert json.loads((tmp_path / "failed" / "bad.csv.error.json").read_text())["message"] == "bad"


def test_a_neighbour_who_always_wins_costs_the_error_json_not_the_service(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    (tmp_path / "processing").mkdir()
    bad = tmp_path / "processing" / "bad.csv"
    bad.write_text("t,x\n")
    _neighbour_takes_the_temporary(monkeypatch, 99)
    assert inbox.file_failed([bad], tmp_path / "failed", {"message": "bad"}, None) == tmp_path / "failed" / "bad.csv"
    assert not (tmp_path / "failed" / "bad.csv.error.json").exists()
