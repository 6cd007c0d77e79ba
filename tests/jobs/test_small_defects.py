"""Issue 17's smaller defects, one test each."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from emgpost.engine import metrics
from emgpost.job import JobOptions
from emgpost.testing.bagfixtures import write_demo
from emgpost.testing.synth import experiment1_demo, write_csv
from emgpost.testing.synth_emg import write_demo_with_emg

from ..jobs.test_bad_input import _run


def test_jerk_mhav_is_null_without_outliers() -> None:
    t = np.linspace(0.0, 1.0, 201)
    z = np.zeros_like(t)
    pos, vel, acc = (np.column_stack([t**k, z, z]) for k in (4, 3, 2))
    jerk = np.column_stack([24 * t, z, z])  # |jerk| uniform over [0, 24]: no upper outliers
    m = metrics.profile(t, pos, vel, acc, jerk, ("x", "y", "z"))
    assert m["jerk_outliers"] == 0 and m["jerk_MHAV"] is None
    assert "jerk_MHAV" not in metrics.reduction(m, metrics.profile(t, pos, vel, acc, 2 * jerk, ("x", "y", "z")))
    spiky = jerk.copy()
    spiky[100, 0] = 100.0
    s = metrics.profile(t, pos, vel, acc, spiky, ("x", "y", "z"))
    assert s["jerk_outliers"] == 1 and s["jerk_MHAV"] == 100.0


def test_bag_without_sigma_runs_tight_and_names_the_reader_fix(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """No σ topic and no EMG: not an error, ρ_min everywhere, one note naming the bag's ways to give σ."""
    bag = write_demo(experiment1_demo(duration=3.0, rate=50.0, seed=1), tmp_path / "n.bag", "ros1", sigma_type="none")
    rc, out, err = _run(capsys, ["run", str(bag), "--out", str(tmp_path / "o")])
    assert rc == 0 and "(verified)" in out, err
    notes = [line for line in err.splitlines() if "no stiffness signal" in line]
    assert len(notes) == 1 and "constant_sigma=" in notes[0] and "sigma_topic=" in notes[0], err
    assert "sigma column" not in notes[0]  # the CSV wording does not fit a bag
    m = json.loads((tmp_path / "o" / "manifest.json").read_text())
    assert m["stiffness"]["source"] == "none" and m["tolerance"]["rho_used_max"] == m["tolerance"]["rho_min_m"]
    rc, out, err = _run(
        capsys, ["run", str(bag), "--out", str(tmp_path / "o"), "--reader-option", "constant_sigma=0.5"]
    )
    assert rc == 0 and "(verified)" in out and "no stiffness signal" not in err, err
    rc, out, err = _run(capsys, ["run", str(bag), "--out", str(tmp_path / "q"), "-q"])
    assert rc == 0 and err == "", err  # -q silences the note; the manifest still has it


@pytest.mark.parametrize("fmt,name", [("ros1", "d.bag"), ("ros2-mcap", "d2"), ("mcap-json", "d.mcap")])
def test_a_relative_topic_name_resolves_in_the_root_namespace(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], fmt: str, name: str
) -> None:
    bag = write_demo(experiment1_demo(duration=3.0, rate=50.0, seed=2), tmp_path / name, fmt)
    rc, out, err = _run(
        capsys,
        [
            "run",
            str(bag),
            "--out",
            str(tmp_path / "o"),
            "--reader-option",
            "pose_topic=robot/pose",
            "--reader-option",
            "sigma_topic=emg/sigma",
        ],
    )
    assert rc == 0 and "(verified)" in out, err
    rc, out, err = _run(
        capsys, ["run", str(bag), "--out", str(tmp_path / "o2"), "--reader-option", "pose_topic=robot/nothing"]
    )
    assert rc == 2 and "no such topic" in err and "/robot/pose" in err


