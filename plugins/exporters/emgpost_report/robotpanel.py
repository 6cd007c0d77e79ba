"""The report's robot panel (with ``--robot``): joint positions against their limits, joint speeds against their
limits, and the manipulability over time, from the certified joint path (``Trajectory.robot.series``)."""

from __future__ import annotations

from typing import Any

import numpy as np

from emgpost_report.draw import extremes


def robot_figure(figs: Any, traj: Any) -> None:
    """Three stacked plots sharing the time axis; nothing without a robot."""
    robot = getattr(traj, "robot", None)
    if robot is None or not robot.series:
        return
    s = robot.series
    t, q = np.asarray(s["t"]), np.asarray(s["q"])
    lo, hi = np.asarray(s["lower"]), np.asarray(s["upper"])
    cert = robot.certificate
    fig, ax = figs.figure(3, 1, (11.0, 8.4), sharex=True)
    where = (q - lo) / np.where(hi > lo, hi - lo, 1.0)  # 0 at the lower limit, 1 at the upper one
    speed = np.asarray(s["speed_ratio"])
    for j, name in enumerate(robot.joints):  # each line through its envelope's samples: about one per pixel
        k = extremes(where[:, j])
        ax[0, 0].plot(t[k], where[k, j], lw=1.0, label=name)
        k = extremes(speed[:, j])
        ax[1, 0].plot(t[k], speed[k, j], lw=1.0, label=name)
    for y in (0.0, 1.0):
        ax[0, 0].axhline(y, color="#d62728", lw=0.9, ls="--")
    ax[1, 0].axhline(1.0, color="#d62728", lw=0.9, ls="--")
    ax[0, 0].set_ylabel("position in its range\n(0 lower, 1 upper limit)")
    ax[1, 0].set_ylabel("|joint speed| / limit")
    ax[0, 0].set_title(
        f"{robot.robot}: joint positions (smallest margin {cert['joint_limit_margin_min']['value']:.3g} on "
        f"{cert['joint_limit_margin_min']['joint']})",
        fontsize="medium",
    )
    ax[1, 0].set_title(
        f"joint speeds under the {traj.time_law.name} time law (largest {100 * cert['joint_speed_ratio_max']['value']:.0f} % "
        f"of the limit, {cert['joint_speed_ratio_max']['joint']})",
        fontsize="medium",
    )
    ax[0, 0].legend(fontsize="x-small", ncol=min(len(robot.joints), 7), loc="upper right")
    for key, colour, what in (
        ("manipulability", "#1f77b4", "manipulability (Yoshikawa)"),
        ("sigma_min", "#ff7f0e", "smallest singular value of J"),
    ):
        values = np.asarray(s[key])
        k = extremes(values)
        ax[2, 0].plot(t[k], values[k], color=colour, lw=1.0, label=what)
    ax[2, 0].axhline(float(cert["thresholds"]["sigma_min"]), color="#d62728", lw=0.9, ls="--", label="singular below")
    ax[2, 0].set_ylabel("of the held rows of J")
    ax[2, 0].set_xlabel("t [s]")
    ax[2, 0].legend(fontsize="x-small", loc="upper right")
    ax[2, 0].set_ylim(bottom=0.0)
    for a in ax[:, 0]:
        a.grid(True, lw=0.4, alpha=0.5)
    state = "certified" if cert["passed"] else "NOT certified: " + str(cert["first_failure"]["what"])
    figs.add(
        "robot",
        fig,
        f"The path on {robot.robot} ({state}): each joint's position within its limits (dashed), its speed as a "
        "fraction of its limit (dashed: 1), and how far the arm is from a singularity (dashed: the certificate's "
        "threshold on the smallest singular value), on the certified joint path at 1 kHz.",
    )
