"""The enforced tooling's configuration (pyproject.toml) checks what it promises to check.

.ci/run runs ``lint-imports`` on the tree at zero broken contracts. The wall tests prove that a green run means
something: each one copies the packages into ``tmp_path``, adds one forbidden import (or one unlisted face module),
runs the real ``lint-imports`` on the copy and expects it to fail, naming the contract and the offending import.
The mypy test keeps the face's spelled-out strict flags equal to what ``mypy --strict`` means.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PLUGIN_KINDS = ("readers", "tolerance", "solvers", "exporters")
LINT_IMPORTS = Path(sys.executable).with_name("lint-imports")
MYPY = Path(sys.executable).with_name("mypy")

needs_lint_imports = pytest.mark.skipif(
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
        "import emgpost.engine.verify",
        "emgpost's layers",
        "emgpost.spline -> emgpost.engine.verify",
    ),
    "face imports run": (
        "emgpost/lazy.py",
        "import emgpost.jobs.manifest",
        "emgpost's layers",
        "emgpost.lazy -> emgpost.jobs.manifest",
    ),
    "fit imports semg": (
        "emgpost/engine/verify.py",
        "import emgpost.semg.stage",
        "emgpost's layers",
        "emgpost.engine.verify -> emgpost.semg.stage",
    ),
    "run imports app": (
        "emgpost/jobs/manifest.py",
        "import emgpost.app.cli",
        "emgpost's layers",
        "emgpost.jobs.manifest -> emgpost.app.cli",
    ),
    "host imports a plugin": (
        "emgpost/jobs/manifest.py",
        "import emgpost_csv",
        "the host imports no plugin",
        "emgpost.jobs.manifest -> emgpost_csv",
    ),
    "plugin imports run": (
        "plugins/readers/emgpost_csv/__init__.py",
        "import emgpost.jobs.pipeline",
        "plugins import the face only",
        "emgpost_csv -> emgpost.jobs.pipeline",
    ),
    "plugin imports python -m emgpost": (
        "plugins/readers/emgpost_csv/__init__.py",
        "import emgpost.__main__",
        "plugins import the face only",
        "emgpost_csv -> emgpost.__main__",
    ),
    "face imports python -m emgpost": (
        "emgpost/bounds.py",
        "import emgpost.__main__",
        "emgpost's layers",
        "emgpost.bounds -> emgpost.__main__",
    ),
    "plugin imports testing": (
        "plugins/solvers/emgpost_piqp/__init__.py",
        "import emgpost.testing.synth",
        "plugins import the face only",
        "emgpost_piqp -> emgpost.testing.synth",
    ),
    "two face modules import each other": (
        "emgpost/errors.py",
        "import emgpost.csvtable",
        "no import cycles",
        "No cycles are allowed in emgpost.\n",
    ),
    "a plugin's modules import each other": (
        "plugins/tolerance/emgpost_constraints/ball.py",
        "import emgpost_constraints.cylinder",
        "no import cycles",
        "No cycles are allowed in emgpost_constraints.",
    ),
    "plugin imports another plugin": (
        "plugins/exporters/emgpost_fmu/__init__.py",
        "import emgpost_robots.krl",
        "no plugin imports another",
        "emgpost_fmu -> emgpost_robots.krl",
    ),
}


@needs_lint_imports
@pytest.mark.parametrize("case", sorted(VIOLATIONS))
def test_one_forbidden_import_breaks_its_contract(tmp_path: Path, case: str) -> None:
    rel, line, contract, chain = VIOLATIONS[case]
    _copy_tree(tmp_path)
    with (tmp_path / rel).open("a", encoding="utf-8") as f:
        f.write(f"\n{line}  # added by tests/test_import_walls.py\n")
    done = _lint_imports(tmp_path)
    assert done.returncode != 0, done.stdout + done.stderr
    # a contract's status line: "<name> BROKEN", or "<name> BROKEN (2 ignored imports)"
    broken = [ln for ln in done.stdout.splitlines() if re.search(r" BROKEN( \(.*\))?$", ln)]
    assert any(ln.startswith(contract) for ln in broken), done.stdout
    assert chain in done.stdout, done.stdout


@needs_lint_imports
def test_a_new_top_level_module_must_be_given_a_layer(tmp_path: Path) -> None:
    """The layers contract is exhaustive: a module added to the face and not listed in it fails."""
    _copy_tree(tmp_path)
    (tmp_path / "emgpost" / "newface.py").write_text('"""Not yet in any layer."""\n', encoding="utf-8")
    done = _lint_imports(tmp_path)
    assert done.returncode != 0, done.stdout + done.stderr
    assert "emgpost.newface" in done.stdout, done.stdout


def test_mypy_is_strict_everywhere() -> None:
    """`strict = true` for the whole tree (the face, the host's rooms, the first-party plugins), and no override
    turns one of its checks off for some module."""
    config = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["tool"]["mypy"]
    assert config.get("strict") is True
    loosened = [o["module"] for o in config.get("overrides", []) if any(v is False for v in o.values())]
    assert loosened == [], loosened
    waived = [o["module"] for o in config.get("overrides", []) if set(o) - {"module", "ignore_missing_imports"}]
    assert waived == [], "an override may only name third-party modules without types"


ARCHITECTURE = ROOT / "docs" / "architecture.md"


def _layer(i: int) -> set[str]:
    """The module names of layer ``i`` of the layers contract over ``emgpost``."""
    config = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["tool"]["importlinter"]
    layers = next(c for c in config["contracts"] if c["type"] == "layers" and c.get("containers") == ["emgpost"])
    return {name.strip() for name in re.split(r"[:|]", layers["layers"][i])}


def _face_layer() -> set[str]:
    return _layer(-1)


def test_the_face_layer_is_every_top_level_module() -> None:
    below = {"app", "jobs", "engine", "semg", "testing", "api"}  # api: the top layer, beside app
    found = {p.stem for p in (ROOT / "emgpost").glob("*.py") if p.stem != "__init__"} - below
    found |= {p.parent.name for p in (ROOT / "emgpost").glob("*/__init__.py")} - below
    top = _layer(0)  # `python -m emgpost`, on top of every layer
    assert top == {"__main__"} and not top & _face_layer()
    found -= top
    assert _face_layer() == found, "a new top-level module must be given a layer in [tool.importlinter]"


def test_architecture_doc_links_resolve_and_name_the_whole_face() -> None:
    text = ARCHITECTURE.read_text(encoding="utf-8")
    links = [m for m in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", text) if "://" not in m]
    assert len(links) > 30, links
    missing = [link for link in links if not (ARCHITECTURE.parent / link).exists()]
    assert missing == [], f"docs/architecture.md links to paths that do not exist: {missing}"
    face_paragraph = text[text.index("**The face**") : text.index("**The host imports no plugin**")]
    named = set(re.findall(r"\[`(\w+)`\]", face_paragraph))
    assert named == _face_layer()
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert "(docs/architecture.md)" in readme
