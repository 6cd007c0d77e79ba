"""manifest.json: what went in, what was chosen, what came out, and how it was checked.

The schema is ``emgpost/schemas/manifest.schema.json`` (package data); tests validate every manifest
they produce against it.
"""

from __future__ import annotations

import hashlib
import importlib.metadata as md
import platform
from pathlib import Path
from typing import Any

SCHEMA_ID = "https://emgpost.dev/schemas/manifest/1"
DEPENDENCIES = ("numpy", "scipy", "clarabel", "piqp", "proxsuite", "pluggy", "click")


def sha256_of(path: Path) -> str:
    """Hex sha256 of a file, or of every file of a directory in sorted order."""
    h = hashlib.sha256()
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    for f in files:
        if path.is_dir():
            h.update(str(f.relative_to(path)).encode() + b"\0")
        with f.open("rb") as fh:
            for chunk in iter(lambda: fh.read(1 << 20), b""):
                h.update(chunk)
    return h.hexdigest()


def version_of(dist: str) -> str | None:
    """Installed version of a distribution, or None."""
    try:
        return md.version(dist)
    except md.PackageNotFoundError:
        return None


def environment() -> dict[str, Any]:
    """emgpost, Python and dependency versions."""
    return {
        "emgpost": version_of("emgpost") or "unknown",
        "python": platform.python_version(),
        "platform": platform.platform(),
        "dependencies": {d: version_of(d) for d in DEPENDENCIES},
    }


def written_by_emgpost(folder: Path) -> bool:
    """A folder emgpost wrote holds its manifest (and only emgpost writes that schema id)."""
    import json

    try:
        doc = json.loads((Path(folder) / "manifest.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return isinstance(doc, dict) and doc.get("$schema") == SCHEMA_ID


def margin_text(value: float | None, kind: str | None) -> str:
    """A worst margin as people read it: mm for Cartesian demonstrations, mrad for joint ones (whose q are radians)."""
    if value is None:
        return "-"
    return f"{value * 1e3:.4f} mrad" if kind == "joint" else f"{value * 1e3:.4f} mm"
