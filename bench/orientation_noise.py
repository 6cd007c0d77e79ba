"""The orientation tolerance against the orientation noise of real pose recordings.

For each rate (25, 50, 100 Hz) and white rotation noise (rms per axis, degrees) it writes the 60 s
hand-guided recording of ``tests/noisy_pose.py`` with σ = 1 everywhere, so every sample gets the tightest
orientation tolerance ρ_min (what a recording without any stiffness source gets), and runs
``emgpost run`` on it with the old default ``--orientation-tol-deg 0.1,1`` and with the current default.
It prints the orientation's N (or the error), the verified worst margin, and the smallest ρ_min whose
N search finds at most samples/10 control points, a smoothing fit rather than one that interpolates the
noise (bisection on the search alone, box rows as the job builds them), with its N.
Not a test; run by hand (the table in docs/math.md)::

    python bench/orientation_noise.py [--rates 25,50,100] [--noise 0.02,0.05,0.1,0.2]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests.noisy_pose, the recordings the tests use

from emgpost import orientation
from emgpost.app.cli import main
from emgpost.engine import search
from emgpost.errors import InfeasibleError
from emgpost.job import JobOptions
from emgpost.types import ConeBlock
from tests.noisy_pose import recording, write_csv


def job(path: Path, out: Path, *extra: str) -> str:
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        rc = main(["run", str(path), "--out", str(out), "-q", "--force", *extra])
    if rc != 0:
        last = err.getvalue().strip().splitlines()[-1]
        return f"exit {rc} ({'infeasible' if 'fit is infeasible' in last else last[:40]})"
    ori = json.loads((out / "manifest.json").read_text())["orientation"]
    return f"N={ori['N']}, margin {math.degrees(ori['verification']['worst_margin']):.3f}°"


def noise_peak(t: np.ndarray, quat: np.ndarray, noise_free: np.ndarray) -> float:
    """The largest deviation [°] of one local roll, pitch or yaw angle from the noise-free one (what the box bounds)."""
    ref = orientation.mean_quaternion(noise_free)
    a, b = (
        np.unwrap(orientation.quat_to_rpy(orientation.quat_mul(orientation.quat_conj(ref)[None, :], q)), axis=0)
        for q in (quat, noise_free)
    )
    return float(np.degrees(np.abs(a - b)).max())


def smallest(t: np.ndarray, rpy: np.ndarray) -> tuple[float, int]:
    """The smallest uniform box tolerance [°] whose N search finds N ≤ samples/10 (a fit, not an interpolation)."""
    n = len(t)
    u = search.sample_parameters(t)
    g = np.broadcast_to(np.vstack([np.eye(3), -np.eye(3)]), (n - 2, 6, 3))

    def found(deg: float) -> int | None:
        h = np.full((n - 2, 6), math.radians(deg) - 1e-9)  # the job's safety shrink in rad
        blk = ConeBlock(kind="nonneg", label="box", samples=np.arange(1, n - 1), G=g, h=h)
        try:
            found_n = search.search_n(u, rpy, np.ones(n), (blk,)).N
        except InfeasibleError:
            return None
        return found_n if found_n <= n // 10 else None

    lo, hi = 0.005, 5.0
    while hi / lo > 1.005:
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if found(mid) is None else (lo, mid)
    return hi, found(hi) or 0


def main_() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rates", default="25,50,100")
    ap.add_argument("--noise", default="0.02,0.05,0.1,0.2")
    args = ap.parse_args()
    new = JobOptions()
    now = f"{math.degrees(new.orientation_rho_min):g},{math.degrees(new.orientation_rho_max):g}"
    print(f"60 s, σ = 1 (ρ = ρ_min at every sample); current default --orientation-tol-deg {now}")
    print("| rate | noise rms (peak) | samples | 0.1,1 (old default) | " + now + " | smallest ρ_min, N ≤ n/10 |")
    print("|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for rate in (float(r) for r in args.rates.split(",")):
            for noise in (float(x) for x in args.noise.split(",")):
                path = write_csv(Path(tmp) / f"r{rate:g}_n{noise:g}.csv", rate, noise)
                old = job(path, Path(tmp) / "old", "--orientation-tol-deg", "0.1,1")
                cur = job(path, Path(tmp) / "new")
                t, _, quat = recording(rate, noise)
                peak = noise_peak(t, quat, recording(rate, 0.0)[2])
                rpy, _, _ = orientation.local_rpy(quat, t, path.name)
                least, n_least = smallest(t, rpy)
                print(
                    f"| {rate:g} Hz | {noise:g}° ({peak:.2f}°) | {len(t)} | {old} | {cur} | {least:.3f}° (N={n_least}) |",
                    flush=True,
                )


if __name__ == "__main__":
    main_()
