"""Each option's help says what its flag does: a ``--no-…`` flag's help describes switching the thing off."""

from __future__ import annotations

import pytest

from emgpost import options as face
from emgpost.job import JobOptions

NEGATED = [item for item in face.options(JobOptions) if item.opt.kind == "flag" and item.opt.negate]


def test_there_are_negated_flags_to_check() -> None:
    assert {item.path for item in NEGATED} >= {"orientation", "joint_time_law"}


@pytest.mark.parametrize("item", NEGATED, ids=lambda item: item.path)
def test_a_no_flags_help_describes_what_the_flag_does(item: face.Option) -> None:
    flag, text = item.opt.flag, item.opt.help
    assert flag is not None and flag.startswith("--no-")
    # the flag switches the field off: its help starts there, and names the job-file key that does the same
    assert text.startswith("Do not"), text
    assert f"key {item.path} = false" in text and "by default" in text
