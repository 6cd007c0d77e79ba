"""run, batch and watch --help list their options in sections (input, tolerance, fit, time law, robot, outputs,
service, cluster) and end with examples; the sections table names every job option and nothing that is not one."""

from __future__ import annotations

import shlex

import click
import pytest
from click.testing import CliRunner

from emgpost import options as face
from emgpost.app import cli, flags
from emgpost.job import JobOptions

COMMANDS = ("run", "batch", "watch")


def _help(name: str) -> str:
    res = CliRunner().invoke(cli.cli, [name, "--help"], terminal_width=120)
    assert res.exit_code == 0, res.output
    return res.output


def test_every_job_option_has_a_section_and_every_name_in_the_table_is_a_parameter() -> None:
    sectioned = [n for _title, names in flags.HELP_SECTIONS for n in names]
    assert len(sectioned) == len(set(sectioned)), "a parameter in two sections"
    fields = {flags._param(item.attr) for item in face.options(JobOptions) if item.opt.flag}
    assert fields <= set(sectioned), sorted(fields - set(sectioned))
    params = {p.name for c in COMMANDS for p in cli.cli.commands[c].params}
    assert set(sectioned) <= params, sorted(set(sectioned) - params)


@pytest.mark.parametrize("name", COMMANDS)
def test_help_reads_in_sections_and_ends_with_examples(name: str) -> None:
    text = _help(name)
    titles = [line[:-1] for line in text.splitlines() if line and not line.startswith(" ") and line.endswith(":")]
    expected = {"run": ["Outputs"], "batch": ["Outputs", "Service", "Cluster"], "watch": ["Outputs", "Service"]}
    assert titles[:7] == ["Job file", "Input", "sEMG and stiffness", "Tolerance", "Fit", "Time law", "Robot"]
    assert titles[7:] == [*expected[name], "Other options"]
    other = text.split("Other options:")[1].split("Examples:")[0]
    assert "--rho" not in other and "--export" not in other  # no job option falls through to the rest
    examples = [line.strip() for line in text.split("Examples:")[1].splitlines() if line.strip()]
    assert len(examples) >= 3 and all(e.startswith(f"emgpost {name} ") for e in examples)
    command = cli.cli.commands[name]
    known = {opt for p in command.params if isinstance(p, click.Option) for opt in (*p.opts, *p.secondary_opts)}
    for example in examples:  # each example's flags exist
        args = shlex.split(example.split("#")[0])[2:]
        assert {a.split("=")[0] for a in args if a.startswith("-")} <= known, example
