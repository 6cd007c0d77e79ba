"""The README's first command works as written on a fresh copy of the project.

It creates its own virtual environment and installs the project from the copy,
so it takes a minute; set EMGPOST_SKIP_README_INSTALL=1 to skip it locally
(CI never sets it).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import jsonschema
import pytest

from ..conftest import ROOT


def readme_commands() -> dict[str, str]:
    lines = (ROOT / "README.md").read_text().splitlines()
    out = {}
    for i, line in enumerate(lines):
        if line.startswith("# 1. install, then run the main job"):
            out["main"] = lines[i + 1]
        if line.startswith("# 2. install, then run the tests"):
            out["tests"] = lines[i + 1]
    return out


def test_readme_has_both_commands_and_ci_runs_the_second() -> None:
    cmds = readme_commands()
    assert set(cmds) == {"main", "tests"}
    assert "pip install" in cmds["main"] and "emgpost run fixtures/" in cmds["main"]
    assert (
        "pytest" in cmds["tests"]
        and ".[test,dask,ray,robots]" in cmds["tests"]
        and "examples/emgpost-fanuc" in cmds["tests"]
    )
    ci = (ROOT / ".ci" / "run").read_text()
    assert "# 2\\. install, then run the tests" in ci and 'eval "$cmd"' in ci


@pytest.mark.skipif(os.environ.get("EMGPOST_SKIP_README_INSTALL") == "1", reason="EMGPOST_SKIP_README_INSTALL=1")
def test_readme_first_command_works_as_written(tmp_path: Path) -> None:
    copy = tmp_path / "emgpost"
    files = subprocess.run(
        ["git", "ls-files", "-co", "--exclude-standard"], cwd=ROOT, capture_output=True, text=True, check=False
    )
    names = files.stdout.split() if files.returncode == 0 and files.stdout else None
    if names is None:
        shutil.copytree(ROOT, copy, ignore=shutil.ignore_patterns(".venv", ".git", "out", "__pycache__", "*.egg-info"))
    else:
        for name in names:
            src = ROOT / name
            if src.is_file():
                (copy / name).parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(src, copy / name)
    cmd = readme_commands()["main"]
    proc = subprocess.run(cmd, shell=True, cwd=copy, capture_output=True, text=True, timeout=900, check=False)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "(verified)" in proc.stdout
    out = copy / "out" / "demo"
    manifest = json.loads((out / "manifest.json").read_text())
    jsonschema.validate(manifest, json.loads((ROOT / "schemas" / "manifest.schema.json").read_text()))
    assert manifest["verification"]["passed"] and manifest["verification"]["worst_margin"] >= 0
    assert (out / "trajectory.json").is_file() and (out / "samples.csv").is_file()
