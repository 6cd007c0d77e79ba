"""Code written twice: no six lines of code stand in two places of the tree, but the copies kept on purpose.

A window is six consecutive lines of code (comments, docstrings, blank lines and imports left out, whitespace
collapsed) with at least 120 characters in them, so a run of closing brackets is not a copy. The same window in
two places (two files, or two places of one file) is a pair. The development tools find look-alike code too (the
same shape with other names); this check, which CI runs, holds the exact copies: a pair that is not in
``KEPT`` fails, naming both places.
"""

from __future__ import annotations

import re
import subprocess
from collections import defaultdict
from pathlib import Path

from ..conftest import ROOT

WINDOW = 6
MIN_CHARS = 120
# Pairs kept on purpose, with the reason: a test shows the check catches what it forbids (below).
KEPT = {
    # the arm-recording generator must import without emgpost (tests/jobs/test_arm_recording.py loads it alone),
    # so it carries its own copy of the quaternion product
    ("emgpost/orientation.py", "emgpost/testing/armbag.py"),
}
IMPORT = re.compile(r"^(import |from \S+ import )")


def code_lines(text: str) -> list[tuple[int, str]]:
    """(line number, normalised text) of the lines that are code."""
    out: list[tuple[int, str]] = []
    in_doc = False
    for number, raw in enumerate(text.splitlines(), 1):
        s = raw.strip()
        quotes = s.count('"""') + s.count("'''")
        if in_doc or quotes:
            in_doc = in_doc != (quotes % 2 == 1)
            continue
        if not s or s.startswith("#") or IMPORT.match(s):
            continue
        out.append((number, " ".join(re.sub(r"\s+#.*$", "", s).split())))
    return out


def pairs(root: Path, files: list[str]) -> dict[tuple[str, str], tuple[int, int]]:
    """Every pair of places sharing a window: (file, file) -> the first lines of one such window in each."""
    seen: dict[tuple[str, ...], list[tuple[str, int]]] = defaultdict(list)
    for name in files:
        lines = code_lines((root / name).read_text(encoding="utf-8"))
        for k in range(len(lines) - WINDOW + 1):
            window = tuple(s for _n, s in lines[k : k + WINDOW])
            if sum(map(len, window)) >= MIN_CHARS:
                seen[window].append((name, lines[k][0]))
    found: dict[tuple[str, str], tuple[int, int]] = {}
    for places in seen.values():
        if len(places) < 2:
            continue
        (a, la), (b, lb) = places[0], places[1]
        if a == b and abs(la - lb) < WINDOW:
            continue
        found.setdefault((a, b), (la, lb))
    return found


def tracked(root: Path) -> list[str]:
    out = subprocess.run(["git", "ls-files", "*.py"], cwd=root, capture_output=True, text=True, check=True).stdout
    return [f for f in out.split() if (root / f).is_file()]


def test_no_code_is_written_twice() -> None:
    found = {k: v for k, v in pairs(ROOT, tracked(ROOT)).items() if k not in KEPT}
    assert not found, "the same code in two places (make one serve both): " + "; ".join(
        f"{a}:{la} ~ {b}:{lb}" for (a, b), (la, lb) in sorted(found.items())
    )


def test_kept_pairs_are_still_there() -> None:
    """A kept pair that is gone is taken out of ``KEPT`` too, so the list stays the truth."""
    found = pairs(ROOT, tracked(ROOT))
    assert all(k in found for k in KEPT), sorted(k for k in KEPT if k not in found)


def test_the_check_catches_a_copy(tmp_path: Path) -> None:
    body = "".join(f"    total_{i} = compute_something(value_{i}, factor={i}) + offset_{i}\n" for i in range(7))
    (tmp_path / "a.py").write_text(f'"""A."""\n\nimport os\n\n\ndef one():\n{body}')
    (tmp_path / "b.py").write_text(f"# b\ndef two():\n    # the same, copied\n{body}")
    (tmp_path / "c.py").write_text("def three():\n    return 1\n")
    assert set(pairs(tmp_path, ["a.py", "b.py", "c.py"])) == {("a.py", "b.py")}
