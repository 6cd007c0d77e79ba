"""Three accuracy levels, as the paper's task asks of the operator (sec. V-A).

σ below ``low`` → ρ_max, above ``high`` → ρ_min, in between → the middle of
the two: a monotone non-increasing step function with exact endpoints.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

from emgpost import lazy
from emgpost.errors import UsageError
from emgpost.types import FloatArray, MapperCapabilities

if TYPE_CHECKING:
    import numpy as np
else:  # on first use: registration (`emgpost plugins`, `emgpost backends`) imports no numpy
    np = lazy.module("numpy")


class ThreeLevelMapper:
    """ρ in {ρ_max, (ρ_min+ρ_max)/2, ρ_min} by σ thresholds ``low`` (0.33) and ``high`` (0.66)."""

    name = "three-level"
    capabilities = MapperCapabilities(description="three tolerance levels by σ thresholds low=0.33, high=0.66")

    def map(self, sigma: FloatArray, rho_min: float, rho_max: float, options: Mapping[str, Any]) -> FloatArray:
        """Step map; options ``low`` and ``high`` with 0 < low < high < 1."""
        unknown = sorted(set(options) - {"low", "high"})
        if unknown:
            raise UsageError(f"mapper 'three-level' has no option {unknown[0]!r}; valid: low, high")
        low, high = float(options.get("low", 0.33)), float(options.get("high", 0.66))
        if not 0 < low < high < 1:
            raise UsageError(f"mapper 'three-level': need 0 < low < high < 1, got low={low}, high={high}")
        s = np.clip(np.asarray(sigma, dtype=np.float64), 0.0, 1.0)
        mid = 0.5 * (rho_min + rho_max)
        return np.where(s >= high, rho_min, np.where(s > low, mid, rho_max))
