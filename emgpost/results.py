"""What a job found, as typed values: the N search, the constrained fit, the verification, the
constraint rows, the metrics and the timings of each fitted problem.

``emgpost.jobs.manifest`` alone turns these into ``manifest.json``; the CLI, batch and the
exporters that read the job (``Trajectory.job``) read their attributes. The one value that
holds a trajectory, :class:`emgpost.trajectory.JobResult`, lives with it, so this module
imports no trajectory. The metrics of the
paper (Table II, sec. VI-D) are computed here too, so an exporter without a job record can
work them out from a trajectory with the same code the job used.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Protocol

import numpy as np

from emgpost.types import Demonstration, FloatArray

Margins = tuple[tuple[str, FloatArray, FloatArray], ...]  # (constraint label, sample indices, margin) per block
Problem = Literal["position", "joints", "orientation"]


class Sampled(Protocol):
    """What :meth:`Metrics.measure` reads of a trajectory (``emgpost.trajectory.Trajectory`` is one)."""

    @property
    def demo(self) -> Demonstration: ...
    @property
    def units(self) -> str: ...
    def times(self, rate: float | None) -> FloatArray: ...
    def position(self, t: FloatArray) -> FloatArray: ...
    def velocity(self, t: FloatArray) -> FloatArray: ...
    def acceleration(self, t: FloatArray) -> FloatArray: ...
    def jerk(self, t: FloatArray) -> FloatArray: ...


# --------------------------------------------------------------------------- one fitted problem


@dataclass(frozen=True, slots=True, kw_only=True)
class Search:
    """How N was found (Algorithm 1's first stage) and with which λ the constrained solve then ran."""

    method: str  # "minimal" | "fast" | "linear" (the paper's)
    N: int  # the N chosen: N + 1 control points
    minimal: bool  # every N from n_start to N - 1 was tried and is infeasible: N is the paper's (the linear search's)
    n_start: int  # the first N tried
    # (N, worst margin) in the order tried; for an infeasible N the margin may be that of a prescreen of
    # every 8th sample (no better than the true one); -inf where the least-squares system was singular
    tried: tuple[tuple[int, float], ...]
    solves: int  # least-squares solves on every sample
    coarse_solves: int  # least-squares solves on a subsample (the fast search's bracketing)
    seconds: float
    lam: float  # the λ of J = J1 + λ J2 (u in [0, 1])
    strategy: str  # how the rows reached the solver: "working-set" | "full"


@dataclass(frozen=True, slots=True, kw_only=True)
class Fit:
    """The constrained solve at the N found: its costs and what the solver did."""

    J1: float  # Σ w_j ||s(u*_j) - q_j||²
    J2: float  # ∫₀¹ ||s''(u)||² du
    lam: float
    solver: str  # the backend's name
    solver_plugin: str | None  # the plugin that registered it
    solver_cones: frozenset[str]  # the cones it takes natively
    warm_start: bool  # its capability
    status: str  # emgpost.types.Status value, or "not-needed" when the smoothing fit already met every row
    status_text: str  # the backend's own status text
    iterations: int
    solve_time: float  # s, inside the backend, every round
    warm_started: bool
    constraint_rows: int  # rows of every block
    strategy: str  # "working-set" | "full"
    rounds: tuple[Mapping[str, float], ...]  # per solve: samples, rows, iterations, seconds (and what it left)
    cones: str  # the job's --cones: "exact" | "inscribed"
    cone_handling: str  # how the cones reached the solver (emgpost.problem.ConePlan.description)
    approximations: tuple[str, ...]  # one note per cone replaced by a polytope
    notes: tuple[str, ...]
    baseline: Mapping[str, float]  # J1, J2 and J of the least-squares and smoothing fits at the same N

    @property
    def J(self) -> float:
        """J1 + λ J2."""
        return self.J1 + self.lam * self.J2


@dataclass(frozen=True, slots=True, kw_only=True)
class WorstMargin:
    """Where one constraint is tightest."""

    label: str  # the constraint block's label
    margin: float  # units of q; >= 0 is inside
    sample: int  # index of the demonstrated sample
    t: float  # s, its time


@dataclass(frozen=True, eq=False, slots=True, kw_only=True)
class Verification:
    """The independent check of the fit at every sample against the exact rows (emgpost.engine.verify)."""

    method: str
    samples_checked: int
    passed: bool
    worst_margin: float  # units of q; >= 0 is inside
    worst: Mapping[str, WorstMargin]  # per constraint label
    endpoint_error: float  # max |s(u) - q| at the two interpolated ends
    max_error: float  # max ||e_j|| over all samples
    margins: Margins = ()  # every margin the check computed (one float per sample and block)

    @property
    def where(self) -> WorstMargin | None:
        """The tightest constraint of all, or None when no block had samples."""
        return min(self.worst.values(), key=lambda w: w.margin) if self.worst else None


@dataclass(frozen=True, slots=True, kw_only=True)
class Constraints:
    """The rows a constraint set emitted for one problem (before the fit's safety shrink)."""

    name: str  # the constraint set
    cones: frozenset[str]  # kinds in its blocks
    rows_per_block: Mapping[str, int]  # label -> constrained samples
    notes: tuple[str, ...]
    meta: Mapping[str, Any]
    safety: float  # units of q: the rows handed to the solver were shrunk by this


@dataclass(frozen=True, eq=False, slots=True, kw_only=True)
class ProblemResult:
    """One fitted problem of a job (emgpost.problem.FitSpec): position, joints or orientation."""

    problem: Problem
    search: Search
    fit: Fit
    verification: Verification
    constraints: Constraints


# --------------------------------------------------------------------------- the job


@dataclass(frozen=True, slots=True, kw_only=True)
class InputSummary:
    """What was read."""

    path: Path
    sha256: str
    reader: str
    samples: int
    duration: float  # s
    axes: tuple[str, ...]
    kind: str  # "cartesian" | "joint"

    @property
    def name(self) -> str:
        """The input's file or folder name."""
        return self.path.name


@dataclass(frozen=True, slots=True, kw_only=True)
class Smoothing:
    """λ and where it came from (docs/math.md, "The smoothing parameter")."""

    lam: float  # on u in [0, 1]
    mu: float  # s⁴, the duration-invariant form: λ = μ Σw / T⁴
    source: Literal["lambda", "smoothing", "default"]
    weight_sum: float
    duration: float  # s


@dataclass(frozen=True, slots=True, kw_only=True)
class Metrics:
    """The paper's metrics of the demonstration (before) and of the fit (after), sampled at ``rate`` Hz."""

    units: str  # "m" | "rad"
    rate: float  # Hz
    before: Mapping[str, Any]
    after: Mapping[str, Any]
    change: Mapping[str, float]  # after / before - 1 of the scalar metrics (negative: reduced)

    @classmethod
    def measure(cls, trajectory: Sampled) -> Metrics:
        """Before: the demonstration by numerical differentiation; after: the trajectory at the demonstration's rate."""
        demo = trajectory.demo
        rate = (demo.n - 1) / demo.duration
        ts = trajectory.times(rate)
        before = demonstration(np.asarray(demo.t), np.asarray(demo.q), tuple(demo.axes))
        # a Trajectory gives the four at once: the same values, with a third fewer spline evaluations
        motion = getattr(trajectory, "motion", None)
        pos, vel, acc, jerk = (
            motion(ts)
            if motion is not None
            else (trajectory.position(ts), trajectory.velocity(ts), trajectory.acceleration(ts), trajectory.jerk(ts))
        )
        after = profile(ts, pos, vel, acc, jerk, tuple(demo.axes))
        return cls(units=trajectory.units, rate=rate, before=before, after=after, change=reduction(before, after))


@dataclass(frozen=True, slots=True, kw_only=True)
class Timings:
    """Seconds per stage, in the order they ran (read, stiffness, imports, constraints, search, solve, verify, …, export)."""

    stages: Mapping[str, float]

    @property
    def total(self) -> float:
        """Every stage together."""
        return float(sum(self.stages.values()))


@dataclass(frozen=True, slots=True, kw_only=True)
class Refit:
    """The job's own fit (N search, constrained solve, verification) with every tolerance scaled by ``rho_scale``."""

    rho_scale: float
    N: int
    J1: float
    J2: float
    J: float
    worst_margin: float
    solver: str


@dataclass(frozen=True, eq=False, slots=True, kw_only=True)
class JobRecord:
    """What the job knows, handed to exporters whose capabilities say ``reads_job`` (they run after every other one).

    ``position`` and ``orientation`` are the fitted problems (search, fit, verification with its per-sample
    margins, constraint rows); ``certificates`` every program exporter's certificate so far, by exporter;
    ``notes`` the job's notes (constraint set, tolerance, stiffness, solver). ``refit(factor)`` reruns the job's
    fit with every tolerance scaled by ``factor`` (Table III's ρ*/2 and 2ρ* columns). ``manifest`` is the
    manifest as it stands then (all but ``outputs`` and the export timing), for an exporter that writes it on.
    """

    position: ProblemResult
    orientation: ProblemResult | None = None
    metrics: Metrics
    smoothing: Smoothing
    rho_range: tuple[float, float]  # the tolerance at σ = 1 and σ = 0 of the position (or joint) problem
    certificates: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    notes: tuple[str, ...] = ()
    refit: Callable[[float], Refit] | None = None
    manifest: Mapping[str, Any] = field(default_factory=dict)


# --------------------------------------------------------------------------- the paper's metrics


def _norm(x: FloatArray) -> FloatArray:
    """Row norms, the same bits as ``np.linalg.norm(x, axis=1)`` (its sum over a row is sequential).

    Column by column: numpy's reduction along a 3-long axis costs ~5 ms on 60 000 rows, these a tenth.
    """
    s = x[:, 0] * x[:, 0]
    for k in range(1, x.shape[1]):
        s += x[:, k] * x[:, k]
    return np.sqrt(s, out=s)


def _peaks(x: FloatArray) -> list[float]:
    return [float(np.abs(x[:, k]).max()) for k in range(x.shape[1])]


def _jerk_stats(jerk: FloatArray) -> dict[str, float | int | None]:
    mag = _norm(jerk)
    q1, q3 = np.percentile(mag, [25, 75])
    high = mag[mag > q3 + 1.5 * (q3 - q1)]
    # No upper outliers: MHAV, a mean over none, is undefined (None, so no -100 % "reduction" is reported)
    return {
        "jerk_MAV": float(mag.mean()),
        "jerk_MHAV": float(high.mean()) if len(high) else None,
        "jerk_outliers": int(len(high)),
    }


def profile(
    t: FloatArray, pos: FloatArray, vel: FloatArray, acc: FloatArray, jerk: FloatArray, axes: tuple[str, ...]
) -> dict[str, Any]:
    """Metrics of one sampled trajectory: Table II's peaks and means, jerk MAV/MHAV, path length, per-axis peaks."""
    v, a = _norm(vel), _norm(acc)
    return {
        "duration_s": float(t[-1] - t[0]),
        "path_length": float(np.sum(_norm(np.diff(pos, axis=0)))),
        "peak_speed": float(v.max()),
        "mean_speed": float(v.mean()),
        "peak_acceleration": float(a.max()),
        "mean_acceleration": float(a.mean()),
        **_jerk_stats(jerk),
        "peak_velocity_per_axis": dict(zip(axes, _peaks(vel), strict=True)),
        "peak_acceleration_per_axis": dict(zip(axes, _peaks(acc), strict=True)),
    }


def demonstration(t: FloatArray, q: FloatArray, axes: tuple[str, ...]) -> dict[str, Any]:
    """Metrics of the raw demonstration by numerical differentiation (``np.gradient``, as the paper's Fig. 11)."""
    vel = np.gradient(q, t, axis=0)
    acc = np.gradient(vel, t, axis=0)
    jerk = np.gradient(acc, t, axis=0)
    return profile(t, q, vel, acc, jerk, axes)


def reduction(before: Mapping[str, Any], after: Mapping[str, Any]) -> dict[str, float]:
    """Relative change after/before - 1 of the scalar metrics (negative = reduced)."""
    out = {}
    for key, b in before.items():
        a = after.get(key)
        if isinstance(b, float) and isinstance(a, float) and b != 0:
            out[key] = a / b - 1.0
    return out
