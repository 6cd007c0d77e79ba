"""Time laws: how the fitted geometric path s(u), u in [0, 1], is run in time.

The geometry never changes with the time law (paper sec. III-C): a law is a
monotone u(t) with its first two derivatives, and the robot's position,
velocity and acceleration are s(u), s'(u) u̇ and s''(u) u̇² + s'(u) ü.

- ``demo``: the demonstration's own timing, u = (t - t0)/T (the default);
- ``constant-speed``: the path run at the cruise speed ``--speed`` wherever
  the WHOLE acceleration vector allows it: tangential and centripetal
  together, ‖a‖ = sqrt(a_t² + (κV²)²) <= ``--accel`` everywhere, so the law
  ramps up and down at the ends and slows down (to a crawl at near-cusps,
  where the hand stopped and turned back) wherever the path curves. Classic
  velocity-profile planning in arc length S: the speed cap
  V <= sqrt(accel/κ) from the path's curvature κ(S) (its maximum over each
  planning interval, sharp peaks located by golden-section search), then a
  forward and a backward pass with constant tangential acceleration per
  interval and the allowance sqrt(accel² - (κV²)²). Planned at 98 % of
  ``--accel``, then turned into a u(t) table like time-optimal's (below): its
  nodes carry the plan's exact (u, u̇), by arc-length inversion (Newton);
  between them the speed can pass the plan's by ~1e-4, measured, so the
  cruise is re-planned lower by that much;
- ``time-optimal``: the fastest timing under per-axis ``--vmax`` and
  ``--amax``, by TOPP-RA (the ``toppra`` library, Pham & Pham 2018); TOPP-RA
  has no jerk limit, so none is offered. TOPP-RA is given the path
  parameterised by ARC LENGTH (ds/dS = s'/‖s'‖ has unit length, so recordings
  whose hand stops mid-way, where ds/du vanishes, stay well-conditioned), on a
  grid refined where the path turns, with 1 % headroom on every limit; the
  result is mapped back to u(t) (u̇ = Ṡ/‖s'‖) on a grid fine enough that the
  constant-ü law tracks it.

Every law is its table (:class:`emgpost.trajectory.TimeLaw`): u(t) piecewise
quadratic, constant ü on each interval, continuous in u and u̇. It is what the
samples, the exporters, the FMU and trajectory.json's ``time_mapping`` all
evaluate, and what is verified: there is no second, exact function beside it.

Guarantees: every law is verified after planning, at 1 kHz AND at its grid
points (both one-sided accelerations) and grid-interval midpoints, with the
velocity and acceleration computed exactly as :mod:`emgpost.trajectory` does
and with NO allowance: ‖a‖ <= accel (and speed <= --speed) for
constant-speed, |v_k| <= vmax_k and |a_k| <= amax_k on every axis for
time-optimal. If the check fails the law is re-planned with the limits
tightened by the excess; ``info["worst_limit_ratio"]`` (the largest measured
value over limit) is never above 1, or an :class:`InfeasibleError` says where
along the path (arc length, u, demonstration time) and why.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any, TypeVar, cast

import numpy as np

from emgpost.engine.arcpath import ArcPath, curvature, import_toppra, toppra_path, toppra_speeds
from emgpost.errors import InfeasibleError, SolverError, UsageError
from emgpost.spline import BSpline
from emgpost.trajectory import TimeLaw
from emgpost.types import FloatArray

T = TypeVar("T")

LAWS = ("demo", "constant-speed", "time-optimal")
CHECK_RATE = 1000.0  # Hz, the verification rate (plus every grid point and interval midpoint)


def law_from_grid(
    name: str,
    u: FloatArray,
    sd: FloatArray,
    info: dict[str, Any],
    stuck: str = "{name}: the path speed is zero on an interval near u = {u:.4f}; cannot reach the end",
) -> TimeLaw:
    """Integrate a u̇(u) profile on a grid with constant ü per interval (``stuck``: the error where u̇ is 0 at both
    ends of an interval, formatted with ``name`` and ``u``)."""
    du = np.diff(u)
    vsum = sd[:-1] + sd[1:]
    if np.any(vsum <= 0):
        k = int(np.argmax(vsum <= 0))
        raise InfeasibleError(stuck.format(name=name, u=u[k]))
    dt = 2 * du / vsum
    t = np.concatenate([[0.0], np.cumsum(dt)])
    udd = (sd[1:] ** 2 - sd[:-1] ** 2) / (2 * du)
    return TimeLaw(name=name, t=t, u=u, ud=sd, udd=udd, info={**info, "duration_s": float(t[-1])})


def _limit(name: str, value: Any, what: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise UsageError(f"{name} must be a positive {what}, got {value!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise UsageError(f"{name} must be a positive {what}, got {value}")
    return v


def replan(
    plan: Callable[[FloatArray], tuple[T, FloatArray]], scale: FloatArray, max_rounds: int, factor: float
) -> tuple[T, FloatArray, FloatArray, int, bool]:
    """Plan with the limits scaled by ``scale``; while a measured/limit ratio is above 1, plan again with that
    limit's scale lowered by its excess (times ``factor``). Returns the last plan, its ratios, the scale it was
    planned at, the rounds and whether every ratio is at most 1."""
    for rounds in range(1, max_rounds + 1):
        result, ratios = plan(scale)
        if np.all(ratios <= 1.0):
            return result, ratios, scale, rounds, True
        scale = np.where(ratios > 1.0, scale * factor / ratios, scale)
    return result, ratios, scale, max_rounds, False


def _check_times(duration: float, rate: float, extra: FloatArray) -> FloatArray:
    n = int(math.floor(duration * rate + 1e-9)) + 1
    return np.unique(np.concatenate([np.arange(n) / rate, [0.0, duration], extra]).clip(0.0, duration))


# ---------------------------------------------------------------------------- constant speed


def _pass(w: list[float], ds: list[float], kap: list[float], A: float, steps: Any) -> None:
    """One sweep of velocity-profile planning on V², in place: for (i, j, k) in ``steps``, cap w[j] by
    the largest V² reachable from w[i] over interval k with V² - w[i] <= 2 ΔS sqrt(A² - κ² V⁴)."""
    for i, j, k in steps:
        v2 = w[i]
        if w[j] <= v2:
            continue  # not speeding up in this direction: the other sweep limits it
        c = 4 * ds[k] * ds[k] * kap[k] * kap[k]
        disc = max(0.0, (1 + c) * 4 * ds[k] * ds[k] * A * A - c * v2 * v2)
        reach = (v2 + math.sqrt(disc)) / (1 + c)
        if reach < w[j]:
            w[j] = max(reach, v2)


def _profile(S: FloatArray, kap: FloatArray, speed: float, A: float) -> FloatArray:
    """V at the grid S, V(0) = V(L) = 0, with a_t constant per interval and a_t² + (κ V²)² <= A² on it."""
    node = np.concatenate([[kap[0]], np.maximum(kap[:-1], kap[1:]), [kap[-1]]])
    with np.errstate(divide="ignore"):
        cap = np.minimum(speed * speed, np.where(node > 0, A / node, np.inf))
    cap[0] = cap[-1] = 0.0
    w = cap.tolist()
    ds, kl = np.diff(S).tolist(), kap.tolist()
    m = len(ds)
    _pass(w, ds, kl, A, zip(range(m), range(1, m + 1), range(m), strict=True))  # forward: accelerating
    _pass(
        w, ds, kl, A, zip(range(m, 0, -1), range(m - 1, -1, -1), range(m - 1, -1, -1), strict=True)
    )  # backward: braking
    return cast(FloatArray, np.sqrt(np.maximum(np.array(w), 0.0)))


def constant_speed(
    spline: BSpline,
    speed: float,
    accel: float,
    *,
    samples: int = 4000,
    check_rate: float = CHECK_RATE,
    headroom: float = 0.98,
    max_rounds: int = 6,
    demo_time: tuple[float, float] | None = None,
) -> TimeLaw:
    """The path at cruise ``speed`` [units/s] with ‖a‖ <= ``accel`` [units/s²], centripetal included.

    ``demo_time`` = (t0, T) of the demonstration only names places in messages.
    """
    speed = _limit("--speed", speed, "path speed in m/s (rad/s for joints)")
    accel = _limit("--accel", accel, "path acceleration in m/s² (rad/s² for joints)")
    path = ArcPath(spline)
    length = path.length
    S = path.grid(samples, 0.01)
    kap = path.interval_max_curvature(S)
    uS = path.invert(S)
    plan, cruise = headroom * accel, speed * (1 - 1e-9)  # the table's overshoot is measured, then re-planned
    for rounds in range(1, max_rounds + 1):  # noqa: B007 - the round that passed is reported below
        V = _profile(S, kap, cruise, plan)
        vsum = V[:-1] + V[1:]
        if np.any(vsum <= 0):
            k = int(np.argmax(vsum <= 0))
            raise InfeasibleError(
                f"constant-speed: the path has a cusp at {path.where(float(S[k]), demo_time)} (s' = 0 where it "
                "turns back, unbounded curvature): the speed cap sqrt(accel/κ) is zero on a whole planning interval "
                "there; smooth the fit more (--lambda / --smoothing)"
            )
        law = _table("constant-speed", path, S, V * V, accel, SUBTOL, {}, demo_time)
        _tv, vel, _ta, acc = _checked(law, spline, check_rate)
        anorm, vnorm = np.linalg.norm(acc, axis=1), np.linalg.norm(vel, axis=1)
        accel_ratio, speed_ratio = float(anorm.max()) / accel, float(vnorm.max()) / speed
        if accel_ratio <= 1.0 and speed_ratio <= 1.0:
            break
        if accel_ratio > 1.0:
            plan *= 0.999 / accel_ratio
        if speed_ratio > 1.0:  # between its nodes the table's speed ‖s'(u)‖ u̇ can pass the plan's V (SUBTOL)
            cruise *= (1 - 1e-6) / speed_ratio
    else:
        raise InfeasibleError(
            f"constant-speed: after {max_rounds} plans the law still reaches ‖a‖ = {accel_ratio:.4f} x --accel "
            f"and speed {speed_ratio:.4f} x --speed; the path's curvature varies too sharply to plan (raise --accel "
            "or smooth the fit more)"
        )
    info: dict[str, Any] = {
        "speed": speed,
        "accel": accel,
        "length": length,
        "peak_speed": float(vnorm.max()),
        "duration_s": law.duration,
        "peak_accel": float(anorm.max()),
        "accel_ratio": accel_ratio,
        "speed_ratio": speed_ratio,
        "worst_limit_ratio": max(accel_ratio, speed_ratio),
        "checked_at_hz": check_rate,
        "checked": "1 kHz, every table-interval midpoint and both sides of every table point; no allowance",
        "bound": "‖a‖ = sqrt(a_t² + (κ V²)²) <= accel (tangential and centripetal)",
        "planned_at": plan / accel,
        "cruise_planned_at": cruise / speed,
        "rounds": rounds,
        "planning_intervals": len(S) - 1,
        "law_grid": len(law.t),
        "speed_limited_fraction": _speed_limited_fraction(S, kap, plan, speed, length),
        "slowdowns": _slowdowns(
            S, np.concatenate([[0.0], np.cumsum(2 * np.diff(S) / vsum)]), uS, V, kap, speed, demo_time
        ),
        "grid": "u(t) is the table: constant ü per interval through the arc-length plan's exact (u, u̇) at its nodes",
    }
    _check_reached(S, V, cruise, speed, accel)
    return TimeLaw(name=law.name, t=law.t, u=law.u, ud=law.ud, udd=law.udd, info=info)


def _check_reached(S: FloatArray, V: FloatArray, cruise: float, speed: float, accel: float) -> None:
    """A UsageError if the plan never reaches the cruise: the operator's number would be a promise the robot breaks."""
    peak = float(V.max())
    if peak < cruise * (1 - 1e-6):
        where = int(np.argmax(V))
        raise UsageError(
            f"constant-speed: --speed {speed:g} is never reached on this path within --accel {accel:g} "
            f"(path length {float(S[-1]):.4g}, curvature included): the fastest it allows is {peak:.4g}, at arc "
            f"length {S[where]:.4g}; lower --speed to at most {math.floor(peak * 1e4) / 1e4:g} or raise --accel"
        )


