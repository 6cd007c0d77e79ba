"""The paper's trajectory metrics, before (the demonstration) and after (the fit).

Table II: peak and mean ||velocity|| and ||acceleration||; Table III: J1, J2;
sec. VI-D: jerk MAV (mean of |jerk|) and MHAV (mean of the |jerk| values above
Q3 + 1.5 IQR of their own distribution, the upper outliers); plus path length
and per-axis peaks. The demonstration's derivatives are numerical
(``np.gradient`` on its timestamps, as in the paper's Fig. 11), the fit's are
exact.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from emgpost.types import FloatArray


def _norm(x: FloatArray) -> FloatArray:
    """Row norms, the same bits as ``np.linalg.norm(x, axis=1)`` (its sum over a row is sequential).

    Column by column: numpy's reduction along a 3-long axis costs ~5 ms on 60 000 rows, these a tenth.
    """
    s = x[:, 0] * x[:, 0]
    for k in range(1, x.shape[1]):
        s += x[:, k] * x[:, k]
    return np.sqrt(s, out=s)


def _peaks(x: FloatArray) -> list[float]:
    return [float(np.abs(x[:, k]).max()) for k in range(x.shape[1])]


def _jerk_stats(jerk: FloatArray) -> dict[str, float | int | None]:
    mag = _norm(jerk)
    q1, q3 = np.percentile(mag, [25, 75])
    high = mag[mag > q3 + 1.5 * (q3 - q1)]
    # No upper outliers: MHAV, a mean over none, is undefined (None, so no -100 % "reduction" is reported)
    return {"jerk_MAV": float(mag.mean()), "jerk_MHAV": float(high.mean()) if len(high) else None,
            "jerk_outliers": int(len(high))}


def profile(t: FloatArray, pos: FloatArray, vel: FloatArray, acc: FloatArray, jerk: FloatArray, axes: tuple[str, ...]) -> dict[str, Any]:
    """Metrics of one sampled trajectory."""
    v, a = _norm(vel), _norm(acc)
    return {
        "duration_s": float(t[-1] - t[0]),
        "path_length": float(np.sum(_norm(np.diff(pos, axis=0)))),
        "peak_speed": float(v.max()), "mean_speed": float(v.mean()),
        "peak_acceleration": float(a.max()), "mean_acceleration": float(a.mean()),
        **_jerk_stats(jerk),
        "peak_velocity_per_axis": dict(zip(axes, _peaks(vel), strict=True)),
        "peak_acceleration_per_axis": dict(zip(axes, _peaks(acc), strict=True)),
    }


def demonstration(t: FloatArray, q: FloatArray, axes: tuple[str, ...]) -> dict[str, Any]:
    """Metrics of the raw demonstration by numerical differentiation."""
    vel = np.gradient(q, t, axis=0)
    acc = np.gradient(vel, t, axis=0)
    jerk = np.gradient(acc, t, axis=0)
    return profile(t, q, vel, acc, jerk, axes)


def reduction(before: dict[str, Any], after: dict[str, Any]) -> dict[str, float]:
    """Relative change after/before - 1 of the scalar metrics (negative = reduced)."""
    out = {}
    for key, b in before.items():
        a = after.get(key)
        if isinstance(b, float) and isinstance(a, float) and b != 0:
            out[key] = a / b - 1.0
    return out
