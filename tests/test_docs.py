"""The plugin guide is true: every hook is in it, and its example plugin works."""

from __future__ import annotations

import inspect
import re
import subprocess
import sys
import types

import numpy as np

from emgpost import hookspecs
from emgpost.run import plugins

from .conftest import ROOT

GUIDE = ROOT / "docs" / "writing-a-plugin.md"


def test_every_hook_signature_and_docstring_is_in_the_guide() -> None:
    text = GUIDE.read_text()
    for name, fn in inspect.getmembers(hookspecs, inspect.isfunction):
        if hasattr(fn, "emgpost_spec"):
            assert f"def {name}{inspect.signature(fn)}" in text, f"hook {name} is missing from {GUIDE.name}"
            assert inspect.cleandoc(fn.__doc__ or "") in text, f"hook {name}'s docstring is stale in {GUIDE.name}"


def test_hook_reference_is_current() -> None:
    proc = subprocess.run([sys.executable, str(ROOT / "docs" / "hook_reference.py"), "--check"], check=False)
    assert proc.returncode == 0, "run: python docs/hook_reference.py"


def test_the_guides_plugin_runs() -> None:
    code = re.search(r"```python\n(# emgpost_hello/__init__.py\n.*?)```", GUIDE.read_text(), re.S).group(1)
    mod = types.ModuleType("emgpost_hello")
    exec(compile(code, "emgpost_hello/__init__.py", "exec"), mod.__dict__)  # noqa: S102 - our own doc
    host = plugins.load(entry_points=False, environ={}, modules=[mod])
    square = host.registry.mappers["square"]
    rho = square.map(np.linspace(0, 1, 11), 0.005, 0.025, {})
    assert np.isclose(rho[0], 0.025) and np.isclose(rho[-1], 0.005) and np.all(np.diff(rho) <= 0)
    assert host.registry.plugins["emgpost_hello"].provides == ["mapper:square"]
