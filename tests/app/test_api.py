"""The Python API (emgpost.fit, emgpost.Fit, emgpost.run) gives what the CLI gives, in memory, typed."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import emgpost
from emgpost.app import cli
from emgpost.errors import ConfigError, InfeasibleError, UsageError

from ..conftest import EXAMPLE, ROOT

T = np.linspace(0.0, 4.0, 401)
PATH = np.column_stack([0.3 * np.cos(T), 0.3 * np.sin(T), 0.2 + 0.01 * T])
NOISY = PATH + np.random.default_rng(7).normal(0.0, 2e-4, PATH.shape)
SIGMA = 0.5 + 0.5 * np.sin(T)


@pytest.fixture(scope="module")
def fitted() -> emgpost.Fit:
    return emgpost.fit(T, NOISY, SIGMA, rho_min=0.001, rho_max=0.005)


def test_fit_in_memory_is_the_clis_fit_of_the_same_numbers(fitted: emgpost.Fit, tmp_path: Path) -> None:
    csv = tmp_path / "same.csv"
    rows = np.column_stack([T, NOISY, SIGMA])
    np.savetxt(csv, rows, delimiter=",", header="t,x,y,z,sigma", comments="", fmt="%.17g")
    out = tmp_path / "o"
    assert cli.main(["run", str(csv), "--out", str(out), "-q", "--rho-min", "0.001", "--rho-max", "0.005"]) == 0
    doc = json.loads((out / "manifest.json").read_text())
    assert fitted.n == doc["search"]["N"]
    assert pytest.approx((doc["cost"]["J1"], doc["cost"]["J2"]), rel=1e-9) == fitted.J
    assert fitted.worst_margin == pytest.approx(doc["verification"]["worst_margin"], rel=1e-9, abs=1e-15)
    assert fitted.verified and doc["verification"]["passed"]


def test_a_fit_holds_its_spline_margins_and_samples(fitted: emgpost.Fit) -> None:
    margins = fitted.margins
    assert margins.shape == (T.size,) and np.all(np.isfinite(margins)) and margins.min() == fitted.worst_margin
    assert np.all(margins >= 0)
    ball = emgpost.fit(T, NOISY, SIGMA, rho_min=0.001, rho_max=0.005, constraints="ball")
    err = np.linalg.norm(ball.spline(T) - NOISY, axis=1)  # the ball: within ρ of every sample, by any measure
    assert np.all(err <= ball.trajectory.tolerance_at(T) - ball.margins + 1e-12) and ball.margins.min() >= 0
    np.testing.assert_allclose(fitted.spline(T), fitted.trajectory.position(T), atol=1e-12)
    np.testing.assert_allclose(fitted.spline.derivative()(T), fitted.trajectory.velocity(T), atol=1e-9)
    frame = fitted.samples(50)
    assert list(frame.columns) == ["t", "x", "y", "z", "vx", "vy", "vz", "ax", "ay", "az", "rho"] and len(frame) == 201
    np.testing.assert_allclose(frame["x"].to_numpy(), fitted.spline(frame["t"].to_numpy())[:, 0], atol=1e-12)
    text = repr(fitted)
    assert text.startswith("<emgpost.Fit N=") and "verified=True" in text and len(text) < 160


def test_samples_without_pandas_are_a_structured_array(fitted: emgpost.Fit, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "pandas", None)  # what `import pandas` does where it is not installed
    arr = fitted.samples(20)
    assert isinstance(arr, np.ndarray) and arr.dtype.names is not None and arr.dtype.names[:4] == ("t", "x", "y", "z")
    assert arr.shape == (81,) and arr["rho"].min() >= 0.001 - 1e-12


def test_export_writes_what_the_cli_writes_and_refits_for_a_program(fitted: emgpost.Fit, tmp_path: Path) -> None:
    said: list[str] = []
    again = emgpost.fit(T, NOISY, SIGMA, rho_min=0.001, rho_max=0.005, progress=said.append)
    spline = again.export("spline-json", tmp_path / "spline")
    assert [p.name for p in spline.outputs] == ["trajectory.json", "manifest.json"]
    assert not any("fitting again" in line for line in said)  # no program: the fit in hand is written
    krl = again.export("krl", tmp_path / "krl", name="PICK")
    assert any("fitting again" in line for line in said)  # a program keeps a share of the tolerance for its path
    doc = json.loads((tmp_path / "krl" / "manifest.json").read_text())
    assert doc["options"]["exporters"] == ["krl"] and doc["programs"]["certificates"]["krl"]["passed"]
    assert (tmp_path / "krl" / "PICK.src").is_file() and fitted.n <= krl.search.N
    with pytest.raises(UsageError, match="not empty"):  # an output folder that is not emgpost's is not replaced
        (tmp_path / "theirs").mkdir()
        (tmp_path / "theirs" / "notes.txt").write_text("mine")
        again.export("krl", tmp_path / "theirs")
    assert (tmp_path / "theirs" / "notes.txt").read_text() == "mine"


def test_run_is_the_clis_run(tmp_path: Path) -> None:
    job = emgpost.run(EXAMPLE, tmp_path / "api", exporters=["spline-json"])
    assert cli.main(["run", str(EXAMPLE), "--out", str(tmp_path / "cli"), "-q", "-e", "spline-json"]) == 0
    cli_doc = json.loads((tmp_path / "cli" / "manifest.json").read_text())
    assert cli_doc["search"]["N"] == job.search.N and job.verification.passed
    assert (tmp_path / "api" / "trajectory.json").read_text() == (tmp_path / "cli" / "trajectory.json").read_text()


@pytest.mark.parametrize(
    ("call", "error", "text"),
    [
        (lambda: emgpost.fit(T, NOISY, rho_mn=0.001), ConfigError, "did you mean 'rho_min'?"),
        (lambda: emgpost.fit(T, NOISY[:, :1].repeat(4, axis=1)), UsageError, "(n, 3) or (n, 2)"),
        (lambda: emgpost.fit(T, NOISY, constraints="cylnder"), ConfigError, "cylinder"),
        (lambda: emgpost.fit(T[::-1], NOISY), UsageError, "strictly increasing"),
        (lambda: emgpost.fit(T, np.where(T[:, None] > 2, np.nan, NOISY)), UsageError, "not finite"),
        (lambda: emgpost.fit(T, NOISY, rho_min=1e-7, rho_max=2e-7, search="linear"), InfeasibleError, "--rho-min"),
        (lambda: emgpost.run(ROOT / "no-such.csv", ROOT / "never"), Exception, "no such file"),
    ],
)
def test_errors_are_typed_with_the_clis_line(call: object, error: type[Exception], text: str) -> None:
    with pytest.raises(error) as info:
        call()  # type: ignore[operator]
    assert isinstance(info.value, emgpost.errors.EmgpostError) and text in str(info.value)
    assert "\n" not in str(info.value)


def test_import_emgpost_loads_no_job_machinery_and_the_api_on_first_use() -> None:
    code = (
        "import sys, emgpost; a = 'emgpost.jobs' in sys.modules; emgpost.fit; "
        "print(a, 'emgpost.jobs' in sys.modules, emgpost.fit is emgpost.api.fit)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["False", "True", "True"]


def test_a_users_script_type_checks_under_mypy_strict(tmp_path: Path) -> None:
    script = tmp_path / "notebook.py"
    script.write_text(
        "import numpy as np\nimport emgpost\n\n"
        "t = np.linspace(0.0, 1.0, 50)\n"
        "f: emgpost.Fit = emgpost.fit(t, np.zeros((50, 3)), rho_min=0.001)\n"
        "n: int = f.n\nj1, j2 = f.J\nok: bool = f.verified and f.worst_margin >= 0\n"
        "wrong: str = f.n\n"
    )
    res = subprocess.run(
        [sys.executable, "-m", "mypy", "--strict", "--no-incremental", "--follow-imports=silent", str(script)],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env={**os.environ, "MYPYPATH": str(ROOT)},  # an editable install's import hook is invisible to mypy
    )
    # the one planted mistake is found, and nothing else: the API's names are typed, not Any
    lines = [line for line in res.stdout.splitlines() if ": error:" in line]
    assert len(lines) == 1 and "notebook.py:9" in lines[0] and 'type "int"' in lines[0], res.stdout
