"""Time laws: how the fitted geometric path s(u), u in [0, 1], is run in time.

The geometry never changes with the time law (paper sec. III-C): a law is a
monotone u(t) with its first two derivatives, and the robot's position,
velocity and acceleration are s(u), s'(u) u̇ and s''(u) u̇² + s'(u) ü.

- ``demo``: the demonstration's own timing, u = (t - t0)/T (the default);
- ``constant-speed``: arc-length parameterisation at a given path speed with
  trapezoidal ramps of a given acceleration at the ends;
- ``time-optimal``: the fastest u(t) under per-axis velocity and acceleration
  limits, by TOPP-RA (the ``toppra`` library, Pham & Pham 2018); TOPP-RA has
  no jerk limit, so none is offered. Limits are enforced on a grid; the result
  is re-checked at 1 kHz and, where the grid let a limit slip by more than the
  allowed fraction, the limits are tightened by that ratio and solved again.

Between grid points every law here has constant ü (TOPP-RA's own
``ParametrizeConstAccel``), so u(t) is exact piecewise-quadratic, not an
interpolation of samples.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from collections.abc import Callable
from typing import Any

import numpy as np

from emgpost.errors import InfeasibleError, UsageError
from emgpost.spline import BSpline
from emgpost.types import FloatArray, freeze

LAWS = ("demo", "constant-speed", "time-optimal")


@dataclass(frozen=True, eq=False, slots=True, kw_only=True)
class TimeLaw:
    """Piecewise-constant-ü u(t) on a grid; t from 0 (the first sample) to ``duration``."""

    name: str
    t: FloatArray  # (m,) s, grid times, t[0] = 0
    u: FloatArray  # (m,) path parameter at the grid
    ud: FloatArray  # (m,) du/dt at the grid [1/s]
    udd: FloatArray  # (m-1,) constant d²u/dt² on each interval [1/s²]
    info: dict[str, Any] = field(default_factory=dict)
    exact: Callable[[FloatArray], tuple[FloatArray, FloatArray, FloatArray]] | None = None  # overrides the grid

    def __post_init__(self) -> None:
        freeze(self, "t", "u", "ud", "udd")

    @property
    def duration(self) -> float:
        """Total time [s]."""
        return float(self.t[-1])

    def __call__(self, t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(u, u̇, ü) at times ``t`` [s from the start], clipped to the law's span."""
        tt = np.clip(np.asarray(t, dtype=np.float64), 0.0, self.duration)
        if self.exact is not None:
            return self.exact(tt)
        i = np.clip(np.searchsorted(self.t, tt, side="right") - 1, 0, len(self.t) - 2)
        tau = tt - self.t[i]
        a = self.udd[i]
        u = self.u[i] + self.ud[i] * tau + 0.5 * a * tau * tau
        return np.clip(u, 0.0, 1.0), self.ud[i] + a * tau, a


def demo_law(duration: float) -> TimeLaw:
    """u = t/T."""
    return TimeLaw(name="demo", t=np.array([0.0, duration]), u=np.array([0.0, 1.0]),
                   ud=np.full(2, 1.0 / duration), udd=np.zeros(1), info={"duration_s": duration})


def _from_grid(name: str, u: FloatArray, sd: FloatArray, info: dict[str, Any]) -> TimeLaw:
    """Integrate a u̇(u) profile on a grid with constant ü per interval."""
    du = np.diff(u)
    vsum = sd[:-1] + sd[1:]
    if np.any(vsum <= 0):
        k = int(np.argmax(vsum <= 0))
        raise InfeasibleError(f"{name}: the path speed is zero on an interval near u = {u[k]:.4f}; cannot reach the end")
    dt = 2 * du / vsum
    t = np.concatenate([[0.0], np.cumsum(dt)])
    udd = (sd[1:] ** 2 - sd[:-1] ** 2) / (2 * du)
    return TimeLaw(name=name, t=t, u=u, ud=sd, udd=udd, info={**info, "duration_s": float(t[-1])})


