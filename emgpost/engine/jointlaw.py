"""The time-optimal law with a robot: TOPP-RA under the Cartesian limits and the robot's joint limits at once.

The geometric path is unchanged (so the tolerance certificate still holds):
only its timing u(t) is planned. TOPP-RA (``toppra``) runs on the stacked
path P(u) = [s(u), q(u)], the fitted Cartesian path and its IK'd joint path,
parameterised by the arc length of P: it never stalls where the hand stopped
but the wrist still turned (or the other way round), which an arc length of
s alone would. The limits are ``--vmax``/``--amax`` on each Cartesian axis
and the model's joint speed and acceleration limits on each joint (as
lowered by ``--joint-vmax``/``--joint-amax``). The law is then checked at
1 kHz, at every grid midpoint and on both sides of every grid point with no
allowance, and re-planned tighter until every ratio is at most 1.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, cast

import numpy as np

from emgpost.engine.arcpath import (
    GAUSS_W,
    GAUSS_X,
    by_arc_length,
    import_toppra,
    invert_arc_length,
    toppra_path,
    toppra_speeds,
)
from emgpost.engine.timelaw import CHECK_RATE, law_from_grid, replan
from emgpost.errors import InfeasibleError
from emgpost.spline import BSpline
from emgpost.trajectory import TimeLaw
from emgpost.types import FloatArray

TABLE = 2**16  # u intervals of the arc-length table of P
SUBSTEPS = 8  # u(t) table rows per TOPP-RA interval at least
LOG_STEP = 0.02  # largest change of log ‖P'(u)‖ between two rows of the u(t) table
MAX_ROWS = 500_000

Deriv = Callable[[FloatArray, int], FloatArray]  # (u, order) -> d^order P / du^order, (n, m)


class StackedPath:
    """P(u) = [s(u), q(u)] and its arc length σ(u), inverted by Newton on a Gauss-Legendre table."""

    def __init__(self, deriv: Deriv) -> None:
        self.deriv = deriv
        u = np.linspace(0.0, 1.0, TABLE + 1)
        half = 0.5 * np.diff(u)
        nodes = (u[:-1] + half)[:, None] + half[:, None] * GAUSS_X[None, :]
        speed = np.linalg.norm(deriv(nodes.ravel(), 1), axis=1).reshape(nodes.shape)
        self.u_tab = u
        self.s_tab = np.concatenate([[0.0], np.cumsum((speed @ GAUSS_W) * half)])
        self.length = float(self.s_tab[-1])
        if not self.length > 0:
            raise InfeasibleError("the fitted path and its joint path have zero length; there is nothing to time")
        self.rows_per_length = 0.0
        self._rows: FloatArray | None = None

    def grid(self, base: int, theta: float) -> FloatArray:
        """``base`` uniform intervals of σ, refined so P turns by at most ~``theta`` rad in each (its near-cusps,
        where the hand turned back, get their own points: TOPP-RA holds its limits at the grid points only)."""
        d1 = self.deriv(self.u_tab, 1)
        tang = d1 / np.maximum(np.linalg.norm(d1, axis=1), 1e-300)[:, None]
        turn = 2 * np.arcsin(np.clip(0.5 * np.linalg.norm(np.diff(tang, axis=0), axis=1), 0.0, 1.0))
        cost = self.s_tab * (base / self.length) + np.concatenate([[0.0], np.cumsum(turn)]) / theta
        m = max(2, int(np.ceil(cost[-1])))
        S = np.interp(np.linspace(0.0, cost[-1], m + 1), cost, self.s_tab)
        S = S[np.concatenate([[True], np.diff(S) > 1e-12 * self.length])]
        S[0], S[-1] = 0.0, self.length
        return cast(FloatArray, S)

    def table(self) -> FloatArray:
        """Arc lengths of the u(t) table: ``SUBSTEPS`` per TOPP-RA interval, and more where ‖P'(u)‖ changes fast
        (log ‖P'‖ by at most LOG_STEP a row), so a constant ü per row tracks TOPP-RA's constant σ̈ there too."""
        if self._rows is None:
            n = np.linalg.norm(self.deriv(self.u_tab, 1), axis=1)
            logn = np.log(np.maximum(n, 1e-12 * float(n.max()) + 1e-300))
            cost = (
                self.s_tab * (self.rows_per_length)
                + np.concatenate([[0.0], np.cumsum(np.abs(np.diff(logn)))]) / LOG_STEP
            )
            m = int(min(MAX_ROWS, max(2, np.ceil(cost[-1]))))
            self._rows = np.interp(np.linspace(0.0, cost[-1], m + 1), cost, self.s_tab)
        return self._rows

    def invert(self, S: FloatArray) -> FloatArray:
        """u with σ(u) = S."""
        return invert_arc_length(S, self.u_tab, self.s_tab, lambda u: self.deriv(u, 1))

    def geometric(self, S: FloatArray, order: int) -> FloatArray:
        """d^order P / dσ^order at σ = S."""
        return by_arc_length(self.deriv, self.invert(S), order)


def _law(path: StackedPath, deriv: Deriv, grid: FloatArray, sd: Any, info: dict[str, Any]) -> TimeLaw:
    """The u(t) table of TOPP-RA's path velocities ``sd`` at ``grid``: constant σ̈ per interval, on path.table()."""
    x = np.maximum(np.asarray(sd, dtype=np.float64), 0.0) ** 2
    sdd = np.diff(x) / (2 * np.diff(grid))
    fine_S = np.unique(np.concatenate([grid, path.table()]))
    owner = np.clip(np.searchsorted(grid, fine_S, side="right") - 1, 0, len(grid) - 2)
    fine_x = np.maximum(x[owner] + 2 * sdd[owner] * (fine_S - grid[owner]), 0.0)
    fine_x[-1] = x[-1]
    fine_u = path.invert(fine_S)
    fine_u[0], fine_u[-1] = 0.0, 1.0
    fine_ud = np.sqrt(fine_x) / np.maximum(np.linalg.norm(deriv(fine_u, 1), axis=1), 1e-300)
    return law_from_grid(
        "time-optimal",
        fine_u,
        fine_ud,
        info,
        stuck="{name}: the path speed is zero near u = {u:.4f}; the limits allow no motion there",
    )


def _ratios(
    law: TimeLaw, deriv: Deriv, vlim: FloatArray, alim: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(check times, |velocity| / limit, |acceleration| / limit): at CHECK_RATE and every grid midpoint, and the
    acceleration on both sides of every grid point."""
    tc = np.unique(np.concatenate([np.arange(0.0, law.duration, 1.0 / CHECK_RATE), 0.5 * (law.t[:-1] + law.t[1:])]))
    u, ud, udd = law(tc)
    d1, d2 = deriv(u, 1), deriv(u, 2)
    vel = d1 * ud[:, None]
    acc = d2 * (ud * ud)[:, None] + d1 * udd[:, None]
    g1, g2 = deriv(law.u, 1), deriv(law.u, 2)
    acc_grid = np.concatenate(
        [
            g2[1:] * (law.ud[1:] ** 2)[:, None] + g1[1:] * law.udd[:, None],
            g2[:-1] * (law.ud[:-1] ** 2)[:, None] + g1[:-1] * law.udd[:, None],
        ]
    )
    return tc, np.abs(vel) / vlim, np.abs(np.concatenate([acc, acc_grid])) / alim


def time_optimal(
    spline: BSpline,
    joints: Deriv,
    vmax: FloatArray,
    amax: FloatArray,
    joint_vmax: FloatArray,
    joint_amax: FloatArray | None,
    joint_names: tuple[str, ...],
    *,
    gridpoints: int = 1000,
    headroom: float = 0.98,
    max_rounds: int = 6,
) -> TimeLaw:
    """TOPP-RA on [s(u), q(u)] under per-axis |ṡ| <= vmax, |s̈| <= amax and per-joint |q̇|, |q̈| limits."""
    toppra, algo, constraint = import_toppra()
    d, k = spline.coef.shape[1], len(joint_vmax)
    vlim = np.concatenate([np.broadcast_to(vmax, (d,)), joint_vmax])
    jam = np.full(k, np.inf) if joint_amax is None else np.asarray(joint_amax, dtype=np.float64)
    alim = np.concatenate([np.broadcast_to(amax, (d,)), jam])
    names = ("x", "y", "z")[:d] + tuple(joint_names)

    def deriv(u: FloatArray, order: int) -> FloatArray:
        return np.hstack([spline(u, order) if order else spline(u), joints(u, order)])

    path = StackedPath(deriv)
    tpath = toppra_path(toppra, path.geometric, d + k, path.length)
    grid = path.grid(gridpoints, 0.05)
    path.rows_per_length = SUBSTEPS * gridpoints / path.length
    big = 1e9  # "no published limit": TOPP-RA takes finite bounds

    def plan(scale: FloatArray) -> tuple[tuple[TimeLaw, FloatArray, FloatArray, FloatArray], FloatArray]:
        try:
            sd, _K = toppra_speeds(
                algo, constraint, tpath, grid, np.minimum(vlim * scale[0], big), np.minimum(alim * scale[1], big)
            )
        except Exception as exc:  # toppra raises bare exceptions on numerical trouble
            raise InfeasibleError(f"time-optimal with the robot's joint limits: TOPP-RA failed ({exc})") from exc
        if sd is None or not np.all(np.isfinite(sd)):
            raise InfeasibleError(
                "time-optimal with the robot's joint limits: TOPP-RA found no controllable timing; raise "
                "--amax / --joint-amax, or smooth the fit more"
            )
        law = _law(path, deriv, grid, sd, {"vmax": vlim[:d].tolist(), "amax": alim[:d].tolist()})
        tc, vr, ar = _ratios(law, deriv, vlim, alim)
        return (law, tc, vr, ar), np.array([vr.max(), ar.max()])

    (law, tc, vr, ar), ratios, scale, rounds, passed = replan(plan, np.array([headroom, headroom]), max_rounds, 0.995)
    if not passed:
        raise InfeasibleError(
            f"time-optimal with the robot's joint limits: after {max_rounds} TOPP-RA solves the law still reaches "
            f"{ratios.max():.4f} x a limit between grid points; smooth the fit more"
        )
    jv, ja = vr[:, d:], ar[:, d:]
    jwv = np.unravel_index(int(np.argmax(jv)), jv.shape)
    info = {
        **law.info,
        "joint_vmax": joint_vmax.tolist(),
        "joint_amax": None if joint_amax is None else [None if not np.isfinite(x) else float(x) for x in jam],
        "limit_scale": scale.tolist(),
        "worst_limit_ratio": float(ratios.max()),
        "velocity_ratio": float(vr[:, :d].max()),
        "acceleration_ratio": float(ar[:, :d].max()),
        "joint_velocity_ratio": float(jv.max()),
        "joint_acceleration_ratio": float(np.nan_to_num(ja, nan=0.0).max()),
        "worst_joint": {"t_s": float(tc[jwv[0]]), "joint": names[d + int(jwv[1])], "limit": "velocity"},
        "checked_at_hz": CHECK_RATE,
        "checked": "1 kHz, every grid-interval midpoint and both sides of every grid point; no allowance",
        "rounds": rounds,
        "law_grid": len(law.t),
        "jerk": "not limited: TOPP-RA has no jerk constraint",
        "method": "TOPP-RA (toppra) on [s(u), q(u)], the Cartesian path and its IK'd joint path, by their joint arc "
        "length; Cartesian --vmax/--amax and the robot's joint limits",
    }
    return TimeLaw(name=law.name, t=law.t, u=law.u, ud=law.ud, udd=law.udd, info=info)
