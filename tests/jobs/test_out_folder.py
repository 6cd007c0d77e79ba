"""--out: a new, empty or emgpost-written folder, replaced whole, so no program of another demo stays beside a manifest."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from emgpost.app import cli

from ..conftest import EXAMPLE


def _run(src: Path, out: Path, *args: str) -> int:
    return cli.main(["run", str(src), "-o", str(out), "-q", *args])


def test_a_reused_out_keeps_nothing_of_the_earlier_job(tmp_path: Path) -> None:
    a, b = tmp_path / "A.csv", tmp_path / "B.csv"
    shutil.copy(EXAMPLE, a)
    shutil.copy(EXAMPLE, b)
    out = tmp_path / "out"
    assert _run(a, out, "-e", "krl,samples-csv") == 0
    assert {p.name for p in out.iterdir()} >= {"A.src", "A.dat", "A.krl.certificate.json"}
    assert _run(b, out, "-e", "rapid") == 0
    names = {p.name for p in out.iterdir()}
    assert names == {"B.mod", "B.rapid.certificate.json", "manifest.json"}  # A's .src/.dat are gone
    m = json.loads((out / "manifest.json").read_text())
    assert m["input"]["name"] == "B.csv" and {o["path"] for o in m["outputs"]} == names - {"manifest.json"}
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no staging or old folder left


def test_a_folder_emgpost_did_not_write_is_refused_unless_forced(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("the integrator's own file\n")
    assert _run(EXAMPLE, out) == 2
    err = capsys.readouterr().err
    assert "is not empty and holds no emgpost manifest.json" in err and "--force" in err and "Traceback" not in err
    assert (out / "notes.txt").read_text() == "the integrator's own file\n" and len(list(out.iterdir())) == 1
    assert _run(EXAMPLE, out, "--force") == 0
    assert not (out / "notes.txt").exists() and (out / "manifest.json").exists()


def test_an_empty_folder_is_used(tmp_path: Path) -> None:
    out = tmp_path / "empty"
    out.mkdir()
    assert _run(EXAMPLE, out) == 0 and (out / "manifest.json").exists()


def test_the_input_inside_out_is_never_replaced(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "o"
    out.mkdir()
    src = out / "demo.csv"
    shutil.copy(EXAMPLE, src)
    assert _run(src, out, "--force") == 2
    assert "is inside the output folder" in capsys.readouterr().err and src.read_bytes() == EXAMPLE.read_bytes()


def test_a_failed_job_leaves_the_earlier_output_intact(tmp_path: Path) -> None:
    out = tmp_path / "o"
    assert _run(EXAMPLE, out) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    assert _run(EXAMPLE, out, "--rho-min", "0.03") == 2  # rho_min > rho_max: refused before anything is written
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


@pytest.mark.parametrize("kind", ["fifo", "devzero-link"])
def test_run_on_a_fifo_or_device_fails_at_once(kind: str, tmp_path: Path) -> None:
    import os
    import subprocess
    import sys

    src = tmp_path / "demo.csv"
    if kind == "fifo":
        os.mkfifo(src)
    else:
        src.symlink_to("/dev/zero")
    r = subprocess.run(
        [sys.executable, "-m", "emgpost.app.cli", "run", str(src), "-o", str(tmp_path / "o"), "-q"],
        capture_output=True,
        text=True,
        timeout=60,
    )  # a hang fails the test instead of CI
    assert r.returncode == 2 and "not a file" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "o").exists()


def test_files_flushed_together_are_complete_when_the_block_ends(tmp_path: Path) -> None:
    """Inside synced_together the fsyncs run in threads; when the block ends every file is there, whole, under
    its own name, and no temporary file is left."""
    from emgpost import atomic

    data = {f"f{i}.bin": bytes([i]) * (1000 + 250_000 * i) for i in range(4)}
    with atomic.synced_together():
        for name, blob in data.items():
            atomic.write_bytes(tmp_path / name, blob)
        atomic.write_text(tmp_path / "t.json", "{}\n")
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([*data, "t.json"])
    for name, blob in data.items():
        assert (tmp_path / name).read_bytes() == blob


def test_an_error_inside_synced_together_is_the_one_raised(tmp_path: Path) -> None:
    from emgpost import atomic

    with pytest.raises(ZeroDivisionError), atomic.synced_together():
        atomic.write_text(tmp_path / "a.txt", "a")
        with atomic.atomic_open(tmp_path / "b.txt") as fh:
            fh.write("partial")
            _ = 1 / 0
    assert [p.name for p in tmp_path.iterdir()] == ["a.txt"]  # b.txt's temporary file removed, never renamed
