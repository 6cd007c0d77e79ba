"""Constraint sets of the paper's sec. III-B: box (eq. 12), ball (eq. 13), cylinder (eqs. 14-15)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from emgpost import hookimpl, lazy

if TYPE_CHECKING:
    from collections.abc import Callable

    from emgpost.contracts import ConstraintSet
    from emgpost_constraints.ball import Ball
    from emgpost_constraints.box import Box
    from emgpost_constraints.cylinder import Cylinder

__all__ = ["Ball", "Box", "Cylinder"]

# the sets imported on first use: `emgpost --help` imports this module (for its commands, if any) and not them;
# no __dir__, as pluggy reads every attribute dir() lists when the plugin is registered
__getattr__ = lazy.exports(
    globals(), ("emgpost_constraints.ball", "emgpost_constraints.box", "emgpost_constraints.cylinder")
)[0]


@hookimpl
def register_constraint_sets(register: Callable[[ConstraintSet], None]) -> None:
    """Register box, ball and cylinder."""
    from emgpost_constraints.ball import Ball
    from emgpost_constraints.box import Box
    from emgpost_constraints.cylinder import Cylinder

    register(Box())
    register(Ball())
    register(Cylinder())
