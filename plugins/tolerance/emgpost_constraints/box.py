"""Box (polyhedron) constraint, eq. (12): |e_j,k| <= ρ_j,k per axis."""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

from emgpost import lazy
from emgpost.bounds import ToleranceBound, box_bound
from emgpost.types import ConeBlock, ConstraintCapabilities, ConstraintRows, Demonstration, FloatArray, ToleranceProfile

if TYPE_CHECKING:
    import numpy as np
else:  # on first use: registration (`emgpost plugins`, `emgpost backends`) imports no numpy
    np = lazy.module("numpy")


class Box:
    """Per-axis bounds; a QP, so every solver takes it natively."""

    name = "box"
    capabilities = ConstraintCapabilities(emits=frozenset({"nonneg"}))

    def straight_line_bound(self, tolerance: ToleranceProfile, dim: int, options: Mapping[str, Any]) -> ToleranceBound:
        """|e_k| ≤ ρ_k per axis, so ||e|| ≤ ||ρ_axis|| (ρ·√d when every axis has ρ)."""
        return box_bound(tolerance, dim, self.name)

    def rows(
        self, demo: Demonstration, u: FloatArray, tolerance: ToleranceProfile, options: Mapping[str, Any]
    ) -> ConstraintRows:
        """2d non-negative rows per interior sample: ρ - e >= 0 and ρ + e >= 0."""
        d = demo.dim
        j = np.arange(1, demo.n - 1)
        rho = tolerance.per_axis(d)[j]
        eye = np.eye(d)
        g = np.broadcast_to(np.vstack([eye, -eye]), (len(j), 2 * d, d))
        return ConstraintRows(blocks=(ConeBlock(kind="nonneg", label="box", samples=j, G=g, h=np.hstack([rho, rho])),))
