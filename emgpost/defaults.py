"""The host's default decisions, registered ``trylast`` so any plugin can override them."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from emgpost.hookspecs import hookimpl


@hookimpl(trylast=True)
def select_reader(path: Path, readers: Mapping[str, Any], options: Mapping[str, Any]) -> Any:
    """First reader by name that says it can read ``path``."""
    for name in sorted(readers):
        if readers[name].can_read(path):
            return readers[name]
    return None


@hookimpl(trylast=True)
def select_solver(cones: frozenset[str], solvers: Mapping[str, Any], options: Mapping[str, Any]) -> Any:
    """Native support first, then (unless exact) a QP-only backend; ties by name."""
    native = [n for n in sorted(solvers) if cones <= solvers[n].capabilities.cones]
    if native:
        return solvers[native[0]]
    if options.get("exact"):
        return None
    qp = [n for n in sorted(solvers) if (cones - {"soc"}) <= solvers[n].capabilities.cones]
    return solvers[qp[0]] if qp else None
