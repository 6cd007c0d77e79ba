"""Independent check of a fitted trajectory against its tolerances.

The spline is re-evaluated with ``scipy.interpolate.BSpline`` (not emgpost's
own basis code) at every sample, and each error is checked in float64
against the *exact* constraint rows the constraint set emitted: before the
safety shrink and before any inscribed-polytope approximation. Nothing from
the solver is trusted but the control points.
"""

from __future__ import annotations

import math
from typing import cast

import numpy as np

from emgpost.errors import VerificationError
from emgpost.results import Margins, Verification, WorstMargin
from emgpost.spline import BSpline
from emgpost.types import ConeBlock, FloatArray

METHOD = "scipy.interpolate.BSpline re-evaluation at every sample, exact cones, float64"


def errors_of(spline: BSpline, u: FloatArray, q: FloatArray) -> FloatArray:
    """s(u*_j) - q_j evaluated by scipy, (n, d)."""
    from scipy.interpolate import BSpline as ScipyBSpline  # the verification stage's own import

    ref = ScipyBSpline(np.asarray(spline.knots), np.asarray(spline.coef), spline.degree, extrapolate=False)
    return np.asarray(ref(u)) - q


def plain_margin(blk: ConeBlock, e: FloatArray) -> FloatArray:
    """The cone margin of every entry from h - G e, with none of the fit's shortcuts.

    The fit screens polytopes through their ball, uses shared rows and ± row
    pairs (``ConeBlock.margin_cols``); the check of what is written out does
    not reuse any of that, so a mistake there cannot hide a violation here.
    """
    es = e[blk.samples]
    s = np.array(blk.h)
    for axis in range(es.shape[1]):
        s -= blk.G[:, :, axis] * es[:, axis, None]
    if blk.kind == "nonneg":
        return cast(FloatArray, s.min(axis=1))
    if blk.kind == "zero":
        return cast(FloatArray, -np.abs(s).max(axis=1))
    return cast(FloatArray, s[:, 0] - np.sqrt(np.einsum("km,km->k", s[:, 1:], s[:, 1:])))


def verify(
    spline: BSpline,
    u: FloatArray,
    t: FloatArray,
    q: FloatArray,
    blocks: tuple[ConeBlock, ...],
    *,
    tolerance: float = 0.0,
) -> Verification:
    """Check every sample; raise ``VerificationError`` if a margin is below ``-tolerance``."""
    e = errors_of(spline, u, q)
    if not np.all(np.isfinite(e)):
        raise VerificationError("the fitted spline is not finite at every sample")
    worst: dict[str, WorstMargin] = {}
    overall = math.inf
    per_sample: list[tuple[str, FloatArray, FloatArray]] = []
    for blk in blocks:
        if not len(blk.samples):
            continue
        m = plain_margin(blk, e)
        per_sample.append((blk.label, np.asarray(blk.samples), m))
        i = int(np.argmin(m))
        entry = WorstMargin(label=blk.label, margin=float(m[i]), sample=int(blk.samples[i]), t=float(t[blk.samples[i]]))
        if blk.label not in worst or entry.margin < worst[blk.label].margin:
            worst[blk.label] = entry
        overall = min(overall, entry.margin)
    end_err = float(max(np.abs(e[0]).max(), np.abs(e[-1]).max()))
    margins: Margins = tuple(per_sample)
    result = Verification(
        method=METHOD,
        samples_checked=int(len(u)),
        worst_margin=float(overall) if math.isfinite(overall) else 0.0,
        worst=worst,
        endpoint_error=end_err,
        max_error=float(np.linalg.norm(e, axis=1).max()),
        passed=overall >= -tolerance and end_err <= 1e-9 * max(1.0, float(np.abs(q).max())),
        margins=margins,
    )
    if not result.passed:
        bad = result.where or WorstMargin(label="endpoints", margin=-end_err, sample=0, t=0.0)
        raise VerificationError(
            f"the fitted trajectory leaves its tolerance: {bad.label} margin {bad.margin:.3g} "
            f"at t = {bad.t:.3f} s (allowed {-tolerance:.3g}); endpoint error {end_err:.3g}. "
            "This is a solver accuracy problem: try another --solver"
        )
    return result
