"""A job: its options, the job itself and what it produced (the types of the plugin contract's job hooks).

Defaults are the paper's experiment 1 (sec. V-A); units are SI (metres, radians, seconds).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


@dataclass(frozen=True, slots=True, kw_only=True)
class StiffnessOptions:
    """How σ is made from raw sEMG (ignored when the input has a σ column)."""

    calibration: str = "robust"  # "robust" (percentile of the squeeze plateaus) | "max" (paper eq. 2)
    e_max: float | None = None  # a known e_max [mV, summed RMS envelope]; overrides any MVC recording
    mvc_window: tuple[float, float] | None = None  # s: the MVC squeezes are this part of the EMG recording
    mains_hz: float | None = 50.0  # powerline notch; 60 in the Americas; None: no notch
    causal: bool = False  # causal chain (what a live feedback loop sees) instead of zero-phase
    channels: int | None = 8  # expected channel count; None: any
    expected_squeezes: int = 3


PAPER_LAMBDA = 1e-5  # the paper's λ on u ∈ [0, 1]: what --lambda 1e-5 gives on any demo
# The default smoothing, duration- and rate-invariant (docs/math.md, "The smoothing
# parameter"): λ = μ Σw / T⁴ with μ in s⁴. μ = 2.16e-3 s⁴ is the paper's λ = 1e-5 on a
# 60 s demonstration at 1 kHz (Σw = 60 001 samples): 1e-5 · 60⁴ / 60 001 = 2.15996e-3.
DEFAULT_SMOOTHING = 2.16e-3
SMOOTHING_FORMULA = "lambda = mu * sum(w) / T^4, T = t_n - t_0 [s], mu [s^4]; J2 is over u in [0, 1]"


def smoothing_lambda(mu: float, weight_sum: float, duration: float) -> float:
    """λ on u ∈ [0, 1] for the duration-invariant μ [s⁴]: λ = μ Σw / T⁴."""
    return mu * weight_sum / duration**4


def smoothing_mu(lam: float, weight_sum: float, duration: float) -> float:
    """The μ [s⁴] that a λ on u ∈ [0, 1] amounts to for this demonstration (inverse of smoothing_lambda)."""
    return lam * duration**4 / weight_sum
CERTIFICATE_SUFFIX = ".certificate.json"  # a program exporter's check of its own file (emgpost.export)
PROGRAM_SHARE = 0.1  # default β when a program exporter is asked for (docs/exporters.md, "Budget")


@dataclass(frozen=True, slots=True, kw_only=True)
class JobOptions:
    """Everything a job can be told; defaults are the paper's experiment 1."""

    reader: str | None = None  # None: chosen by select_reader
    mapper: str = "linear"
    constraints: str | None = None  # None: cylinder for 3-D positions, else box
    solver: str | None = None  # None: chosen by select_solver
    lam: float | None = None  # the paper's λ on u in [0, 1], fixed whatever the duration; None: from smoothing
    smoothing: float | None = None  # μ [s⁴], duration-invariant: λ = μ (Σw) / T⁴; None (and no lam): DEFAULT_SMOOTHING
    rho_min: float = 0.005  # m, tolerance at σ = 1
    rho_max: float = 0.025  # m, tolerance at σ = 0
    n_start: int | None = None  # first N tried; None: from n_ratio, else 3
    n_ratio: float | None = None  # samples per control point for the first N
    search: str = "fast"  # "fast" | "linear" (the paper's)
    strategy: str = "working-set"  # "working-set" | "full": how the rows reach the solver
    cones: str = "exact"  # QP-only backends: "exact" (tangent-plane cuts, the true cones) | "inscribed" (polytope)
    facets: int | None = None  # inscribed polytope facets (--cones inscribed)
    exact: bool = False  # refuse any approximation of the cones: --cones inscribed is refused
    safety: float = 1e-6  # m (or rad): rows are shrunk by this so solver tolerance cannot leak out
    exporters: tuple[str, ...] = ("spline-json", "samples-csv")
    program_share: float | None = None  # β: with a program exporter the fit keeps (1 - β) ρ, the program's path the rest; None: PROGRAM_SHARE
    export_options: dict[str, Any] = field(default_factory=dict)
    constraint_options: dict[str, Any] = field(default_factory=dict)
    solver_options: dict[str, Any] = field(default_factory=dict)
    reader_options: dict[str, Any] = field(default_factory=dict)
    mapper_options: dict[str, Any] = field(default_factory=dict)
    emg: StiffnessOptions = StiffnessOptions()  # raw sEMG → σ
    axis_scale: tuple[float, ...] | None = None  # box: per-axis tolerance = ρ × factor
    allow_loosen: bool = False  # accept scale factors > 1 (axis_scale, epsilon_scale, delta_scale) that widen past ρ_max
    orientation: bool = True  # fit the orientation too when the input has quaternions
    orientation_rho_min: float = math.radians(0.1)  # rad, orientation tolerance at σ = 1 (paper: 0.1°)
    orientation_rho_max: float = math.radians(1.0)  # rad, at σ = 0 (paper: 1°)
    joint_rho_min: float = 0.005  # rad, joint demonstrations: tolerance at σ = 1
    joint_rho_max: float = 0.02  # rad, at σ = 0
    time_law: str = "demo"  # "demo" | "constant-speed" | "time-optimal"
    speed: float = 0.1  # constant-speed: path speed [m/s, rad/s for joints]
    accel: float = 0.5  # constant-speed: ramp acceleration [m/s²]
    vmax: tuple[float, ...] = (0.25,)  # time-optimal: per-axis velocity limit (one value = every axis)
    amax: tuple[float, ...] = (1.0,)  # time-optimal: per-axis acceleration limit


@dataclass(frozen=True, slots=True, kw_only=True)
class Job:
    """An input, where its results go, and how to make them."""

    input: Path
    out: Path
    options: JobOptions = JobOptions()
    force: bool = False  # replace an --out folder that emgpost did not write


# What a job produced is typed in emgpost.results; JobResult is re-exported here, next to Job, where the
# lifecycle hooks name it.
from emgpost.results import JobResult as JobResult  # noqa: E402
