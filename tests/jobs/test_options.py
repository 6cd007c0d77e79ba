"""One source of truth for job options.

* a new ``JobOptions`` field with its ``Opt`` is seen by the CLI (help and parsing), the generated
  schema and the config loader, with no other edit;
* ``run --config`` / ``--set`` and the precedence job file < ``--set`` < explicit flags;
* every option, exporter options included, is refused before the read (did you mean …); an exporter
  that cannot take the demonstration is refused after the read and before the fit; so is an
  unwritable ``--out`` before the read.
"""

from __future__ import annotations

import dataclasses
import json
import types
from pathlib import Path
from typing import Any

import click
import jsonschema
import numpy as np
import pytest
from click.testing import CliRunner

import emgpost.job
from emgpost import hookimpl
from emgpost import options as fields
from emgpost.app import flags
from emgpost.errors import ConfigError, UsageError
from emgpost.job import JobOptions
from emgpost.jobs import config, pipeline, plugins
from emgpost.jobs import options as checks
from emgpost.types import Demonstration, ReaderCapabilities

from ..conftest import circle_csv, cli_run

FAST = ["--constraints", "box", "--solver", "piqp", "-q"]


# ------------------------------------------------------------------ adding an option is one edit


# the one edit: a field with its Opt, whose flag, unit and bounds every generator reads
JERK_LIMIT = {"kind": "number", "flag": "--jerk-limit", "unit": "m/s³", "lo": 0.0, "hi": 1e6, "lo_open": True}


@pytest.fixture
def extended(monkeypatch: pytest.MonkeyPatch) -> type:
    """JobOptions with one more field, put where every generator looks for the options (emgpost.job.JobOptions)."""
    field = fields.opt(None, help="Largest path jerk [m/s³].", **JERK_LIMIT)
    cls = dataclasses.make_dataclass(
        "JobOptions", [("jerk_limit", float | None, field)], bases=(JobOptions,), frozen=True, kw_only=True, slots=True
    )
    monkeypatch.setattr(emgpost.job, "JobOptions", cls)
    return cls


def test_a_new_field_reaches_schema_loader_and_cli(extended: type, tmp_path: Path) -> None:
    # the schema
    sch = config.schema()
    prop = sch["properties"]["jerk_limit"]
    assert prop["type"] == "number" and prop["exclusiveMinimum"] == 0 and prop["maximum"] == 1e6
    assert "jerk" in prop["description"]
    jsonschema.Draft202012Validator.check_schema(sch)
    with pytest.raises(ConfigError, match=r"key 'jerk_limit': must be <= 1e\+06, got 5000000"):
        config.from_mapping({"jerk_limit": 5e6})
    # the config loader: a job file, --set, and what `config check` prints back
    job = tmp_path / "job.toml"
    job.write_text("jerk_limit = 2.5\n", encoding="utf-8")
    cfg = config.load(job)
    assert isinstance(cfg.options, extended) and cfg.options.jerk_limit == 2.5
    assert config.load(job, config.parse_assignments(["jerk_limit=3"])).options.jerk_limit == 3.0
    assert config.to_mapping(cfg)["jerk_limit"] == 2.5
    with pytest.raises(ConfigError, match=r"unknown key 'jerk_limt' \(did you mean 'jerk_limit'\?\)"):
        config.load(None, config.parse_assignments(["jerk_limt=3"]))

    # the CLI: --help and parsing, through the decorator run, batch and watch share
    seen: dict[str, Any] = {}

    @click.command()
    @flags.job_options
    def cmd(config_path: Path | None, assignments: tuple[str, ...], **values: Any) -> None:
        seen["opts"] = flags.load_config(config_path, assignments, None, flags.given_flags(values)).options

    runner = CliRunner()
    res = runner.invoke(cmd, ["--help"])
    assert res.exit_code == 0 and "--jerk-limit FLOAT" in res.output and "Largest path jerk" in res.output
    res = runner.invoke(cmd, ["--config", str(job), "--jerk-limit", "4"])
    assert res.exit_code == 0, res.output
    assert seen["opts"].jerk_limit == 4.0 and seen["opts"].rho_min == JobOptions().rho_min
    res = runner.invoke(cmd, ["--jerk-limit", "1e9"])
    assert isinstance(res.exception, UsageError) and "--jerk-limit (jerk_limit) must be a number in (0, 1e+06]" in str(
        res.exception
    )


