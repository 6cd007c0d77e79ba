"""Start-up imports stay at the floor: what each command imports, not how long it takes.

``emgpost --help``, ``--version`` and ``plugins`` load every plugin (plugins
may add commands) but none of the heavy modules a stage needs: those are
imported inside the function or stage that uses them. Each check runs in a
new interpreter, so ``sys.modules`` holds exactly what the command imported.
Timings are in ``bench/startup_bench.py``, not here.
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

from emgpost.engine import prefix

from ..conftest import ROOT

# Heavy third-party modules, and emgpost's own job machinery, that no start-up path may import.
HEAVY = (
    "scipy.sparse",
    "scipy.linalg",
    "scipy.signal",
    "scipy.stats",
    "scipy.optimize",
    "scipy.interpolate",
    "scipy.spatial",
    "scipy.integrate",
    "scipy.fft",
    "scipy.special",
    "rosbags",
    "mcap",
    "mcap_ros2",
    "mcap_protobuf",
    "google.protobuf",
    "ruamel",
    "toppra",
    "matplotlib",
    "fmpy",
    "clarabel",
    "piqp",
    "proxsuite",
    "dask",
    "distributed",
    "ray",
    "hypothesis",
    "jsonschema",
    "pandas",
    "rich",
    "xml.etree",
    "emgpost.jobs.pipeline",
    "emgpost.trajectory",
    "emgpost.engine.search",
    "emgpost.semg.filters",
    "emgpost.semg.envelope",
    "emgpost.engine.verify",
    "emgpost.engine.timelaw",
    "emgpost.export.program",
)
# Imported at registration by another module (plugins/emgpost_constraints/cylinder.py).
ELSEWHERE = ("scipy.ndimage",)

PROBE = """
import contextlib, io, json, sys
from emgpost.app import cli
names = json.loads(sys.argv[1])
for args in json.loads(sys.argv[2]):
    with contextlib.redirect_stdout(io.StringIO()):
        rc = cli.main(args)
    assert rc == 0, (args, rc)
print(json.dumps(sorted(n for n in sys.modules if any(n == h or n.startswith(h + ".") for h in names))))
"""


def loaded(commands: list[list[str]], names: tuple[str, ...] = HEAVY + ELSEWHERE, cwd: Path | None = None) -> list[str]:
    """The modules among ``names`` (and their submodules) a new interpreter holds after running ``commands``."""
    proc = subprocess.run(
        [sys.executable, "-c", PROBE, json.dumps(names), json.dumps(commands)],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
        cwd=cwd or ROOT,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def not_elsewhere(mods: list[str]) -> list[str]:
    """``mods`` less what the modules in ELSEWHERE import themselves (scipy.ndimage pulls in scipy.special)."""
    if not any(m.startswith(ELSEWHERE) for m in mods):
        return mods
    code = (
        f"import sys, numpy, scipy; before = set(sys.modules); import {', '.join(ELSEWHERE)}; "
        "print('\\n'.join(set(sys.modules) - before))"
    )
    pulled = set(
        subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=True
        ).stdout.split()
    )
    return [m for m in mods if m not in pulled and not m.startswith(ELSEWHERE)]


@pytest.mark.parametrize(
    "args",
    [
        ["--help"],
        ["--version"],
        ["plugins"],
        ["plugins", "--json"],
        ["run", "--help"],
        ["batch", "--help"],
        ["watch", "--help"],
        ["config", "--help"],
    ],
)
def test_start_up_imports_nothing_heavy(args: list[str]) -> None:
    got = not_elsewhere(loaded([args]))
    assert got == [], f"emgpost {' '.join(args)} imports {got}; import them inside the function or stage that uses them"


def test_every_plugin_is_registered_without_its_heavy_imports() -> None:
    """The registry (names, capabilities as data) is complete while nothing heavy is imported."""
    assert not_elsewhere(loaded([["plugins", "--json"]])) == []
    from emgpost.jobs import plugins

    host = plugins.load()
    for kind in ("reader", "mapper", "constraint", "solver", "exporter"):
        assert host.registry.objects[kind], kind
    assert {"clarabel", "piqp", "proxsuite"} <= set(host.registry.solvers)
    assert {"csv", "mcap", "rosbag"} <= set(host.registry.readers)
    assert {"krl", "rapid", "urscript", "fmu2", "ros2-mcap", "poses-csv", "spline-json"} <= set(host.registry.exporters)


# What only a read, a solve or an export uses, which the modules defining the registered classes import there:
# `emgpost plugins` imports every such module, so none of these (`emgpost backends` takes emgpost.problem's cone plan).
AT_WORK = (
    "tempfile",
    "zipfile",
    "subprocess",
    "difflib",
    "emgpost.problem",
    "emgpost.companions",
    "emgpost.csvtable",
    "emgpost.sigma",
    "emgpost.export.paths",
    "emgpost.export.margins",
    "emgpost.export.viapoints",
    "emgpost_fmu.csource",
)


def test_listing_the_plugins_imports_only_what_registration_needs() -> None:
    assert loaded([["plugins"], ["plugins", "--json"]], names=AT_WORK) == []
    assert loaded([["backends"]], names=AT_WORK) == ["emgpost.problem"]


@pytest.mark.parametrize("args", [["plugins"], ["plugins", "--json"], ["backends"], ["backends", "--json"]])
def test_listing_the_plugins_and_backends_imports_no_numpy(args: list[str]) -> None:
    """Registration is classes and capabilities as data: numpy (its import and its BLAS threads) waits for a job."""
    got = loaded([args], names=("numpy",))
    assert got == [], f"emgpost {' '.join(args)} imports {got[:5]}; defer numpy to the functions that use it"


def test_loading_the_registry_for_a_job_imports_no_numpy() -> None:
    """A job's registry load (every plugin imported, hooks called) leaves numpy to the stages that compute."""
    code = (
        "import sys; from emgpost.jobs import plugins; host = plugins.load(); "
        "print(len(host.registry.exporters), 'numpy' in sys.modules)"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=True, cwd=ROOT
    )
    count, numpy_loaded = proc.stdout.split()
    assert int(count) > 0 and numpy_loaded == "False", proc.stdout


