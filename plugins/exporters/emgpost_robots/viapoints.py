"""The via-point reduction lives in :mod:`emgpost.export.viapoints` (public, for third-party exporters).

Kept here so ``from emgpost_robots import viapoints`` keeps working;
``reduce(traj, ...)`` plans against the job's constraints as the built-in
program exporters do.
"""

from __future__ import annotations

from emgpost.export.program import plan
from emgpost.export.viapoints import BLEND_SHARE, BREAK_ANGLE_DEG, ViaPoints
from emgpost.trajectory import Trajectory

__all__ = ["BLEND_SHARE", "BREAK_ANGLE_DEG", "ViaPoints", "reduce"]


def reduce(
    traj: Trajectory, *, model: str = "linear", chord_share: float = 0.5, blend_cap: float | None = None
) -> ViaPoints:
    """Points and blends for ``traj`` (position only), printed to 1 µm; ``model`` "linear" or "interpolating"."""
    return plan(
        traj,
        model="blended-lines" if model == "linear" else model,
        chord_share=chord_share,
        blend_cap=blend_cap,
        resolution=1e-6,
    )