def test_generated_schema_is_the_checked_in_copy_and_round_trips() -> None:
    doc = fields.to_doc(JobOptions())
    jsonschema.validate(doc, config.schema())
    assert fields.from_doc(doc, JobOptions) == JobOptions()
    every = {f.name for f in dataclasses.fields(JobOptions)}
    mapped = {i.field.name for i in fields.options(JobOptions)} | {"orientation_rho_max", "joint_rho_max"}
    assert every <= mapped  # every field carries an Opt (the second of a pair is named by the first)


# ------------------------------------------------------------------ run --config / --set and precedence


def test_precedence_file_then_set_then_flags(tmp_path: Path) -> None:
    job = tmp_path / "job.toml"
    job.write_text("rho_min = 0.004\nrho_max = 0.03\n[emg]\nmains = 60\n", encoding="utf-8")
    load = lambda sets, given: flags.load_config(job, sets, None, given).options  # noqa: E731
    assert load((), {}).rho_min == 0.004
    assert load(("rho_min=0.003",), {}).rho_min == 0.003
    assert load(("rho_min=0.003",), {"rho_min": 0.002}).rho_min == 0.002
    o = load(("emg.causal=true",), {"emg.mains_hz": None})
    assert o.rho_max == 0.03 and o.emg.causal is True and o.emg.mains_hz is None
    # option tables merge key by key: a flag adds to the file's table
    job.write_text("[export_options.krl]\ntool = 2\n", encoding="utf-8")
    o = load(("krl.base=3",), {"export_options": {"krl": {"motion": "lin"}}})
    assert o.export_options == {"krl": {"tool": 2, "base": 3, "motion": "lin"}}


