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
4. The path as printed (positions on the print grid, ``grid``), both
   models: where the tool stands still and turns, segments are a few µm
   long, and rounding the points moves where an image falls along one by a
   good part of it, and the orientation interpolated there with it. Every
   sample is checked on the printed points too (the position against the
   required margin less the resolution term, which was kept for this very
   rounding), and points are added as in 3 until it holds; a failing via
   sample gets the sample after it. A plan that holds on the printed points
   is the plan of the unrounded ones, unchanged.

The requirement never goes below what the spline itself has: where the fit
left less than the safety margin plus the printing resolution (possible
only with ``program_share`` 0), a point on that very sample is the best any
path can do and the certificate of the printed program decides.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from emgpost.export import margins, paths
from emgpost.export.margins import SampleConstraints, take_rows
from emgpost.export.paths import OrientationConstraints, PathCheck, ProgramPath
from emgpost.orientation import make_continuous
from emgpost.types import FloatArray, IntArray

if TYPE_CHECKING:  # annotations only: numpy.typing is not imported when the exporters register
    import numpy.typing as npt

BLEND_SHARE = 0.45  # r <= 0.45 x the shorter adjacent segment (UR's overlap rule, RoboDK uses 0.4)
BREAK_ANGLE_DEG = 90.0  # a turn sharper than this ends an interpolating spline block
BISECT_STEPS = 14
BLEND_RESOLUTION = 2e-5  # m: blends are found to 20 µm or 2 %, whichever is larger (they print to 0.1 mm)
BLEND_PRECISION = 0.02


@dataclass(frozen=True, eq=False, slots=True, kw_only=True)
class ViaPoints:
    """The kept points, their blends, and the margins the path model gives every sample."""

    path: ProgramPath
    demands: Demands
    notes: tuple[str, ...] = field(default=())
    _check: PathCheck | None = field(default=None, repr=False)

    @property
    def check(self) -> PathCheck:
        """Margins of every sample on the unrounded path (computed on first use: the certificate of the file is what counts)."""
        if self._check is None:
            object.__setattr__(self, "_check", _check(self.demands, self.path))
        assert self._check is not None
        return self._check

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
    def stop(self) -> npt.NDArray[np.bool_]:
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
            "kept": self.kept,
            "samples": int(self.demands.pos.shape[0]),
            "model": self.model,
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
    grid: float = 0.0  # m: the step the program prints positions to (0: the unrounded path is checked)
    res: float = 0.0  # m: the most a point moves when printed (the resolution term of req)


