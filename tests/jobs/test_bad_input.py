"""Bad input and bad options: every one exits with status 2 and one message.

Each failing run must
  * exit with status 2 (a user-fixable error),
  * print a message naming the file (and line / column where that applies) or
    the option, and saying what was expected or what the valid choices are,
  * print no Python traceback,
  * leave nothing behind: ``--out`` does not exist and its parent holds no
    ``.staging`` directory or ``.part`` file,
  * leave the input file byte-for-byte unchanged.

The CLI runs in-process through ``emgpost.app.cli.main``; one test runs the
installed ``emgpost`` console script to show a real terminal sees no traceback.
"""

from __future__ import annotations

import re
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from emgpost.app import cli
from emgpost.errors import UsageError
from emgpost.jobs import pipeline

from ..conftest import cli_run

ROOT = Path(__file__).resolve().parents[2]
DEMO = ROOT / "fixtures" / "demo_small.csv"

HEADER = ["t", "x", "y", "z", "sigma"]
COMMENT = "# tiny synthetic demonstration written by tests/jobs/test_bad_input.py"
FIRST_DATA_LINE = 3  # line 1: comment, line 2: header
N_ROWS = 50
FAST = ["--constraints", "box", "--solver", "piqp", "-q"]


def _table(n: int = N_ROWS) -> dict[str, list[str]]:
    """Column name -> formatted values of a smooth, valid demonstration."""
    t = np.arange(n) / 100.0
    cols = {
        "t": t,
        "x": 0.40 + 0.02 * np.sin(2 * np.pi * t),
        "y": -0.10 + 0.02 * np.cos(2 * np.pi * t),
        "z": 0.30 + 0.01 * t,
        "sigma": np.full(n, 0.5),
    }
    return {k: [f"{v:.6f}" for v in vals] for k, vals in cols.items()}


def _csv(table: dict[str, list[str]], header: list[str] | None = None) -> str:
    header = header or list(table)
    n = len(next(iter(table.values())))
    rows = [",".join(table[h][i] for h in header) for i in range(n)]
    return "\n".join([COMMENT, ",".join(header), *rows]) + "\n"


def _line(row: int) -> int:
    """File line number (1-based) of data row ``row`` (0-based)."""
    return FIRST_DATA_LINE + row


def good_csv() -> str:
    return _csv(_table())


def _set(row: int, column: str, value: str) -> str:
    table = _table()
    table[column][row] = value
    return _csv(table)


def _no_y() -> str:  # without z it would be a planar (x, y) demonstration
    return _csv(_table(), ["t", "x", "z", "sigma"])


def _raw_emg() -> str:
    table = _table()
    del table["sigma"]
    for k in range(8):
        table[f"emg{k}"] = ["0.001"] * N_ROWS
    return _csv(table)


def _drop_field(row: int) -> str:
    lines = good_csv().splitlines()
    i = _line(row) - 1
    lines[i] = lines[i].rsplit(",", 1)[0]
    return "\n".join(lines) + "\n"


def _extra_field(row: int) -> str:
    lines = good_csv().splitlines()
    i = _line(row) - 1
    lines[i] += ",7.0"
    return "\n".join(lines) + "\n"


def _first_rows(n: int) -> str:
    return _csv(_table(n))


