"""Job files: schema, validation messages, command-line overrides, `emgpost config`."""

from __future__ import annotations

import json
from pathlib import Path

import jsonschema
import pytest

from emgpost.app import cli
from emgpost.errors import ConfigError, UsageError
from emgpost.job import SigmaOptions
from emgpost.jobs import config, pipeline
from emgpost.jobs.plugins import Host

from ..conftest import ROOT

FULL = """
# every key of a job file
mapper = "linear"
constraints = "ball"
solver = "clarabel"
lambda = 2e-5
rho_min = 0.004
rho_max = 0.02
n_start = 5
search = "linear"
strategy = "full"
facets = 24
exact = false
safety = 2e-6
exporters = ["spline-json"]
rate = 50
axis_scale = [1, 1, 0.5]
report = false

[reader_options]
pose_topic = "/robot/pose"

[constraint_options]
stop_speed = 0.01

[solver_options]
max_iter = 500

[export_options.report]
title = "cell 2"

[emg]
calibration = "max"
mains = 60
causal = true
channels = 0
mvc_window = [2, 30]
"""


def write(tmp_path: Path, text: str, name: str = "job.toml") -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def test_schema_file_is_a_valid_json_schema() -> None:
    """The checked-in schema is a copy of the generated one: `emgpost config --schema > schemas/job.schema.json`."""
    sch = json.loads((ROOT / "schemas" / "job.schema.json").read_text())
    jsonschema.Draft202012Validator.check_schema(sch)
    assert config.schema() == sch, "regenerate it: emgpost config --schema > schemas/job.schema.json"


def test_full_file_maps_onto_job_options(tmp_path: Path, host: Host) -> None:
    cfg = config.load(write(tmp_path, FULL), host=host)
    o = cfg.options
    assert (o.mapper, o.constraints, o.solver, o.lam, o.rho_min, o.rho_max) == (
        "linear",
        "ball",
        "clarabel",
        2e-5,
        0.004,
        0.02,
    )
    assert (o.n_start, o.search, o.strategy, o.facets, o.safety) == (5, "linear", "full", 24, 2e-6)
    assert o.exporters == ("spline-json",) and o.axis_scale == (1.0, 1.0, 0.5)
    assert o.export_options == {"report": {"title": "cell 2"}, "*": {"rate": 50.0}}
    assert o.reader_options == {"pose_topic": "/robot/pose"} and o.solver_options == {"max_iter": 500}
    assert o.emg == SigmaOptions(calibration="max", mains_hz=60.0, causal=True, channels=None, mvc_window=(2.0, 30.0))
    assert cfg.options.report is False
    # what `config check --json` prints is itself a valid job file that loads to the same options
    doc = config.to_mapping(cfg)
    jsonschema.validate(doc, config.schema())
    assert config.from_mapping(doc, host=host).options == o


def test_empty_file_is_the_run_defaults(tmp_path: Path) -> None:
    cfg = config.load(write(tmp_path, "# nothing\n"))
    assert cfg.options == pipeline.JobOptions() and cfg.options.report is None  # unset: the command decides
    assert cfg.digest() == config.JobConfig().digest()
    assert config.load(write(tmp_path, "rho_min = 0.004\n", "b.toml")).digest() != cfg.digest()


