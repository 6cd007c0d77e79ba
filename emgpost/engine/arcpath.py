"""A path by its arc length S: S -> u by exact inversion, dP/dS and d²P/dS², and the TOPP-RA plumbing.

The time laws (:mod:`emgpost.engine.timelaw`, :mod:`emgpost.engine.jointlaw`) plan in
arc length: ds/dS = s'/‖s'‖ has unit length, so a recording whose hand stops
mid-way, where ds/du vanishes, stays well-conditioned. The inversion is Newton
on each interval of a fine arc-length table, the arc length inside it by
5-point Gauss-Legendre, exact to rounding even where ‖s'(u)‖ dips by orders of
magnitude.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, cast

import numpy as np

from emgpost.errors import InfeasibleError, UsageError
from emgpost.spline import BSpline
from emgpost.types import FloatArray

TABLE = 2**17  # u intervals of the arc-length / curvature table
GAUSS_X, GAUSS_W = np.polynomial.legendre.leggauss(5)  # 5-point Gauss-Legendre on [-1, 1]


Tangent = Callable[[FloatArray], FloatArray]  # u -> dP/du, (n, m)


def invert_arc_length(S: FloatArray, u_tab: FloatArray, s_tab: FloatArray, tangent: Tangent) -> FloatArray:
    """u with arc(u) = S on the table (u_tab, s_tab) of a path with derivative ``tangent`` (S clipped to the path).

    Newton on each table interval, the arc length inside it by 5-point Gauss-Legendre:
    exact to rounding even where ‖P'(u)‖ dips by orders of magnitude.
    """
    length = float(s_tab[-1])
    S = np.clip(np.atleast_1d(np.asarray(S, dtype=np.float64)), 0.0, length)
    k = np.clip(np.searchsorted(s_tab, S, side="right") - 1, 0, len(u_tab) - 2)
    lo, hi = u_tab[k], u_tab[k + 1]
    base = s_tab[k]
    span = np.maximum(s_tab[k + 1] - base, 1e-300)
    u = lo + (hi - lo) * np.clip((S - base) / span, 0, 1)
    for _ in range(8):
        half = 0.5 * (u - lo)
        nodes = (lo + half)[:, None] + half[:, None] * GAUSS_X[None, :]
        inner = (np.linalg.norm(tangent(nodes.ravel()), axis=1).reshape(nodes.shape) @ GAUSS_W) * half
        f = base + inner - S
        d = np.maximum(np.linalg.norm(tangent(u), axis=1), 1e-12)
        u = np.clip(u - f / d, lo, hi)
        if not np.any(np.abs(f) > 1e-15 * length):
            break
    return u


def by_arc_length(deriv: Callable[[FloatArray, int], FloatArray], u: FloatArray, order: int) -> FloatArray:
    """d^order P / dS^order at the parameters ``u`` (order 0, 1 or 2), S the arc length, from ``deriv(u, k)``."""
    if order == 0:
        return deriv(u, 0)
    d1 = deriv(u, 1)
    n2 = np.maximum(np.einsum("ij,ij->i", d1, d1), 1e-300)
    if order == 1:
        return cast(FloatArray, d1 / np.sqrt(n2)[:, None])
    if order == 2:
        d2 = deriv(u, 2)
        return cast(FloatArray, (d2 - (np.einsum("ij,ij->i", d1, d2) / n2)[:, None] * d1) / n2[:, None])
    raise ValueError(f"order must be 0, 1 or 2, got {order}")


def import_toppra() -> tuple[Any, Any, Any]:
    """toppra, toppra.algorithm and toppra.constraint, quiet; a UsageError saying how to install them if missing."""
    try:
        import toppra
        import toppra.algorithm as algo
        import toppra.constraint as constraint
    except ImportError as exc:  # a declared dependency; say how to get it back
        raise UsageError("the time-optimal law needs the toppra package: pip install toppra") from exc
    toppra.setup_logging(level="ERROR")
    return toppra, algo, constraint


def toppra_path(toppra: Any, geometric: Callable[[FloatArray, int], FloatArray], dof: int, length: float) -> Any:
    """A TOPP-RA geometric path over S in [0, length] whose ``order``-th derivative is ``geometric(S, order)``."""

    def call(_self: Any, ss: Any, order: int = 0) -> np.ndarray:
        scalar = np.ndim(ss) == 0
        out = geometric(np.atleast_1d(ss), order)
        return out[0] if scalar else out

    # toppra ships no types: the subclass is made by type() so strict typing needs no waiver for it
    body = {
        "__call__": call,
        "dof": property(lambda _self: dof),
        "path_interval": property(lambda _self: np.array([0.0, length])),
    }
    return type("Path", (toppra.interpolator.AbstractGeometricPath,), body)()


def toppra_speeds(algo: Any, constraint: Any, path: Any, grid: FloatArray, v: FloatArray, a: FloatArray) -> Any:
    """TOPP-RA's (path velocity at ``grid``, controllable sets) under |Ṗ| <= v and |P̈| <= a, per coordinate."""
    cons = [
        constraint.JointVelocityConstraint(np.column_stack([-v, v])),
        constraint.JointAccelerationConstraint(np.column_stack([-a, a])),
    ]
    inst = algo.TOPPRA(cons, path, gridpoints=grid, parametrizer="ParametrizeConstAccel")
    _sdd, sd, _v, K = inst.compute_parameterization(0, 0, return_data=True)
    return sd, K


