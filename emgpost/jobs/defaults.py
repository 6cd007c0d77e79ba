"""The host's default decisions, registered ``trylast`` so any plugin can override them."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from emgpost.errors import CapabilityError
from emgpost.hookspecs import hookimpl

if TYPE_CHECKING:
    from emgpost.problem import ConePlan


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

    from emgpost.problem import plan_cones  # when a solver is chosen, not when the host starts

    def rank(name: str) -> tuple[int, str]:
        return (getattr(solvers[name].capabilities, "preference", 100), name)

    def plan(name: str) -> ConePlan | None:
        # --exact with polytopes is refused; with tangent-plane cuts (the default) QP backends are exact
        try:
            return plan_cones(
                cones,
                solvers[name].capabilities.cones,
                cones=options.get("cones", "inscribed"),
                exact=bool(options.get("exact")),
                solver=name,
            )
        except CapabilityError:
            return None

    plans = {n: plan(n) for n in solvers}
    native = sorted((n for n, p in plans.items() if p is not None and p.handling in ("native", "none")), key=rank)
    fits = native or sorted((n for n, p in plans.items() if p is not None), key=rank)
    return solvers[fits[0]] if fits else None
