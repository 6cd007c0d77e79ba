"""Via-point reduction: the fewest program points whose controller path stays in the tolerance.

A robot program does not replay the B-spline; the controller interpolates
its own path between the programmed points. Two path models cover the
exporters here:

- ``"linear"`` (KRL LIN … C_DIS, RAPID MoveL with zones, URScript movep):
  straight segments between the points, and inside a sphere of radius r_i
  around each interior point the controller's corner blend. Whatever the
  exact blend curve of a vendor is, it lies inside that sphere (it leaves the
  incoming segment and joins the outgoing one at distance r_i from the
  point), so a blend point is within r_i of the via point s(u_i), which is on
  the spline; and a spline sample whose nearest segment point lies inside
  the sphere is within d_j + r_i of the blend. Both bounds are checked, so the
  result holds for any blend shape that respects its radius.
- ``"interpolating"`` (KRL SPLINE/SPL, which passes through every point):
  no corner blends; the path between points is modelled as the chord-length
  cubic interpolant through them (KUKA's planner is proprietary; the header
  says so). Points are added where that model leaves the tolerance.

The tolerance at each spline sample is ρ_j, and the per-axis box half-width
when it is tighter (the Euclidean bound then implies the box). Both
directions are checked: every spline sample is near the path, and every
path point is near the spline.

The reduction is greedy farthest-reach (from each kept point, the farthest
sample whose chord still fits): optimal when a chord that fits implies that
its sub-chords fit, which holds up to corner cases of self-approaching paths.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import numpy.typing as npt
from scipy.interpolate import CubicSpline

from emgpost.trajectory import Trajectory
from emgpost.types import FloatArray, IntArray

BLEND_SHARE = 0.45  # r <= 0.45 x the shorter adjacent segment (UR's overlap rule, RoboDK uses 0.4)
FINE = 24  # samples per segment of the interpolating model
BREAK_ANGLE_DEG = 90.0  # a turn sharper than this ends an interpolating spline block
ROUNDING = 2e-6  # m: coordinates are printed to 1 µm (0.001 mm), at most 0.9 µm off in 3-D


@dataclass(frozen=True, eq=False, slots=True, kw_only=True)
class ViaPoints:
    """The kept points and what the controller path does between them."""

    index: IntArray  # (k,) demonstration sample indices of the via points, first and last included
    points: FloatArray  # (k, 3) s(u_j) in metres
    blend: FloatArray  # (k,) corner blend radius in metres (0 at the ends and for "interpolating")
    deviation: FloatArray  # (n,) bound on the distance between spline sample j and the controller path, metres
    tolerance: FloatArray  # (n,) the (scaled) tolerance of each sample, metres; held to it minus ROUNDING
    model: Literal["linear", "interpolating"]
    notes: tuple[str, ...] = field(default=())
    ori_deviation: FloatArray | None = None  # (n,) rad: controller orientation (slerp along each chord) vs the fitted one
    ori_tolerance: FloatArray | None = None  # (n,) rad
    stop: npt.NDArray[np.bool_] | None = None  # (k,) the controller stops exactly here (ends, no blend, end of a spline block)

    @property
    def kept(self) -> int:
        """Number of via points."""
        return int(self.index.shape[0])

    @property
    def worst_deviation(self) -> float:
        """Largest deviation bound, metres."""
        return float(self.deviation.max())

    @property
    def worst_ratio(self) -> float:
        """Largest deviation / tolerance (<= 1 by construction)."""
        return float((self.deviation / self.tolerance).max())

    def report(self) -> dict[str, Any]:
        """For program headers and tests."""
        return {
            "kept": self.kept, "samples": int(self.deviation.shape[0]), "model": self.model,
            "worst_deviation_m": self.worst_deviation, "worst_ratio": self.worst_ratio,
            "max_blend_m": float(self.blend.max()) if self.kept else 0.0,
            "worst_orientation_deviation_rad": None if self.ori_deviation is None else float(self.ori_deviation.max()),
            "worst_orientation_ratio": None if self.ori_deviation is None or self.ori_tolerance is None
            else float((self.ori_deviation / self.ori_tolerance).max()),
        }


def sample_tolerance(traj: Trajectory) -> FloatArray:
    """ρ_j, or the tightest per-axis half-width when a box profile is tighter."""
    rho = np.asarray(traj.tolerance.rho, dtype=np.float64)
    if traj.tolerance.rho_axis is not None:
        rho = np.minimum(rho, np.asarray(traj.tolerance.rho_axis).min(axis=1))
    return rho


def _seg_dist(p: FloatArray, a: FloatArray, b: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Distance from each row of p to segment [a, b], and the foot's distance from b."""
    ab = b - a
    L2 = float(ab @ ab)
    s = np.zeros(len(p)) if L2 == 0.0 else np.clip((p - a) @ ab / L2, 0.0, 1.0)
    foot = a + s[:, None] * ab
    return np.linalg.norm(p - foot, axis=1), np.linalg.norm(b - foot, axis=1)


