"""Cylinder constraint, eqs. (14)-(15), with a robust tangent and a stop fallback.

In the frame R_j = [t n b]ᵀ the error must satisfy |t·e| <= ε_j (along the
path) and ||(n·e, b·e)|| <= δ_j (across it). The paper's tangent
(q_{j+1} - q_j)/||·|| is undefined where the hand holds still and, at 1 kHz,
dominated by tremor and sensor noise, so the tangent here is the direction of
the velocity of the path smoothed over ``tangent_window`` seconds (a
triangular moving average, which also nulls most of the 8-12 Hz tremor).
Where that smoothed speed is below ``stop_speed`` the direction means
nothing, and the sample gets a ball of radius min(ε, δ) instead (the
"stop-ball" rows; the manifest lists how many and where).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, cast

from emgpost import lazy
from emgpost.bounds import ToleranceBound, cylinder_bound
from emgpost.errors import UsageError, close_names
from emgpost.types import ConeBlock, ConstraintCapabilities, ConstraintRows, Demonstration, FloatArray, ToleranceProfile
from emgpost_constraints.ball import ball_block

if TYPE_CHECKING:
    import numpy as np
else:  # on first use: registration (`emgpost plugins`, `emgpost backends`) imports no numpy
    np = lazy.module("numpy")

DEFAULTS = {"epsilon_scale": 1.0, "delta_scale": 1.0, "stop_speed": 0.005, "tangent_window": 0.1}


def _box_twice(q: FloatArray, size: int) -> FloatArray:
    """``uniform_filter1d`` twice down the rows (mode "nearest"): scipy.ndimage's compiled filter, loaded alone.

    ``import scipy.ndimage`` brings scipy.special and more with it (0.1 s of every cylinder job); its
    C filter needs none of that and gives the same bits. Where it cannot be loaded alone, the public one.
    """
    nd = lazy.extension("scipy.ndimage._nd_image")
    if nd is None:
        from scipy.ndimage import uniform_filter1d

        return cast(
            FloatArray,
            uniform_filter1d(uniform_filter1d(q, size, axis=0, mode="nearest"), size, axis=0, mode="nearest"),
        )
    out = q
    for _ in range(2):
        x, out = out, np.zeros(out.shape, dtype=out.dtype.name)
        nd.uniform_filter1d(x, size, 0, out, 0, 0.0, 0)  # axis 0, mode "nearest" (code 0), cval 0, origin 0
    return out


def robust_tangent(t: FloatArray, q: FloatArray, window: float) -> tuple[FloatArray, FloatArray]:
    """Unit tangent (n, 3) and smoothed speed (n,) [m/s] of the demonstrated path."""
    dt = float(np.median(np.diff(t)))
    # clipped to the data: a window of 0.1 s over samples 0.3 ns apart would otherwise be 3e8 samples long
    size = max(1, min(len(t), int(round(min(window / dt, 1e12)))))
    smooth = _box_twice(np.asarray(q), size)
    vel = np.gradient(smooth, t, axis=0)
    speed = np.linalg.norm(vel, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        tangent = vel / speed[:, None]
    return tangent, speed


def normal_frame(tangent: FloatArray) -> tuple[FloatArray, FloatArray]:
    """n_j: the largest of t×i, t×j, t×k, normalised (sec. III-B); b_j = t × n."""
    cands = np.stack([np.cross(tangent, e) for e in np.eye(3)], axis=1)  # (n, 3, 3)
    best = np.argmax(np.linalg.norm(cands, axis=2), axis=1)
    n = cands[np.arange(len(tangent)), best]
    n /= np.linalg.norm(n, axis=1)[:, None]
    return n, np.cross(tangent, n)


class Cylinder:
    """Axial slab plus radial disc per sample; 3-D positions only."""

    name = "cylinder"
    capabilities = ConstraintCapabilities(emits=frozenset({"nonneg", "soc"}), dims=(3,))

    def straight_line_bound(self, tolerance: ToleranceProfile, dim: int, options: Mapping[str, Any]) -> ToleranceBound:
        """||e_j|| ≤ √(ε_j² + δ_j²); the stop-ball's min(ε, δ) is inside it."""
        opts = _options(options)
        return cylinder_bound(tolerance, float(opts["epsilon_scale"]), float(opts["delta_scale"]), self.name)

    def rows(
        self, demo: Demonstration, u: FloatArray, tolerance: ToleranceProfile, options: Mapping[str, Any]
    ) -> ConstraintRows:
        """Axial (2 non-negative rows), radial (3-row SOC) or stop-ball (4-row SOC) per sample."""
        opts = _options(options)
        if demo.kind != "cartesian":
            raise UsageError(
                "the cylinder constraint is for Cartesian positions; joint and orientation data take box or ball"
            )
        if demo.dim != 3:
            raise UsageError(
                f"the cylinder constraint needs 3-D positions, this demonstration has {demo.dim} axes; use box or ball"
            )
        j = np.arange(1, demo.n - 1)
        tangent, speed = robust_tangent(demo.t, demo.q, float(opts["tangent_window"]))
        eps = opts["epsilon_scale"] * tolerance.rho
        delta = opts["delta_scale"] * tolerance.rho
        moving = speed[j] >= opts["stop_speed"]
        moving &= np.all(np.isfinite(tangent[j]), axis=1)
        jm, js = j[moving], j[~moving]
        t_hat = tangent[jm]
        n_hat, b_hat = normal_frame(t_hat)
        axial = ConeBlock(
            kind="nonneg",
            label="cylinder-axial",
            samples=jm,
            G=np.stack([t_hat, -t_hat], axis=1),
            h=np.column_stack([eps[jm], eps[jm]]),
        )
        g = np.zeros((len(jm), 3, 3))
        g[:, 1], g[:, 2] = n_hat, b_hat
        h = np.zeros((len(jm), 3))
        h[:, 0] = delta[jm]
        radial = ConeBlock(kind="soc", label="cylinder-radial", samples=jm, G=g, h=h)
        stop = ball_block(js, np.minimum(eps, delta)[js], 3, "stop-ball")
        spans = _runs(js, demo.t)
        notes: tuple[str, ...] = ()
        if len(js):
            notes = (
                f"{len(js)} of {len(j)} samples fell back to a ball of radius min(ε, δ) because the "
                f"smoothed speed was below {opts['stop_speed']} m/s (hand still): "
                + ", ".join(f"{a:.2f}-{b:.2f} s" for a, b in spans[:10])
                + (" ..." if len(spans) > 10 else ""),
            )
        return ConstraintRows(
            blocks=(axial, radial, stop),
            notes=notes,
            meta={"options": opts, "stop_samples": int(len(js)), "stop_intervals_s": [[a, b] for a, b in spans]},
        )


