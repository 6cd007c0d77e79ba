"""A 6-D demonstration like the paper's experiment 2 (sec. V-B, Fig. 14/16).

From a home pose the hand moves down-left while tilting the tool to reach a
first welding point, holds it, returns, then does the mirror image on the
right with the opposite tilt. The stiffness is high near both points. Tool
"down" is a half turn about x; the tilt is a roll about the path's x axis.
Position tremor as in ``emgpost.testing.synth`` (8-12 Hz, ~0.1 mm), orientation
tremor ~0.03°, seeded and deterministic.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal

from emgpost.orientation import quat_mul, rpy_to_quat
from emgpost.types import FloatArray, freeze


@dataclass(frozen=True, eq=False, slots=True, kw_only=True)
class SixDofDemo:
    """t [s], q [m], quat (x, y, z, w), sigma, and the intended (noise-free) path."""

    t: FloatArray
    q: FloatArray
    quat: FloatArray
    sigma: FloatArray
    q_ref: FloatArray
    tilt_ref: FloatArray  # (n,) intended roll about x [rad]

    def __post_init__(self) -> None:
        freeze(self, "t", "q", "quat", "sigma", "q_ref", "tilt_ref")


def _minjerk(x: FloatArray) -> FloatArray:
    return 10 * x**3 - 15 * x**4 + 6 * x**5


def experiment2_demo(
    *, duration: float = 16.0, rate: float = 100.0, seed: int = 0, tilt_deg: float = 30.0
) -> SixDofDemo:
    """The tilted-welding-points demonstration; ``duration`` >= 8 s."""
    if not duration >= 8.0 or not rate >= 50.0:
        raise ValueError(f"experiment2_demo needs duration >= 8 s and rate >= 50 Hz, got {duration} s at {rate} Hz")
    rng = np.random.default_rng(seed)
    n = int(round(duration * rate))
    t = np.arange(n) / rate
    home = np.array([0.5, 0.0, 0.35])
    a = home + np.array([0.0, 0.12, -0.15])  # down-left
    b = home + np.array([0.0, -0.12, -0.15])  # down-right
    tilt = np.radians(tilt_deg)
    # (start time fraction, end time fraction, from, to, tilt from, tilt to); holds in between
    legs = [
        (0.05, 0.22, home, a, 0.0, tilt),
        (0.30, 0.45, a, home, tilt, 0.0),
        (0.52, 0.69, home, b, 0.0, -tilt),
        (0.77, 0.92, b, home, -tilt, 0.0),
    ]
    x = np.tile(home, (n, 1))
    roll = np.zeros(n)
    tau = t / duration
    for f0, f1, p0, p1, r0, r1 in legs:
        s = _minjerk(np.clip((tau - f0) / (f1 - f0), 0, 1))
        on = tau >= f0
        x[on] = p0 + (p1 - p0) * s[on, None]
        roll[on] = r0 + (r1 - r0) * s[on]
    stiff = np.where((np.abs(tau - 0.26) < 0.07) | (np.abs(tau - 0.73) < 0.07), 0.9, 0.1)
    sos = signal.butter(2, 3.0, fs=rate, output="sos")
    sigma = np.clip(signal.sosfiltfilt(sos, stiff) + rng.normal(scale=0.01, size=n), 0, 1)
    band = signal.butter(2, [8.0, min(12.0, 0.45 * rate)], btype="bandpass", fs=rate, output="sos")
    tremor = signal.sosfiltfilt(band, rng.normal(size=(n, 3)), axis=0)
    tremor *= 1e-4 / tremor.std(axis=0) * (1 + 0.5 * sigma[:, None])
    q = x + tremor + rng.normal(scale=5e-5, size=(n, 3))
    otrem = signal.sosfiltfilt(band, rng.normal(size=(n, 3)), axis=0)
    otrem *= np.radians(0.03) / otrem.std(axis=0)
    down = np.array([1.0, 0.0, 0.0, 0.0])  # half turn about x: tool z down
    local = rpy_to_quat(np.column_stack([roll, np.zeros(n), np.zeros(n)]) + otrem)
    quat = quat_mul(down[None, :], local)
    quat[rng.random(n) < 0.05] *= -1  # recorders flip signs: the reader must cope
    return SixDofDemo(t=t, q=q, quat=quat, sigma=sigma, q_ref=x, tilt_ref=roll)


def write_csv(demo: SixDofDemo, path: str) -> None:
    """``t,x,y,z,qx,qy,qz,qw,sigma`` (the CSV reader's format)."""
    from emgpost import atomic

    with atomic.atomic_open(path, "w", encoding="utf-8", newline="\n") as fh:
        fh.write("# emgpost.testing.synth6d.experiment2_demo\n# units: t s; x y z m; quaternion x y z w; sigma 1\n")
        fh.write("t,x,y,z,qx,qy,qz,qw,sigma\n")
        np.savetxt(
            fh,
            np.column_stack([demo.t, demo.q, demo.quat, demo.sigma]),
            delimiter=",",
            fmt=["%.6f"] + ["%.9f"] * 3 + ["%.12f"] * 4 + ["%.6f"],
        )
