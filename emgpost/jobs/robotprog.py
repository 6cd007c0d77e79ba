"""The robot check of one written program: IK at each demonstrated sample's image on the program's controller path.

:func:`program_check` makes the check a job's certified joint path carries
(``JointPath.check_points``): every image (the point of the program's path a
demonstrated sample is held to) is solved by IK from that sample's own joint
solution, then checked for reach, joint limits, singularity and joint speed
at the time the job's time law reaches the sample. On a joint demonstration
(its Cartesian programs write FK of the fitted joints) the joint images are
also compared with the demonstrated joints: reported, with their ratio to the
joint tolerance, because a Cartesian program leaves the joints to the
controller's IK (:mod:`emgpost.jobs.toolpath`).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from emgpost.engine import kinematics, robot
from emgpost.engine.kinematics import Chain
from emgpost.errors import InputError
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
        sc = robot.scan(chain, at.q, robot.rate_blocks(at.q, np.asarray(t_law, dtype=np.float64), still_zero=True))
        res_r = at.residual_rad if at.residual_rad is not None else np.zeros(len(at.q))
        bad_reach = (at.residual_m > robot.RESIDUAL_M) | (res_r > robot.RESIDUAL_M)
        bad_limit = sc.margin.value < 0
        bad_sing = at.sigma_min < robot.SINGULAR_MIN
        # rates are judged on a path the arm reaches: next to an unreached pose they measure the IK's miss
        bad_speed = (sc.speed.value > 1.0) & ~bad_reach.any()
        bad = bad_reach | bad_limit | bad_sing | bad_speed
        out = _figures(chain, at, sc, res_r, rot is not None, t_demo)
        if joints is not None:
            out["joint_images"] = joint_deviation(chain, at.q, joints, t_demo)
        out.update(passed=not bad.any(), first_failure=None, time_s=round(time.perf_counter() - start, 4))
        if not bad.any():
            return out
        j = int(np.flatnonzero(bad)[0])
        out["first_failure"] = _failure(
            chain, at, sc, j, t_demo, bool(bad_reach[j]), bool(bad_limit[j]), bool(bad_sing[j])
        )
        if not opts.allow_uncertified:
            raise InputError(
                f"robot {chain.name}: the {exporter} program is not certified: {out['first_failure']['what']}; no file "
                "was written. Give the program less of the tolerance (--program-share), place the demonstration with "
                "--robot-base, or pass --allow-uncertified"
            )
        return out

    return check


def _figures(
    chain: Chain, at: robot.Reached, sc: robot.Scan, res_r: FloatArray, rot: bool, t_demo: FloatArray
) -> dict[str, Any]:
    """A program's robot figures: IK residuals, the smallest limit margin, manipulability, singular value, rates."""

    def entry(w: robot.Worst, smallest: bool) -> dict[str, Any]:
        i, k = w.worst(smallest=smallest)
        return {"value": float(w.value[i]), "joint": chain.joints[k], "t": float(t_demo[i])}

    out: dict[str, Any] = {
        "robot": chain.name,
        "samples_checked": len(at.residual_m),
        "ik_residual_max_m": float(at.residual_m.max()),
        "ik_residual_max_rad": float(res_r.max()) if rot else None,
        "joint_limit_margin_min": entry(sc.margin, True),
        "manipulability_min": {
            "value": float(at.manipulability.min()),
            "t": float(t_demo[int(np.argmin(at.manipulability))]),
        },
        "sigma_min": {"value": float(at.sigma_min.min()), "t": float(t_demo[int(np.argmin(at.sigma_min))])},
        "joint_speed_ratio_max": entry(sc.speed, False),
    }
    if sc.accel is not None:
        out["joint_accel_ratio_max"] = entry(sc.accel, False)
    return out


def _failure(
    chain: Chain,
    at: robot.Reached,
    sc: robot.Scan,
    j: int,
    t_demo: FloatArray,
    reach: bool,
    limit: bool,
    singular: bool,
) -> dict[str, Any]:
    """The record of the first failing sample ``j``: its figure, joint, value and the sentence saying it."""
    where = f"at sample {j} (t = {t_demo[j]:.3f} s)"
    if reach:
        fail = {"figure": "reach", "joint": None, "value": float(at.residual_m[j])}
        what = f"{where} the program's point is outside the workspace ({at.residual_m[j] * 1e3:.3g} mm away)"
    elif limit:
        k, v = int(sc.margin.joint[j]), float(sc.margin.value[j])
        fail = {"figure": "joint limit", "joint": chain.joints[k], "value": v}
        what = f"{where} joint {k + 1} ({chain.joints[k]}) is {-v:.4g} {chain.units[k]} beyond its limit"
    elif singular:
        fail = {"figure": "singularity", "joint": None, "value": float(at.sigma_min[j])}
        what = f"{where} the arm is at a singularity (smallest singular value {at.sigma_min[j]:.3g})"
    else:
        k, v = int(sc.speed.joint[j]), float(sc.speed.value[j])
        fail = {"figure": "joint speed", "joint": chain.joints[k], "value": v}
        what = f"{where} joint {k + 1} ({chain.joints[k]}) runs at {v:.3g}x its speed limit"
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


def worst_at(values: FloatArray, worst: int) -> tuple[int, int]:
    """(point, joint) of the entry ``worst`` of a flattened (n, k) array."""
    return int(worst // values.shape[1]), int(worst % values.shape[1])
