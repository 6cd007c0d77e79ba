"""Euclidean ball constraint, eq. (13): ||e_j|| <= ρ_j."""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

from emgpost import lazy
from emgpost.bounds import ToleranceBound, ball_bound
from emgpost.types import ConeBlock, ConstraintCapabilities, ConstraintRows, Demonstration, FloatArray, ToleranceProfile

if TYPE_CHECKING:
    import numpy as np
else:  # on first use: registration (`emgpost plugins`, `emgpost backends`) imports no numpy
    np = lazy.module("numpy")


def ball_block(samples: np.ndarray, radius: np.ndarray, d: int, label: str) -> ConeBlock:
    """One second-order cone per sample: (ρ_j, -e_j) in SOC^(d+1)."""
    g = np.zeros((len(samples), d + 1, d))
    g[:, 1:, :] = np.eye(d)
    h = np.zeros((len(samples), d + 1))
    h[:, 0] = radius
    return ConeBlock(kind="soc", label=label, samples=samples, G=g, h=h)


class Ball:
    """A ball of radius ρ_j around each sample (second-order cones)."""

    name = "ball"
    capabilities = ConstraintCapabilities(emits=frozenset({"soc"}))

    def straight_line_bound(self, tolerance: ToleranceProfile, dim: int, options: Mapping[str, Any]) -> ToleranceBound:
        """||e|| ≤ ρ: the ball's radius is the straight-line bound."""
        return ball_bound(tolerance, self.name)

    def rows(
        self, demo: Demonstration, u: FloatArray, tolerance: ToleranceProfile, options: Mapping[str, Any]
    ) -> ConstraintRows:
        """d+1 rows per interior sample."""
        j = np.arange(1, demo.n - 1)
        return ConstraintRows(blocks=(ball_block(j, tolerance.rho[j], demo.dim, "ball"),))
