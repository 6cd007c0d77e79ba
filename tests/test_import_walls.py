"""The import walls in pyproject.toml's [tool.importlinter] catch what they promise to catch.

.ci/run runs ``lint-imports`` on the tree at zero broken contracts. These tests prove that a green run means
something: each one copies the packages into ``tmp_path``, adds one forbidden import (or one unlisted face module),
runs the real ``lint-imports`` on the copy and expects it to fail, naming the contract and the offending import.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PLUGIN_KINDS = ("readers", "tolerance", "solvers", "exporters")
LINT_IMPORTS = Path(sys.executable).with_name("lint-imports")

pytestmark = pytest.mark.skipif(
    not LINT_IMPORTS.exists(), reason="lint-imports is not installed (pip install -e '.[test]')"
)


def _copy_tree(dst: Path) -> None:
    """emgpost/, plugins/ and pyproject.toml, as the source (no caches, no egg-info)."""
    skip = shutil.ignore_patterns("__pycache__", "*.egg-info", "*.pyc")
    shutil.copytree(ROOT / "emgpost", dst / "emgpost", ignore=skip)
    shutil.copytree(ROOT / "plugins", dst / "plugins", ignore=skip)
    shutil.copy2(ROOT / "pyproject.toml", dst / "pyproject.toml")


def _lint_imports(tree: Path) -> subprocess.CompletedProcess[str]:
    # The copy comes first on the path, ahead of the editable install's finder, so grimp reads the copy's files.
    path = [str(tree)] + [str(tree / "plugins" / kind) for kind in PLUGIN_KINDS]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(path)}
    return subprocess.run(
        [str(LINT_IMPORTS), "--no-cache"], cwd=tree, env=env, capture_output=True, text=True, timeout=300
    )


# (file in the copy, line appended to it, the contract's name as lint-imports prints it, the chain it must show)
VIOLATIONS = {
    "face imports fit": (
        "emgpost/spline.py",
        "import emgpost.fit.verify",
        "emgpost's layers",
        "emgpost.spline -> emgpost.fit.verify",
    ),
    "face imports run": (
        "emgpost/lazy.py",
        "import emgpost.run.manifest",
        "emgpost's layers",
        "emgpost.lazy -> emgpost.run.manifest",
    ),
    "fit imports semg": (
        "emgpost/fit/verify.py",
        "import emgpost.semg.stage",
        "emgpost's layers",
        "emgpost.fit.verify -> emgpost.semg.stage",
    ),
    "run imports app": (
        "emgpost/run/manifest.py",
        "import emgpost.app.cli",
        "emgpost's layers",
        "emgpost.run.manifest -> emgpost.app.cli",
    ),
    "host imports a plugin": (
        "emgpost/run/manifest.py",
        "import emgpost_csv",
        "the host imports no plugin",
        "emgpost.run.manifest -> emgpost_csv",
    ),
    "plugin imports run": (
        "plugins/readers/emgpost_csv/__init__.py",
        "import emgpost.run.pipeline",
        "plugins import the face only",
        "emgpost_csv -> emgpost.run.pipeline",
    ),
    "plugin imports testing": (
        "plugins/solvers/emgpost_piqp/__init__.py",
        "import emgpost.testing.synth",
        "plugins import the face only",
        "emgpost_piqp -> emgpost.testing.synth",
    ),
    "plugin imports another plugin": (
        "plugins/exporters/emgpost_fmu/__init__.py",
        "import emgpost_robots.krl",
        "no plugin imports another",
        "emgpost_fmu -> emgpost_robots.krl",
    ),
}


@pytest.mark.parametrize("case", sorted(VIOLATIONS))
def test_one_forbidden_import_breaks_its_contract(tmp_path: Path, case: str) -> None:
    rel, line, contract, chain = VIOLATIONS[case]
    _copy_tree(tmp_path)
    with (tmp_path / rel).open("a", encoding="utf-8") as f:
        f.write(f"\n{line}  # added by tests/test_import_walls.py\n")
    done = _lint_imports(tmp_path)
    assert done.returncode != 0, done.stdout + done.stderr
    broken = [ln for ln in done.stdout.splitlines() if ln.endswith(" BROKEN")]
    assert any(ln.startswith(contract) for ln in broken), done.stdout
    assert chain in done.stdout, done.stdout


def test_a_new_top_level_module_must_be_given_a_layer(tmp_path: Path) -> None:
    """The layers contract is exhaustive: a module added to the face and not listed in it fails."""
    _copy_tree(tmp_path)
    (tmp_path / "emgpost" / "newface.py").write_text('"""Not yet in any layer."""\n', encoding="utf-8")
    done = _lint_imports(tmp_path)
    assert done.returncode != 0, done.stdout + done.stderr
    assert "emgpost.newface" in done.stdout, done.stdout
