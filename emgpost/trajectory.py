"""The verified trajectory handed to exporters: the geometric spline, its time law,
and (for 6-D demonstrations) the fitted orientation; and :class:`JobResult`, what a
finished job produced, the trajectory with the typed results of :mod:`emgpost.results`."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from emgpost import results
from emgpost.orientation import quaternion_from_local

# What a job hands the exporters that read it (``Trajectory.job``) is a result type; it is also
# importable from here, where the trajectory names it.
from emgpost.results import JobRecord as JobRecord
from emgpost.results import Margins as Margins
from emgpost.robots import JointPath
from emgpost.spline import BSpline
from emgpost.types import ConeBlock, Demonstration, FloatArray, ToleranceProfile, freeze


@dataclass(frozen=True, eq=False, slots=True, kw_only=True)
class TimeLaw:
    """u(t) as a table: piecewise quadratic in t (constant ü on each interval), continuous in u and u̇.

    t runs from 0 (the first sample) to ``duration``. This table is the law: the samples, the
    exporters, the verification of the limits and trajectory.json (its ``time_mapping``) all evaluate
    it, as :meth:`__call__` does. Construction checks that the quadratics join: each interval's end
    value and slope are the next row's ``u`` and ``ud`` to 1e-9 (relative to the largest u̇ for u̇).
    """

    name: str
    t: FloatArray  # (m,) s, grid times, t[0] = 0
    u: FloatArray  # (m,) path parameter at the grid
    ud: FloatArray  # (m,) du/dt at the grid [1/s]
    udd: FloatArray  # (m-1,) constant d²u/dt² on each interval [1/s²]
    info: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        freeze(self, "t", "u", "ud", "udd")
        m = len(self.t)
        if m < 2 or not (len(self.u) == len(self.ud) == m and len(self.udd) == m - 1) or self.t[0] != 0:
            raise ValueError(
                f"time law {self.name!r}: t, u, ud need m >= 2 rows and udd m - 1, t[0] = 0; got "
                f"{len(self.t)}, {len(self.u)}, {len(self.ud)}, {len(self.udd)} rows, t[0] = {self.t[:1].tolist()}"
            )
        dt = np.diff(self.t)
        jump_u = np.abs(self.u[:-1] + self.ud[:-1] * dt + 0.5 * self.udd * dt * dt - self.u[1:])
        jump_ud = np.abs(self.ud[:-1] + self.udd * dt - self.ud[1:]) / max(float(np.abs(self.ud).max()), 1e-300)
        if not (np.all(dt > 0) and np.all(jump_u <= 1e-9) and np.all(jump_ud <= 1e-9)):
            k = int(np.argmax(np.maximum(jump_u, jump_ud) if np.all(dt > 0) else dt <= 0))
            raise ValueError(
                f"time law {self.name!r} is not a C1 table at row {k} (t = {self.t[k]:.6g} s): t must increase and "
                f"each interval must end at the next row's u and ud (jump {jump_u[k]:.3g} in u, {jump_ud[k]:.3g} in "
                "ud relative to the largest)"
            )

    @property
    def duration(self) -> float:
        """Total time [s]."""
        return float(self.t[-1])

    def __call__(self, t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(u, u̇, ü) at times ``t`` [s from the start], clipped to the law's span."""
        tt = np.clip(np.asarray(t, dtype=np.float64), 0.0, self.duration)
        i = np.clip(np.searchsorted(self.t, tt, side="right") - 1, 0, len(self.t) - 2)
        tau = tt - self.t[i]
        a = self.udd[i]
        u = self.u[i] + self.ud[i] * tau + 0.5 * a * tau * tau
        return np.clip(u, 0.0, 1.0), self.ud[i] + a * tau, a


def demo_law(duration: float) -> TimeLaw:
    """u = t/T."""
    return TimeLaw(
        name="demo",
        t=np.array([0.0, duration]),
        u=np.array([0.0, 1.0]),
        ud=np.full(2, 1.0 / duration),
        udd=np.zeros(1),
        info={"duration_s": duration},
    )