def refused(tmp_path: Path, text: str, error: type[Exception], match: str) -> tuple[Path, Exception]:
    """The job file ``text`` (job.toml), refused by config.load with ``error`` matching ``match``: the file, the error."""
    path = write(tmp_path, text + "\n")
    with pytest.raises(error, match=match) as info:
        config.load(path)
    return path, info.value


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("solvr = 'clarabel'", r"unknown key 'solvr' \(did you mean 'solver'\?\); valid keys: reader, mapper"),
        ("search = 'slow'", r"key 'search': \"slow\" is not a valid choice; valid choices: minimal, fast, linear"),
        ("strategy = 3", r"key 'strategy': 3 is not a valid choice; valid choices: working-set, full"),
        ("rho_min = 'small'", r"key 'rho_min': expected number, got \"small\""),
        ("rho_min = 0", r"key 'rho_min': must be > 0, got 0"),
        ("n_start = 2.5", r"key 'n_start': expected integer"),
        ("exact = 1", r"key 'exact': expected boolean"),
        ("exporters = []", r"key 'exporters': needs at least 1 item"),
        ("exporters = ['spline-json', 3]", r"key 'exporters\[1\]': expected string"),
        ("[emg]\nmains = 55", r"key 'emg.mains': 55 is not a valid choice; valid choices: 50, 60, none"),
        ("[emg]\nmain = 50", r"unknown key 'emg.main' in \[emg\] \(did you mean 'mains'\?\)"),
        ("[emg]\nmvc_window = [1, 2, 3]", r"key 'emg.mvc_window': takes at most 2"),
        ("emg = 3", r"key 'emg': expected object"),
    ],
)
def test_errors_name_the_key_and_the_choices(tmp_path: Path, text: str, match: str) -> None:
    path, err = refused(tmp_path, text, ConfigError, match)
    assert str(err).startswith(str(path))
    # jsonschema agrees with the built-in validator on everything the schema alone decides
    import tomllib

    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(tomllib.loads(text), config.schema())


# a job file that breaks one of emgpost.job.RULES, and what the refusal says
RULE_BREAKS = {
    "lambda = 1e-5\nsmoothing = 1.0": r"give either --lambda \(the paper's λ\) or --smoothing .*, not both",
    "rho_min = 0.03\nrho_max = 0.02": r"--rho-min \(0.03 m\) is larger than --rho-max \(0.02 m\); swap them",
    "exact = true\ncones = 'inscribed'": r"--exact refuses the inscribed-polytope approximation",
    "joint_tol = [0.02, 0.01]": r"--joint-tol MIN,MAX must satisfy 0 < MIN <= MAX, got 0.02,0.01",
}


@pytest.mark.parametrize(("text", "match"), list(RULE_BREAKS.items()))
def test_a_rule_between_keys_is_checked_once_on_the_merged_job(tmp_path: Path, text: str, match: str) -> None:
    """The rules of emgpost.job.RULES, not the schema: the file is named, and the command line can mend it."""
    path, err = refused(tmp_path, text, UsageError, match)
    assert str(err).startswith(f"{path}: ")
    import tomllib

    jsonschema.validate(tomllib.loads(text), config.schema())  # each key alone is valid
    if text.startswith("rho_min"):  # the rule is checked after the flags are merged: --rho-max mends it
        assert config.load(path, flags={"rho_max": 0.05}).options.rho_max == 0.05


@pytest.mark.parametrize(
    ("text", "match"),
    [
        (
            "solver = 'gurobi'",
            r"key 'solver': no solver named 'gurobi' is installed; valid choices: clarabel, piqp, proxsuite",
        ),
        (
            "constraints = 'cylindre'",
            r"key 'constraints': no constraint named 'cylindre' is installed \(did you mean 'cylinder'\?\)",
        ),
        ("exporters = ['spline-json', 'pdf']", r"key 'exporters\[1\]': no exporter named 'pdf'"),
        ("mapper = 'linaer'", r"did you mean 'linear'"),
    ],
)
def test_plugin_names_are_checked_against_the_registry(tmp_path: Path, host: Host, text: str, match: str) -> None:
    if "gurobi" in text and set(host.registry.solvers) != {"clarabel", "piqp", "proxsuite"}:
        match = r"key 'solver': no solver named 'gurobi' is installed; valid choices: "
    with pytest.raises(ConfigError, match=match):
        config.load(write(tmp_path, text + "\n"), host=host)


def test_toml_syntax_error_names_file_and_line(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"job.toml: not valid TOML: .*line 2"):
        config.load(write(tmp_path, "rho_min = 0.004\nsolver = \n"))
    with pytest.raises(ConfigError, match="cannot read the job file"):
        config.load(tmp_path / "missing.toml")


