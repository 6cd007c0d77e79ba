"""The robot programs of the bundled example from the command line, and third-party checkers (krllint,
rapidchecker) on them when they are installed."""

from __future__ import annotations

import importlib.util
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from emgpost.jobs import plugins

from ...conftest import EXAMPLE
from .programs import rapidchecker, run

# ------------------------------------------------------------------ every program format from the command line

DONE_WHEN = ("krl", "rapid", "urscript", "fmu2", "fmu3", "ros2-mcap")


@pytest.mark.skipif(
    not set(DONE_WHEN) <= set(plugins.load(environ={}).registry.exporters),
    reason="the exporter plugins are not entry points yet (pyproject.toml [project.entry-points.emgpost])",
)
def test_cli_run_exports_everything_for_the_bundled_example(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """`emgpost run DEMO --export krl,rapid,urscript,fmu2,fmu3,ros2-mcap`, names listed by `emgpost backends`."""
    import json

    from emgpost.app import cli

    assert cli.main(["backends", "--json"]) == 0
    listed = {it["name"] for it in json.loads(capsys.readouterr().out)["backends"] if it["kind"] == "exporter"}
    assert set(DONE_WHEN) <= listed
    out = tmp_path / "o"
    assert cli.main(["run", str(EXAMPLE), "--out", str(out), "--export", ",".join(DONE_WHEN), "--quiet"]) == 0
    names = {str(p.relative_to(out)) for p in out.rglob("*") if p.is_file()}
    assert {
        "demo_small.src",
        "demo_small.dat",
        "demo_small.mod",
        "demo_small.script",
        "demo_small_fmi2.fmu",
        "demo_small_fmi3.fmu",
        "demo_small_ros2_mcap/metadata.yaml",
        "demo_small_ros2_mcap/demo_small_ros2_mcap.mcap",
        "manifest.json",
    } <= names


# ------------------------------------------------------------------ third-party checkers (optional test tools)


KRLLINT = shutil.which("krllint", path=os.pathsep.join([str(Path(sys.executable).parent), os.environ.get("PATH", "")]))


@pytest.mark.skipif(KRLLINT is None, reason="krllint not installed (pip install krllint)")
def test_krllint_finds_nothing(oriented: tuple, rhost: plugins.Host, oriented_csv: Path, tmp_path: Path) -> None:
    """krllint (KRL style: keyword case, indentation, whitespace) on both motion styles."""
    run(rhost, oriented_csv, tmp_path / "lin", ("krl",), krl={"motion": "lin"})
    run(rhost, oriented_csv, tmp_path / "st", ("krl",), krl={"status": 6, "turn": 27})
    run(rhost, oriented_csv, tmp_path / "demo", ("krl",), krl={"motion": "lin", "speed": "demo"})
    files = [
        oriented[1] / "oriented.src",
        oriented[1] / "oriented.dat",
        tmp_path / "lin" / "oriented.src",
        tmp_path / "st" / "oriented.src",
        tmp_path / "st" / "oriented.dat",
        tmp_path / "demo" / "oriented.src",
    ]
    res = subprocess.run([str(KRLLINT), *map(str, files)], capture_output=True, text=True, check=False)
    # krllint exits 0 even with findings: read its summary
    for what in ("violated conventions", "possible refactorings", "found warnings", "found errors", "fatal errors"):
        counts = re.findall(rf"(\d+) {what}", res.stdout)
        assert counts and set(counts) == {"0"}, res.stdout


def test_rapidchecker_accepts_the_module(
    oriented: tuple, rhost: plugins.Host, oriented_csv: Path, tmp_path: Path
) -> None:
    """rapidchecker (a pyparsing RAPID grammar; AGPL, so only run as a CLI here)."""
    if importlib.util.find_spec("rapidchecker") is None:
        pytest.skip("rapidchecker not installed (pip install rapidchecker)")
    shutil.copy(oriented[1] / "oriented.mod", tmp_path / "oriented.mod")
    res = rapidchecker(tmp_path, "oriented.mod")
    assert res.returncode == 0, res.stdout + res.stderr
    run(rhost, oriented_csv, tmp_path / "demo", ("rapid",), rapid={"speed": "demo", "proc": "Weld1"})
    shutil.copy(tmp_path / "demo" / "oriented.mod", tmp_path / "speeds.mod")
    res = rapidchecker(tmp_path, "speeds.mod")
    assert res.returncode == 0, res.stdout + res.stderr
    assert "    PROC orientedPath()" in (tmp_path / "oriented.mod").read_text().splitlines()  # a named routine, no main
    broken = (tmp_path / "oriented.mod").read_text().replace("MoveL pEmg3, vEmg", "MoveL pEmg3 vEmg")
    (tmp_path / "broken.mod").write_text(broken)
    res = rapidchecker(tmp_path, "broken.mod")
    assert res.returncode == 1 and "Expected ';'" in res.stdout  # the checker really checks