def test_constraint_sets_register_without_scipy_ndimage() -> None:
    assert loaded([["plugins"]], names=ELSEWHERE) == []


def test_job_machinery_imports_the_sEMG_chain_only_when_it_runs(tmp_path: Path) -> None:
    """Importing the pipeline (batch, watch, config check do) leaves scipy.signal out; a CSV with σ never needs it."""
    code = "import sys, emgpost.jobs.pipeline, emgpost.jobs.config, emgpost.app.batch; print(sorted(m for m in sys.modules if m.startswith('scipy.signal')))"
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=True, cwd=ROOT
    )
    assert proc.stdout.strip() == "[]"
    out = tmp_path / "out"
    got = loaded(
        [["run", "--quiet", str(ROOT / "fixtures" / "demo_small.csv"), "--out", str(out)]],
        names=("scipy.signal", "rosbags", "mcap", "toppra", "matplotlib", "fmpy", "piqp", "proxsuite"),
    )
    assert got == [], got
    assert (out / "manifest.json").is_file()


def test_version_loads_no_plugin_unless_one_is_required() -> None:
    """``--version`` alone imports no plugin module; a required plugin is still checked first."""
    assert loaded([["--version"]], names=("emgpost_csv", "emgpost_robots", "emgpost_ros")) == []
    assert loaded([["--version"], ["plugins"]], names=("emgpost_csv",)) == ["emgpost_csv"]
    proc = subprocess.run(
        [sys.executable, "-m", "emgpost", "--require-plugin", "emgpost_no_such_plugin", "--version"],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
        cwd=ROOT,
    )
    assert proc.returncode == 2 and "emgpost_no_such_plugin" in proc.stderr, proc.stderr


def test_a_built_in_command_and_its_help_import_no_plugin() -> None:
    """A built-in command needs no plugin's register_commands: ``run --help`` imports no plugin module."""
    plugin_modules = ("emgpost_csv", "emgpost_robots", "emgpost_ros", "emgpost_fanuc", "emgpost_clarabel")
    for args in (["run", "--help"], ["batch", "--help"], ["config", "--help"], ["example", "--help"]):
        assert loaded([args], names=plugin_modules) == [], args


def test_help_and_version_import_neither_the_job_options_nor_importlib_metadata() -> None:
    """The command list needs the commands' one-line help, not their options; the version needs no metadata parser."""
    assert loaded([["--help"]], names=("emgpost.job", "importlib.metadata")) == []
    assert loaded([["--version"]], names=("numpy", "emgpost.types", "importlib.metadata")) == []
    assert "emgpost.job" in loaded([["run", "--help"]], names=("emgpost.job",))


