"""docs/api.md's examples run as written (doctest): the Python API is what its page says."""

from __future__ import annotations

import doctest

from ..conftest import ROOT


def test_api_page_examples_run() -> None:
    failures, tried = doctest.testfile(
        str(ROOT / "docs" / "api.md"),
        module_relative=False,
        optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE,
        verbose=False,
    )
    assert tried >= 25 and failures == 0