def test_an_e_max_that_pins_sigma_warns(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "d").mkdir()
    pose = write_demo_with_emg(tmp_path / "d", duration=10.0)["pose"]
    notes = {}
    for e_max in ("1e-6", "1e6", None):
        out = tmp_path / f"o{e_max}"
        rc, _out, err = _run(
            capsys, ["run", str(pose), "-o", str(out), "-c", "box", *(["--e-max", e_max] if e_max else [])]
        )
        assert rc == 0, err
        notes[e_max] = [
            n
            for n in json.loads((out / "manifest.json").read_text())["stiffness"]["notes"]
            if n.startswith("warning: σ")
        ]
        assert all(n in err for n in notes[e_max])
    assert "saturated at 1" in notes["1e-6"][0] and "larger --e-max" in notes["1e-6"][0]
    assert "σ is below 0.01" in notes["1e6"][0] and "smaller --e-max" in notes["1e6"][0]
    assert notes[None] == []


@pytest.mark.parametrize("kind,article", [("exporter", "an exporter"), ("reader", "a reader"), ("solver", "a solver")])
def test_registration_error_reads_as_english(kind: str, article: str) -> None:
    from emgpost.errors import PluginError
    from emgpost.jobs import plugins

    class Nameless:
        name = "Not A Name"

    with pytest.raises(PluginError, match=f"^registered {article} without a valid name"):
        plugins.checked_name(kind, Nameless())


def _service(tmp_path: Path) -> tuple:
    from emgpost.app import service
    from emgpost.jobs import config
    from emgpost.jobs.plugins import load

    log = (tmp_path / "log.jsonl").open("w", encoding="utf-8")
    s = service.Service(
        tmp_path / "inbox",
        tmp_path / "outbox",
        config.JobConfig(options=JobOptions(report=False)),
        load(),
        settle=0.0,
        log=log,
        timeout=None,
    )
    s.start()
    for i in range(3):  # three contents: the same one twice would be a duplicate, not a job
        write_csv(experiment1_demo(duration=2.0, rate=50.0, seed=20 + i), s.inbox / f"d{i}.csv")
    return s, log