def _poly_dist(p: FloatArray, poly: FloatArray) -> FloatArray:
    """Distance from each row of p to the polyline ``poly`` (m, 3)."""
    a, b = poly[:-1], poly[1:]
    ab = b - a
    L2 = np.einsum("ij,ij->i", ab, ab)
    L2 = np.where(L2 == 0.0, 1.0, L2)
    s = np.clip(np.einsum("kij,ij->ki", p[:, None, :] - a[None], ab) / L2[None], 0.0, 1.0)
    foot = a[None] + s[..., None] * ab[None]
    return np.linalg.norm(p[:, None, :] - foot, axis=2).min(axis=1)


def _slerp_angle(qa: FloatArray, qb: FloatArray, s: FloatArray, q: FloatArray) -> FloatArray:
    """Angle [rad] between slerp(qa, qb, s) and each row of q (sign-free)."""
    if qa @ qb < 0:
        qb = -qb
    theta = float(np.arccos(np.clip(qa @ qb, -1.0, 1.0)))
    if theta < 1e-9:
        qs = np.repeat(qa[None], len(s), axis=0)
    else:
        qs = (np.sin((1 - s) * theta)[:, None] * qa + np.sin(s * theta)[:, None] * qb) / np.sin(theta)
    return 2 * np.arccos(np.clip(np.abs(np.einsum("ij,ij->i", qs, q)), -1.0, 1.0))


def _chord_fraction(p: FloatArray, a: FloatArray, b: FloatArray) -> FloatArray:
    """Where along chord [a, b] the controller is when the TCP is nearest to each p (0..1)."""
    ab = b - a
    L2 = float(ab @ ab)
    return np.zeros(len(p)) if L2 == 0.0 else np.clip((p - a) @ ab / L2, 0.0, 1.0)


def _ori_dev(pos: FloatArray, quat: FloatArray, keep: list[int]) -> FloatArray:
    """Orientation deviation per sample of controller slerp along each chord from the fitted orientation."""
    dev = np.zeros(len(pos))
    for a, b in zip(keep[:-1], keep[1:], strict=True):
        s = _chord_fraction(pos[a : b + 1], pos[a], pos[b])
        dev[a : b + 1] = np.maximum(dev[a : b + 1], _slerp_angle(quat[a], quat[b], s, quat[a : b + 1]))
    return dev


def _greedy(pos: FloatArray, budget: FloatArray, quat: FloatArray | None = None, ori_budget: FloatArray | None = None) -> list[int]:
    """Farthest-reach chords with every sample within ``budget`` of its chord (and of its slerped orientation)."""
    n = len(pos)
    keep = [0]
    a = 0
    while a < n - 1:
        b = a + 1
        while b + 1 < n:
            d, _ = _seg_dist(pos[a + 1 : b + 1], pos[a], pos[b + 1])
            if np.any(d > budget[a + 1 : b + 1]):
                break
            if quat is not None and ori_budget is not None:
                s = _chord_fraction(pos[a + 1 : b + 1], pos[a], pos[b + 1])
                if np.any(_slerp_angle(quat[a], quat[b + 1], s, quat[a + 1 : b + 1]) > ori_budget[a + 1 : b + 1]):
                    break
            b += 1
        keep.append(b)
        a = b
    return keep