def test_command_line_overrides_file_values(tmp_path: Path) -> None:
    path = write(tmp_path, "rho_min = 0.004\nsmoothing = 0.5\n[emg]\nmains = 60\ncausal = true\n")
    over = config.parse_assignments(["emg.mains=50", "rho_max=0.03", "lambda=1e-4"])
    cfg = config.load(path, over)
    o = cfg.options
    assert o.rho_min == 0.004 and o.rho_max == 0.03  # file value kept, CLI value added
    assert o.emg.mains_hz == 50.0 and o.emg.causal is True  # tables merge key by key
    assert o.lam == 1e-4 and o.smoothing is None  # --lambda replaces the file's smoothing
    assert cfg.source.endswith("+ command line")
    with pytest.raises(ConfigError, match=r"command line: key 'search'"):
        config.load(path, {"search": "slow"})
    with pytest.raises(ConfigError, match="--set must look like KEY=VALUE"):
        config.parse_assignments(["rho_min"])


def test_cli_config_schema_and_check(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["config", "--schema"]) == 0
    assert json.loads(capsys.readouterr().out) == config.schema()
    good = write(tmp_path, FULL)
    assert cli.main(["config", "check", str(good)]) == 0
    out = capsys.readouterr().out
    assert "OK" in out and 'constraints = "ball"' in out
    assert cli.main(["config", "check", str(good), "--set", "constraints=box", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["constraints"] == "box"
    bad = write(tmp_path, "[emg]\ncalibration = 'median'\n", "bad.toml")
    assert cli.main(["config", "check", str(bad)]) == 2
    err = capsys.readouterr().err
    assert (
        "bad.toml" in err
        and "emg.calibration" in err
        and "valid choices: robust, max" in err
        and "Traceback" not in err
    )


KEY_OF_FIELD = {
    "lam": "lambda",
    "orientation_rho_min": "orientation_tol_deg",
    "orientation_rho_max": "orientation_tol_deg",
    "joint_rho_min": "joint_tol",
    "joint_rho_max": "joint_tol",
}


def test_every_job_option_has_a_job_file_key() -> None:
    """Every JobOptions field has a job-file key in the generated schema (its Opt; the second of a pair is named by the first)."""
    import dataclasses

    props = config.schema()["properties"]
    missing = [f.name for f in dataclasses.fields(pipeline.JobOptions) if KEY_OF_FIELD.get(f.name, f.name) not in props]
    assert not missing, f"JobOptions fields without a job-file key: {missing}"
    emg_props = props["emg"]["properties"]
    emg_missing = [
        f.name for f in dataclasses.fields(SigmaOptions) if {"mains_hz": "mains"}.get(f.name, f.name) not in emg_props
    ]
    assert not emg_missing


def test_time_law_and_orientation_keys(tmp_path: Path) -> None:
    import math

    fields = {f for f in pipeline.JobOptions.__dataclass_fields__}
    if not {"time_law", "orientation_rho_min", "vmax"} <= fields:
        pytest.skip("this build has no time law / orientation options")
    cfg = config.load(
        write(
            tmp_path,
            'time_law = "time-optimal"\nvmax = 0.3\namax = [1, 2, 3]\norientation = false\n'
            "orientation_tol_deg = [0.2, 2]\njoint_tol = [0.01, 0.03]\n",
        )
    )
    o = cfg.options
    assert (o.time_law, o.vmax, o.amax, o.orientation) == ("time-optimal", (0.3,), (1.0, 2.0, 3.0), False)
    assert o.orientation_rho_min == pytest.approx(math.radians(0.2)) and o.joint_rho_max == 0.03
    with pytest.raises(
        ConfigError,
        match=r"key 'time_law': \"fast\" is not a valid choice; valid choices: demo, constant-speed, time-optimal",
    ):
        config.load(write(tmp_path, 'time_law = "fast"\n', "b.toml"))
    with pytest.raises(ConfigError, match=r"key 'vmax\[1\]': must be > 0"):
        config.load(write(tmp_path, "vmax = [1, 0]\n", "c.toml"))