def test_status_never_lists_a_job_as_running_and_queued(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from emgpost.app import batch

    s, log = _service(tmp_path)
    seen: list[dict] = []
    real = batch.convert

    def spy(*a: object, **k: object) -> object:  # the real conversion; status.json read while it runs
        seen.append(json.loads((s.outbox / "status.json").read_text()))
        return real(*a, **k)

    monkeypatch.setattr(batch, "convert", spy)
    try:
        s.poll_once()  # the first look only notes each file's signature; the next one takes the settled files
        s.poll_once()
    finally:
        s.close()
        log.close()
    for st in seen:
        assert st["running"]["input"] not in st["queued"], st
    assert [st["running"]["input"] for st in seen] == ["d0.csv", "d1.csv", "d2.csv"]
    assert seen[0]["queued"] == ["d1.csv", "d2.csv"] and seen[2]["queued"] == []


def test_requeue_log_says_what_happened_not_the_internals(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from emgpost.app import batch, service
    from emgpost.errors import SolverError

    s, log = _service(tmp_path)

    def interrupted(*_a: object, **_k: object) -> object:
        s.abandon = True  # what interrupt() sets from the signal handler; a solver then wraps the interruption
        raise SolverError("clarabel failed: Requeue()")

    monkeypatch.setattr(batch, "convert", interrupted)
    try:
        s.poll_once()
        with pytest.raises(service.Requeue):
            s.poll_once()
    finally:
        s.close()
        log.close()
    evs = [json.loads(line) for line in (tmp_path / "log.jsonl").read_text().splitlines()]
    (req,) = [e for e in evs if e["event"] == "requeued"]
    assert (
        "second stop signal" in req["reason"]
        and "Requeue" not in json.dumps(req)
        and "SolverError" not in json.dumps(req)
    )
    assert (s.inbox / "d0.csv").is_file() and not list((s.inbox / "failed").iterdir())


def test_joint_margins_are_radians_not_mm(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from emgpost.jobs import manifest

    from ..plugins.exporters.test_program_paths import joint_bag

    src = tmp_path / "in"
    src.mkdir()
    joint_bag(src)
    rc, out, err = _run(
        capsys,
        [
            "batch",
            str(src),
            "--out",
            str(tmp_path / "out"),
            "--no-report",
            "--set",
            "reader_options.constant_sigma=0.5",
        ],
    )
    assert rc == 0, out + err
    (row,) = [ln for ln in out.splitlines() if ln.startswith("arm_bag")]
    assert row.split()[1] == "done" and row.split()[-3] == "mrad" and " mm" not in row
    rc, out, err = _run(
        capsys, ["run", str(src / "arm_bag"), "--out", str(tmp_path / "one"), "--reader-option", "constant_sigma=0.5"]
    )
    assert rc == 0 and re.search(r"worst margin \d+\.\d{4} mrad \(verified\)", out) and " mm " not in out, out
    assert (
        manifest.margin_text(0.0012, "joint") == "1.2000 mrad"
        and manifest.margin_text(0.0012, "cartesian") == "1.2000 mm"
    )


def _commands() -> list[list[str]]:
    import click

    from emgpost.app import cli

    cli.main(["--help"])  # registers plugin commands and the verbosity options, as every invocation does
    out = []

    def walk(group: click.Group, path: list[str]) -> None:
        for name, cmd in group.commands.items():
            out.append([*path, name])
            if isinstance(cmd, click.Group):
                walk(cmd, [*path, name])

    walk(cli.cli, [])
    return out


def test_every_command_takes_verbose_and_quiet(capsys: pytest.CaptureFixture[str]) -> None:
    from emgpost.app import cli

    cmds = _commands()
    assert {"run", "batch", "watch", "plugins", "backends", "config"} <= {c[0] for c in cmds}
    for cmd in cmds:
        for flag in ("-v", "-vv", "-q", "--verbose", "--quiet"):
            assert cli.main([*cmd, flag, "--help"]) == 0, (cmd, flag, capsys.readouterr())
    capsys.readouterr()


def test_verbosity_changes_what_is_logged(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A bag with no σ: -q hides the note lines of the stiffness stage and the progress; -v adds emgpost's INFO messages."""
    import logging

    from emgpost.app import cli

    bag = write_demo(experiment1_demo(duration=3.0, rate=50.0, seed=1), tmp_path / "n.bag", "ros1", sigma_type="none")
    args = ["run", str(bag), "--reader-option", "constant_sigma=0.5"]
    assert cli.main([*args, "--out", str(tmp_path / "a"), "-q"]) == 0
    quiet = capsys.readouterr()
    assert quiet.err == "" and "(verified)" in quiet.out
    logging.getLogger("emgpost.test").info("an info line")  # nothing shown at the default level
    assert capsys.readouterr().err == ""
    assert cli.main(["plugins", "-v"]) == 0
    assert logging.getLogger("emgpost").getEffectiveLevel() == logging.INFO
    assert cli.main(["plugins", "-vv"]) == 0 and logging.getLogger("emgpost").getEffectiveLevel() == logging.DEBUG
    assert cli.main(["plugins"]) == 0 and logging.getLogger("emgpost").getEffectiveLevel() == logging.WARNING
    capsys.readouterr()


@pytest.mark.parametrize("fmt,name", [("ros1", "d.bag"), ("ros2-mcap", "d2")])
def test_stiffness_source_names_the_bag_topic(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], fmt: str, name: str
) -> None:
    bag = write_demo(experiment1_demo(duration=3.0, rate=50.0, seed=4), tmp_path / name, fmt)
    rc, out, err = _run(capsys, ["run", str(bag), "--out", str(tmp_path / "o")])
    assert rc == 0, err
    source = json.loads((tmp_path / "o" / "manifest.json").read_text())["stiffness"]["source"]
    assert source == "sigma topic /emg/sigma" and "column" not in source
