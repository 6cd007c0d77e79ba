"""The lazily imported public names of emgpost.export and emgpost.testing (emgpost.lazy.exports)."""

from __future__ import annotations

import importlib
import subprocess
import sys

import pytest


@pytest.mark.parametrize("package", ["emgpost.export", "emgpost.testing"])
def test_every_listed_name_resolves_and_an_unlisted_one_does_not(package: str) -> None:
    mod = importlib.import_module(package)
    for name in mod.__all__:
        assert getattr(mod, name) is not None, name  # found in one of the package's modules
        assert name in dir(mod), name
    with pytest.raises(AttributeError, match=rf"module '{package}' has no attribute 'no_such_name'"):
        _ = mod.no_such_name


def test_importing_the_packages_imports_none_of_their_names() -> None:
    # the point of the lazy names: a plugin registering pays for what it uses
    code = (
        "import sys, emgpost.export, emgpost.testing; "
        "print(sorted(m for m in sys.modules if m.startswith(('emgpost.export.', 'emgpost.testing.'))))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert "emgpost.export.exporter" not in out and "emgpost.testing.contracts" not in out, out


def test_a_name_comes_from_its_own_module() -> None:
    import emgpost.export as export
    import emgpost.testing as testing

    assert export.ProgramExporter.__module__ == "emgpost.export.exporter"
    assert export.KRL.name == "krl"
    assert testing.ProgramExporterContract.__module__ == "emgpost.testing.programcontract"
    assert testing.RobotModelContract.__module__ == "emgpost.testing.robotcontract"
