"""Shell completion (click's): plugin and robot names complete to what is installed, a topic to the input's."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from emgpost.testing import armbag


def complete(words: str, cwd: Path) -> list[str]:
    """What bash completion offers for the last word of ``words`` (click's bash_complete protocol)."""
    env = {
        **os.environ,
        "_EMGPOST_COMPLETE": "bash_complete",
        "COMP_WORDS": words,
        "COMP_CWORD": str(len(words.split()) - 1),
    }
    res = subprocess.run(
        [sys.executable, "-c", "import sys; from emgpost.app import cli; sys.exit(cli.main())"],
        env=env,
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 0, res.stderr
    return [line.split(",", 1)[1] for line in res.stdout.splitlines() if "," in line]


@pytest.mark.parametrize(
    ("words", "offered"),
    [
        ("emgpost run x.csv -e kr", ["krl"]),
        ("emgpost run x.csv -e krl,ra", ["krl,rapid"]),
        ("emgpost run x.csv -c cy", ["cylinder"]),
        ("emgpost batch d --solver pi", ["piqp"]),
        ("emgpost run x.csv --robot ur", ["ur10", "ur3", "ur5"]),
        ("emgpost run x.csv --reader-option pose", ["pose_topic="]),
    ],
)
def test_names_complete_to_what_is_installed(words: str, offered: list[str], tmp_path: Path) -> None:
    assert complete(words, tmp_path) == offered


def test_a_topic_completes_to_the_inputs_topics(tmp_path: Path) -> None:
    bag = armbag.write_arm(armbag.arm_recording(), tmp_path / "arm.bag", "ros1")
    offered = complete(f"emgpost run {bag} --reader-option pose_topic=", tmp_path)
    assert f"pose_topic={armbag.JOINT_TOPIC}" in offered and all(o.startswith("pose_topic=/") for o in offered)