# id -> (file content, patterns the message must match; "{path}" is the input path)
CSV_CASES: dict[str, tuple[Callable[[], str], list[str]]] = {
    "missing-y": (
        _no_y,
        [
            r"{path}, line 2: missing column\(s\) y;",
            r"expected t \[s\], x y z \[m\] \(or x y\) and sigma",
            r"found: t, x, z, sigma",
        ],
    ),
    "raw-emg-no-sigma": (
        _raw_emg,
        [
            r"{path}: raw sEMG but no MVC calibration",
            r"--mvc-window START:END",
            r"a known --e-max",
        ],
    ),
    "nan": (
        lambda: _set(10, "y", "nan"),
        [
            rf"{{path}}, line {_line(10)}, column 'y': value is nan",
            r"remove or repair those rows",
        ],
    ),
    "inf": (
        lambda: _set(20, "sigma", "inf"),
        [
            rf"{{path}}, line {_line(20)}, column 'sigma': value is inf",
            r"remove or repair those rows",
        ],
    ),
    "minus-inf": (
        lambda: _set(5, "z", "-inf"),
        [
            rf"{{path}}, line {_line(5)}, column 'z': value is -inf",
            r"remove or repair those rows",
        ],
    ),
    "non-numeric": (
        lambda: _set(7, "x", "abc"),
        [
            rf"{{path}}, line {_line(7)}, column 'x': 'abc' is not a number",
        ],
    ),
    "empty-field": (
        lambda: _set(7, "t", ""),
        [
            rf"{{path}}, line {_line(7)}, column 't': '' is not a number",
        ],
    ),
    "too-few-fields": (
        lambda: _drop_field(12),
        [
            rf"{{path}}, line {_line(12)}: 4 field\(s\), the header has 5 \(t,x,y,z,sigma\)",
        ],
    ),
    "too-many-fields": (
        lambda: _extra_field(12),
        [
            rf"{{path}}, line {_line(12)}: 6 field\(s\), the header has 5 \(t,x,y,z,sigma\)",
        ],
    ),
    "decreasing-t": (
        lambda: _set(30, "t", "0.280000"),
        [
            rf"{{path}}, line {_line(30)}: decreasing timestamp t = 0\.28 after t = 0\.29 on line {_line(29)}",
            r"timestamps must strictly increase",
        ],
    ),
    "duplicated-t": (
        lambda: _set(30, "t", "0.290000"),
        [
            rf"{{path}}, line {_line(30)}: duplicated timestamp t = 0\.29 after t = 0\.29 on line {_line(29)}",
            r"timestamps must strictly increase",
        ],
    ),
    "three-rows": (
        lambda: _first_rows(3),
        [
            r"{path}: 3 data row\(s\); a cubic B-spline needs at least 4 samples",
        ],
    ),
    "empty-file": (
        lambda: "",
        [
            r"{path}: no header line; expected columns t,x,y,z,sigma",
        ],
    ),
    "comments-only": (
        lambda: "# nothing here\n\n# still nothing\n",
        [
            r"{path}: no header line; expected columns t,x,y,z,sigma",
        ],
    ),
    "header-only": (
        lambda: f"{COMMENT}\nt,x,y,z,sigma\n",
        [
            r"{path}: 0 data row\(s\); a cubic B-spline needs at least 4 samples",
        ],
    ),
}

