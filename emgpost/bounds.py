"""What a tolerance means as a straight-line (Euclidean) distance.

A constraint set bounds each sample's error e_j = s(u_j) - q_j in its own
shape: a box bounds every axis by ρ (so ||e|| may reach ρ·√d), a ball bounds
||e|| by ρ, a cylinder bounds the part along the local tangent by ε and the
part across it by δ (so ||e|| may reach √(ε² + δ²), √2·ρ by default).
``straight_line_bound`` says which, per sample, with a one-line description,
the largest tolerance actually used after any scale factor, and the options
that loosen past ρ (a factor > 1), which a job accepts only with
``allow_loosen`` (``--allow-loosen``).

A constraint set describes itself by an optional method

    def straight_line_bound(self, tolerance: ToleranceProfile, dim: int,
                            options: Mapping[str, Any]) -> ToleranceBound

(``emgpost.contracts.DescribesBound``); the built-in box, ball and cylinder
have it. For a set without it the bound is reported as unknown. This module
is part of emgpost's public face: plugins may import it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from emgpost import lazy
from emgpost.errors import EmgpostError, PluginError, UsageError
from emgpost.types import FloatArray, ToleranceProfile, freeze

if TYPE_CHECKING:
    import numpy as np
else:  # on first use: registration (`emgpost plugins`, `emgpost backends`) imports no numpy
    np = lazy.module("numpy")

__all__ = ["ToleranceBound", "ball_bound", "box_bound", "cylinder_bound", "straight_line_bound", "unknown_bound"]


@dataclass(frozen=True, eq=False, slots=True, kw_only=True)
class ToleranceBound:
    """How far, in a straight line, the trajectory may be from each sample."""

    name: str  # the constraint set
    description: str  # one line, e.g. "ball: straight-line deviation ≤ ρ"
    bound: FloatArray | None = None  # (n,) bound on ||e_j|| in units of q; None: unknown
    factor: float | None = None  # the largest bound_j / ρ_j (√2 for the default cylinder); None: unknown
    largest: dict[str, float] = field(
        default_factory=dict
    )  # largest tolerance used per part after scales, e.g. {"epsilon": .., "delta": ..}
    loosened: tuple[str, ...] = ()  # settings that widen a part past ρ, e.g. ("epsilon_scale = 1.5",)

    def __post_init__(self) -> None:
        freeze(self, "bound")
        if self.bound is not None and (
            self.bound.ndim != 1 or not np.all(np.isfinite(self.bound)) or np.any(self.bound <= 0)
        ):
            raise ValueError("a straight-line bound must be (n,) finite and > 0")

    @property
    def known(self) -> bool:
        """Whether the set stated its bound."""
        return self.bound is not None

    @property
    def bound_max(self) -> float | None:
        """The largest straight-line bound over the samples (units of q), None when unknown."""
        return float(self.bound.max()) if self.bound is not None and len(self.bound) else None

    @property
    def largest_max(self) -> float | None:
        """The largest tolerance of any part (axis half-width, ρ, ε or δ) after scales, None when unknown."""
        return max(self.largest.values()) if self.largest else None

    def as_dict(self) -> dict[str, Any]:
        """For the manifest."""
        return {
            "meaning": self.description,
            "straight_line_bound_max_m": self.bound_max,
            "straight_line_factor": self.factor,
            "largest_tolerance_used_m": self.largest_max,
            "largest_tolerance_used": dict(self.largest),
            "loosened": list(self.loosened),
        }


def _num(x: float) -> str:
    return f"{x:.4g}"


def _times_rho(k: float) -> str:
    return "ρ" if math.isclose(k, 1.0, rel_tol=1e-12) else f"{_num(k)} ρ"


def _ratio(num: FloatArray, rho: FloatArray) -> float:
    return float(np.max(num / rho)) if len(rho) else 1.0


def ball_bound(tolerance: ToleranceProfile, name: str = "ball") -> ToleranceBound:
    """A ball of radius ρ: the straight-line bound is ρ itself."""
    rho = np.asarray(tolerance.rho)
    return ToleranceBound(
        name=name,
        description=f"{name}: straight-line deviation ≤ ρ",
        bound=rho,
        factor=1.0,
        largest={"rho": float(rho.max())},
    )


def box_bound(tolerance: ToleranceProfile, dim: int, name: str = "box") -> ToleranceBound:
    """|e_k| ≤ ρ_k on each axis: the straight-line bound is ||ρ_axis||, ρ·√d when every axis has ρ."""
    rho = np.asarray(tolerance.rho)
    axis = tolerance.per_axis(dim)
    bound = np.linalg.norm(axis, axis=1)
    factor = _ratio(bound, rho)
    scale = axis / rho[:, None]
    const = bool(np.allclose(scale, scale[:1], rtol=1e-9, atol=0)) if len(rho) else True
    if const and np.allclose(scale[:1], 1.0, rtol=1e-12, atol=0):
        desc = (
            f"{name}: |e| ≤ ρ on each of the {dim} axes (per axis, not a distance); "
            f"straight-line deviation ≤ ρ·√{dim} = {_num(factor)} ρ"
        )
    elif const:
        s = scale[0] if len(rho) else np.ones(dim)
        desc = (
            f"{name}: |e_k| ≤ ρ × ({', '.join(_num(v) for v in s)}) per axis (axis_scale); "
            f"straight-line deviation ≤ ρ·‖axis_scale‖ = {_num(factor)} ρ"
        )
    else:
        desc = (
            f"{name}: |e_k| ≤ ρ_k per axis (per-sample half-widths); straight-line deviation ≤ ‖ρ_axis‖ "
            f"≤ {_num(factor)} ρ"
        )
    loosened: tuple[str, ...] = ()
    top = float(np.max(scale)) if len(rho) else 1.0
    if top > 1 + 1e-12:
        loosened = (f"--axis-scale (axis_scale) factor {_num(top)} > 1",)
    return ToleranceBound(
        name=name, description=desc, bound=bound, factor=factor, largest={"axis": float(axis.max())}, loosened=loosened
    )


def cylinder_bound(
    tolerance: ToleranceProfile, epsilon_scale: float = 1.0, delta_scale: float = 1.0, name: str = "cylinder"
) -> ToleranceBound:
    """Axial |t·e| ≤ ε = epsilon_scale·ρ, radial ≤ δ = delta_scale·ρ: ||e|| ≤ √(ε² + δ²).

    Where the hand holds still the cylinder plugin uses a ball of radius
    min(ε, δ) instead, which is inside √(ε² + δ²), so that bound holds at
    every sample.
    """
    rho = np.asarray(tolerance.rho)
    eps, delta = epsilon_scale * rho, delta_scale * rho
    bound = np.hypot(eps, delta)
    factor = math.hypot(epsilon_scale, delta_scale)
    stop = min(epsilon_scale, delta_scale)
    desc = (
        f"{name}: axial ε = {_times_rho(epsilon_scale)}, radial δ = {_times_rho(delta_scale)}; "
        f"straight-line deviation ≤ √(ε²+δ²) = {_num(factor)} ρ (≤ min(ε, δ) = {_times_rho(stop)} where the hand holds still)"
    )
    loosened = tuple(
        f"constraint option {k} = {_num(v)} > 1"
        for k, v in (("epsilon_scale", epsilon_scale), ("delta_scale", delta_scale))
        if v > 1
    )
    return ToleranceBound(
        name=name,
        description=desc,
        bound=bound,
        factor=factor,
        largest={"epsilon": float(eps.max()), "delta": float(delta.max())},
        loosened=loosened,
    )


def unknown_bound(name: str) -> ToleranceBound:
    """A set that does not describe its straight-line bound."""
    return ToleranceBound(
        name=name, description=f"{name}: straight-line bound unknown (the constraint set does not state one)"
    )


def straight_line_bound(
    name: str,
    tolerance: ToleranceProfile,
    options: Mapping[str, Any] | None = None,
    *,
    dim: int,
    constraint_set: Any = None,
) -> ToleranceBound:
    """The straight-line bound of constraint set ``name`` for this tolerance profile and these options.

    With ``constraint_set`` given, its ``straight_line_bound`` method answers
    (unknown without one); otherwise the built-in box, ball and cylinder are
    known by name and any other name is unknown.
    """
    options = options or {}
    if constraint_set is not None:
        method = getattr(constraint_set, "straight_line_bound", None)
        if not callable(method):
            return unknown_bound(name)
        try:
            got = method(tolerance, dim, options)
        except EmgpostError:
            raise
        except Exception as exc:
            raise PluginError(
                f"constraint set {name!r}: straight_line_bound failed: {type(exc).__name__}: {exc}"
            ) from exc
        if not isinstance(got, ToleranceBound):
            raise PluginError(
                f"constraint set {name!r}: straight_line_bound returned {type(got).__name__}, not a ToleranceBound"
            )
        if got.bound is not None and got.bound.shape != tolerance.rho.shape:
            raise PluginError(
                f"constraint set {name!r}: straight_line_bound gave {got.bound.shape} bounds for {tolerance.rho.shape} samples"
            )
        return got
    if name == "box":
        return box_bound(tolerance, dim)
    if name == "ball":
        return ball_bound(tolerance)
    if name == "cylinder":
        scales = {k: options.get(k, 1.0) for k in ("epsilon_scale", "delta_scale")}
        for k, v in scales.items():
            if not (isinstance(v, int | float) and v > 0):
                raise UsageError(f"cylinder option {k} must be a positive number, got {v!r}")
        return cylinder_bound(tolerance, float(scales["epsilon_scale"]), float(scales["delta_scale"]))
    return unknown_bound(name)
