"""The job's imports are a stage of their own after the read: the manifest times them on their own line."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from emgpost.jobs import warm

from ..conftest import ROOT

JOB = """
import json, sys
from emgpost.app import cli
before = sorted(m for m in ("scipy.linalg", "scipy.sparse", "emgpost.engine.lsq") if m in sys.modules)
rc = cli.main(["run", "-q", sys.argv[1], "--out", sys.argv[2]])
print(json.dumps({"rc": rc, "before": before}))
"""


def _small_job(code: str, out: Path) -> dict[str, object]:
    """What ``code`` prints last (JSON) after running ``emgpost run`` on the small demo into ``out``."""
    proc = subprocess.run(
        [sys.executable, "-c", code, str(ROOT / "fixtures" / "demo_small.csv"), str(out)],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    got: dict[str, object] = json.loads(proc.stdout.strip().splitlines()[-1])
    return got


def test_the_manifest_has_an_imports_line_between_the_read_and_the_fit(tmp_path: Path) -> None:
    out = tmp_path / "out"
    got = _small_job(JOB, out)
    assert got == {"rc": 0, "before": []}  # importing the CLI (plugins loaded) leaves the fit's imports to the job
    timing = json.loads((out / "manifest.json").read_text())["timing_s"]
    keys = list(timing)
    assert keys[:3] == ["read", "stiffness", "imports"] and keys[3] == "constraints", keys
    assert timing["imports"] >= 0 and abs(timing["total"] - sum(v for k, v in timing.items() if k != "total")) < 1e-9


def test_a_module_that_fails_to_import_is_left_to_its_stage() -> None:
    warm.import_all(("emgpost_no_such_module_xyz", "json"))
    assert "json" in sys.modules and "emgpost_no_such_module_xyz" not in sys.modules


def test_every_job_import_exists() -> None:
    import importlib.util

    assert all(importlib.util.find_spec(name) is not None for name in warm.JOB_IMPORTS)


BAD_JOB = """
import json, sys
from emgpost.app import cli
rc = cli.main(["run", "-q", sys.argv[1], "--out", sys.argv[2]])
print(json.dumps({"rc": rc, "after": sorted(m for m in ("scipy.sparse", "emgpost.jobs.fitting") if m in sys.modules)}))
"""


def test_an_input_refused_at_the_read_never_pays_for_the_fits_imports(tmp_path: Path) -> None:
    bad = tmp_path / "bad.csv"
    bad.write_text("t,x,y,z,sigma\n" + "".join(f"{i / 100},0,0,0,0.5\n" for i in range(20)) + "0.2,zero,0,0,0.5\n")
    proc = subprocess.run(
        [sys.executable, "-c", BAD_JOB, str(bad), str(tmp_path / "out")],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    got = json.loads(proc.stdout.strip().splitlines()[-1])
    assert got == {"rc": 2, "after": []}, proc.stderr[-2000:]
    assert "line 22" in proc.stderr and "'zero' is not a number" in proc.stderr


SIGMA_JOB = """
import json, sys
from emgpost.app import cli
rc = cli.main(["run", "-q", sys.argv[1], "--out", sys.argv[2]])
chain = ("emgpost.semg.calibration", "emgpost.semg.emgsigma", "emgpost.semg.filters", "emgpost.semg.quality")
print(json.dumps({"rc": rc, "chain": sorted(m for m in chain if m in sys.modules)}))
"""


def test_a_sigma_column_job_never_imports_the_semg_chain(tmp_path: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-c", SIGMA_JOB, str(ROOT / "fixtures" / "demo_small.csv"), str(tmp_path / "out")],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert json.loads(proc.stdout.strip().splitlines()[-1]) == {"rc": 0, "chain": []}, proc.stderr[-2000:]
    stiffness = json.loads((tmp_path / "out" / "manifest.json").read_text())["stiffness"]
    assert stiffness["source"] == "sigma column"


GC_JOB = """
import gc, json, sys
from emgpost.app import cli
seen = []
def probe(phase, info):
    if phase == "start":  # a collection begins: were the fit's modules being imported?
        seen.append({"fit": "emgpost.jobs.fitting" in sys.modules, "sparse": "scipy.sparse" in sys.modules})
gc.callbacks.append(probe)
rc = cli.main(["run", "-q", sys.argv[1], "--out", sys.argv[2]])
print(json.dumps({"rc": rc, "on": gc.isenabled(), "frozen": gc.get_freeze_count(), "seen": seen}))
"""


def test_a_job_collects_garbage_but_not_over_the_modules_it_imported(tmp_path: Path) -> None:
    """The collector runs during the job; the imports' objects are frozen, not scanned by every collection."""
    got = _small_job(GC_JOB, tmp_path / "out")
    assert got["rc"] == 0 and got["on"]
    assert isinstance(got["frozen"], int) and got["frozen"] > 10_000  # start-up's and the fit's modules and classes
    seen = got["seen"]
    assert isinstance(seen, list) and any(s["fit"] for s in seen)  # the job's work collects as usual


def test_the_imports_pause_the_collector_and_restore_it() -> None:
    import gc

    assert gc.isenabled()
    warm.import_all(("json",))
    assert gc.isenabled()
    gc.disable()  # a caller's own choice is left alone
    try:
        warm.import_all(("json",))
        assert not gc.isenabled()
    finally:
        gc.enable()