def _blends(pos: FloatArray, tol: FloatArray, keep: list[int], share: float, cap: float | None) -> tuple[FloatArray, FloatArray]:
    """Largest safe blend radius per via point, and the resulting deviation bound per sample."""
    n = len(pos)
    dev = np.zeros(n)
    near = np.full(n, np.inf)  # distance of each sample's foot from the via point ending its segment
    after = np.full(n, np.inf)  # ... from the via point starting it
    for a, b in zip(keep[:-1], keep[1:], strict=True):
        d, to_b = _seg_dist(pos[a : b + 1], pos[a], pos[b])
        dev[a : b + 1] = np.maximum(dev[a : b + 1], d)
        near[a : b + 1] = np.minimum(near[a : b + 1], to_b)
        after[a : b + 1] = np.minimum(after[a : b + 1], np.linalg.norm(pos[b] - pos[a]) - to_b)
    blend = np.zeros(len(keep))
    bound = dev.copy()
    for i in range(1, len(keep) - 1):
        h, j, k = keep[i - 1], keep[i], keep[i + 1]
        seg = min(np.linalg.norm(pos[j] - pos[h]), np.linalg.norm(pos[k] - pos[j]))
        r = min(share * tol[j], BLEND_SHARE * seg, cap if cap is not None else np.inf)
        # Samples whose foot lies inside the blend sphere: before j (foot near its end) and after j (near its start).
        foot = np.concatenate([near[h + 1 : j], after[j + 1 : k]])
        slack = np.concatenate([tol[h + 1 : j] - dev[h + 1 : j], tol[j + 1 : k] - dev[j + 1 : k]])
        for _ in range(50):  # shrinking r shrinks the set inside the sphere: a monotone fixed point
            inside = foot <= r
            r_new = min(r, float(slack[inside].min())) if inside.any() else r
            if r_new >= r:
                break
            r = max(r_new, 0.0)
        blend[i] = r
        for lo, hi, dist in ((h + 1, j, near), (j + 1, k, after)):
            m = dist[lo:hi] <= r
            bound[lo:hi][m] = np.maximum(bound[lo:hi][m], dev[lo:hi][m] + r)
    return blend, bound


def _breaks(pos: FloatArray, keep: list[int]) -> list[int]:
    """Kept samples where the path turns by more than BREAK_ANGLE_DEG (or stands still): a spline block ends there.

    An interpolating spline through a reversal (down to a welding point and
    back up) loops; a KRL SPLINE block ending there stops exactly, as a
    programmer would write it.
    """
    out = []
    cos_max = np.cos(np.radians(BREAK_ANGLE_DEG))
    for i in range(1, len(keep) - 1):
        a, b = pos[keep[i]] - pos[keep[i - 1]], pos[keep[i + 1]] - pos[keep[i]]
        na, nb = float(np.linalg.norm(a)), float(np.linalg.norm(b))
        if na == 0.0 or nb == 0.0 or a @ b < cos_max * na * nb:
            out.append(keep[i])
    return out


def _block_dev(pos: FloatArray, keep: list[int], dev: FloatArray) -> None:
    """Deviation from the chord-length cubic through one block of kept points, both directions (into ``dev``)."""
    pts = pos[keep]
    chord = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    if len(keep) < 3 or np.any(np.diff(chord) <= 0):
        # two points (or a repeated point) describe a straight segment
        for a, b in zip(keep[:-1], keep[1:], strict=True):
            dev[a : b + 1] = np.maximum(dev[a : b + 1], _seg_dist(pos[a : b + 1], pos[a], pos[b])[0])
        return
    cs = CubicSpline(chord, pts, bc_type="natural")
    for i, (a, b) in enumerate(zip(keep[:-1], keep[1:], strict=True)):
        fine = cs(np.linspace(chord[i], chord[i + 1], FINE + 1))
        fwd = _poly_dist(pos[a : b + 1], fine)
        rev = _poly_dist(fine, pos[a : b + 1])  # a bulge of the interpolant away from the spline
        # attribute the reverse deviation to the samples of the segment (their tolerance governs)
        dev[a : b + 1] = np.maximum(dev[a : b + 1], np.maximum(fwd, rev.max()))