@dataclass(frozen=True, eq=False, slots=True, kw_only=True)
class Trajectory:
    """s(u) on u in [0, 1], run in time by ``law`` (default: the demonstration's timing).

    Robot time t runs from ``t0`` (the first sample's time) to ``t1`` =
    t0 + law duration. ``position``, ``velocity``, ``acceleration`` and
    ``jerk`` are in ``units`` per second of robot time. With the demo law,
    u = (t - t0)/(t1 - t0) (to rounding: the table t = [0, T], u̇ = 1/T), as the spline JSON says.
    """

    spline: BSpline
    t0: float  # s, time of the first sample
    t1: float  # s, end of the motion (t0 + law duration)
    axes: tuple[str, ...]
    units: str  # "m" for cartesian, "rad" for joint
    kind: str  # "cartesian" | "joint"
    demo: Demonstration
    tolerance: ToleranceProfile
    u: FloatArray  # (n,) sample parameters u*_j of the demonstration
    info: dict[str, Any] = field(default_factory=dict)  # job id, input name, emgpost version
    law: TimeLaw | None = None  # None: the demonstration's own timing
    orientation: BSpline | None = None  # local roll-pitch-yaw [rad] relative to ``q_ref`` (emgpost.orientation)
    q_ref: FloatArray | None = None  # (4,) reference quaternion (x, y, z, w)
    orientation_tolerance: FloatArray | None = None  # (n,) rad per sample
    # What programs are held to (emgpost.export): the job's exact rows against demo.q, before the
    # fit's safety shrink and before any inscribed polytope, and the fit's safety distance.
    constraints: tuple[ConeBlock, ...] = ()
    safety: float = 0.0  # units of q
    orientation_constraints: tuple[ConeBlock, ...] = ()  # box rows of the local RPY, against orientation_target
    orientation_target: FloatArray | None = None  # (n, 3) the demonstration's local roll-pitch-yaw [rad]
    program_share: float = 0.0  # β: the fit was held to (1 - β) of every tolerance, the programs get the rest
    sigma: FloatArray | None = None  # (n,) the stiffness σ of each demonstration sample the job used, NaN where unknown
    job: JobRecord | None = (
        None  # set only for exporters that declare ``reads_job`` (emgpost.types.ExporterCapabilities)
    )
    robot: JointPath | None = None  # with --robot: the certified joint path and its certificate (emgpost.robots)

    def __post_init__(self) -> None:
        freeze(self, "u", "q_ref", "orientation_tolerance", "orientation_target", "sigma")
        if self.law is None:
            object.__setattr__(self, "law", demo_law(self.t1 - self.t0))

    @property
    def duration(self) -> float:
        """T = t1 - t0 in seconds."""
        return self.t1 - self.t0

    @property
    def time_law(self) -> TimeLaw:
        """The law in use."""
        assert self.law is not None
        return self.law

    def _u(self, t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        return self.time_law(np.atleast_1d(np.asarray(t, dtype=np.float64)) - self.t0)

    def position(self, t: FloatArray) -> FloatArray:
        """s(u(t)), (len(t), d) in ``units``."""
        return self.spline(self._u(t)[0])

    def velocity(self, t: FloatArray) -> FloatArray:
        """ds/dt = s'(u) u̇, (len(t), d) in ``units``/s."""
        u, ud, _ = self._u(t)
        return self.spline(u, 1) * ud[:, None]

    def acceleration(self, t: FloatArray) -> FloatArray:
        """d²s/dt² = s''(u) u̇² + s'(u) ü, (len(t), d) in ``units``/s²."""
        u, ud, udd = self._u(t)
        return self._acceleration(ud, udd, self.spline(u, 1), self.spline(u, 2))

    def _acceleration(self, ud: FloatArray, udd: FloatArray, s1: FloatArray, s2: FloatArray) -> FloatArray:
        return s2 * (ud * ud)[:, None] + s1 * udd[:, None]

    def jerk(self, t: FloatArray) -> FloatArray:
        """d³s/dt³ = s''' u̇³ + 3 s'' u̇ ü (ü piecewise constant), in ``units``/s³."""
        u, ud, udd = self._u(t)
        return self._jerk(ud, udd, self.spline(u, 2), self.spline(u, 3))

    def _jerk(self, ud: FloatArray, udd: FloatArray, s2: FloatArray, s3: FloatArray) -> FloatArray:
        return s3 * (ud**3)[:, None] + 3 * s2 * (ud * udd)[:, None]

    def motion(self, t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """(position, velocity, acceleration, jerk) at t, the values of each method bit for bit, with the time law
        and each derivative of the spline evaluated once (the metrics read all four at the demonstration's rate)."""
        u, ud, udd = self._u(t)
        s1, s2 = self.spline(u, 1), self.spline(u, 2)
        acceleration = self._acceleration(ud, udd, s1, s2)
        return self.spline(u), s1 * ud[:, None], acceleration, self._jerk(ud, udd, s2, self.spline(u, 3))

    def sampled(self, t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray | None]:
        """(position, velocity, acceleration, ``tolerance_at``, quaternion or None) at t, the values of each
        method bit for bit, with the time law and each derivative of the spline evaluated once."""
        u, ud, udd = self._u(t)
        s1 = self.spline(u, 1)
        acceleration = self._acceleration(ud, udd, s1, self.spline(u, 2))
        return self.spline(u), s1 * ud[:, None], acceleration, self._rho(u), self._quaternion(u)

    def rpy(self, t: FloatArray) -> FloatArray | None:
        """Fitted local roll-pitch-yaw [rad] at t, or None for a position-only demonstration."""
        if self.orientation is None:
            return None
        return self.orientation(self._u(t)[0])

    def quaternion(self, t: FloatArray) -> FloatArray | None:
        """Fitted orientation (x, y, z, w) at t, or None for a position-only demonstration."""
        return self._quaternion(self._u(t)[0])

    def _quaternion(self, u: FloatArray) -> FloatArray | None:
        if self.orientation is None or self.q_ref is None:
            return None
        return quaternion_from_local(self.q_ref, self.orientation(u))

    def tolerance_at(self, t: FloatArray) -> FloatArray:
        """The position tolerance ρ of the demonstration sample at the same path parameter."""
        return self._rho(self._u(t)[0])

    def _rho(self, u: FloatArray) -> FloatArray:
        return np.interp(u, self.u, self.tolerance.rho)

    def times(self, rate: float | None) -> FloatArray:
        """Sample times at ``rate`` Hz from t0 to t1 inclusive, or the demo's own times (demo law)."""
        if rate is None:
            if self.time_law.name == "demo":
                return np.asarray(self.demo.t)
            rate = (self.demo.n - 1) / float(self.demo.t[-1] - self.demo.t[0])
        n = max(2, int(np.floor(self.duration * rate + 1e-9)) + 1)
        t = self.t0 + np.arange(n) / rate
        if t[-1] < self.t1 - 1e-12:
            t = np.append(t, self.t1)
        return t


@dataclass(frozen=True, eq=False, slots=True, kw_only=True)
class JobResult:
    """What a finished job produced: typed, and as the manifest it wrote."""

    input: results.InputSummary
    position: results.ProblemResult  # the demonstration's own axes: position (Cartesian) or joints
    # the local roll-pitch-yaw, when the input had quaternions and it was fitted
    orientation: results.ProblemResult | None
    smoothing: results.Smoothing
    metrics: results.Metrics
    timings: results.Timings
    outputs: tuple[Path, ...]  # every file written, manifest.json last
    trajectory: Trajectory
    manifest: Mapping[str, Any] = field(default_factory=dict)  # manifest.json as written (emgpost.jobs.manifest)

    @property
    def search(self) -> results.Search:
        """The position (or joint) problem's N search."""
        return self.position.search

    @property
    def fit(self) -> results.Fit:
        """The position (or joint) problem's constrained solve."""
        return self.position.fit

    @property
    def verification(self) -> results.Verification:
        """The position (or joint) problem's verification."""
        return self.position.verification

    @property
    def constraints(self) -> results.Constraints:
        """The position (or joint) problem's constraint rows."""
        return self.position.constraints
