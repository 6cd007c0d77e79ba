"""Euclidean ball constraint, eq. (13): ||e_j|| <= ρ_j."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from emgpost.types import ConeBlock, ConstraintCapabilities, ConstraintRows, Demonstration, FloatArray, ToleranceProfile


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

    def rows(self, demo: Demonstration, u: FloatArray, tolerance: ToleranceProfile, options: Mapping[str, Any]) -> ConstraintRows:
        """d+1 rows per interior sample."""
        j = np.arange(1, demo.n - 1)
        return ConstraintRows(blocks=(ball_block(j, tolerance.rho[j], demo.dim, "ball"),))
