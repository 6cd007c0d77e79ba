"""First contact: the mistakes a new user makes with their own recording, each with its outcome.

One table in four files: this one (plugin names and options, exporter options, job files, `emgpost example`),
test_first_contact_files.py, test_first_contact_units.py and test_first_contact_bags.py; the row, the builders of
its input and the check every row gets are in tests/jobs/mistakes.py. Each row is a realistic mistake: how its input
is made (a real CSV, a real ROS 1 / ROS 2 bag written with rosbags, a real MCAP file, or one of the real third-party
bags when ``../shared`` is there), the command line, the exit status, and what the message must say. A mistake the tool should simply take
(a BOM, upper-case column names, a ``;``-separated file, a planar x, y file) is a row with exit 0, and its
check says what was read. Every other row exits 2 with exactly one line on stderr, ``Error: ...``, that
names the file (or, for an option refused before the read, the option) and the fix; no traceback, and no
output folder is left behind.

The CSV reader reads ``;``-, tab- and blank-separated files (the header line says which, as a spreadsheet's
``sep=;`` line does) and refuses decimal commas with the fix: a ``;`` file with ``.`` decimals is unambiguous,
one with ``,`` decimals is not worth guessing at. A CSV with ``x, y`` and no ``z`` is a planar demonstration,
fitted with box constraints by default, like a turtlesim bag.

A recording without any stiffness source (a bag with poses only, a CSV without ``sigma``) runs at the tight
tolerance, ρ_min everywhere, with one note naming how to give σ. A tolerance the recording cannot meet
(position, orientation or joints) is exit 2, naming the problem, the option and a value that fits.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from emgpost.app import cli

from ..conftest import EXAMPLE, ROOT
from .mistakes import FAST, RUN, Row, check, csv, example, fanuc, ids, job_file, manifest_of, missing

# a table, one mistake a row (two lines where it is long), left as written by the formatter
# fmt: off
ROWS: list[Row] = [
    # ---- plugin names and options
    Row("-e krll", csv(), [*RUN, "-e", "krll"], 2, ["no exporter named 'krll'", "did you mean 'krl'?"]),
    Row("-c cylnder", csv(), [*RUN, "-c", "cylnder"], 2, ["no constraint set named 'cylnder'", "did you mean 'cylinder'?"]),
    Row("-s clarabell", csv(), [*RUN, "-s", "clarabell"], 2, ["no solver named 'clarabell'", "did you mean 'clarabel'?"]),
    Row("--mapper lineer", csv(), [*RUN, "--mapper", "lineer"], 2, ["no stiffness mapper named 'lineer'", "did you mean 'linear'?"]),
    Row("--time-law constant_speed", csv(), [*RUN, "--time-law", "constant_speed"], 2, ["'constant_speed' is not one of", "'constant-speed'"]),
    Row("a typo'd --constraint-option", csv(),
        [*RUN, "--constraint-option", "stop_sped=0.01"], 2, ["--constraint-option stop_sped", "did you mean 'stop_speed'?"]),
    Row("a typo'd --solver-option", csv(),
        [*RUN, "-s", "clarabel", "--solver-option", "max_itr=50"], 2, ["--solver-option max_itr", "did you mean 'max_iter'?"]),
    Row("a typo'd --export-option", csv(), [*RUN, "-e", "krl", "--export-option", "krl.moton=lin"], 2, ["export option krl.moton", "did you mean 'motion'?"]),
    Row("a typo'd --mapper-option", csv(),
        [*RUN, "--mapper", "power", "--mapper-option", "gama=2"], 2, ["'power' has no option 'gama'", "valid options: gamma"]),
    Row("a bag's reader option on a CSV", csv(),
        [*RUN, "--reader-option", "pose_topic=/robot/pose"], 2, ["{name}", "unknown reader option(s) pose_topic", "a CSV file has none"]),
    Row("a typo'd CSV reader option", csv(), [*RUN, "--reader-option", "emg_scal=2"], 2, ["{name}", "did you mean 'emg_scale'?"]),
    Row("an unknown --set key", csv(), [*RUN, "--set", "rho_mn=0.004"], 2, ["unknown key 'rho_mn'", "did you mean 'rho_min'?"]),
    # ---- exporter options: bounded, and checked before the read
    Row("urscript.feature=1e308", csv(),
        [*RUN, "-e", "urscript", "--export-option", "urscript.feature=[1e308,0,0,0,0,0]"], 2,
        ["exporter 'urscript': option feature=[1e+308, 0, 0, 0, 0, 0]", "must be 6 values", "emgpost backends"]),
    Row("krl.tool=99 with a misspelt input: the option is refused first", missing,
        [*RUN, "-e", "krl", "--export-option", "krl.tool=99"], 2, ["exporter 'krl': option tool=99: must be an integer in 1..16"]),
    Row("a NaN exporter option", csv(),
        [*RUN, "-e", "krl", "--export-option", "krl.speed=NaN"], 2, ["exporter 'krl': option speed=NaN: must be demo or a number in (0, 2]"]),
    Row("Fanuc uframe=99", fanuc(csv()),
        [*RUN, "-e", "fanuc-ls", "--set", "fanuc-ls.uframe=99"], 2, ["exporter 'fanuc-ls': option uframe=99: must be an integer in 0..9"]),
    Row("an exporter option out of bounds in the job file", job_file('exporters = ["krl"]\n[export_options.krl]\nbase = 99\n'),
        [*RUN, "--config", "{tmp}/job.toml"], 2, ["job.toml", "option base=99: must be an integer in 0..32"]),
    # ---- job files
    Row("--config names a missing file", csv(), [*RUN, "--config", "{tmp}/nosuch.toml"], 2, ["nosuch.toml: cannot read the job file"]),
    Row("--config names the CSV", csv(), [*RUN, "--config", "{input}"], 2, ["demo.csv: not valid TOML"]),
    Row("a typo'd key in the job file", job_file('consraints = "box"\n'),
        [*RUN, "--config", "{tmp}/job.toml"], 2, ["job.toml: unknown key 'consraints'", "did you mean 'constraints'?"]),
    # ---- emgpost example
    Row("example over an existing file", example, ["example", "{input}"], 2, ["demo_small.csv exists; pass --force"]),
    Row("example to a non-CSV name", lambda tmp: None, ["example", "{tmp}/demo.txt"], 2, ["demo.txt: the example is a CSV file", "ending in .csv"]),
]
# fmt: on


@pytest.mark.parametrize("row", ROWS, ids=ids(ROWS))
def test_first_contact(row: Row, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    check(row, tmp_path, capsys)


def test_the_table_holds_the_mistakes_the_issue_names() -> None:
    from . import test_first_contact_bags, test_first_contact_files, test_first_contact_units

    rows = [*ROWS, *test_first_contact_files.ROWS, *test_first_contact_units.ROWS, *test_first_contact_bags.ROWS]
    assert len(rows) >= 40 and len(set(ids(rows))) == len(rows)
    text = " ".join(r.what for r in rows)
    for mistake in ("time", "pos_x", "percent", "mm", "ms", "';'", "2-D", "topic", "krll", "cylnder", "clarabell"):
        assert mistake in text, mistake
    assert sum(r.rc == 2 for r in rows) >= 40


def test_the_example_command_writes_the_bundled_demo(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """`emgpost example` writes the package data, a byte-for-byte copy of fixtures/demo_small.csv, and runs."""
    shipped = ROOT / "emgpost" / "data" / "demo_small.csv"
    assert shipped.read_bytes() == EXAMPLE.read_bytes(), "copy fixtures/demo_small.csv to emgpost/data/"
    monkeypatch.chdir(tmp_path)
    assert cli.main(["example"]) == 0
    assert (tmp_path / "demo_small.csv").read_bytes() == EXAMPLE.read_bytes()
    assert cli.main(["example", "--force", "other.csv"]) == 0 and (tmp_path / "other.csv").is_file()
    assert cli.main(["example"]) == 2  # never overwrites without --force
    assert cli.main(["example", "--force"]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["demo_small.csv", "other.csv"]  # atomic: no .part left
    assert cli.main(["run", "demo_small.csv", "--out", "out/demo", "-q", *FAST]) == 0
    assert manifest_of(tmp_path / "out" / "demo")["verification"]["passed"]


def test_demo_generators_import_without_pytest(tmp_path: Path) -> None:
    """emgpost.testing's generators import where pytest is not installed."""
    import subprocess
    import sys

    code = (
        "import sys; sys.modules['pytest'] = None\n"
        "import emgpost.testing.synth, emgpost.testing.synth_emg, emgpost.testing.bagfixtures\n"
        "assert emgpost.testing.synth.experiment1_demo(duration=1.0, rate=50.0, seed=1).t.size == 50\n"
        "try:\n    from emgpost.testing import ExporterContract\nexcept ImportError as e:\n    print(e)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 0, proc.stderr
    assert "ExporterContract needs pytest" in proc.stdout
