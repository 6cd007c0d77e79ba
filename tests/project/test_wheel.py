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

PACKAGES = {"emgpost": ROOT / "emgpost", "emgpost.schemas": ROOT / "schemas"} | {
    p.name: p for p in sorted(ROOT.glob("plugins/*/emgpost_*"))
}
# C sources of extension modules (setup.py): compiled into the wheel, not shipped as data; and what they build to
EXTENSION_SOURCES = {"emgpost/engine/prefixkernel.c"}
BUILT = (".so", ".pyd")


def test_schemas_are_package_data_read_through_importlib_resources() -> None:
    """One copy: the top-level schemas/ folder is the package emgpost.schemas, in editable and wheel installs."""
    for name in ("job.schema.json", "manifest.schema.json", "trajectory.schema.json"):
        res = resources.files("emgpost.schemas").joinpath(name)
        assert res.is_file(), name
        assert json.loads(res.read_text(encoding="utf-8"))["$schema"]
        assert res.read_bytes() == (ROOT / "schemas" / name).read_bytes(), name
    assert config.schema() == json.loads((ROOT / "schemas" / "job.schema.json").read_text())
    assert not (ROOT / "emgpost" / "schemas").exists(), "the schemas live once, in the top-level schemas/"


def test_the_listed_packages_are_every_package_in_the_tree() -> None:
    """pyproject lists the packages (schemas/ lives outside emgpost/); a new subpackage must not miss the wheel."""
    st = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    where = {"emgpost": ROOT / "emgpost", **{name: ROOT / path for name, path in st["package-dir"].items()}}
    found = {"emgpost.schemas"}
    for top, path in where.items():
        if top == "emgpost.schemas":
            continue
        found.add(top)
        found |= {f"{top}.{'.'.join(p.parent.relative_to(path).parts)}" for p in path.rglob("*/__init__.py")}
    assert sorted(st["packages"]) == sorted(found)
    assert all((ROOT / path / "__init__.py").is_file() for path in st["package-dir"].values())


def test_every_data_file_of_a_package_is_in_package_data() -> None:
    data = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]
    missing = []
    for name, pkg in PACKAGES.items():
        patterns = data.get(name, []) + data.get("*", [])
        for f in pkg.rglob("*"):
            if f.is_dir() or f.suffix in (".py", ".pyc", *BUILT) or "__pycache__" in f.parts:
                continue
            rel = f.relative_to(pkg).as_posix()
            if f"{name}/{rel}" in EXTENSION_SOURCES:
                continue
            if not any(fnmatch.fnmatch(rel, p) for p in patterns):
                missing.append(f"{name}/{rel}")
    assert not missing, f"not in [tool.setuptools.package-data]: {missing}"


def test_every_extension_source_is_built_by_setup_py() -> None:
    setup = (ROOT / "setup.py").read_text()
    for src in EXTENSION_SOURCES:
        assert f'"{src}"' in setup, src
        assert (ROOT / src).is_file(), src
        stub = (ROOT / src).with_suffix(".pyi")
        assert stub.is_file(), f"{src} has no type stub beside it"
    data = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]
    assert "*.pyi" in data["emgpost.engine"], "the compiled modules' stubs must ship in the wheel"


def test_no_package_reads_files_beside_the_source_tree() -> None:
    """Paths built from __file__ up into the repository (parents[1] / "schemas") break in a wheel."""
    bad = re.compile(r"__file__\)?(\.resolve\(\))?\.(parents\[\d\]|parent\.parent)")
    hits = [
        f"{f.relative_to(ROOT)}:{n}"
        for pkg in PACKAGES.values()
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