def arc_length(spline: BSpline, samples: int) -> tuple[FloatArray, FloatArray]:
    """(u grid, cumulative arc length [units of s]) by Gauss-Legendre per grid interval."""
    u = np.linspace(0.0, 1.0, samples + 1)
    x, w = np.polynomial.legendre.leggauss(5)
    a, b = u[:-1], u[1:]
    nodes = (0.5 * (b - a)[:, None] * x[None, :] + 0.5 * (a + b)[:, None]).ravel()
    speed = np.linalg.norm(spline(nodes, 1), axis=1).reshape(-1, 5)
    seg = 0.5 * (b - a) * (speed @ w)
    return u, np.concatenate([[0.0], np.cumsum(seg)])


def constant_speed(spline: BSpline, speed: float, accel: float, *, samples: int = 4000) -> TimeLaw:
    """Arc length at ``speed`` [units/s], ramping up and down with ``accel`` [units/s²]."""
    if not (math.isfinite(speed) and speed > 0):
        raise UsageError(f"--speed must be a positive path speed in m/s (rad/s for joints), got {speed}")
    if not (math.isfinite(accel) and accel > 0):
        raise UsageError(f"--accel must be a positive path acceleration, got {accel}")
    # u(t) solves arc(u) = S(t) exactly, S the trapezoidal arc length in time
    # (closed form): Newton on each table interval with the arc length inside it
    # by Gauss-Legendre, so u̇ = V/||s'|| and ü follow from one function even
    # where the operator nearly stopped and ||s'(u)|| dips by orders of magnitude.
    u_fine, s_fine = arc_length(spline, 8 * samples)
    length = float(s_fine[-1])
    if length <= 0:
        raise InfeasibleError("constant-speed: the fitted path has zero length")
    gx, gw = np.polynomial.legendre.leggauss(5)

    def invert(S: FloatArray) -> FloatArray:
        k = np.clip(np.searchsorted(s_fine, S, side="right") - 1, 0, len(u_fine) - 2)
        lo, hi = u_fine[k], u_fine[k + 1]
        span = np.maximum(s_fine[k + 1] - s_fine[k], 1e-300)
        u = lo + (hi - lo) * np.clip((S - s_fine[k]) / span, 0, 1)
        for _ in range(6):
            half = 0.5 * (u - lo)
            nodes = (lo + half)[:, None] + half[:, None] * gx[None, :]
            inner = (np.linalg.norm(spline(nodes.ravel(), 1), axis=1).reshape(nodes.shape) @ gw) * half
            f = s_fine[k] + inner - S
            d = np.maximum(np.linalg.norm(spline(u, 1), axis=1), 1e-12)
            u = np.clip(u - f / d, lo, hi)
        return u
    vmax = speed if speed * speed / accel <= length else math.sqrt(accel * length)
    t_ramp = vmax / accel
    s_ramp = 0.5 * accel * t_ramp**2
    total = 2 * t_ramp + (length - 2 * s_ramp) / vmax

    def arc(tt: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        tt = np.asarray(tt, dtype=np.float64)
        up, down = tt < t_ramp, tt > total - t_ramp
        S = np.where(up, 0.5 * accel * tt**2, s_ramp + vmax * (tt - t_ramp))
        S = np.where(down, length - 0.5 * accel * (total - tt) ** 2, S)
        V = np.where(up, accel * tt, np.where(down, accel * (total - tt), vmax))
        A = np.where(up, accel, np.where(down, -accel, 0.0))
        return np.clip(S, 0.0, length), V, A

    def exact(tt: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        S, V, A = arc(tt)
        u = invert(S)
        d1, d2 = spline(u, 1), spline(u, 2)
        norm = np.maximum(np.linalg.norm(d1, axis=1), 1e-12)
        ud = V / norm
        udd = (A - ud * ud * np.einsum("ij,ij->i", d1, d2) / norm) / norm
        return u, ud, udd

    grid_t = np.linspace(0.0, total, samples + 1)
    gu, gud, _ = exact(grid_t)
    return TimeLaw(
        name="constant-speed", t=grid_t, u=gu, ud=gud, udd=np.diff(gud) / np.diff(grid_t), exact=exact,
        info={"speed": speed, "accel": accel, "length": length, "peak_speed": vmax, "duration_s": total,
              "grid": "the t/u/ud/udd tables sample the exact arc-length law"},
    )


def time_optimal(
    spline: BSpline, vmax: FloatArray, amax: FloatArray, *, gridpoints: int = 2000, check_rate: float = 1000.0,
    tolerance: float = 0.01, max_rounds: int = 4,
) -> TimeLaw:
    """TOPP-RA under per-axis |v| <= vmax and |a| <= amax, re-checked at ``check_rate`` Hz."""
    try:
        import toppra
        import toppra.algorithm as algo
        import toppra.constraint as constraint
    except ImportError as exc:  # a declared dependency; say how to get it back
        raise UsageError("the time-optimal law needs the toppra package: pip install toppra") from exc
    d = spline.coef.shape[1]
    vmax = np.broadcast_to(np.asarray(vmax, dtype=np.float64), (d,)).copy()
    amax = np.broadcast_to(np.asarray(amax, dtype=np.float64), (d,)).copy()
    for name, lim in (("--vmax", vmax), ("--amax", amax)):
        if not np.all(np.isfinite(lim)) or np.any(lim <= 0):
            raise UsageError(f"{name} must be positive for every axis, got {lim.tolist()}")
    toppra.setup_logging(level="WARNING")

    class Path(toppra.interpolator.AbstractGeometricPath):  # type: ignore[misc]
        def __call__(self, ss: Any, order: int = 0) -> np.ndarray:
            scalar = np.ndim(ss) == 0
            out = spline(np.clip(np.atleast_1d(ss), 0.0, 1.0), order)
            return out[0] if scalar else out

        @property
        def dof(self) -> int:
            return d

        @property
        def path_interval(self) -> np.ndarray:
            return np.array([0.0, 1.0])

    scale = 1.0
    worst = math.inf
    law = None
    for _ in range(max_rounds):
        grid = np.linspace(0.0, 1.0, gridpoints + 1)
        cons = [
            constraint.JointVelocityConstraint(np.column_stack([-vmax * scale, vmax * scale])),
            constraint.JointAccelerationConstraint(np.column_stack([-amax * scale, amax * scale])),
        ]
        inst = algo.TOPPRA(cons, Path(), gridpoints=grid, parametrizer="ParametrizeConstAccel")
        try:
            _sdd, sd, _v, _k = inst.compute_parameterization(0, 0, return_data=True)
        except Exception as exc:  # toppra raises bare exceptions on numerical trouble
            raise InfeasibleError(f"time-optimal: TOPP-RA failed ({type(exc).__name__}: {exc})") from exc
        if sd is None or not np.all(np.isfinite(sd)):
            raise InfeasibleError(
                f"time-optimal: no parameterisation meets |v| <= {vmax.tolist()} and |a| <= {amax.tolist()} "
                "(TOPP-RA found the problem infeasible); raise the limits"
            )
        sd = np.maximum(np.asarray(sd, dtype=np.float64), 0.0)  # path velocities (not squared)
        law = _from_grid("time-optimal", grid, sd, {"vmax": vmax.tolist(), "amax": amax.tolist(), "gridpoints": gridpoints})
        t = np.arange(0.0, law.duration, 1.0 / check_rate)
        u, ud, udd = law(t)
        vel = spline(u, 1) * ud[:, None]
        acc = spline(u, 2) * (ud * ud)[:, None] + spline(u, 1) * udd[:, None]
        worst = float(max(np.max(np.abs(vel) / vmax), np.max(np.abs(acc) / amax)))
        if worst <= 1.0 + tolerance:
            break
        scale /= worst
    assert law is not None
    info = {**law.info, "limit_scale": scale, "worst_limit_ratio": worst, "checked_at_hz": check_rate,
            "jerk": "not limited: TOPP-RA has no jerk constraint", "method": "TOPP-RA (toppra), ParametrizeConstAccel"}
    if worst > 1.0 + tolerance:
        info["warning"] = f"limits exceeded by {100 * (worst - 1):.2f} % after {max_rounds} rounds"
    return TimeLaw(name=law.name, t=law.t, u=law.u, ud=law.ud, udd=law.udd, info=info)
