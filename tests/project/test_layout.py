"""The layout: small modules and test files, tests named after what they test, one way to start the command line,
and no old import paths."""

from __future__ import annotations

import importlib
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
MAX_LINES = 600


def _modules() -> list[Path]:
    return sorted(
        p for base in ("emgpost", "plugins") for p in (ROOT / base).rglob("*.py") if "__pycache__" not in p.parts
    )


def test_every_module_is_under_600_lines() -> None:
    sizes = {p.relative_to(ROOT).as_posix(): len(p.read_text().splitlines()) for p in _modules()}
    assert len(sizes) > 50  # the walk found the tree
    big = {k: v for k, v in sizes.items() if v >= MAX_LINES}
    assert not big, f"modules of {MAX_LINES} lines or more: {big}; split them by concern"


# a test file is named after the code it tests: not after an issue ("test_issue_17.py", "test_17.py") or a grab bag
BAD_TEST_NAME = re.compile(r"issue|small_defects|defects|misc|(^|_)#?\d+(_|$)", re.IGNORECASE)
# a comment or docstring says its reason itself, not which issue asked for it
CITES_AN_ISSUE = re.compile(r"\bissue\s+#?\d+", re.IGNORECASE)


def findings_in_tests(root: Path) -> list[str]:
    """Every Python file under ``root/tests`` of 600 lines or more or citing an issue number, and every test file
    named after an issue or a grab bag of defects."""
    found = []
    for p in sorted((root / "tests").rglob("*.py")):
        if "__pycache__" in p.parts:
            continue
        rel = p.relative_to(root).as_posix()
        lines = p.read_text(encoding="utf-8").splitlines()
        if len(lines) >= MAX_LINES:
            found.append(f"{rel}: {len(lines)} lines; split it along its sections")
        found += [
            f"{rel}:{k}: cites an issue number; say the reason"
            for k, ln in enumerate(lines, 1)
            if CITES_AN_ISSUE.search(ln)
        ]
        if p.name.startswith("test_") and BAD_TEST_NAME.search(p.stem[len("test_") :]):
            found.append(f"{rel}: named after an issue or a grab bag; name it after the code it tests")
    return found


def test_every_test_file_is_under_600_lines_and_named_after_what_it_tests() -> None:
    assert len(list((ROOT / "tests").rglob("test_*.py"))) > 50  # the walk found the tests
    assert findings_in_tests(ROOT) == []


def test_the_test_file_rule_catches_what_it_forbids(tmp_path: Path) -> None:
    (tmp_path / "tests" / "run").mkdir(parents=True)
    (tmp_path / "tests" / "run" / "test_pipeline.py").write_text("x = 1\n" * (MAX_LINES - 1))  # 599 lines: fine
    (tmp_path / "tests" / "helpers.py").write_text("x = 1\n" * MAX_LINES)  # a helper module too
    citing = "X = 1  # " + "Issue" + " 17: the limit"  # (split, so that this file does not cite one itself)
    (tmp_path / "tests" / "run" / "test_config.py").write_text(f'"""Job files."""\n\n{citing}\n')
    for name in ("test_issue_24.py", "test_small_defects.py", "test_17.py", "test_misc.py"):
        (tmp_path / "tests" / "run" / name).write_text("")
    named = "named after an issue or a grab bag; name it after the code it tests"
    assert findings_in_tests(tmp_path) == [
        "tests/helpers.py: 600 lines; split it along its sections",
        f"tests/jobs/test_17.py: {named}",
        "tests/jobs/test_config.py:3: cites an issue number; say the reason",
        *(f"tests/jobs/{n}: {named}" for n in ("test_issue_24.py", "test_misc.py", "test_small_defects.py")),
    ]


def test_the_complexity_ceiling_has_no_exemption() -> None:
    """C901 (at most 12 paths through a function) holds for the tests and benches as for the product."""
    import tomllib

    lint = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["tool"]["ruff"]["lint"]
    assert "C901" in lint["select"] and lint["mccabe"]["max-complexity"] == 12
    exempt = {glob: codes for glob, codes in lint["per-file-ignores"].items() if "C901" in codes}
    assert exempt == {}, f"split these functions into named steps instead: {exempt}"


@pytest.mark.parametrize("old", ["emgpost.cli", "emgpost.pipeline", "emgpost.service", "emgpost.synth", "emgpost.emg"])
def test_the_old_import_paths_are_gone(old: str) -> None:
    """0.1.0 had no users to keep: the paths from before the layered layout no longer import
    (docs/architecture.md: the old paths)."""
    with pytest.raises(ModuleNotFoundError):
        importlib.import_module(old)


def test_python_m_emgpost_and_the_cli_module_run_the_command_line() -> None:
    for mod in ("emgpost", "emgpost.app.cli"):
        out = subprocess.run([sys.executable, "-m", mod, "plugins"], capture_output=True, text=True, timeout=120)
        assert out.returncode == 0, (mod, out.stderr)
        assert "reader:csv" in out.stdout and "solver:clarabel" in out.stdout, mod


def test_the_console_script_is_the_cli_modules_console() -> None:
    from importlib.metadata import entry_points

    (ep,) = [e for e in entry_points(group="console_scripts") if e.name == "emgpost"]
    assert ep.value == "emgpost.app.cli:console"
    from emgpost.app import cli

    assert ep.load() is cli.console


def test_the_orientation_problem_is_not_disguised_as_a_joint_demo() -> None:
    import numpy as np

    from emgpost.errors import UsageError
    from emgpost.job import JobOptions
    from emgpost.jobs import fitting
    from emgpost.types import Demonstration, ToleranceProfile
    from emgpost_constraints import Box, Cylinder

    t = np.linspace(0.0, 1.0, 11)
    demo = Demonstration(t=t, q=np.zeros((11, 3)), axes=("x", "y", "z"))
    spec = fitting.orientation_spec(demo, np.zeros((11, 3)), np.full(11, 0.5), JobOptions())
    assert spec.problem == "orientation" and spec.demo.kind == "orientation" and spec.margin_unit == "mrad"
    tol = ToleranceProfile(rho=np.full(11, 0.01))
    u = np.linspace(0.0, 1.0, 11)
    assert Box().rows(spec.demo, u, tol, {}).blocks  # a box holds angles as it holds any axes
    with pytest.raises(UsageError, match="Cartesian positions"):
        Cylinder().rows(spec.demo, u, tol, {})
    with pytest.raises(ValueError, match="unknown demonstration kind 'pose'"):
        Demonstration(t=t, q=np.zeros((11, 3)), axes=("x", "y", "z"), kind="pose")  # type: ignore[arg-type]