def demands(
    pos: FloatArray,
    u: FloatArray,
    cons: SampleConstraints,
    *,
    safety: float,
    resolution: float,
    chord_share: float,
    quat: FloatArray | None = None,
    ocons: OrientationConstraints | None = None,
    orientation_safety: float = 0.0,
    orientation_resolution: float = 0.0,
    grid: float = 0.0,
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
    return Demands(
        pos=pos,
        u=u,
        cons=cons,
        need=need,
        req=req,
        quat=quat,
        ocons=ocons,
        need_o=need_o,
        req_o=req_o,
        grid=grid,
        res=resolution,
    )


def _ranges(A: IntArray, B: IntArray, step: int = 1) -> tuple[IntArray, IntArray]:
    """Concatenated interior samples of the segments (A[s], B[s]) (every ``step``-th) and the segment of each."""
    lens = np.maximum((B - A - 1 + step - 1) // step, 0)
    seg = np.repeat(np.arange(len(A)), lens)
    first = np.concatenate([[0], np.cumsum(lens)[:-1]]) if len(lens) else np.zeros(0, np.int64)
    offs = np.arange(int(lens.sum())) - np.repeat(first, lens)
    return np.repeat(A + 1, lens) + step * offs, seg


def _shortfall(dm: Demands, A: IntArray, B: IntArray, j: IntArray, seg: IntArray) -> FloatArray:
    """How far each listed sample's foot on its segment's chord falls short of its margin (> 0: too far).

    Samples listed in increasing order with few gaps (the interiors of
    adjacent chords) are evaluated as one run of consecutive samples, the
    gaps too and then dropped: the rows are read as slices, not gathered.
    """
    if not len(j):
        return np.zeros(0)
    lo, hi = int(j[0]), int(j[-1]) + 1
    if hi - lo <= RUN_SPAN * len(j) and bool(np.all(j[1:] > j[:-1])):
        run = np.zeros(hi - lo, dtype=np.int64)  # a gap's sample on the first segment: any segment does
        run[j - lo] = seg
        return _shortfall_in(dm, A, B, range(lo, hi), run)[j - lo]
    return _shortfall_in(dm, A, B, j, seg)


RUN_SPAN = 1.25  # listed samples evaluated as one run when it is at most this many times as long


def _shortfall_in(dm: Demands, A: IntArray, B: IntArray, j: IntArray | range, seg: IntArray) -> FloatArray:
    """``_shortfall`` of samples ``j`` (a range: a run of them), a chunk at a time (every step is per sample)."""
    size = margins.CHUNK
    if len(j) <= size:
        return _shortfall_of(dm, A, B, _rows(j), seg)
    return np.concatenate(
        [_shortfall_of(dm, A, B, _rows(j[a : a + size]), seg[a : a + size]) for a in range(0, len(j), size)]
    )


def _rows(j: IntArray | range) -> IntArray | slice:
    return slice(j.start, j.stop) if isinstance(j, range) else j


def _shortfall_of(dm: Demands, A: IntArray, B: IntArray, j: IntArray | slice, seg: IntArray) -> FloatArray:
    pa, pb = take_rows(dm.pos, A[seg]), take_rows(dm.pos, B[seg])
    f, foot = paths.feet(pa, pb, dm.pos[j] if isinstance(j, slice) else take_rows(dm.pos, j))
    short = dm.need[j] - dm.cons.margin(j, foot)
    if dm.quat is not None and dm.ocons is not None and dm.need_o is not None:
        q = paths.slerp_of_segments(dm.quat[A], dm.quat[B], seg, f)
        target = dm.ocons.constraints.target
        rpy = paths.local_rpy_near(dm.ocons.q_ref, q, target[j] if isinstance(j, slice) else take_rows(target, j))
        short = np.maximum(short, dm.need_o[j] - dm.ocons.constraints.margin(j, rpy))
    return short


def _worst(short: FloatArray, j: IntArray, seg: IntArray, count: int) -> tuple[FloatArray, IntArray]:
    """Per segment (seg sorted): the largest shortfall (-inf if none) and its sample (-1 if none)."""
    big = np.full(count, -np.inf)
    at = np.full(count, -1, dtype=np.int64)
    if len(j):
        starts = np.flatnonzero(np.r_[True, seg[1:] != seg[:-1]])
        s = seg[starts]
        big[s] = np.maximum.reduceat(short, starts)
        hit = np.flatnonzero(short == big[seg])
        first = hit[np.r_[True, seg[hit][1:] != seg[hit][:-1]]]
        at[seg[first]] = j[first]
    return big, at


MERGE_ENOUGH = 0.01  # stop merging when a round drops at most 1 % of the points
PRESCREEN = (256, 16)  # every 256th, then every 16th sample first: most chords tried while splitting fail there already


def _fits(dm: Demands, A: IntArray, B: IntArray, *, split: bool = True) -> tuple[npt.NDArray[np.bool_], IntArray]:
    """Per segment: whether its chord fits, and where to split it (-1 if it has no interior sample).

    ``split``: the split point is the worst sample on the every-16th grid at
    least (a better split keeps fewer points); without it only fits matter.
    """
    big = np.full(len(A), -np.inf)
    at = np.full(len(A), -1, dtype=np.int64)
    fail = np.zeros(len(A), bool)
    for step in (
        PRESCREEN if not split else PRESCREEN[-1:]
    ):  # coarse to fine: a chord that fails on a few samples needs no more
        live = np.flatnonzero(~fail)
        if not len(live):
            break
        js, ss = _ranges(A[live], B[live], step)
        ss = live[ss]
        b_s, a_s = _worst(_shortfall(dm, A, B, js, ss), js, ss, len(A))
        now = (b_s > 0) & ~fail
        big[now], at[now] = b_s[now], a_s[now]
        fail |= now
    if not fail.all():
        keep = np.flatnonzero(~fail)
        jr, sr = _ranges(A[keep], B[keep])
        sr = keep[sr]
        big_r, at_r = _worst(_shortfall(dm, A, B, jr, sr), jr, sr, len(A))
        take = ~fail
        big[take], at[take] = big_r[take], at_r[take]
    return ~(big > 0), at


def chords(dm: Demands) -> list[int]:
    """Split, then merge: the chords every sample's foot keeps its margin on, few of them, O(n log n).

    Split: every chord that does not fit is split at its worst sample, all
    chords of a level in one batched evaluation (about log2(n / chord)
    levels). Merge: points whose two neighbours' chord fits are dropped,
    alternate points at a time so no two removals interact, until none can
    go. Greedy farthest reach keeps a few points fewer, but needs a
    sequential search per chord.
    """
    n = dm.pos.shape[0]
    done: list[int] = [0, n - 1]
    A, B = np.array([0]), np.array([n - 1])
    while len(A):
        ok, worst = _fits(dm, A, B)
        bad = ~ok & (worst >= 0)
        w = worst[bad]
        done.extend(w.tolist())
        A, B = np.concatenate([A[bad], w]), np.concatenate([w, B[bad]])
    keep = np.unique(np.asarray(done, dtype=np.int64))
    for _ in range(8):
        removed = 0
        before = len(keep)
        for parity in (1, 0):
            if len(keep) < 3:
                break
            i = np.arange(1, len(keep) - 1)
            i = i[i % 2 == parity]
            if not len(i):
                continue
            ok, _ = _fits(dm, keep[i - 1], keep[i + 1], split=False)
            if ok.any():
                keep = np.delete(keep, i[ok])
                removed += int(ok.sum())
        if removed <= MERGE_ENOUGH * before:  # another round would save a few points at the cost of a full pass
            break
    kept: list[int] = keep.tolist()
    return kept


def blends(dm: Demands, path: ProgramPath, cap: float | None, zone_slack: float = 1e-5) -> FloatArray:
    """Largest safe blend distance per point (0 at the ends), by bisection on a monotone test, all points at once."""
    k = path.kept
    r_out = np.zeros(k)
    if k < 3:
        return r_out
    pts, idx = path.points, np.asarray(path.index)
    i = np.arange(1, k - 1)
    L = np.linalg.norm(np.diff(pts, axis=0), axis=1)  # (k-1,)
    r_max = np.minimum(BLEND_SHARE * np.minimum(L[i - 1], L[i]), np.inf if cap is None else cap)
    # The via sample's own reach along both chords bounds r first (few rows), so that far fewer samples
    # are within reach of the exact step below.
    v0 = idx[i]
    e_in = pts[i] - pts[i - 1]
    e_out = pts[i + 1] - pts[i]
    e_in /= np.maximum(np.linalg.norm(e_in, axis=1, keepdims=True), 1e-300)
    e_out /= np.maximum(np.linalg.norm(e_out, axis=1, keepdims=True), 1e-300)
    own = dm.cons.reach(v0, pts[i], np.stack([-e_in, e_out]), dm.req[v0]).min(axis=0)
    r_max = np.minimum(r_max, np.maximum(own, 0.0))
    # the samples each blend can reach: those of the two segments around its point, with their feet's distance
    _, f, c, _ = paths.blended_images(ProgramPath(model="blended-lines", points=pts, index=idx), dm.pos)
    n = len(f)
    jj = np.arange(n)
    end_b, start_b = c, c - 1  # blend (0-based over i) at the end of segment c is point c + 1, i.e. b = c
    m_end = (end_b >= 0) & (end_b < len(i))
    m_start = (start_b >= 0) & (start_b < len(i))
    j = np.concatenate([jj[m_end], jj[m_start]])
    b = np.concatenate([end_b[m_end], start_b[m_start]])
    dist = np.concatenate([((1.0 - f) * L[c])[m_end], (f * L[c])[m_start]])
    reach = dist <= r_max[b] + zone_slack  # no blend reaches farther
    j, b, dist = j[reach], b[reach], dist[reach]

    def failing(r: FloatArray, only: npt.NDArray[np.bool_] | None = None) -> npt.NDArray[np.bool_]:
        inside = dist <= r[b] + zone_slack  # printing can move a foot across the zone's edge
        if only is not None:
            inside &= only[b]
        jj, bb = j[inside], b[inside]
        bad = np.zeros(len(i), bool)
        if len(jj):
            tri = paths.blend_triangle(path, i[bb], r[bb])
            short = dm.cons.margin(jj, tri).min(axis=0) < dm.req[jj]
            bad[np.unique(bb[short])] = True
        return bad

    # Exactly: sample j is in the zone once r >= dist_j (less the slack), and then needs the triangle's entry
    # and exit points within its region, i.e. r <= c_j, its reach from the corner along both chords (the
    # regions are convex: a margin along a ray is concave, so the reach is where it first drops below req).
    # Two passes, both exact: every 8th sample first gives an upper bound r_sub; a sample farther than
    # r_sub (plus the slack) along its chord cannot bound r below r_sub, so only the nearer ones are needed.
    def bounds(sel: IntArray) -> FloatArray:
        bb = b[sel]
        v = take_rows(pts[i], bb)
        din = v - take_rows(pts[i - 1], bb)
        dout = take_rows(pts[i + 1], bb) - v
        din /= np.maximum(np.linalg.norm(din, axis=1, keepdims=True), 1e-300)
        dout /= np.maximum(np.linalg.norm(dout, axis=1, keepdims=True), 1e-300)
        c = dm.cons.reach(j[sel], v, np.stack([-din, dout]), dm.req[j[sel]]).min(axis=0)
        out = np.array(r_max)
        if len(sel):
            np.minimum.at(out, bb, np.maximum(c, dist[sel] - zone_slack - 1e-12))
        return out

    r_sub = bounds(np.arange(0, len(j), 8))
    r_star = np.minimum(r_sub, bounds(np.flatnonzero(dist <= r_sub[b] + zone_slack)))
    r_star = np.maximum(r_star, 0.0) * (1.0 - 1e-9)
    lo, hi = np.zeros(len(i)), np.array(r_max)
    fail = failing(r_star)  # confirms the exact bound; a blend it rejects (round-off) is bisected below it
    lo[~fail] = r_star[~fail]
    hi[fail] = r_star[fail]
    for _ in range(BISECT_STEPS):
        open_: npt.NDArray[np.bool_] = fail & (hi - lo > np.maximum(BLEND_RESOLUTION, BLEND_PRECISION * hi))
        if not open_.any():
            break
        mid = np.where(open_, 0.5 * (lo + hi), lo)
        bad_mid = failing(mid, open_)
        hi = np.where(open_ & bad_mid, mid, hi)
        lo = np.where(open_ & ~bad_mid, mid, lo)
    r_out[i] = np.where(lo > 1e-7, lo, 0.0)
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


def printed(path: ProgramPath, grid: float) -> ProgramPath:
    """``path`` with its positions on the print grid (``grid`` m; 0: as they are), the points a program reads back."""
    if grid <= 0:
        return path
    return dataclasses.replace(path, points=np.round(path.points / grid) * grid)


def _short(dm: Demands, chk: PathCheck) -> FloatArray:
    """How far each sample's image falls short of its required margins (> 0: fails)."""
    short = dm.req - chk.position
    if chk.orientation is not None and dm.req_o is not None:
        short = np.maximum(short, dm.req_o - chk.orientation)
    return short


def _short_printed(dm: Demands, chk: PathCheck) -> FloatArray:
    """``_short`` on the printed path, whose position rounding is the one the resolution term already allows for."""
    short = (dm.req - dm.res) - chk.position
    if chk.orientation is not None and dm.req_o is not None:
        short = np.maximum(short, dm.req_o - chk.orientation)
    return short


def _worst_inner(keep: list[int], short: FloatArray) -> list[int]:
    """Where to add points: the worst interior sample of every segment holding a failing one.

    A failing via sample (on the printed path its image is no longer its own
    point: on a short segment rounding moves it along, and the orientation
    interpolated there with it) gets the sample after it, so that its segment
    turns only as far as the fitted orientation does in one sample.
    """
    at = np.asarray(keep, dtype=np.int64)
    bad = np.flatnonzero(short > 0)
    seg = paths.segment_of(at, bad)
    add = set()
    for s in np.unique(seg[at[seg] != bad]):
        a, b = keep[s], keep[s + 1]
        if b - a >= 2:
            add.add(a + 1 + int(np.argmax(short[a + 1 : b])))
    for s in seg[at[seg] == bad]:
        if keep[s + 1] - keep[s] >= 2:
            add.add(keep[s] + 1)
    return sorted(add)


def _merged(old: PathCheck | None, part: PathCheck) -> PathCheck:
    """A partial re-check (NaN where not evaluated) over the previous full one."""
    if old is None:
        return part
    ori = (
        None
        if old.orientation is None or part.orientation is None
        else np.where(np.isnan(part.orientation), old.orientation, part.orientation)
    )
    return PathCheck(position=np.where(np.isnan(part.position), old.position, part.position), orientation=ori)


PRINTED_ROUNDS = 16  # blended lines: rounds of points added where the printed path leaves a sample (2-3 do)
CREEPING = (
    "the printed points leave a sample where the tool creeps while it turns (its image moves along a segment of a "
    "few µm as the points are rounded); the certificate decides"
)


def _blended(dm: Demands, keep: list[int], cap: float | None) -> tuple[ProgramPath, list[str]]:
    """Chords and blends, then points added where the path as printed leaves a sample."""
    for _ in range(PRINTED_ROUNDS):
        path = ProgramPath(
            model="blended-lines",
            points=dm.pos[keep],
            index=np.asarray(keep, dtype=np.int64),
            quat=None if dm.quat is None else dm.quat[keep],
        )
        path = dataclasses.replace(path, blend=blends(dm, path, cap))
        if dm.grid <= 0:
            return path, []
        short = _short_printed(dm, _check(dm, printed(path, dm.grid)))
        if not (short > 0).any():
            return path, []
        add = _worst_inner(keep, short)
        if not add:
            return path, [CREEPING]
        keep = sorted({*keep, *add})
    return path, [CREEPING]


def _interpolating(dm: Demands, keep: list[int]) -> tuple[ProgramPath, PathCheck, list[str]]:
    """SPLINE blocks: the worst sample of every failing segment added until every sample holds, unrounded and printed.

    The unrounded path first (only the blocks that got a point re-checked),
    then the printed one: rounding the positions moves where an image falls
    on a short segment, and so the orientation interpolated there.
    """
    breaks = set(_breaks(dm.pos, keep))
    ends = np.array(sorted({keep[0], *breaks, keep[-1]}))  # block boundaries (samples): inserting never moves them
    n = len(dm.pos)
    only: npt.NDArray[np.bool_] | None = None  # blocks to re-check on the unrounded path (None: all)
    stale: npt.NDArray[np.bool_] | None = None  # blocks changed since the printed path was checked (None: all)
    chk = pchk = None
    notes: list[str] = []
    on_grid = False  # whether the failures are the printed path's
    for _ in range(200):
        path = ProgramPath(
            model="interpolating",
            points=dm.pos[keep],
            index=np.asarray(keep, dtype=np.int64),
            stops=np.isin(keep, list(breaks)),
            quat=None if dm.quat is None else dm.quat[keep],
        )
        chk = _merged(chk, paths.check(path, dm.cons, dm.pos, dm.u, dm.ocons, only=only))
        short = _short(dm, chk)
        if not (short > 0).any():
            if dm.grid <= 0:
                break
            pchk = _merged(pchk, paths.check(printed(path, dm.grid), dm.cons, dm.pos, dm.u, dm.ocons, only=stale))
            stale = np.zeros(n, bool)
            short, on_grid = _short_printed(dm, pchk), True
            if not (short > 0).any():
                break
        add = _worst_inner(keep, short)
        if not add:
            notes.append(
                CREEPING
                if on_grid
                else "the interpolating model leaves the tolerance between adjacent samples; use motion=lin"
            )
            break
        keep, on_grid = sorted({*keep, *add}), False
        only = np.zeros(n, bool)
        for a in add:
            k = int(np.searchsorted(ends, a, side="right"))
            only[ends[max(k - 1, 0)] : ends[min(k, len(ends) - 1)] + 1] = True
        if stale is not None:
            stale |= only
    assert chk is not None
    return path, chk, notes


def reduce(dm: Demands, *, model: str = "blended-lines", blend_cap: float | None = None) -> ViaPoints:
    """Choose the points, blends or SPLINE blocks for ``model``, held to every sample's margins as printed."""
    if model not in ("blended-lines", "interpolating"):
        raise ValueError(f"unknown via-point model {model!r}")
    keep = chords(dm)
    if model == "blended-lines":
        # the unrounded check is computed when asked (the certificate of the file is what counts)
        path, notes = _blended(dm, keep, blend_cap)
        return ViaPoints(path=path, demands=dm, notes=tuple(notes))
    path, chk, notes = _interpolating(dm, keep)
    return ViaPoints(path=path, demands=dm, notes=tuple(notes), _check=chk)