def arc_length(spline: BSpline, samples: int) -> tuple[FloatArray, FloatArray]:
    """(u grid, cumulative arc length [units of s]) by Gauss-Legendre per grid interval."""
    u = np.linspace(0.0, 1.0, samples + 1)
    a, b = u[:-1], u[1:]
    nodes = (0.5 * (b - a)[:, None] * GAUSS_X[None, :] + 0.5 * (a + b)[:, None]).ravel()
    speed = np.linalg.norm(spline(nodes, 1), axis=1).reshape(-1, 5)
    seg = 0.5 * (b - a) * (speed @ GAUSS_W)
    return u, np.concatenate([[0.0], np.cumsum(seg)])


def curvature(spline: BSpline, u: FloatArray) -> FloatArray:
    """κ(u) = ‖s'' - (s'·s''/‖s'‖²) s'‖ / ‖s'‖² of the geometric path (inf where s' = 0)."""
    d1, d2 = spline(u, 1), spline(u, 2)
    n2 = np.einsum("ij,ij->i", d1, d1)
    with np.errstate(divide="ignore", invalid="ignore"):
        perp = d2 - (np.einsum("ij,ij->i", d1, d2) / n2)[:, None] * d1
        k = np.linalg.norm(perp, axis=1) / n2
    return np.where(n2 > 0, k, np.inf)


