"""The house's rules, measured on the tree as it is (bench/house_figures.py): no module imports another's private
names, the import graph (deferred and typing-only imports counted) has no cycle and no edge running back up a
layer, and no function is longer than 80 lines. Each rule is shown to catch what it forbids."""

from __future__ import annotations

import importlib.util
import shutil
import sys
from pathlib import Path

from ..conftest import ROOT

MAX_FUNCTION_LINES = 80


def _figures_module(root: Path):
    spec = importlib.util.spec_from_file_location("house_figures", root / "bench" / "house_figures.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules["house_figures"] = mod
    spec.loader.exec_module(mod)
    return mod


def test_no_private_imports_cycles_or_back_edges() -> None:
    f = _figures_module(ROOT).figures()
    assert f["private_imports"] == [], "make the shared helper public where it lives, or merge the modules"
    assert f["cycles"] == [], "break the cycle with an interface module both use, or one owner of the type"
    assert f["back_edges"] == [], "a lower layer may not import a higher one (docs/architecture.md)"


def test_no_function_over_80_lines() -> None:
    hf = _figures_module(ROOT)
    long = [row for row in hf.longest_functions(hf.modules(), most=50) if int(row[0]) > MAX_FUNCTION_LINES]
    assert long == [], f"split these into named steps: {long}"


def test_the_rules_catch_what_they_forbid(tmp_path: Path) -> None:
    copy = tmp_path / "tree"
    for part in ("emgpost", "plugins", "bench"):
        shutil.copytree(ROOT / part, copy / part, ignore=shutil.ignore_patterns("__pycache__"))
    (copy / "emgpost" / "spline.py").write_text(
        (copy / "emgpost" / "spline.py").read_text()
        + "\n\ndef _late():\n    from emgpost.engine.search import _x  # noqa\n"
    )
    body = "\n".join(f"    x{k} = {k}" for k in range(MAX_FUNCTION_LINES + 1))
    (copy / "emgpost" / "atomic.py").write_text(
        (copy / "emgpost" / "atomic.py").read_text() + f"\n\ndef _long():\n{body}\n"
    )
    hf = _figures_module(copy)
    hf.ROOT = copy
    f = hf.figures()
    assert any("_x from emgpost.engine.search" in p for p in f["private_imports"])
    assert "emgpost.spline -> emgpost.engine.search" in f["back_edges"]
    assert any("_long" in where and n > MAX_FUNCTION_LINES for n, where in hf.longest_functions(hf.modules(), most=5))