def _speed_limited_fraction(S: FloatArray, kap: FloatArray, plan: float, speed: float, length: float) -> float:
    """The share of the path where the curvature's cap sqrt(accel/κ) is below the cruise speed."""
    capped = np.concatenate([[np.inf], np.sqrt(plan / np.maximum(np.maximum(kap[:-1], kap[1:]), 1e-300)), [np.inf]])
    limited = capped < speed
    return float(np.sum(np.diff(S)[(limited[:-1] | limited[1:])]) / length)


def _slowdowns(
    S: FloatArray,
    tk: FloatArray,
    uS: FloatArray,
    V: FloatArray,
    kap: FloatArray,
    speed: float,
    demo_time: tuple[float, float] | None,
) -> list[dict[str, float]]:
    """The ten slowest local minima of the planned speed V below 95 % of the cruise, in path order."""
    slow = np.flatnonzero((V[1:-1] <= V[:-2]) & (V[1:-1] < V[2:]) & (V[1:-1] < 0.95 * speed)) + 1
    slow = slow[np.argsort(V[slow])][:10]
    return [
        {
            "arc_length": float(S[i]),
            "t_s": float(tk[i]),
            "u": float(uS[i]),
            "speed": float(V[i]),
            "curvature": float(max(kap[i - 1], kap[i])),
            **({"demo_t_s": float(demo_time[0] + uS[i] * demo_time[1])} if demo_time is not None else {}),
        }
        for i in sorted(slow.tolist())
    ]