# id -> (extra argv, patterns); the input is a valid CSV
OPTION_CASES: dict[str, tuple[list[str], list[str]]] = {
    "rho-min-above-rho-max": (
        ["--rho-min", "0.03", "--rho-max", "0.01"],
        [
            r"--rho-min \(0\.03 m\) is larger than --rho-max \(0\.01 m\); swap them",
        ],
    ),
    "rho-min-zero": (
        ["--rho-min", "0"],
        [r"--rho-min \(rho_min/rho_max\) must be a positive length in metres, got 0\.0"],
    ),
    "rho-min-negative": (
        ["--rho-min", "-0.01"],
        [r"--rho-min \(rho_min/rho_max\) must be a positive length in metres, got -0\.01"],
    ),
    "rho-max-zero": (
        ["--rho-max", "0"],
        [r"--rho-max \(rho_min/rho_max\) must be a positive length in metres, got 0\.0"],
    ),
    "rho-max-negative": (
        ["--rho-max", "-1"],
        [r"--rho-max \(rho_min/rho_max\) must be a positive length in metres, got -1\.0"],
    ),
    "rho-max-nan": (
        ["--rho-max", "nan"],
        [r"--rho-max \(rho_min/rho_max\) must be a positive length in metres, got nan"],
    ),
    "lambda-negative": (["--lambda", "-1"], [r"λ \(--lambda\) must be >= 0, got -1\.0"]),
    "lambda-and-smoothing": (
        ["--lambda", "1e-5", "--smoothing", "0.1"],
        [
            r"give either --lambda \(the paper's λ\) or --smoothing \(duration-invariant μ\), not both",
        ],
    ),
    "unknown-solver": (
        ["--solver", "nosuch"],
        [
            r"no solver named 'nosuch' is installed \(valid choices: [^)]*\bclarabel\b",
            r"\bpiqp\b",
        ],
    ),
    "unknown-constraints": (
        ["--constraints", "nosuch"],
        [
            r"no constraint set named 'nosuch' is installed \(valid choices: [^)]*\bcylinder\b",
            r"\bbox\b",
        ],
    ),
    "unknown-mapper": (
        ["--mapper", "nosuch"],
        [
            r"no stiffness mapper named 'nosuch' is installed \(valid choices: [^)]*\blinear\b",
        ],
    ),
    "unknown-exporter": (
        ["--export", "nosuch"],
        [
            r"no exporter named 'nosuch' is installed \(valid choices: [^)]*\bspline-json\b",
            r"\bsamples-csv\b",
        ],
    ),
    "unknown-reader": (
        ["--reader", "nosuch"],
        [
            r"no reader named 'nosuch' is installed \(valid choices: [^)]*\bcsv\b",
        ],
    ),
    "exact-inscribed-ball-piqp": (
        ["--exact", "--cones", "inscribed", "--constraints", "ball", "--solver", "piqp"],
        [
            r"--exact refuses the inscribed-polytope approximation that --cones inscribed asks for",
        ],
    ),
    "cylinder-n-start-2": (
        ["--constraints", "cylinder", "--n-start", "2"],
        [
            r"--n-start must be at least 3, got 2",
        ],
    ),
    "epsilon-scale-above-1-needs-allow-loosen": (
        ["--constraint-option", "epsilon_scale=1.5"],
        [
            r"constraint option epsilon_scale = 1\.5 > 1 loosens the cylinder tolerance past ρ",
            r"pass --allow-loosen \(job file: allow_loosen = true\)",
        ],
    ),
    "axis-scale-above-1-needs-allow-loosen": (
        ["--constraints", "box", "--axis-scale", "1,2,1"],
        [
            r"--axis-scale \(axis_scale\) factor 2 > 1 loosens the box tolerance past ρ",
            r"pass --allow-loosen",
        ],
    ),
}


def _strays(parent: Path) -> list[Path]:
    return [p for p in parent.iterdir() if ".staging" in p.name or p.name.endswith(".part")]


def _assert_clean_failure(
    rc: int, out: str, err: str, *, patterns: list[str], path: Path, before: bytes | None, out_dir: Path
) -> None:
    text = out + err
    assert rc == 2, text
    assert "Traceback" not in text
    assert err.startswith("Error: "), err
    assert str(path) in err, err
    for pat in patterns:
        pat = pat.replace("{path}", re.escape(str(path)))
        assert re.search(pat, err), f"{pat!r} not in {err!r}"
    assert not out_dir.exists(), f"{out_dir} was created"
    assert _strays(out_dir.parent) == []
    if before is None:
        assert not path.exists()
    else:
        assert path.read_bytes() == before


