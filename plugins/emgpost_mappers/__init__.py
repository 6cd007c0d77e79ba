"""Stiffness-to-tolerance mappers.

Direction (DESIGN.md): a stiff hand asks for precision, so σ = 1 gives ρ_min
and σ = 0 gives ρ_max. The paper's eq. (3) as printed does the opposite of
its own text; emgpost follows the text.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from emgpost.hookspecs import hookimpl
from emgpost.types import FloatArray, MapperCapabilities


class LinearMapper:
    """ρ = ρ_max - (ρ_max - ρ_min) σ (eq. 3 with the direction of sec. II-A's text)."""

    name = "linear"
    capabilities = MapperCapabilities(description="the paper's linear scaling, stiff hand = tight tolerance")

    def map(self, sigma: FloatArray, rho_min: float, rho_max: float, options: Mapping[str, Any]) -> FloatArray:
        """Linear map of clip(σ, 0, 1) onto [ρ_min, ρ_max], decreasing."""
        s = np.clip(np.asarray(sigma, dtype=np.float64), 0.0, 1.0)
        return rho_max - (rho_max - rho_min) * s


@hookimpl
def register_stiffness_mappers(register: Any) -> None:
    """Register the built-in mappers."""
    register(LinearMapper())
