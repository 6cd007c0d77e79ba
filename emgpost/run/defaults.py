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
    """Native support first, then a QP-only backend (cones as cuts, or polytopes unless exact); then by preference, then name."""
    def rank(name: str) -> tuple[int, str]:
        return (getattr(solvers[name].capabilities, "preference", 100), name)

    native = sorted((n for n in solvers if cones <= solvers[n].capabilities.cones), key=rank)
    if native:
        return solvers[native[0]]
    if options.get("exact") and options.get("cones", "inscribed") == "inscribed":
        return None  # --exact with polytopes is refused; with tangent-plane cuts (the default) QP backends are exact
    qp = sorted((n for n in solvers if (cones - {"soc"}) <= solvers[n].capabilities.cones), key=rank)
    return solvers[qp[0]] if qp else None