def _checked(law: TimeLaw, spline: BSpline, check_rate: float) -> tuple[FloatArray, ...]:
    """(times, velocity, times, acceleration) of ``law`` evaluated as emgpost.trajectory does, where it is
    verified: at ``check_rate``, every interval midpoint, and every table point (for the acceleration both
    sides of it, arriving and leaving)."""
    tc = _check_times(law.duration, check_rate, 0.5 * (law.t[:-1] + law.t[1:]))
    u, ud, udd = law(tc)
    ug = law.u
    d1c, d2c, d1g, d2g = spline(u, 1), spline(u, 2), spline(ug, 1), spline(ug, 2)
    vel = np.concatenate([d1c * ud[:, None], d1g * law.ud[:, None]])
    acc = np.concatenate(
        [
            d2c * (ud * ud)[:, None] + d1c * udd[:, None],
            d2g[1:] * (law.ud[1:] ** 2)[:, None] + d1g[1:] * law.udd[:, None],  # arriving at each table point
            d2g[:-1] * (law.ud[:-1] ** 2)[:, None] + d1g[:-1] * law.udd[:, None],  # leaving it
        ]
    )
    return np.concatenate([tc, law.t]), vel, np.concatenate([tc, law.t[1:], law.t[:-1]]), acc


# ---------------------------------------------------------------------------- time-optimal


