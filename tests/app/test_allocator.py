"""The command line's allocator tuning (emgpost/app/allocator.py), each case in a fresh interpreter: numpy is told
not to madvise huge pages before or after its import, a user's own NUMPY_MADVISE_HUGEPAGE is kept, and
EMGPOST_MALLOC=system leaves the process alone."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

pytestmark = pytest.mark.skipif(
    not sys.platform.startswith("linux"), reason="glibc's mallopt and numpy's madvise: Linux"
)

PROBE = """
import os, sys
first = sys.argv[1] == "numpy-first"
if first:
    import numpy
from emgpost.app import allocator
tuned = allocator.tune()
import numpy
print(tuned, os.environ.get("NUMPY_MADVISE_HUGEPAGE"), numpy._core.multiarray._get_madvise_hugepage())
"""


def probe(order: str, **env: str) -> list[str]:
    clean = {k: v for k, v in os.environ.items() if k not in ("NUMPY_MADVISE_HUGEPAGE", "EMGPOST_MALLOC")}
    out = subprocess.run(
        [sys.executable, "-c", PROBE, order], env={**clean, **env}, capture_output=True, text=True, check=True
    )
    return out.stdout.split()


def numpy_default() -> str:
    """What numpy does on this kernel when nobody says (False on kernels before 4.6)."""
    return probe("numpy-first", EMGPOST_MALLOC="system")[2]


@pytest.mark.parametrize("order", ["emgpost-first", "numpy-first"])
def test_the_cli_turns_numpys_huge_page_advice_off_before_or_after_numpys_import(order: str) -> None:
    tuned, env, advice = probe(order)
    assert env == "0" and advice == "False", (tuned, env, advice)


def test_a_users_own_numpy_setting_is_kept() -> None:
    assert probe("emgpost-first", NUMPY_MADVISE_HUGEPAGE="1")[1:] == ["1", numpy_default()]


def test_emgpost_malloc_system_leaves_numpy_and_glibc_alone() -> None:
    tuned, env, advice = probe("emgpost-first", EMGPOST_MALLOC="system")
    assert (tuned, env) == ("False", "None") and advice == numpy_default()
