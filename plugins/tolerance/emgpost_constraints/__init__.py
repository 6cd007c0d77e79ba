"""Constraint sets of the paper's sec. III-B: box (eq. 12), ball (eq. 13), cylinder (eqs. 14-15)."""

from __future__ import annotations

from typing import Any

from emgpost.hookspecs import hookimpl
from emgpost_constraints.ball import Ball
from emgpost_constraints.box import Box
from emgpost_constraints.cylinder import Cylinder

__all__ = ["Ball", "Box", "Cylinder"]


@hookimpl
def register_constraint_sets(register: Any) -> None:
    """Register box, ball and cylinder."""
    register(Box())
    register(Ball())
    register(Cylinder())
