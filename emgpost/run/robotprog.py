"""The robot check of one written program: IK at each demonstrated sample's image on the program's controller path.

:func:`program_check` makes the check a job's certified joint path carries
(``JointPath.check_points``): every image (the point of the program's path a
demonstrated sample is held to) is solved by IK from that sample's own joint
solution, then checked for reach, joint limits, singularity and joint speed
at the time the job's time law reaches the sample. On a joint demonstration
(its Cartesian programs write FK of the fitted joints) the joint images are
also compared with the demonstrated joints: reported, with their ratio to the
joint tolerance, because a Cartesian program leaves the joints to the
controller's IK (:mod:`emgpost.run.toolpath`).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from emgpost.errors import InputError
from emgpost.fit import kinematics, robot
from emgpost.fit.kinematics import Chain
from emgpost.job import JobOptions
from emgpost.types import FloatArray

Check = Callable[[FloatArray, FloatArray | None, str], dict[str, Any]]


@dataclasses.dataclass(frozen=True, eq=False)
class JointReference:
    """A joint demonstration's own joints at its samples, and each one's tolerance [rad or m], both (n, k)."""

    q: FloatArray
    tolerance: FloatArray


def program_check(
    chain: Chain,
    opts: JobOptions,
    t_demo: FloatArray,
    q_seed: FloatArray,
    orientation: bool,
    t_law: FloatArray,
    joints: JointReference | None = None,
) -> Check:
    """The check of a program's path: IK at each demonstrated sample's image, seeded from ``q_seed`` (that sample's
    solution), and the joint speeds and accelerations of those images at the times ``t_law`` the time law reaches
    them; InputError naming the first failing sample unless the job allows an uncertified output."""

    def check(image: FloatArray, quat: FloatArray | None, exporter: str) -> dict[str, Any]:
        start = time.perf_counter()
        rot = kinematics.quat_matrix(quat) if (quat is not None and orientation) else None
        tg = robot.Targets(np.asarray(image, dtype=np.float64), rot)
        at = robot.converge(chain, q_seed, tg, iterations=12)
        fig = robot.figures(chain, at, *rates(at.q, t_law))
        res_r = fig.residual_rad if fig.residual_rad is not None else np.zeros(len(at.q))
        bad_reach = (fig.residual_m > robot.RESIDUAL_M) | (res_r > robot.RESIDUAL_M)
        bad_limit = np.asarray((fig.margin < 0).any(axis=1))
        bad_sing = fig.sigma_min < robot.SINGULAR_MIN
        # rates are judged on a path the arm reaches: next to an unreached pose they measure the IK's miss
        bad_speed = np.asarray((fig.speed > 1.0).any(axis=1)) & ~bad_reach.any()
        bad = bad_reach | bad_limit | bad_sing | bad_speed
        out = _figures(chain, fig, res_r, rot is not None, t_demo)
        if joints is not None:
            out["joint_images"] = joint_deviation(chain, at.q, joints, t_demo)
        out.update(passed=not bad.any(), first_failure=None, time_s=round(time.perf_counter() - start, 4))
        if not bad.any():
            return out
        j = int(np.flatnonzero(bad)[0])
        out["first_failure"] = _failure(
            chain, fig, j, t_demo, bool(bad_reach[j]), bool(bad_limit[j]), bool(bad_sing[j])
        )
        if not opts.allow_uncertified:
            raise InputError(
                f"robot {chain.name}: the {exporter} program is not certified: {out['first_failure']['what']}; no file "
                "was written. Give the program less of the tolerance (--program-share), place the demonstration with "
                "--robot-base, or pass --allow-uncertified"
            )
        return out

    return check


def _figures(chain: Chain, fig: robot.Figures, res_r: FloatArray, rot: bool, t_demo: FloatArray) -> dict[str, Any]:
    """A program's robot figures: IK residuals, the smallest limit margin, manipulability and singular value."""
    wm = worst_at(fig.margin, int(np.argmin(fig.margin)))
    return {
        "robot": chain.name,
        "samples_checked": len(fig.residual_m),
        "ik_residual_max_m": float(fig.residual_m.max()),
        "ik_residual_max_rad": float(res_r.max()) if rot else None,
        "joint_limit_margin_min": {
            "value": float(fig.margin[wm]),
            "joint": chain.joints[wm[1]],
            "t": float(t_demo[wm[0]]),
        },
        "manipulability_min": {
            "value": float(fig.manipulability.min()),
            "t": float(t_demo[int(np.argmin(fig.manipulability))]),
        },
        "sigma_min": {"value": float(fig.sigma_min.min()), "t": float(t_demo[int(np.argmin(fig.sigma_min))])},
        **rate_figures(chain, fig, t_demo),
    }


