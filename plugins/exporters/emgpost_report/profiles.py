"""The paper's motion profiles (its Fig. 11): position per axis against time, the demonstration, the fit and the
± ρ band, and the deviation of the fit from each demonstrated sample as a share of that sample's ρ.

Both use the fit at each sample's own parameter u_j, the points the tolerance holds, so they are on the
demonstration's clock whatever the time law (the kinematics figure shows the fit on its own clock).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from emgpost_report.draw import DEMO, FIT, LIMIT, TUBE, keep, label, peaks

ROW_HEIGHT = 1.9  # inches per axis
PIXELS = 1000  # points per line: about one per pixel of a panel as wide as the page (11 in, ≈1000 px)


def position_figure(figs: Any, traj: Any, fitted: np.ndarray, scale: float, su: str) -> None:
    """One panel per axis, sharing the time axis: demonstration ± ρ (band), the demonstration, the fit."""
    axes = list(traj.axes)
    t = np.asarray(traj.demo.t)
    q = np.asarray(traj.demo.q) * scale
    rho = np.asarray(traj.tolerance.rho) * scale
    k = keep(len(t), PIXELS)
    fig, ax = figs.figure(len(axes), 1, (11.0, ROW_HEIGHT * len(axes) + 0.7), sharex=True)
    for i, name in enumerate(axes):
        p = ax[i, 0]
        p.fill_between(t[k], q[k, i] - rho[k], q[k, i] + rho[k], color=TUBE, lw=0, label="demonstration ± ρ")
        p.plot(t[k], q[k, i], color=DEMO, lw=0.8, label="demonstration")
        p.plot(t[k], fitted[k, i] * scale, color=FIT, lw=1.2, label="fitted")
        p.set_ylabel(label(f"{name} [{su}]"))
        p.grid(True, lw=0.4, alpha=0.5)
    # above the panels (emgpost_report.layout keeps a row for it): inside one it would hide the curves
    fig.legend(*ax[0, 0].get_legend_handles_labels(), loc="upper center", fontsize="small", ncol=3)
    ax[-1, 0].set_xlabel("t [s] (the demonstration's clock)")
    figs.add(
        "position",
        fig,
        "Position on each axis against time (the paper's Fig. 11): the demonstration (grey), the band ± ρ about it "
        "(the extent of the ball of radius ρ along one axis) and the fit at each sample's parameter u_j, so on the "
        "demonstration's clock whatever the time law.",
    )


def deviation_figure(figs: Any, traj: Any, fitted: np.ndarray) -> None:
    """|s(u_j) − q_j| / ρ_j per sample, the largest of each run of samples drawn, with the lines at 1 and 1 − β."""
    t = np.asarray(traj.demo.t)
    rho = np.asarray(traj.tolerance.rho)
    share = np.linalg.norm(fitted - np.asarray(traj.demo.q), axis=1) / np.where(rho > 0, rho, np.nan)
    share = np.nan_to_num(share, nan=0.0)
    worst = int(np.argmax(share))
    beta = float(getattr(traj, "program_share", 0.0) or 0.0)
    fig, ax = figs.figure(1, 1, (11.0, 3.0))
    p = ax[0, 0]
    pt, ps = peaks(t, share, PIXELS)
    p.plot(pt, ps, color=FIT, lw=0.9, label="|deviation| / ρ")
    p.axhline(1.0, color=LIMIT, lw=0.9, ls="--", label="ρ")
    if beta > 0:
        p.axhline(1.0 - beta, color="#ff7f0e", lw=0.9, ls=":", label=f"(1 − β) ρ, β = {beta:g}: the fit's own bound")
    p.set_ylim(0.0, max(1.05, 1.05 * float(share[worst])))
    p.set_title(
        f"|deviation| / ρ: largest {share[worst]:.3f} at t = {t[worst]:.3f} s, median {np.median(share):.3f}",
        fontsize="medium",
    )
    p.set_ylabel("|s(u_j) − q_j| / ρ_j")
    p.set_xlabel("t [s] (the demonstration's clock)")
    p.grid(True, lw=0.4, alpha=0.5)
    fig.legend(*p.get_legend_handles_labels(), loc="upper center", fontsize="small", ncol=3)
    figs.add(
        "deviation",
        fig,
        "The distance of the fit from each demonstrated sample as a share of that sample's tolerance ρ (the "
        "largest of each run of samples is drawn, so no peak is lost). For a ball ≤ 1 is inside; a box also "
        "allows up to √3 (√2 in 2-D) at its corners and a cylinder more along the path: the constraint margins "
        "below are the test, this is how much of each tolerance the fit uses.",
    )
