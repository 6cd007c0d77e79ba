"""The wheel carries what the package reads at run time.

The full check is ``.ci/wheel-smoke`` (build, install non-editable, run every
command from outside the repository); these are its cheap halves that run
with the tests: data lives inside the package, is read with
``importlib.resources``, and pyproject's package-data ships it.
"""

from __future__ import annotations

import fnmatch
import json
import re
import tomllib
from importlib import resources

from emgpost.jobs import config

from ..conftest import ROOT

PACKAGES = [ROOT / "emgpost", *sorted((ROOT / "plugins").glob("emgpost_*"))]


def test_schemas_are_package_data_read_through_importlib_resources() -> None:
    for name in ("job.schema.json", "manifest.schema.json", "trajectory.schema.json"):
        res = resources.files("emgpost").joinpath("schemas", name)
        assert res.is_file(), name
        assert json.loads(res.read_text(encoding="utf-8"))["$schema"]
    assert config.schema() == json.loads((ROOT / "emgpost" / "schemas" / "job.schema.json").read_text())
    assert not (ROOT / "schemas").exists(), "schemas/ moved into emgpost/schemas/ (package data)"


def test_every_data_file_of_a_package_is_in_package_data() -> None:
    data = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]
    missing = []
    for pkg in PACKAGES:
        patterns = data.get(pkg.name, []) + data.get("*", [])
        for f in pkg.rglob("*"):
            if f.is_dir() or f.suffix in (".py", ".pyc") or "__pycache__" in f.parts:
                continue
            rel = f.relative_to(pkg).as_posix()
            if not any(fnmatch.fnmatch(rel, p) for p in patterns):
                missing.append(f"{pkg.name}/{rel}")
    assert not missing, f"not in [tool.setuptools.package-data]: {missing}"


def test_no_package_reads_files_beside_the_source_tree() -> None:
    """Paths built from __file__ up into the repository (parents[1] / "schemas") break in a wheel."""
    bad = re.compile(r"__file__\)?(\.resolve\(\))?\.(parents\[\d\]|parent\.parent)")
    hits = [
        f"{f.relative_to(ROOT)}:{n}"
        for pkg in PACKAGES
        for f in pkg.rglob("*.py")
        for n, line in enumerate(f.read_text(encoding="utf-8").splitlines(), 1)
        if bad.search(line)
    ]
    assert not hits, hits


def test_ci_runs_the_wheel_smoke_test_before_the_tests() -> None:
    run = (ROOT / ".ci" / "run").read_text()
    assert run.index(".ci/wheel-smoke") < run.index("eval")
    smoke = (ROOT / ".ci" / "wheel-smoke").read_text()
    for step in (
        "pip wheel",
        "pip install",
        " plugins",
        " run ",
        "config --schema",
        "config check",
        " batch ",
        " watch ",
        "kill -TERM",
        "timeout",
    ):
        assert step in smoke, step