def _failure(
    chain: Chain, fig: robot.Figures, j: int, t_demo: FloatArray, reach: bool, limit: bool, singular: bool
) -> dict[str, Any]:
    """The record of the first failing sample ``j``: its figure, joint, value and the sentence saying it."""
    where = f"at sample {j} (t = {t_demo[j]:.3f} s)"
    if reach:
        fail = {"figure": "reach", "joint": None, "value": float(fig.residual_m[j])}
        what = f"{where} the program's point is outside the workspace ({fig.residual_m[j] * 1e3:.3g} mm away)"
    elif limit:
        k = int(np.argmin(fig.margin[j]))
        fail = {"figure": "joint limit", "joint": chain.joints[k], "value": float(fig.margin[j, k])}
        what = f"{where} joint {k + 1} ({chain.joints[k]}) is {-fig.margin[j, k]:.4g} {chain.units[k]} beyond its limit"
    elif singular:
        fail = {"figure": "singularity", "joint": None, "value": float(fig.sigma_min[j])}
        what = f"{where} the arm is at a singularity (smallest singular value {fig.sigma_min[j]:.3g})"
    else:
        k = int(np.argmax(fig.speed[j]))
        fail = {"figure": "joint speed", "joint": chain.joints[k], "value": float(fig.speed[j, k])}
        what = f"{where} joint {k + 1} ({chain.joints[k]}) runs at {fig.speed[j, k]:.3g}x its speed limit"
    return {**fail, "t": float(t_demo[j]), "sample": j, "what": what}


def joint_deviation(chain: Chain, q: FloatArray, ref: JointReference, t_demo: FloatArray) -> dict[str, Any]:
    """How far the joint images ``q`` are from the demonstrated joints: the largest deviation per joint [rad or m]
    and the largest as a ratio of its sample's joint tolerance, with joint, sample and time (reported, not held)."""
    dev = np.abs(np.asarray(q) - ref.q)
    ratio = dev / np.maximum(ref.tolerance, 1e-300)
    w = worst_at(ratio, int(np.argmax(ratio)))
    return {
        "reference": "the demonstrated joints (the JointState samples), each against its own --joint-tol",
        "held": False,
        "deviation_max": {j: float(v) for j, v in zip(chain.joints, dev.max(axis=0), strict=True)},
        "ratio_max": {
            "value": float(ratio[w]),
            "joint": chain.joints[w[1]],
            "sample": int(w[0]),
            "t": float(t_demo[w[0]]),
            "deviation": float(dev[w]),
            "tolerance": float(ref.tolerance[w]),
        },
    }


def rates(q: FloatArray, t: FloatArray) -> tuple[FloatArray, FloatArray]:
    """q̇, q̈ of a program's images at the times the job's time law reaches their samples; where the law holds
    still (two samples at one time) the rate is not a motion and counts as zero."""
    return robot.derivatives(q, np.asarray(t, dtype=np.float64), still_zero=True)


def rate_figures(chain: Chain, fig: Any, t: FloatArray) -> dict[str, Any]:
    """The largest joint speed (and acceleration, where the model publishes a limit) as a ratio of the limit."""
    ws = worst_at(fig.speed, int(np.argmax(fig.speed)))
    out: dict[str, Any] = {
        "joint_speed_ratio_max": {"value": float(fig.speed[ws]), "joint": chain.joints[ws[1]], "t": float(t[ws[0]])}
    }
    if fig.accel is not None and np.isfinite(fig.accel).any():
        acc = np.where(np.isfinite(fig.accel), fig.accel, 0.0)
        wa = worst_at(acc, int(np.argmax(acc)))
        out["joint_accel_ratio_max"] = {"value": float(acc[wa]), "joint": chain.joints[wa[1]], "t": float(t[wa[0]])}
    return out


def worst_at(values: FloatArray, worst: int) -> tuple[int, int]:
    """(point, joint) of the entry ``worst`` of a flattened (n, k) array."""
    return int(worst // values.shape[1]), int(worst % values.shape[1])