def _interpolant_dev(pos: FloatArray, keep: list[int], breaks: list[int]) -> FloatArray:
    """Deviation of each sample from the per-block chord-length cubics through the kept points."""
    dev = np.zeros(len(pos))
    bounds = [keep[0], *breaks, keep[-1]]
    for lo, hi in zip(bounds[:-1], bounds[1:], strict=True):
        _block_dev(pos, [k for k in keep if lo <= k <= hi], dev)
    return dev


def reduce(
    traj: Trajectory,
    *,
    model: Literal["linear", "interpolating"] = "linear",
    chord_share: float = 0.5,
    blend_cap: float | None = None,
    scale: float = 1.0,
    quat: FloatArray | None = None,
    ori_tol: FloatArray | None = None,
) -> ViaPoints:
    """Choose via points for ``traj`` (cartesian, x y z in metres).

    ``chord_share`` of each tolerance goes to the straight chords, the rest is
    what the corner blends may use; ``scale`` (<= 1) tightens every tolerance;
    ``blend_cap`` bounds every blend radius (0 = stop at every point).
    With a fitted orientation ``quat`` (n, 4) and its tolerance ``ori_tol``
    (n,) [rad], the orientation the controller interpolates along each chord
    (slerp in proportion to the progress along it) must also stay within
    ``chord_share`` of the orientation tolerance; the rest is left to the
    orientation part of the corner blends.
    """
    pos = np.asarray(traj.spline(traj.u), dtype=np.float64)[:, :3]
    # ROUNDING: the programs print coordinates to 1 µm, which must not eat into the tolerance
    tol = sample_tolerance(traj) * scale - ROUNDING
    notes: list[str] = []
    if model == "interpolating":
        keep = _greedy(pos, tol * chord_share, quat, None if ori_tol is None else ori_tol * chord_share)
        breaks = _breaks(pos, keep)
        for _ in range(len(pos)):
            dev = _interpolant_dev(pos, keep, breaks)
            add = []
            for a, b in zip(keep[:-1], keep[1:], strict=True):
                if np.all(dev[a : b + 1] <= tol[a : b + 1]):
                    continue
                if b - a < 2:
                    continue  # nothing left to insert; reported below
                # split at the worst interior sample: the interpolant must pass through it
                add.append(a + 1 + int(np.argmax(dev[a + 1 : b] / tol[a + 1 : b])))
            if not add:
                break
            keep = sorted({*keep, *add})
        blend = np.zeros(len(keep))
        stop = np.isin(keep, [keep[0], *breaks, keep[-1]])
        bound = _interpolant_dev(pos, keep, breaks)
        if np.any(bound > tol):
            notes.append("the interpolating model leaves the tolerance between adjacent samples; use motion=lin")
    else:
        keep = _greedy(pos, tol * chord_share, quat, None if ori_tol is None else ori_tol * chord_share)
        blend, bound = _blends(pos, tol, keep, 1.0 - chord_share, blend_cap)
        stop = blend <= 0.0
    ori_dev = None
    if quat is not None:
        ori_dev = _ori_dev(pos, quat, keep)
        if ori_tol is not None and np.any(ori_dev > ori_tol):
            notes.append(f"orientation interpolation exceeds its tolerance by up to {np.degrees((ori_dev - ori_tol).max()):.3f} deg")
    return ViaPoints(
        index=np.asarray(keep, dtype=np.int64), points=pos[keep], blend=blend, deviation=bound,
        # reported against the tolerance asked for (scaled), not the rounding-safe one it was held to
        tolerance=tol + ROUNDING, model=model, notes=tuple(notes), ori_deviation=ori_dev, stop=stop,
        ori_tolerance=None if ori_tol is None else np.asarray(ori_tol, dtype=np.float64),
    )
