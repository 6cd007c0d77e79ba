"""Via-point reduction: few program points whose controller path keeps every demonstrated sample's tolerance.

The fitted spline s(u) is inside each sample's region; the program's path is
a different curve (:mod:`emgpost.export.paths`). The reduction keeps
demonstration samples of the spline as points and holds the path model to
each sample's own constraint against q_j, with the fit's safety margin plus
the printing resolution:

1. Chords, greedy farthest reach with galloping search (from each kept point
   try 1, 2, 4, … samples ahead, then bisect between the last chord that fit
   and the first that did not): O(n log n) margin evaluations in all. A
   chord fits when the foot of every sample it replaces keeps the required
   margin plus ``1 - chord_share`` of the slack the spline itself has there,
   which is what the corner blends get.
2. Blends (blended-lines model), per interior point: the largest r, by
   bisection, at most 0.45 of the shorter adjacent chord (UR's rule against
   overlapping blends) and at most the cap, whose triangle (entry, corner,
   exit) lies in the region of every sample whose foot falls in the blend
   zone. Smaller r only shrinks the triangle and the zone, so the test is
   monotone and the bisection exact.
3. Interpolating model (KRL SPL): chords as above start it; then the worst
   sample of every segment whose image leaves its region is added as a
   point until every sample holds.

The requirement never goes below what the spline itself has: where the fit
left less than the safety margin plus the printing resolution (possible
only with ``program_share`` 0), a point on that very sample is the best any
path can do and the certificate of the printed program decides.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from emgpost.export import paths
from emgpost.export.margins import SampleConstraints
from emgpost.export.paths import OrientationConstraints, PathCheck, ProgramPath
from emgpost.orientation import make_continuous
from emgpost.types import FloatArray, IntArray

BLEND_SHARE = 0.45  # r <= 0.45 x the shorter adjacent segment (UR's overlap rule, RoboDK uses 0.4)
BREAK_ANGLE_DEG = 90.0  # a turn sharper than this ends an interpolating spline block
BISECT_STEPS = 16


@dataclass(frozen=True, eq=False, slots=True, kw_only=True)
class ViaPoints:
    """The kept points, their blends, and the margins the path model gives every sample."""

    path: ProgramPath
    check: PathCheck
    notes: tuple[str, ...] = field(default=())

    @property
    def index(self) -> IntArray:
        """Demonstration sample of each point."""
        return self.path.index

    @property
    def points(self) -> FloatArray:
        """(k, d) points in SI units (unrounded)."""
        return self.path.points

    @property
    def blend(self) -> FloatArray:
        """(k,) blend distance [m]; 0 at the ends and where the controller stops."""
        return np.zeros(self.path.kept) if self.path.blend is None else self.path.blend

    @property
    def stop(self) -> FloatArray:
        """(k,) bool: the controller stops exactly here."""
        if self.path.model == "interpolating":
            s = np.zeros(self.path.kept, bool) if self.path.stops is None else np.array(self.path.stops, bool)
            s[[0, -1]] = True
            return s
        return self.blend <= 0.0

    @property
    def kept(self) -> int:
        """Number of via points."""
        return self.path.kept

    @property
    def model(self) -> str:
        """The path model."""
        return self.path.model

    def report(self) -> dict[str, Any]:
        """For program headers and tests."""
        return {
            "kept": self.kept, "samples": int(self.check.position.shape[0]), "model": self.model,
            "worst_margin_m": self.check.worst, "worst_orientation_margin_rad": self.check.worst_orientation,
            "max_blend_m": float(self.blend.max()) if self.kept else 0.0,
        }


@dataclass(frozen=True, eq=False, slots=True, kw_only=True)
class Demands:
    """What every sample needs of the path: positions on the spline, constraints and required margins."""

    pos: FloatArray  # (n, d) s(u_j)
    u: FloatArray  # (n,)
    cons: SampleConstraints
    need: FloatArray  # (n,) margin a chord must keep at sample j (leaves the blend share)
    req: FloatArray  # (n,) margin every image must keep
    quat: FloatArray | None = None  # (n, 4) fitted orientation at the samples, one hemisphere
    ocons: OrientationConstraints | None = None
    need_o: FloatArray | None = None
    req_o: FloatArray | None = None


def demands(
    pos: FloatArray, u: FloatArray, cons: SampleConstraints, *, safety: float, resolution: float, chord_share: float,
    quat: FloatArray | None = None, ocons: OrientationConstraints | None = None, orientation_safety: float = 0.0,
    orientation_resolution: float = 0.0,
) -> Demands:
    """Required margins: the safety margin plus the printing resolution, never more than the spline has."""
    m0 = cons.all_margins(pos)
    req = np.minimum(safety + resolution, m0)
    need = req + (1.0 - chord_share) * np.maximum(np.where(np.isfinite(m0), m0, 0.0) - req, 0.0)
    need_o = req_o = None
    if quat is not None and ocons is not None:
        quat, _ = make_continuous(np.asarray(quat, dtype=np.float64))
        rpy = paths.local_rpy_near(ocons.q_ref, quat, ocons.constraints.target)
        m0o = ocons.constraints.all_margins(rpy)
        req_o = np.minimum(orientation_safety + orientation_resolution, m0o)
        need_o = req_o + (1.0 - chord_share) * np.maximum(np.where(np.isfinite(m0o), m0o, 0.0) - req_o, 0.0)
    else:
        quat, ocons = None, None
    return Demands(pos=pos, u=u, cons=cons, need=need, req=req, quat=quat, ocons=ocons, need_o=need_o, req_o=req_o)


def _chord_fits(dm: Demands, a: int, b: int) -> bool:
    if b - a < 2:
        return True
    j = np.arange(a + 1, b)
    pa, pb = dm.pos[a], dm.pos[b]
    f, foot = paths.feet(np.broadcast_to(pa, (len(j), pa.shape[0])), np.broadcast_to(pb, (len(j), pb.shape[0])), dm.pos[j])
    if np.any(dm.cons.margin(j, foot) < dm.need[j]):
        return False
    if dm.quat is not None and dm.ocons is not None and dm.need_o is not None:
        q = paths.slerp(np.broadcast_to(dm.quat[a], (len(j), 4)), np.broadcast_to(dm.quat[b], (len(j), 4)), f)
        rpy = paths.local_rpy_near(dm.ocons.q_ref, q, dm.ocons.constraints.target[j])
        if np.any(dm.ocons.constraints.margin(j, rpy) < dm.need_o[j]):
            return False
    return True


def chords(dm: Demands, progress: Any = None) -> list[int]:
    """Greedy farthest-reach chords by galloping search, O(n log n) margin evaluations."""
    n = dm.pos.shape[0]
    keep = [0]
    a = 0
    while a < n - 1:
        good, step, bad = a + 1, 2, None
        while good < n - 1:
            b = min(a + step, n - 1)
            if _chord_fits(dm, a, b):
                good, step = b, 2 * step
            else:
                bad = b
                break
        if bad is not None:
            lo, hi = good, bad  # fits at lo, not at hi
            while hi - lo > 1:
                mid = (lo + hi) // 2
                if _chord_fits(dm, a, mid):
                    lo = mid
                else:
                    hi = mid
            good = lo
        keep.append(good)
        a = good
        if progress is not None:
            progress(a / (n - 1))
    return keep


def blends(dm: Demands, path: ProgramPath, cap: float | None, zone_slack: float = 1e-5) -> FloatArray:
    """Largest safe blend distance per point (0 at the ends), by bisection on a monotone test."""
    k = path.kept
    r_out = np.zeros(k)
    if k < 3:
        return r_out
    idx = path.index
    pts = path.points
    for i in range(1, k - 1):
        h, v, w = int(idx[i - 1]), int(idx[i]), int(idx[i + 1])
        L_in, L_out = float(np.linalg.norm(pts[i] - pts[i - 1])), float(np.linalg.norm(pts[i + 1] - pts[i]))
        r_max = min(BLEND_SHARE * min(L_in, L_out), np.inf if cap is None else cap)
        if r_max <= 0:
            continue
        j_in = np.arange(h + 1, v + 1)
        j_out = np.arange(v, w)
        f_in, _ = paths.feet(np.broadcast_to(pts[i - 1], (len(j_in), pts.shape[1])), np.broadcast_to(pts[i], (len(j_in), pts.shape[1])), dm.pos[j_in])
        f_out, _ = paths.feet(np.broadcast_to(pts[i], (len(j_out), pts.shape[1])), np.broadcast_to(pts[i + 1], (len(j_out), pts.shape[1])), dm.pos[j_out])
        d_in, d_out = (1.0 - f_in) * L_in, f_out * L_out

        def fits(r: float) -> bool:
            # samples just outside the zone count too: printing can move a foot across its edge
            j = np.concatenate([j_in[d_in <= r + zone_slack], j_out[d_out <= r + zone_slack]])
            if not len(j):
                return True
            tri = paths.blend_triangle(path, np.full(len(j), i), np.full(len(j), r))
            return bool(np.all(dm.cons.margin(j, tri).min(axis=0) >= dm.req[j]))

        if fits(r_max):
            r_out[i] = r_max
            continue
        lo, hi = 0.0, r_max
        for _ in range(BISECT_STEPS):
            mid = 0.5 * (lo + hi)
            if fits(mid):
                lo = mid
            else:
                hi = mid
        r_out[i] = lo if lo > 1e-7 else 0.0
    return r_out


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


def _check(dm: Demands, path: ProgramPath) -> PathCheck:
    return paths.check(path, dm.cons, dm.pos, dm.u, dm.ocons)


def _failing(dm: Demands, chk: PathCheck) -> FloatArray:
    bad = chk.position < dm.req
    if chk.orientation is not None and dm.req_o is not None:
        bad |= chk.orientation < dm.req_o
    return bad


def reduce(dm: Demands, *, model: str = "blended-lines", blend_cap: float | None = None, progress: Any = None) -> ViaPoints:
    """Choose the points, blends or SPLINE blocks for ``model``; the result is checked on the unrounded points."""
    if model not in ("blended-lines", "interpolating"):
        raise ValueError(f"unknown via-point model {model!r}")
    keep = chords(dm, progress)
    notes: list[str] = []
    quat = None if dm.quat is None else dm.quat
    if model == "blended-lines":
        path = ProgramPath(model="blended-lines", points=dm.pos[keep], index=np.asarray(keep, dtype=np.int64),
                           quat=None if quat is None else quat[keep])
        r = blends(dm, path, blend_cap)
        path = ProgramPath(model="blended-lines", points=path.points, index=path.index, blend=r, quat=path.quat)
        chk = _check(dm, path)
    else:
        breaks = set(_breaks(dm.pos, keep))
        for _ in range(200):
            path = ProgramPath(model="interpolating", points=dm.pos[keep], index=np.asarray(keep, dtype=np.int64),
                               stops=np.isin(keep, list(breaks)), quat=None if quat is None else quat[keep])
            chk = _check(dm, path)
            bad = _failing(dm, chk)
            if not bad.any():
                break
            seg = paths.segment_of(path.index, np.flatnonzero(bad))
            add = []
            for s in np.unique(seg):
                a, b = keep[s], keep[s + 1]
                if b - a < 2:
                    continue
                inner = np.arange(a + 1, b)
                short = dm.req[inner] - chk.position[inner]
                if chk.orientation is not None and dm.req_o is not None:
                    short = np.maximum(short, dm.req_o[inner] - chk.orientation[inner])
                add.append(int(inner[np.argmax(short)]))
            if not add:
                notes.append("the interpolating model leaves the tolerance between adjacent samples; use motion=lin")
                break
            keep = sorted({*keep, *add})
    return ViaPoints(path=path, check=chk, notes=tuple(notes))