def _axis_limits(name: str, lim: Any, d: int) -> FloatArray:
    try:
        arr = np.asarray(lim, dtype=np.float64).ravel()
        out = np.broadcast_to(arr if arr.size != 1 else arr[0], (d,)).copy()
    except (TypeError, ValueError):
        raise UsageError(f"{name} must be one positive limit or one per axis ({d}), got {lim!r}") from None
    if not np.all(np.isfinite(out)) or np.any(out <= 0):
        raise UsageError(f"{name} must be positive for every axis, got {np.asarray(lim).tolist()}")
    return out


MAX_TABLE = 500_000  # rows of a u(t) table
# Per u-table step: turning [rad], change of log‖s'‖, change of apparent accel / amax. Constant ü on a step
# is the secant of u̇²(u) = Ṡ²/‖s'‖²: its acceleration is off the plan's by about half the change of log‖s'‖
# (1.5 % at 0.03, inside the laws' headroom where the hand nearly stopped and ‖s'‖ dips by orders of magnitude).
# Its speed ‖s'(u)‖ u̇ passes the plan's between nodes by ~1e-4 where ‖s'‖ has a bump inside a step (first
# order in the bump, so no affordable grid removes it): the check measures it and constant-speed re-plans its
# cruise lower by that much.
SUBTOL = (0.05, 0.03, 0.02)