@pytest.mark.parametrize("case", list(CSV_CASES), ids=list(CSV_CASES))
def test_bad_csv(case: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    make, patterns = CSV_CASES[case]
    src = tmp_path / f"{case}.csv"
    src.write_text(make(), encoding="utf-8")
    before = src.read_bytes()
    out_dir = tmp_path / "out"
    rc, out, err = cli_run(capsys, ["run", str(src), "--out", str(out_dir), *FAST])
    _assert_clean_failure(rc, out, err, patterns=patterns, path=src, before=before, out_dir=out_dir)


@pytest.mark.parametrize("case", list(OPTION_CASES), ids=list(OPTION_CASES))
def test_bad_option(case: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    argv, patterns = OPTION_CASES[case]
    src = tmp_path / "demo.csv"
    src.write_text(good_csv(), encoding="utf-8")
    before = src.read_bytes()
    out_dir = tmp_path / "out"
    rc, out, err = cli_run(capsys, ["run", str(src), "--out", str(out_dir), "-q", *argv])
    text = out + err
    assert rc == 2, text
    assert "Traceback" not in text
    assert err.startswith("Error: "), err
    for pat in patterns:
        assert re.search(pat, err), f"{pat!r} not in {err!r}"
    assert not out_dir.exists()
    assert _strays(tmp_path) == []
    assert src.read_bytes() == before


def test_exact_ball_piqp_is_exact_and_inscribed_is_refused(tmp_path: Path) -> None:
    """--exact no longer needs a cone solver (PIQP meets the exact cones by cuts); it refuses --cones inscribed."""
    src = tmp_path / "demo.csv"
    src.write_text(good_csv(), encoding="utf-8")
    opts = pipeline.JobOptions(constraints="ball", solver="piqp", exact=True, cones="inscribed")
    job = pipeline.Job(input=src, out=tmp_path / "out", options=opts)
    with pytest.raises(UsageError, match=r"--exact refuses the inscribed-polytope approximation") as info:
        pipeline.run(job, cli.host(), progress=lambda _m: None)
    assert info.value.exit_code == 2
    assert not (tmp_path / "out").exists()
    job = pipeline.Job(
        input=src, out=tmp_path / "out", options=pipeline.JobOptions(constraints="ball", solver="piqp", exact=True)
    )
    doc = pipeline.run(job, cli.host(), progress=lambda _m: None).manifest
    assert doc["solver"]["cones"] == "exact" and doc["solver"]["approximation"] == []
    assert "cuts" in doc["solver"]["cone_handling"] and doc["verification"]["passed"]


def test_missing_input(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    src = tmp_path / "nosuch.csv"
    out_dir = tmp_path / "out"
    rc, out, err = cli_run(capsys, ["run", str(src), "--out", str(out_dir), *FAST])
    _assert_clean_failure(
        rc, out, err, patterns=[r"{path}: no such file or directory"], path=src, before=None, out_dir=out_dir
    )


def test_unknown_suffix(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    src = tmp_path / "demo.txt"
    src.write_text(good_csv(), encoding="utf-8")
    before = src.read_bytes()
    out_dir = tmp_path / "out"
    rc, out, err = cli_run(capsys, ["run", str(src), "--out", str(out_dir), *FAST])
    _assert_clean_failure(
        rc,
        out,
        err,
        path=src,
        before=before,
        out_dir=out_dir,
        patterns=[r"{path}: no installed reader takes this input \([^)]*csv: \.csv", r"name one with --reader"],
    )


def test_console_script_prints_no_traceback(tmp_path: Path) -> None:
    exe = Path(sys.executable).with_name("emgpost")
    if not exe.exists():
        pytest.skip(f"console script not installed next to {sys.executable}")
    src = tmp_path / "header_only.csv"
    src.write_text(f"{COMMENT}\nt,x,y,z,sigma\n", encoding="utf-8")
    before = src.read_bytes()
    out_dir = tmp_path / "out"
    proc = subprocess.run(
        [str(exe), "run", src.name, "--out", out_dir.name],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stdout + proc.stderr
    assert proc.stdout == ""
    # exactly one line: no warnings (e.g. numpy's) or progress noise around the message
    assert proc.stderr.splitlines() == [
        "Error: header_only.csv: 0 data row(s); a cubic B-spline needs at least 4 samples"
    ], proc.stderr
    assert not out_dir.exists()
    assert _strays(tmp_path) == []
    assert src.read_bytes() == before


def test_bundled_example_runs(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    before = DEMO.read_bytes()
    out_dir = tmp_path / "out"
    rc, out, err = cli_run(capsys, ["run", str(DEMO), "--out", str(out_dir), *FAST])
    assert rc == 0, out + err
    assert "Traceback" not in out + err
    assert "(verified)" in out
    for name in ("manifest.json", "trajectory.json", "samples.csv", "samples.meta.json"):
        assert (out_dir / name).is_file(), name
        assert (out_dir / name).stat().st_size > 0, name
    assert _strays(tmp_path) == []
    assert _strays(out_dir) == []
    assert DEMO.read_bytes() == before
