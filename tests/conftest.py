"""Shared fixtures; backend tests are parametrised over the live registry.

A test that takes a ``solver``, ``constraint_set``, ``mapper``, ``reader`` or
``exporter`` argument runs once per registered object of that kind, so a
backend is tested the day it is installed. ``@pytest.mark.needs(**caps)``
skips the backends whose declared capabilities differ.
"""

from __future__ import annotations

import functools
import math
import os
import select
import subprocess
import time
import types
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from emgpost import hookimpl
from emgpost.app import cli
from emgpost.jobs import plugins
from emgpost.testing.synth import experiment1_demo, write_csv

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "fixtures" / "demo_small.csv"
SHARED = ROOT.parent / "shared"

KIND_OF_ARG = {
    "solver": "solver",
    "constraint_set": "constraint",
    "mapper": "mapper",
    "reader": "reader",
    "exporter": "exporter",
}


@functools.cache
def short_csv(path: Path, seed: int, duration: float = 2.0) -> Path:
    """A short synthetic demonstration (50 Hz) written as a CSV file: the stock input of the service tests."""
    write_csv(experiment1_demo(duration=duration, rate=50.0, seed=seed), path)
    return path


def wait_for(cond: Any, timeout: float, what: str) -> None:
    """Poll ``cond`` until it holds; past ``timeout`` seconds, fail naming ``what``."""
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.05)


def cli_run(capsys: pytest.CaptureFixture[str], argv: list[str]) -> tuple[int, str, str]:
    """The command line in this process: its exit status, stdout and stderr."""
    rc = cli.main(argv)
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def circle_csv(folder: Path, name: str = "demo.csv", n: int = 50) -> Path:
    """``n`` samples at 100 Hz of a 2 cm circle, σ = 0.5, as a CSV file in ``folder``: the smallest valid input."""
    t = np.arange(n) / 100.0
    rows = [
        f"{ti:.6f},{0.4 + 0.02 * math.sin(2 * math.pi * ti):.6f},{-0.1 + 0.02 * math.cos(2 * math.pi * ti):.6f},"
        f"{0.3 + 0.01 * ti:.6f},0.5"
        for ti in t
    ]
    path = folder / name
    path.write_text("t,x,y,z,sigma\n" + "\n".join(rows) + "\n", encoding="utf-8")
    return path


def read_terminal(master: int, proc: subprocess.Popen[bytes], timeout: float) -> bytes:
    """What ``proc`` wrote to the pseudo-terminal whose master end is ``master``, until it closed its end or ended, or
    ``timeout`` seconds passed."""
    seen = b""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        ready, _, _ = select.select([master], [], [], 0.1)
        if ready:
            try:
                chunk = os.read(master, 65536)
            except OSError:  # the child closed its end
                break
            if not chunk:
                break
            seen += chunk
        elif proc.poll() is not None:
            break
    return seen


def live_host() -> plugins.Host:
    """The registry built from the installed entry points, as the CLI sees it."""
    return plugins.load(environ={})


def host_with_plugin(name: str, hook: str, obj: object) -> plugins.Host:
    """The live host plus a one-off plugin module ``name`` whose ``hook`` (``register_readers``,
    ``register_solvers``, …) registers ``obj``."""

    def register_it(register: Any) -> None:
        register(obj)

    module = types.SimpleNamespace(__name__=name, **{hook: hookimpl(register_it)})
    return plugins.load(environ={}, modules=[module])


def pytest_terminal_summary(terminalreporter: Any) -> None:
    """The hostile-inbox figures (tests/hostile_figures.py), once, whenever a test that feeds them ran."""
    from .hostile_figures import line

    text = line()
    if text:
        terminalreporter.write_line(text)


def pytest_generate_tests(metafunc: pytest.Metafunc) -> None:
    for arg, kind in KIND_OF_ARG.items():
        if arg not in metafunc.fixturenames:
            continue
        needs: dict[str, object] = {}
        for mark in metafunc.definition.iter_markers("needs"):
            needs.update(mark.kwargs)
        params = []
        for name, obj in sorted(live_host().registry.objects[kind].items()):
            missing = [k for k, v in needs.items() if getattr(obj.capabilities, k, None) != v]
            marks = [pytest.mark.skip(reason=f"{name}: needs {', '.join(missing)}")] if missing else []
            params.append(pytest.param(obj, id=name, marks=marks))
        metafunc.parametrize(arg, params)


@pytest.fixture(scope="session")
def host() -> plugins.Host:
    """The live host."""
    return live_host()


@pytest.fixture(scope="session")
def short_demo_csv(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 6 s, 100 Hz synthetic demonstration (600 samples): small enough for every solver."""
    path = tmp_path_factory.mktemp("demo") / "short.csv"
    write_csv(experiment1_demo(duration=6.0, rate=100.0, seed=3), path)
    return path


@pytest.fixture
def rng() -> np.random.Generator:
    """A seeded generator."""
    return np.random.default_rng(12345)


@pytest.fixture(scope="session", autouse=True)
def every_trajectory_json_meets_its_schema(tmp_path_factory: pytest.TempPathFactory) -> Iterator[None]:
    """At the end of the session: every trajectory.json a job of it wrote (listed with its sha256 in that
    job's manifest.json, so a test's own broken stand-in is not one) is what schemas/
    trajectory.schema.json says."""
    yield
    import hashlib
    import json

    import jsonschema

    from . import trajfile

    bad = []
    for manifest in tmp_path_factory.getbasetemp().rglob("manifest.json"):
        try:
            outputs = json.loads(manifest.read_text(encoding="utf-8")).get("outputs", [])
        except (OSError, ValueError, AttributeError):
            continue  # not a manifest of a job (a test's fixture), or one a test broke on purpose
        for out in outputs if isinstance(outputs, list) else []:
            if not (isinstance(out, dict) and Path(str(out.get("path", ""))).name == "trajectory.json"):
                continue
            path = manifest.parent / str(out["path"])
            if path.is_file() and hashlib.sha256(path.read_bytes()).hexdigest() == out.get("sha256"):
                try:
                    trajfile.load(path)
                except jsonschema.ValidationError as exc:
                    bad.append(f"{path}: {exc.message[:300]}")
    assert not bad, "trajectory.json that its schema refuses:\n" + "\n".join(bad)
