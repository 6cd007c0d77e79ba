"""A failed input is filed in failed/ with an error.json that names where the input now is."""

from __future__ import annotations

import json
from pathlib import Path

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
