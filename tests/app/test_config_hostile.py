"""Job files that are hostile or broken give one line and exit 2 on every command."""

from __future__ import annotations

from pathlib import Path

import pytest

from emgpost.app import cli
from emgpost.jobs import config
from emgpost.options import MAX_NAMES
from emgpost.testing.synth import experiment1_demo, write_csv

CASES = {
    "nested-arrays": ("a = " + "[" * 5000 + "1" + "]" * 5000 + "\n").encode(),
    "nested-tables": ("x = " + "{a = " * 3000 + "1" + "}" * 3000 + "\n").encode(),
    "nested-40": ("a = " + "[" * 40 + "1" + "]" * 40 + "\n").encode(),
    "latin-1-comment": b"# caf\xe9 au lait\nrho_min = 0.004\n",
    "huge": b'exporters = ["samples-csv"' + b', "samples-csv"' * 80_000 + b"]\n",
    "too-many-exporters": ("exporters = [" + ", ".join(f'"e{k}"' for k in range(MAX_NAMES + 1)) + "]\n").encode(),
}
MESSAGES = {
    "nested-arrays": "nested more than",
    "nested-tables": "nested more than",
    "nested-40": "nested more than",
    "latin-1-comment": "line 1: byte 0xe9 is not UTF-8",
    "huge": "bytes is refused",
    "too-many-exporters": f"at most {MAX_NAMES}",
}


@pytest.fixture(scope="module")
def demo(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("in")
    write_csv(experiment1_demo(duration=2.0, rate=50.0, seed=1), d / "d.csv")
    return d


@pytest.mark.parametrize("case", sorted(CASES))
@pytest.mark.parametrize("command", ["config", "run", "batch", "watch"])
def test_a_broken_job_file_is_one_line_and_exit_2(
    case: str, command: str, tmp_path: Path, demo: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    job = tmp_path / "job.toml"
    job.write_bytes(CASES[case])
    argv = {
        "config": ["config", "check", str(job)],
        "run": ["run", str(demo / "d.csv"), "--out", str(tmp_path / "o"), "--config", str(job)],
        "batch": ["batch", str(demo), "--out", str(tmp_path / "o"), "--config", str(job)],
        "watch": ["watch", str(tmp_path / "inbox"), "--out", str(tmp_path / "o"), "--config", str(job)],
    }[command]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith("emgpost:")]
    assert len(lines) == 1 and "Traceback" not in err and "Internal error" not in err, err
    assert str(job) in lines[0] and MESSAGES[case] in lines[0], lines[0]
    assert not (tmp_path / "o").exists() or not any((tmp_path / "o").iterdir())


def test_names_are_taken_once_in_the_order_given(tmp_path: Path) -> None:
    job = tmp_path / "job.toml"
    job.write_text('exporters = ["samples-csv", "spline-json", "samples-csv"]\n')
    assert config.load(job).options.exporters == ("samples-csv", "spline-json")


def test_a_deep_but_legal_job_file_still_loads(tmp_path: Path) -> None:
    job = tmp_path / "job.toml"
    job.write_text("[export_options.krl]\nmotion = 'lin'\n[emg]\nmains = 60\n")
    assert config.load(job).options.export_options["krl"]["motion"] == "lin"