def test_run_takes_a_job_file_with_an_inputs_section(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    src = circle_csv(tmp_path)
    job = tmp_path / "job.toml"
    job.write_text(
        'solver = "piqp"\nrho_min = 0.004\n[[inputs]]\nglob = "demo*.csv"\nconstraints = "ball"\n'
        '[[inputs]]\nglob = "*"\nconstraints = "cylinder"\n',
        encoding="utf-8",
    )
    rc, text = _run(
        capsys,
        ["run", str(src), "--out", str(tmp_path / "a"), "--config", str(job), "--set", "rho_max=0.02", "--json", "-q"],
    )
    assert rc == 0, text
    m = json.loads((tmp_path / "a" / "manifest.json").read_text())
    assert m["constraints"]["set"] == "ball" and m["solver"]["name"] == "piqp"
    assert (m["options"]["rho_min"], m["options"]["rho_max"]) == (0.004, 0.02)
    rc, text = _run(capsys, ["run", str(src), "--out", str(tmp_path / "b"), "--config", str(job), "-c", "box", "-q"])
    assert rc == 0, text
    assert json.loads((tmp_path / "b" / "manifest.json").read_text())["constraints"]["set"] == "box"  # the flag wins


# ------------------------------------------------------------------ refused before the read


@pytest.mark.parametrize(
    "argv",
    [["--set", "krl.moton=lin"], ["--export-option", "krl.moton=lin"], ["--set", "export_options.krl.moton=lin"]],
)
def test_unknown_exporter_option_is_refused_before_the_read(
    argv: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    missing = tmp_path / "not-there.csv"  # reading it would fail with "no such file"
    rc, text = _run(capsys, ["run", str(missing), "--out", str(tmp_path / "o"), "-e", "krl", *FAST, *argv])
    assert rc == 2, text
    assert "krl.moton" in text and "did you mean 'motion'" in text and "no such file" not in text, text
    assert not (tmp_path / "o").exists()


def test_exporter_options_in_a_job_file(tmp_path: Path, host: plugins.Host) -> None:
    job = tmp_path / "job.toml"
    job.write_text('exporters = ["krl"]\n[export_options.krl]\nmoton = "lin"\n', encoding="utf-8")
    with pytest.raises(ConfigError, match=r"job.toml: key 'export_options': .*krl\.moton.*did you mean 'motion'"):
        config.load(job, host=host)
    job.write_text('[export_options.krll]\nmotion = "lin"\n', encoding="utf-8")
    with pytest.raises(ConfigError, match=r"no exporter named 'krll' is installed \(did you mean 'krl'\?\)"):
        config.load(job, host=host)
    job.write_text('[export_options."*"]\nratee = 5\n', encoding="utf-8")
    with pytest.raises(ConfigError, match=r"\*\.ratee.*did you mean 'rate'"):
        config.load(job, host=host)
    job.write_text('[export_options.krl]\nmotion = "lin"\n[export_options."*"]\nrate = 50\n', encoding="utf-8")
    assert config.load(job, host=host).options.export_options["krl"] == {"motion": "lin"}


def test_undeclared_exporter_options_are_not_checked(host: plugins.Host) -> None:
    exporters = host.registry.objects["exporter"]
    name = "spline-json"
    caps = exporters[name].capabilities
    undeclared = types.SimpleNamespace(capabilities=dataclasses.replace(caps, options=None))
    reg = types.SimpleNamespace(objects={"exporter": {**exporters, name: undeclared}})
    checks.check_export_options({name: {"anything": 1}}, (name,), reg)  # a third party's exporter keeps working
    with pytest.raises(UsageError, match="takes no option 'anything'"):
        checks.check_export_options({name: {"anything": 1}}, (name,), host.registry)


def test_unknown_job_key_from_set_gets_did_you_mean(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc, text = _run(capsys, ["run", str(tmp_path / "x.csv"), "--out", str(tmp_path / "o"), "--set", "solvr=piqp"])
    assert rc == 2 and "unknown key 'solvr' (did you mean 'solver'?)" in text, text


@pytest.mark.parametrize("make", ["file", "inside-file"])
def test_unwritable_out_is_refused_before_the_read(
    make: str, tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    src = circle_csv(tmp_path)
    blocker = tmp_path / "blocker"
    blocker.write_text("a file", encoding="utf-8")
    out = blocker / "o" if make == "file" else blocker / "deeper" / "o"

    def no_read(*_a: object, **_k: object) -> None:
        raise AssertionError("the input was read")

    monkeypatch.setattr(pipeline, "read_demo", no_read)
    rc, text = _run(capsys, ["run", str(src), "--out", str(out), *FAST])
    assert rc == 2, text
    assert "is a file, not a folder" in text and "choose another --out" in text, text


# ------------------------------------------------------------------ an exporter that cannot take the demonstration


class _PlanarReader:
    name = "planar"
    capabilities = ReaderCapabilities(suffixes=(".planar",), description="test: a 2-D or joint demonstration")

    def can_read(self, path: Path) -> bool:
        return path.suffix == ".planar"

    def read(self, path: Path, options: Any) -> Demonstration:
        t = np.arange(200) / 100.0
        q = np.column_stack([0.3 * np.sin(t), 0.2 * np.cos(t)])
        kind = "joint" if "joint" in path.stem else "cartesian"
        axes = ("joint1", "joint2") if kind == "joint" else ("x", "y")
        return Demonstration(t=t, q=q, axes=axes, kind=kind, sigma=np.full(len(t), 0.5), source=path)


@pytest.mark.parametrize(
    "stem, exp_name, match",
    [
        ("flat", "krl", r"exporter 'krl' needs a 3-D Cartesian demonstration with axes x, y, z, but .*has axes x, y"),
        ("flat", "poses-csv", r"exporter 'poses-csv' needs a 3-D Cartesian demonstration"),
        ("joint", "rapid", r"exporter 'rapid' takes cartesian demonstrations, but .* is a joint demonstration"),
    ],
)
def test_exporter_that_cannot_take_the_demo_fails_before_the_fit(
    stem: str, exp_name: str, match: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    @hookimpl
    def register_readers(register):
        register(_PlanarReader())

    host = plugins.load(
        environ={}, modules=[types.SimpleNamespace(__name__="planar-plugin", register_readers=register_readers)]
    )
    if exp_name not in host.registry.exporters:
        pytest.skip(f"{exp_name} is not installed")
    path = tmp_path / f"{stem}.planar"
    path.write_text("x")
    read: list[Path] = []
    real_read = pipeline.read_demo
    monkeypatch.setattr(pipeline, "read_demo", lambda job, h: (read.append(job.input), real_read(job, h))[1])

    def no_fit(*_a: object, **_k: object) -> None:
        raise AssertionError("the fit ran")

    monkeypatch.setattr("emgpost.engine.search.search_n", no_fit)  # the real module (the pipeline imports it lazily)
    job = pipeline.Job(input=path, out=tmp_path / "o", options=JobOptions(exporters=(exp_name,), solver="piqp"))
    with pytest.raises(UsageError, match=match):
        pipeline.run(job, host)
    assert read == [path] and not (tmp_path / "o").exists()


def test_limits_doc_names_every_bounded_option() -> None:
    """docs/limits.md stays true: each bounded option of JobOptions is in its table, with its bound."""
    from ..conftest import ROOT

    text = (ROOT / "docs" / "limits.md").read_text(encoding="utf-8")
    for item in fields.options(JobOptions):
        o = item.opt
        if o.lo is None and o.hi is None:
            continue
        assert f"`{item.path}`" in text or f"({item.path})" in text or f"(`{item.path}`" in text, item.path
        if o.hi is not None and o.hi >= 1 and item.path not in ("joint_tol", "emg.expected_squeezes"):
            grouped = f"{o.hi:,.0f}".replace(",", " ") if o.hi >= 1e4 else f"{o.hi:g}"
            assert f"{o.hi:g}".replace("+", "").replace("e0", "e") in text or grouped in text, (item.path, o.hi)


@pytest.mark.parametrize("command", ["batch", "watch"])
def test_batch_and_watch_take_the_same_flags_and_refuse_early(
    command: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    inbox = tmp_path / "in"
    inbox.mkdir()
    circle_csv(inbox)
    out = tmp_path / "out"
    rc, text = _run(capsys, [command, str(inbox), "--out", str(out), "-e", "krl", "--set", "krl.moton=lin"])
    assert rc == 2 and "did you mean 'motion'" in text, text
    rc, text = _run(capsys, [command, str(inbox), "--out", str(out), "--rho-min", "0"])
    assert rc == 2 and "--rho-min (rho_min/rho_max) must be a positive length" in text, text
    rc, text = _run(capsys, [command, str(inbox), "--out", str(out), "--mains", "60", "--set", "emg.mainz=50"])
    assert rc == 2 and "unknown key 'emg.mainz' in [emg] (did you mean 'mains'?)" in text, text
    assert not out.exists() and sorted(p.name for p in inbox.iterdir()) == ["demo.csv"]  # nothing was taken or written
    blocker = tmp_path / "file"
    blocker.write_text("x")
    rc, text = _run(capsys, [command, str(inbox), "--out", str(blocker / "out")])
    assert rc == 2 and "is a file, not a folder" in text, text


def _run(capsys: pytest.CaptureFixture[str], argv: list[str]) -> tuple[int, str]:
    rc, out, err = cli_run(capsys, argv)
    return rc, out + err