def _table(
    name: str,
    path: ArcPath,
    grid: FloatArray,
    x: FloatArray,
    amin: float,
    tol: tuple[float, ...],
    info: dict[str, Any],
    demo_time: tuple[float, float] | None = None,
) -> TimeLaw:
    """The law's u(t) table for a plan with Ṡ² = ``x`` at the arc lengths ``grid``, linear in S between them
    (constant S̈: TOPP-RA's law, and the constant-speed plan's constant tangential acceleration).

    Its nodes carry the plan's exact (u, u̇), and every interval of ``grid`` is cut so that the
    constant-ü law through them tracks the plan: the path turns by <= tol[0] rad, log ‖s'‖ changes by
    <= tol[1], and the apparent acceleration (d log‖s'‖/dS) Ṡ² that ü carries changes by <= tol[2] x
    ``amin`` per step."""
    spline, length = path.spline, path.length
    xt = np.interp(path.s_tab, grid, x)
    h = np.concatenate([[0.0], np.cumsum(np.abs(np.diff(path.log_slope * xt)))])
    cost = path.turning / tol[0] + path.log_variation / tol[1] + h / (tol[2] * amin)
    if not cost[-1] <= MAX_TABLE:
        worst = float(path.s_tab[int(np.nanargmax(np.diff(np.nan_to_num(cost, nan=np.inf))))])
        raise InfeasibleError(
            f"{name}: the path has a cusp at {path.where(worst, demo_time)} (‖s'‖ vanishes where it turns "
            f"back): u(t) would need more than {MAX_TABLE} table rows to follow it; smooth the fit more"
        )
    extra = np.interp(np.arange(1.0, cost[-1]), cost, path.s_tab)
    fine_S = np.unique(np.concatenate([grid, extra]))
    fine_S = fine_S[np.concatenate([[True], np.diff(fine_S) > 1e-12 * length])]
    fine_S[-1] = length
    owner = np.clip(np.searchsorted(grid, fine_S, side="right") - 1, 0, len(grid) - 2)
    fine_u = path.invert(fine_S)
    fine_u[0], fine_u[-1] = 0.0, 1.0
    fine_norm = np.linalg.norm(spline(fine_u, 1), axis=1)
    sdd = np.diff(x) / (2 * np.diff(grid))  # the plan's constant S̈ per interval
    fine_x = np.maximum(x[owner] + 2 * sdd[owner] * (fine_S - grid[owner]), 0.0)
    fine_x[-1] = x[-1]
    fine_ud = np.sqrt(fine_x) / np.maximum(fine_norm, 1e-300)
    stuck = (fine_ud[:-1] + fine_ud[1:]) <= 0
    if np.any(stuck):
        i = int(np.argmax(stuck))
        raise InfeasibleError(
            f"{name}: the path velocity is zero at {path.where(float(fine_S[i]), demo_time)}: the limits "
            "allow no motion through it (a cusp of the path, or limits too small); raise the limits"
        )
    return law_from_grid(name, fine_u, fine_ud, info)