def _options(options: Mapping[str, Any]) -> dict[str, Any]:
    """The cylinder's options over its defaults, checked: ε = epsilon_scale·ρ, δ = delta_scale·ρ."""
    unknown = sorted(k for k in options if k not in DEFAULTS)
    if unknown:  # a typo would otherwise run with the default silently
        close = [c for k in unknown for c in close_names(k, list(DEFAULTS))]
        hint = f" (did you mean {', '.join(map(repr, close))}?)" if close else ""
        raise UsageError(
            f"--constraint-option {unknown[0]}: the cylinder constraint takes no option {', '.join(map(repr, unknown))}"
            f"{hint}; its options: {', '.join(DEFAULTS)}"
        )
    opts = {**DEFAULTS, **dict(options)}
    for key, value in opts.items():
        if not (isinstance(value, int | float) and value > 0) and not (key == "stop_speed" and value == 0):
            raise UsageError(f"cylinder option {key} must be a positive number, got {value!r}")
    return opts


def _runs(samples: np.ndarray, t: FloatArray) -> list[tuple[float, float]]:
    """Contiguous runs of sample indices as (t_start, t_end)."""
    if not len(samples):
        return []
    breaks = np.flatnonzero(np.diff(samples) > 1)
    starts = np.concatenate([[0], breaks + 1])
    ends = np.concatenate([breaks, [len(samples) - 1]])
    return [(float(t[samples[a]]), float(t[samples[b]])) for a, b in zip(starts, ends, strict=True)]