class ArcPath:
    """The geometric path by arc length S in [0, length]: S -> u by exact inversion, and ds/dS, d²s/dS².

    The inversion is Newton on each interval of a fine arc-length table, the
    arc length inside it by 5-point Gauss-Legendre, so u(S) is exact to
    rounding even where the operator nearly stopped and ‖s'(u)‖ dips by orders
    of magnitude. The same table gives the path's curvature κ(S) (the table
    nodes, with every local maximum refined by golden-section search), its
    turning angle and the variation of log ‖s'‖, from which the planning grids
    are built.
    """

    def __init__(self, spline: BSpline, samples: int = TABLE) -> None:
        self.spline = spline
        self.u_tab, self.s_tab = arc_length(spline, samples)
        self.length = float(self.s_tab[-1])
        if not self.length > 0:
            raise InfeasibleError("the fitted path has zero length; there is nothing to time")
        d1 = spline(self.u_tab, 1)
        n = np.linalg.norm(d1, axis=1)
        self.kappa_tab = curvature(spline, self.u_tab)
        tang = d1 / np.maximum(n, 1e-300)[:, None]
        turn = 2 * np.arcsin(np.clip(0.5 * np.linalg.norm(np.diff(tang, axis=0), axis=1), 0.0, 1.0))
        self.turning = np.concatenate([[0.0], np.cumsum(turn)])  # rad, cumulative
        logn = np.log(np.maximum(n, 1e-300 + 1e-12 * float(n.max())))
        self.log_variation = np.concatenate([[0.0], np.cumsum(np.abs(np.diff(logn)))])
        d2 = spline(self.u_tab, 2)
        g = np.einsum("ij,ij->i", d1, d2) / np.maximum(n**3, 1e-300)  # d log‖s'‖ / dS
        self.log_slope = g
        self.peak_u, self.peak_kappa = self._refine_peaks()
        self.peak_s = np.interp(self.peak_u, self.u_tab, self.s_tab)

    def _refine_peaks(self, iterations: int = 40) -> tuple[FloatArray, FloatArray]:
        k = self.kappa_tab
        j = np.flatnonzero((k[1:-1] >= k[:-2]) & (k[1:-1] >= k[2:]) & np.isfinite(k[1:-1])) + 1
        if j.size > 4000:  # keep the sharpest; the table nodes bound the rest
            j = j[np.argsort(k[j])[-4000:]]
        lo, hi = self.u_tab[j - 1].copy(), self.u_tab[j + 1].copy()
        best_u, best = self.u_tab[j].copy(), k[j].copy()
        g = (math.sqrt(5.0) - 1) / 2
        a, b = hi - g * (hi - lo), lo + g * (hi - lo)
        fa, fb = curvature(self.spline, a), curvature(self.spline, b)
        for _ in range(iterations):
            for x, f in ((a, fa), (b, fb)):
                better = f > best
                best_u, best = np.where(better, x, best_u), np.where(better, f, best)
            left = fa > fb  # the maximum is in [lo, b]
            hi, lo = np.where(left, b, hi), np.where(left, lo, a)
            na = np.where(left, hi - g * (hi - lo), b)
            nb = np.where(left, a, lo + g * (hi - lo))
            fn = curvature(self.spline, np.where(left, na, nb))
            a, b, fa, fb = na, nb, np.where(left, fn, fb), np.where(left, fa, fn)
        return best_u, best

    def invert(self, S: FloatArray) -> FloatArray:
        """u with arc(u) = S (S clipped to [0, length])."""
        return invert_arc_length(S, self.u_tab, self.s_tab, lambda u: self.spline(u, 1))

    def geometric(self, S: FloatArray, order: int) -> FloatArray:
        """d^order s / dS^order at arc lengths S (order 0, 1 or 2)."""
        return by_arc_length(lambda u, k: self.spline(u, k) if k else self.spline(u), self.invert(S), order)

    def grid(self, base: int, theta: float) -> FloatArray:
        """Arc lengths from 0 to length: ``base`` uniform intervals, refined to turn at most ~``theta`` rad each."""
        cost = self.s_tab * (base / self.length) + self.turning / theta
        m = max(2, int(math.ceil(cost[-1])))
        S = np.interp(np.linspace(0.0, cost[-1], m + 1), cost, self.s_tab)
        S[0], S[-1] = 0.0, self.length
        keep = np.concatenate([[True], np.diff(S) > 1e-12 * self.length])
        S = S[keep]
        S[-1] = self.length
        return cast(FloatArray, S)

    def interval_max_curvature(self, S: FloatArray) -> FloatArray:
        """The largest κ on each [S_i, S_i+1]: its ends, the table nodes and refined peaks inside."""
        kap = curvature(self.spline, self.invert(S))
        out = np.maximum(kap[:-1], kap[1:])
        m = len(S) - 1
        for s, k in ((self.s_tab, self.kappa_tab), (self.peak_s, self.peak_kappa)):
            for side in ("left", "right"):
                idx = np.clip(np.searchsorted(S, s, side=side) - 1, 0, m - 1)
                np.maximum.at(out, idx, k)
        return out

    def where(self, S: float, demo_time: tuple[float, float] | None) -> str:
        """'arc length 0.412 m (u = 0.3652, demonstration t = 7.30 s)'."""
        u = float(self.invert(np.array([S]))[0])
        at = f"arc length {S:.4g} of {self.length:.4g} (u = {u:.4f}"
        if demo_time is not None:
            at += f", demonstration t = {demo_time[0] + u * demo_time[1]:.2f} s"
        return at + ")"
