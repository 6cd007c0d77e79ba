"""``emgpost example [OUT.csv]``: the bundled demonstration, for a user with nothing but the wheel.

The file is package data (``emgpost/data/demo_small.csv``), a byte-for-byte copy of the repository's
``fixtures/demo_small.csv`` (tests/jobs/test_first_contact.py checks it), so the README's first command has a
variant that needs no checkout.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from emgpost import atomic
from emgpost.errors import UsageError

DEFAULT_NAME = "demo_small.csv"


def data() -> bytes:
    """The bundled example, as shipped."""
    return resources.files("emgpost").joinpath("data", DEFAULT_NAME).read_bytes()


def write(out: Path | None, *, force: bool = False) -> str:
    """Write the example to ``out`` (default ``./demo_small.csv``) atomically; the line to print."""
    target = Path(DEFAULT_NAME) if out is None else Path(out)
    if target.is_dir():
        raise UsageError(f"{target}: is a directory; give a file name, e.g. {target / DEFAULT_NAME}")
    if target.suffix.lower() != ".csv":
        raise UsageError(f"{target}: the example is a CSV file; give a name ending in .csv, e.g. {DEFAULT_NAME}")
    if (target.exists() or target.is_symlink()) and not force:
        raise UsageError(f"{target} exists; pass --force to replace it, or give another name")
    if not target.parent.resolve().is_dir():
        raise UsageError(f"{target}: the folder {target.parent} does not exist; create it or choose another name")
    try:
        atomic.write_bytes(target, data())
    except PermissionError:
        raise UsageError(f"{target}: cannot write here (permission denied); choose another name") from None
    return (
        f"wrote {target} (the bundled example: 20 s at 100 Hz, columns t,x,y,z,sigma); "
        f"try: emgpost run {target} --out out/demo"
    )