def time_optimal(
    spline: BSpline,
    vmax: FloatArray | Sequence[float],
    amax: FloatArray | Sequence[float],
    *,
    gridpoints: int = 1000,
    check_rate: float = CHECK_RATE,
    headroom: float = 0.99,
    max_rounds: int = 5,
    demo_time: tuple[float, float] | None = None,
) -> TimeLaw:
    """TOPP-RA on the arc-length path under per-axis |v| <= vmax and |a| <= amax, verified with no allowance.

    ``gridpoints`` uniform arc-length intervals, refined wherever the path
    turns by more than ~0.05 rad per interval. ``demo_time`` = (t0, T) of the
    demonstration only names places in messages.
    """
    toppra, algo, constraint = import_toppra()
    d = spline.coef.shape[1]
    vmax = _axis_limits("--vmax", vmax, d)
    amax = _axis_limits("--amax", amax, d)
    path = ArcPath(spline)
    # s(S), S the arc length: ds/dS = s'/‖s'‖ never vanishes, even where the hand stopped
    tpath = toppra_path(toppra, path.geometric, d, path.length)
    grid = path.grid(gridpoints, 0.05)
    base_info = {"vmax": vmax.tolist(), "amax": amax.tolist(), "gridpoints": len(grid) - 1, "parameter": "arc length"}

    def plan(scale: FloatArray) -> tuple[tuple[TimeLaw, FloatArray, FloatArray, FloatArray, FloatArray], FloatArray]:
        try:
            sd, K = toppra_speeds(algo, constraint, tpath, grid, vmax * scale[0], amax * scale[1])
        except Exception as exc:  # toppra raises bare exceptions on numerical trouble
            # a crash of the solver, not a property of the path (those are the InfeasibleErrors around): exit 1
            raise SolverError(f"time-optimal: TOPP-RA failed ({type(exc).__name__}: {exc})") from exc
        if sd is None or not np.all(np.isfinite(sd)):
            raise _uncontrollable(path, grid, K, vmax, amax, demo_time)
        x = np.maximum(np.asarray(sd, dtype=np.float64), 0.0) ** 2  # Ṡ² at the grid
        law = _table("time-optimal", path, grid, x, float(amax.min()), SUBTOL, base_info, demo_time)
        tv, vel, ta, acc = _checked(law, spline, check_rate)  # as emgpost.trajectory evaluates it, no allowance
        vr, ar = np.abs(vel) / vmax, np.abs(acc) / amax
        return (law, tv, ta, vr, ar), np.array([vr.max(), ar.max()])

    headrooms = np.array([headroom, headroom])  # of vmax, amax
    (law, tv, ta, vr, ar), ratios, scale, rounds, passed = replan(plan, headrooms, max_rounds, 0.999)
    if not passed:
        raise InfeasibleError(
            f"time-optimal: after {max_rounds} TOPP-RA solves the law still reaches {ratios.max():.4f} x the limits "
            "between grid points; the path's curvature varies too sharply (smooth the fit more)"
        )
    which = int(np.argmax(ratios))
    flat = vr if which == 0 else ar
    k, axis = np.unravel_index(int(np.argmax(flat)), flat.shape)
    tt = (tv if which == 0 else ta)[k]
    info = {
        **law.info,
        "limit_scale": scale.tolist(),
        "worst_limit_ratio": float(ratios.max()),
        "velocity_ratio": float(ratios[0]),
        "acceleration_ratio": float(ratios[1]),
        "worst_at": {"t_s": float(tt), "axis_index": int(axis), "limit": "velocity" if which == 0 else "acceleration"},
        "checked_at_hz": check_rate,
        "checked": "1 kHz, every table-interval midpoint and both sides of every table point; no allowance",
        "rounds": rounds,
        "law_grid": len(law.t),
        "jerk": "not limited: TOPP-RA has no jerk constraint",
        "method": "TOPP-RA (toppra) on the arc-length parameterised path, ParametrizeConstAccel",
    }
    return TimeLaw(name=law.name, t=law.t, u=law.u, ud=law.ud, udd=law.udd, info=info)


def _uncontrollable(
    path: ArcPath,
    grid: FloatArray,
    K: Any,
    vmax: FloatArray,
    amax: FloatArray,
    demo_time: tuple[float, float] | None,
) -> InfeasibleError:
    """Where TOPP-RA found no controllable path velocity: the last grid point whose controllable set is empty."""
    bad = ~np.all(np.isfinite(K), axis=1) | (K[:, 1] < K[:, 0]) if K is not None else np.ones(len(grid), bool)
    i = int(np.flatnonzero(bad)[-1]) if np.any(bad) else 0
    kap = float(curvature(path.spline, path.invert(grid[i : i + 1]))[0])
    return InfeasibleError(
        f"time-optimal: no timing meets |v| <= {vmax.tolist()} and |a| <= {amax.tolist()} at "
        f"{path.where(float(grid[i]), demo_time)}: TOPP-RA found no controllable path velocity there "
        f"(path curvature {kap:.4g} per unit length); raise --amax or smooth the fit more"
    )