def test_the_command_list_imports_the_third_party_entry_modules_and_plugins_what_they_register() -> None:
    """``--help`` imports a third-party plugin's entry module (for its commands) and none of the host's own (they
    add none: plugins.FIRST_PARTY_COMMANDS), nor numpy; ``plugins`` imports what every plugin registers."""
    registered = ("emgpost_fanuc.ls", "emgpost_robots.krl", "emgpost_constraints.ball")
    assert loaded([["--help"]], names=registered) == []
    assert loaded([["plugins"]], names=registered) == sorted(registered)
    assert loaded([["--help"]], names=("emgpost_fanuc", "emgpost_csv", "emgpost_clarabel", "numpy")) == [
        "emgpost_fanuc"
    ]


def test_the_garbage_collector_is_paused_for_start_up_only() -> None:
    """Paused while plugins load and the line is parsed; on again when a command's work starts and after main."""
    import gc

    import click

    from emgpost.app import cli

    seen: dict[str, bool] = {}

    @click.command("gc-probe-test")
    def probe() -> None:
        seen["on"] = gc.isenabled()

    assert gc.isenabled()
    cli.cli.add_command(probe)
    try:
        assert cli.main(["gc-probe-test"]) == 0
    finally:
        cli.cli.commands.pop("gc-probe-test", None)
    assert seen == {"on": True} and gc.isenabled()
    assert cli.main(["--version"]) == 0 and gc.isenabled()
    gc.disable()  # a caller's own choice is left alone
    try:
        assert cli.main(["--version"]) == 0 and not gc.isenabled()
    finally:
        gc.enable()


def test_a_job_without_programs_imports_neither_the_program_machinery_nor_importlib_metadata(tmp_path: Path) -> None:
    """The exporters' progress and the manifest's versions come from light modules (export.progress, entrypoints)."""
    out = tmp_path / "out"
    args = ["run", "--quiet", str(ROOT / "fixtures" / "demo_small.csv"), "--out", str(out)]
    got = loaded(
        [[*args, "-e", "spline-json", "-e", "samples-csv"]],
        names=("importlib.metadata", "emgpost.export.program", "emgpost.export.viapoints", "emgpost.export.paths"),
    )
    assert got == [], got
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["environment"]["dependencies"]["numpy"], manifest["environment"]
    assert manifest["environment"]["search_fit_loop"] == ("numpy" if prefix.kernel is None else "compiled")


def test_a_job_leaves_what_scipy_imports_unused_unexecuted_and_usable(tmp_path: Path) -> None:
    """numpy's submodules and pydoc (imported by scipy's array-API layer) are deferred: not run by a job, real on use."""
    out = tmp_path / "out"
    code = (
        "import sys\nfrom emgpost.app import cli\n"
        f"assert cli.main(['run', '--quiet', {str(ROOT / 'fixtures' / 'demo_small.csv')!r}, '--out', {str(out)!r}]) == 0\n"
        "import scipy.sparse\n"
        "ran = {n: type(sys.modules[n]).__name__ != '_LazyModule' for n in cli.UNUSED_MODULES if n in sys.modules}\n"
        "print(sorted(ran.items()))\n"
        "import numpy.testing\nnumpy.testing.assert_allclose([1.0], [1.0])\n"
        "from numpy.testing import assert_array_equal\n"
        "import numpy as np\nx, w = np.polynomial.legendre.leggauss(2)\n"
        "print(type(sys.modules['numpy.testing']).__name__, assert_array_equal.__module__, round(float(w.sum()), 12))\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-3000:]
    ran, used = proc.stdout.strip().splitlines()[-2:]
    got = dict(ast.literal_eval(ran))
    assert {"numpy.char", "numpy.f2py", "numpy.polynomial", "numpy.testing", "pydoc", "scipy.sparse.csr"} <= set(got), (
        ran
    )
    assert not any(got.values()), ran  # imported by scipy, never executed
    assert used == "module numpy.testing._private.utils 2.0", used  # the real modules once read
    assert (out / "manifest.json").is_file()


def test_a_deferred_module_already_imported_is_left_alone() -> None:
    code = (
        "import sys, json.tool\nfrom emgpost import lazy\n"
        "before = list(sys.meta_path)\nlazy.defer(('json.tool',))\n"
        "assert sys.meta_path == before and type(sys.modules['json.tool']).__name__ == 'module'\n"
        "lazy.defer(('xml.dom.minidom',)); lazy.defer(('xml.dom.minidom',))\n"
        "assert len(sys.meta_path) == len(before) + 1\n"
        "import xml.dom.minidom as m\nassert type(m).__name__ == '_LazyModule'\n"
        "assert m.parseString('<a/>').documentElement.tagName == 'a' and type(m).__name__ == 'module'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120, cwd=ROOT)
