"""The paper's linear map, eq. (3) with the direction of sec. II-A's text."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from emgpost import lazy
from emgpost.types import FloatArray, MapperCapabilities

from .nonlinear import CurveMapper

if TYPE_CHECKING:
    import numpy as np
else:  # on first use: registration (`emgpost plugins`, `emgpost backends`) imports no numpy
    np = lazy.module("numpy")


class LinearMapper(CurveMapper):
    """ρ = ρ_max - (ρ_max - ρ_min) σ (eq. 3 with the direction of sec. II-A's text)."""

    name = "linear"
    capabilities = MapperCapabilities(description="the paper's linear scaling, stiff hand = tight tolerance")

    def curve(self, s: FloatArray, params: Any) -> FloatArray:
        """g(σ) = σ."""
        return np.asarray(s)
