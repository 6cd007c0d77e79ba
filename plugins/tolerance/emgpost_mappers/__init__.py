"""Stiffness-to-tolerance mappers.

Direction (DESIGN.md): a stiff hand asks for precision, so σ = 1 gives ρ_min
and σ = 0 gives ρ_max. The paper's eq. (3) as printed does the opposite of
its own text; emgpost follows the text.

Registered here: ``linear`` (the paper's map) and the nonlinear variants of
notes A.4 in ``nonlinear.py`` (``exponential``, ``logistic``, ``power``,
``deadband``), all ρ = ρ_max − (ρ_max − ρ_min)·g(clip(σ, 0, 1)). Any of them
takes ``options["antichatter"]``, and the sample times as ``map(..., t=...)``
(the host passes them); ``antichatter.apply_antichatter`` does the same on a
ρ series.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from emgpost import hookimpl, lazy

if TYPE_CHECKING:
    from collections.abc import Callable

    from emgpost.contracts import StiffnessMapper

    from .antichatter import apply_antichatter, hold_sigma
    from .linear import LinearMapper
    from .nonlinear import (
        CurveMapper,
        DeadbandMapper,
        DeadbandParams,
        ExponentialMapper,
        ExponentialParams,
        LogisticMapper,
        LogisticParams,
        PowerMapper,
        PowerParams,
    )

__all__ = [
    "CurveMapper",
    "DeadbandMapper",
    "DeadbandParams",
    "ExponentialMapper",
    "ExponentialParams",
    "LinearMapper",
    "LogisticMapper",
    "LogisticParams",
    "PowerMapper",
    "PowerParams",
    "apply_antichatter",
    "hold_sigma",
]

# the mappers imported on first use: `emgpost --help` imports this module (for its commands, if any) and not them;
# no __dir__, as pluggy reads every attribute dir() lists when the plugin is registered
__getattr__ = lazy.exports(
    globals(), ("emgpost_mappers.linear", "emgpost_mappers.nonlinear", "emgpost_mappers.antichatter")
)[0]


@hookimpl
def register_stiffness_mappers(register: Callable[[StiffnessMapper], None]) -> None:
    """Register the built-in mappers."""
    from .linear import LinearMapper
    from .nonlinear import NONLINEAR_MAPPERS

    register(LinearMapper())
    for cls in NONLINEAR_MAPPERS:
        register(cls())
