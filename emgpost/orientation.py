"""Orientation as a fitting problem of its own (paper sec. V-B): quaternions →
continuous local roll-pitch-yaw, and back.

Convention: quaternions are (x, y, z, w), unit, Hamilton. RPY is the ZYX
(yaw-pitch-roll) intrinsic sequence, R = Rz(yaw) Ry(pitch) Rx(roll), the
usual robotics "roll about x, pitch about y, yaw about z" in the fixed frame.

Gimbal lock: RPY is singular at pitch = ±90°. The angles are therefore taken
*relative to the mean orientation* of the demonstration, R = R_ref R_local,
so a demonstration that tilts by tens of degrees stays far from the
singularity; where the local pitch still comes within ``GIMBAL_MARGIN_DEG``
of ±90° the job refuses with the time it happens. The manifest names the
convention and the reference quaternion.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from emgpost import lazy
from emgpost.errors import InputError
from emgpost.types import FloatArray

if TYPE_CHECKING:
    import numpy as np
else:  # on first use: registration (`emgpost plugins`, `emgpost backends`) imports no numpy
    np = lazy.module("numpy")

GIMBAL_MARGIN_DEG = 10.0
CONVENTION = "ZYX intrinsic (R = Rz(yaw) Ry(pitch) Rx(roll)), relative to the mean orientation R_ref: R = R_ref R_local"


def check_quaternions(quat: FloatArray, t: FloatArray, where: str) -> FloatArray:
    """Unit, finite quaternions; InputError naming the first bad sample and its time."""
    q = np.asarray(quat, dtype=np.float64)
    norm = np.linalg.norm(q, axis=1)
    bad = ~np.isfinite(norm) | (np.abs(norm - 1.0) > 1e-3)
    if bad.any():
        i = int(np.argmax(bad))
        what = "zero" if norm[i] == 0 else ("not finite" if not np.isfinite(norm[i]) else f"of norm {norm[i]:.6g}")
        raise InputError(
            f"{where}: quaternion at sample {i} (t = {t[i]:.4f} s) is {what}; expected unit quaternions "
            f"({int(bad.sum())} bad sample(s) in all)"
        )
    unit: FloatArray = q / norm[:, None]
    return unit


def make_continuous(quat: FloatArray) -> tuple[FloatArray, int]:
    """Flip signs so consecutive quaternions lie in the same hemisphere (q and -q are one rotation)."""
    q = np.array(quat, dtype=np.float64)
    dots = np.einsum("ij,ij->i", q[1:], q[:-1])
    flips = np.cumsum(dots < 0) % 2
    q[1:][flips == 1] *= -1
    return q, int(np.count_nonzero(dots < 0))


def mean_quaternion(quat: FloatArray) -> FloatArray:
    """Markley's average: the eigenvector of Σ q qᵀ with the largest eigenvalue (sign-free)."""
    m = quat.T @ quat
    w, v = np.linalg.eigh(m)
    q = v[:, np.argmax(w)]
    return q if q[3] >= 0 else -q


def quat_mul(a: FloatArray, b: FloatArray) -> FloatArray:
    """Hamilton product a ⊗ b for (..., 4) arrays in (x, y, z, w)."""
    ax, ay, az, aw = np.moveaxis(np.asarray(a), -1, 0)
    bx, by, bz, bw = np.moveaxis(np.asarray(b), -1, 0)
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=-1,
    )


def quat_conj(q: FloatArray) -> FloatArray:
    """Inverse of a unit quaternion."""
    out = np.array(q, dtype=np.float64)
    out[..., :3] *= -1
    return out


def quat_to_rpy(q: FloatArray) -> FloatArray:
    """(roll, pitch, yaw) [rad] of unit quaternions, ZYX; (n, 3)."""
    x, y, z, w = np.moveaxis(np.asarray(q), -1, 0)
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.stack([roll, pitch, yaw], axis=-1)


def rpy_to_quat(rpy: FloatArray) -> FloatArray:
    """Unit quaternions (x, y, z, w) of ZYX roll-pitch-yaw angles [rad]."""
    r, p, y = np.moveaxis(np.asarray(rpy, dtype=np.float64), -1, 0)
    cr, sr, cp, sp, cy, sy = np.cos(r / 2), np.sin(r / 2), np.cos(p / 2), np.sin(p / 2), np.cos(y / 2), np.sin(y / 2)
    return np.stack(
        [
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy,
        ],
        axis=-1,
    )


def local_rpy(quat: FloatArray, t: FloatArray, where: str) -> tuple[FloatArray, FloatArray, dict[str, object]]:
    """Continuous RPY relative to the mean orientation, the reference quaternion, and notes."""
    q = check_quaternions(quat, t, where)
    q, flips = make_continuous(q)
    ref = mean_quaternion(q)
    local = quat_mul(quat_conj(ref)[None, :], q)
    rpy = np.unwrap(quat_to_rpy(local), axis=0)
    pitch = np.degrees(np.abs(rpy[:, 1]))
    close = pitch > 90.0 - GIMBAL_MARGIN_DEG
    if close.any():
        i = int(np.argmax(close))
        raise InputError(
            f"{where}: the orientation comes within {GIMBAL_MARGIN_DEG:g}° of the roll-pitch-yaw singularity "
            f"(local pitch {pitch[i]:.1f}° at t = {t[i]:.3f} s) even relative to the mean orientation; "
            "the demonstration turns too far for one RPY chart"
        )
    info = {
        "convention": CONVENTION,
        "reference_quaternion_xyzw": ref.tolist(),
        "sign_flips_fixed": flips,
        "max_local_pitch_deg": float(pitch.max()),
    }
    return rpy, ref, info


def quaternion_from_local(ref: FloatArray, rpy: FloatArray) -> FloatArray:
    """Absolute orientation R_ref R_local(rpy) as unit quaternions, (n, 4)."""
    q = quat_mul(np.asarray(ref)[None, :], rpy_to_quat(rpy))
    unit: FloatArray = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return unit


def angle_between(q1: FloatArray, q2: FloatArray) -> FloatArray:
    """Rotation angle [rad] between unit quaternions, sign-free."""
    d = np.abs(np.einsum("...i,...i->...", q1, q2))
    angle: FloatArray = 2 * np.arccos(np.clip(d, -1.0, 1.0))
    return angle
