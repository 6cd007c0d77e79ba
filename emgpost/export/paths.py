"""Controller path models of robot programs, and the check of every demonstrated sample against them.

A program does not replay the B-spline: the controller makes its own path
between the programmed points. Three models cover the exporters here; each
gives every demonstrated sample j a point of the path (its *image*) and the
check is that the image lies in sample j's own tolerance region
(:class:`~emgpost.export.margins.SampleConstraints`), position and, where
it was fitted, orientation.

``"blended-lines"`` (KRL LIN … C_DIS, RAPID MoveL with zones, URScript movep, Fanuc CR)
    Straight segments between the points. Around an interior point V_i with
    blend distance r_i > 0 the controller leaves the incoming segment at
    A_i (r_i before V_i) and joins the outgoing one at B_i (r_i after it);
    the blend curve in between lies in the triangle A_i V_i B_i. That holds
    for UR's circular blends, RAPID's corner paths and KUKA's approximate
    positioning, which are convex combinations of the corner's points, and
    it still holds when a controller shrinks a blend (the smaller triangle
    is inside the larger one). A sample's image is the foot of its spline
    point on its segment; when that foot lies inside a blend zone the
    whole triangle must lie in the sample's region (the regions are convex,
    so then every blend curve does).
``"interpolating"`` (KRL SPLINE/SPL)
    A curve through every point; modelled per SPLINE block as the
    chord-length natural cubic through the block's points (KUKA's planner is
    not published). A sample's image is the point of its segment's cubic
    nearest to its spline point (found on a fine grid, then evaluated on the
    cubic itself, so it is a point of the model).
``"polyline"`` (URScript servoj streams)
    Straight lines between consecutive targets, each target at a known path
    parameter u_k; a sample's image is the point at its own u between the
    two targets around it.

Orientation: along a segment the controller interpolates the orientation by
slerp in proportion to the progress along it; the image's orientation is
that slerp at the image (in blend zones, at the foot: the vendors' blending
of orientation is not modelled).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from emgpost.export.margins import CHUNK, SampleConstraints, by_chunks, take_rows
from emgpost.orientation import quat_conj, quat_mul, quat_to_rpy
from emgpost.types import FloatArray, IntArray

if TYPE_CHECKING:
    import numpy.typing as npt
    from scipy.interpolate import CubicSpline  # imported where a program path is checked, not when exporters register

    BoolArray = npt.NDArray[np.bool_]
else:  # the same alias as in emgpost.types, without importing numpy.typing when the exporters register
    BoolArray = np.ndarray[tuple[Any, ...], np.dtype[np.bool_]]

Model = Literal["blended-lines", "interpolating", "polyline"]
MODELS: tuple[str, ...] = ("blended-lines", "interpolating", "polyline")
NEWTON_STEPS = 1  # nearest point on the interpolating model's cubic


@dataclass(frozen=True, eq=False, slots=True, kw_only=True)
class ProgramPath:
    """A program's path as the controller is modelled to run it, in SI units (m, rad)."""

    model: Model
    points: FloatArray  # (k, d) the programmed points, as printed, converted to SI
    index: IntArray  # (k,) demonstration sample of each point (blended-lines, interpolating), first and last included
    blend: FloatArray | None = None  # (k,) blend distance r_i [m] (blended-lines), 0 = exact stop
    stops: BoolArray | None = None  # (k,) a SPLINE block ends here (interpolating)
    quat: FloatArray | None = None  # (k, 4) orientation x y z w at each point, as printed
    u: FloatArray | None = None  # (k,) path parameter of each target (polyline)

    @property
    def kept(self) -> int:
        """Number of programmed points."""
        return int(self.points.shape[0])


@dataclass(frozen=True, slots=True, kw_only=True)
class PathCheck:
    """Margins of every demonstrated sample against its image on a program path."""

    position: FloatArray  # (n,) m (units of q); +inf where a sample has no constraint
    orientation: FloatArray | None  # (n,) rad

    @property
    def worst(self) -> float:
        """Worst position margin."""
        finite = self.position[np.isfinite(self.position)]
        return float(finite.min()) if finite.size else float("inf")

    @property
    def worst_orientation(self) -> float | None:
        """Worst orientation margin, if orientation is checked."""
        if self.orientation is None:
            return None
        finite = self.orientation[np.isfinite(self.orientation)]
        return float(finite.min()) if finite.size else None

    @property
    def passed(self) -> bool:
        """Every sample's image inside its region (margin >= 0)."""
        w = self.worst_orientation
        return self.worst >= 0.0 and (w is None or w >= 0.0)


@dataclass(frozen=True, eq=False, slots=True, kw_only=True)
class OrientationConstraints:
    """The fitted orientation's exact rows: local roll-pitch-yaw relative to ``q_ref``."""

    constraints: SampleConstraints  # targets: the demonstration's local RPY (n, 3)
    q_ref: FloatArray  # (4,) x y z w


def local_rpy_near(q_ref: FloatArray, quat: FloatArray, near: FloatArray) -> FloatArray:
    """Local RPY of ``quat`` relative to ``q_ref``, each angle moved by 2π to lie nearest ``near``."""
    quat, near = np.asarray(quat), np.asarray(near)
    inverse = quat_conj(np.asarray(q_ref))[None, :]

    def rows(quat: FloatArray, near: FloatArray) -> FloatArray:
        rpy = quat_to_rpy(quat_mul(inverse, quat))
        return rpy + 2 * np.pi * np.round((near - rpy) / (2 * np.pi))

    return by_chunks(rows, quat, near) if quat.ndim == near.ndim == 2 else rows(quat, near)


def slerp(qa: FloatArray, qb: FloatArray, f: FloatArray) -> FloatArray:
    """Row-wise slerp from qa[i] to qb[i] by f[i] (the short way)."""
    return by_chunks(_slerp, np.asarray(qa, dtype=np.float64), np.asarray(qb, dtype=np.float64), np.asarray(f))


def slerp_of_segments(qa: FloatArray, qb: FloatArray, seg: IntArray, f: FloatArray) -> FloatArray:
    """``slerp(qa[seg], qb[seg], f)``, each segment's arc found once rather than once per row (the same bits)."""
    qa, qb, theta, st, small = _arcs(qa, qb)

    def rows(s: IntArray, f: FloatArray) -> FloatArray:
        return _along(take_rows(qa, s), take_rows(qb, s), take_rows(theta, s), take_rows(st, s), np.take(small, s), f)

    return by_chunks(rows, np.asarray(seg), np.asarray(f))


def _slerp(qa: FloatArray, qb: FloatArray, f: FloatArray) -> FloatArray:
    return _along(*_arcs(qa, qb), f)


def _arcs(qa: FloatArray, qb: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, BoolArray]:
    """Per row: qa, qb on qa's hemisphere, the angle between them, its sine (1 where tiny), and whether it is tiny."""
    qa, qb = np.asarray(qa, dtype=np.float64), np.array(qb, dtype=np.float64)
    dot = np.einsum("ij,ij->i", qa, qb)
    qb[dot < 0] *= -1
    dot = np.abs(dot)
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    small = theta < 1e-9
    st = np.where(small, 1.0, np.sin(theta))
    return qa, qb, theta, st, small


def _along(
    qa: FloatArray, qb: FloatArray, theta: FloatArray, st: FloatArray, small: BoolArray, f: FloatArray
) -> FloatArray:
    """The unit quaternion a fraction f along each row's arc."""
    wa = np.where(small, 1.0 - f, np.sin((1.0 - f) * theta) / st)
    wb = np.where(small, f, np.sin(f * theta) / st)
    q = wa[:, None] * qa + wb[:, None] * qb
    unit: FloatArray = q / np.linalg.norm(q, axis=1, keepdims=True)
    return unit


def segment_of(index: IntArray, j: IntArray) -> IntArray:
    """Segment c (index[c] <= j <= index[c+1]) of each sample; a via sample belongs to the segment it starts."""
    return np.clip(np.searchsorted(index, j, side="right") - 1, 0, len(index) - 2)


def feet(a: FloatArray, b: FloatArray, p: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Fraction along [a_i, b_i] of the foot of p_i (clipped to 0..1), and the foot."""
    ab = b - a
    L2 = np.einsum("ij,ij->i", ab, ab)
    f = np.where(L2 > 0, np.einsum("ij,ij->i", p - a, ab) / np.where(L2 > 0, L2, 1.0), 0.0)
    f = np.clip(f, 0.0, 1.0)
    return f, a + f[:, None] * ab


def _orientation_margin(ocons: OrientationConstraints | None, j: IntArray, q: FloatArray | None) -> FloatArray | None:
    if ocons is None or q is None:
        return None
    rpy = local_rpy_near(ocons.q_ref, q, take_rows(ocons.constraints.target, j))
    return ocons.constraints.margin(j, rpy)


def blended_images(path: ProgramPath, spline_pts: FloatArray) -> tuple[FloatArray, FloatArray, IntArray, IntArray]:
    """Per sample: foot on its segment, fraction along it, segment, and the blend zone it falls in (-1: none)."""
    n = spline_pts.shape[0]
    # the segment of every sample and each segment's length once, not a search and a norm per sample: a search
    # over 10x the points at 10x the samples made this grow faster than the samples (the same values)
    c = _segments(path.index, n)
    L = np.linalg.norm(np.diff(path.points, axis=0), axis=1)
    if n <= CHUNK:
        return _blended_images(path, spline_pts, c, L)
    parts = [_blended_images(path, spline_pts[a : a + CHUNK], c[a : a + CHUNK], L) for a in range(0, n, CHUNK)]
    foot, f, cc, zone = (np.concatenate(column) for column in zip(*parts, strict=True))
    return foot, f, cc, zone


def _segments(index: IntArray, n: int) -> IntArray:
    """``segment_of(index, arange(n))``, by repeating each segment's number over its samples when index runs 0..n-1."""
    index = np.asarray(index)
    k = len(index)
    if k < 2 or index[0] != 0 or index[-1] != n - 1 or np.any(np.diff(index) <= 0):
        return segment_of(index, np.arange(n))
    return np.concatenate([np.repeat(np.arange(k - 1), np.diff(index)), [k - 2]])


def _blended_images(
    path: ProgramPath, spline_pts: FloatArray, c: IntArray, L: FloatArray
) -> tuple[FloatArray, FloatArray, IntArray, IntArray]:
    """blended_images of the samples of segments ``c`` (``spline_pts`` holds theirs), segments of lengths ``L``."""
    n = spline_pts.shape[0]
    f, foot = feet(take_rows(path.points, c), take_rows(path.points, c + 1), spline_pts)
    L = L[c]
    r = np.zeros(path.kept) if path.blend is None else np.asarray(path.blend)
    zone = np.full(n, -1, dtype=np.int64)
    near_end = (1.0 - f) * L <= r[c + 1]
    near_start = f * L <= r[c]
    interior_end = (c + 1 >= 1) & (c + 1 <= path.kept - 2)
    interior_start = c >= 1
    zone[near_start & interior_start & (r[c] > 0)] = c[near_start & interior_start & (r[c] > 0)]
    m_end = near_end & interior_end & (r[c + 1] > 0)
    zone[m_end] = c[m_end] + 1
    return foot, f, c, zone


def blend_triangle(path: ProgramPath, i: IntArray, r: FloatArray | None = None) -> FloatArray:
    """(3, len(i), d): entry point A, corner V and exit point B of the blends at points ``i``."""
    rr = (np.asarray(path.blend)[i] if r is None else np.asarray(r))[:, None]
    v = path.points[i]
    din = v - path.points[i - 1]
    dout = path.points[i + 1] - v
    din = din / np.maximum(np.linalg.norm(din, axis=1, keepdims=True), 1e-300)
    dout = dout / np.maximum(np.linalg.norm(dout, axis=1, keepdims=True), 1e-300)
    return np.stack([v - rr * din, v, v + rr * dout])


def _blocks(path: ProgramPath) -> list[tuple[int, int]]:
    """(first point, last point) of each SPLINE block."""
    stops = np.zeros(path.kept, bool) if path.stops is None else np.asarray(path.stops, bool)
    bounds = [0, *np.flatnonzero(stops[1 : path.kept - 1]).__add__(1).tolist(), path.kept - 1]
    return list(zip(bounds[:-1], bounds[1:], strict=True))


def block_cubic(path: ProgramPath, lo: int, hi: int) -> tuple[CubicSpline | None, FloatArray]:
    """The chord-length natural cubic through points lo..hi (None for a straight piece) and its chord parameters."""
    pts = path.points[lo : hi + 1]
    chord = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    if hi - lo < 2 or np.any(np.diff(chord) <= 0):
        return None, chord
    from scipy.interpolate import CubicSpline

    return CubicSpline(chord, pts, bc_type="natural"), chord


def interpolating_images(
    path: ProgramPath, spline_pts: FloatArray, only: BoolArray | None = None
) -> tuple[FloatArray, FloatArray, IntArray]:
    """Per sample: its image on the model (a point of the cubic), fraction along its segment's parameter, segment.

    The image is the point of its segment's cubic nearest to the sample's
    spline point, by Newton on the squared distance from the chord foot's
    parameter, kept inside the segment: whatever the iteration converges to,
    it is a point of the model, which is all the check needs. With ``only``
    (a sample mask) the rows are those of the samples it holds, in order,
    and the other samples are not evaluated at all (every step is per
    sample: the same bits as their rows of the whole).
    """
    n = spline_pts.shape[0]
    idx = np.asarray(path.index)
    c = _segments(idx, n)
    sel = None if only is None else np.flatnonzero(only)
    if sel is not None:  # a re-check of a few blocks: nothing of the others, not even their chord feet
        c, spline_pts = c[sel], spline_pts[sel]
    f, image = feet(
        take_rows(path.points, c), take_rows(path.points, c + 1), spline_pts
    )  # straight pieces: the foot is the image
    frac = f.copy()
    for lo, hi in _blocks(path):
        a_j, b_j = int(idx[lo]), (int(idx[hi]) if hi < path.kept - 1 else n)
        if sel is not None:  # the block's samples among the rows
            a_j, b_j = (int(x) for x in np.searchsorted(sel, [a_j, b_j]))
        if a_j >= b_j:
            continue
        cs, chord = block_cubic(path, lo, hi)
        if cs is None:
            continue
        sl = slice(a_j, b_j)
        seg = c[sl] - lo
        a, b = chord[seg], chord[seg + 1]
        p = spline_pts[sl]
        par = a + f[sl] * (b - a)
        d1, d2 = cs.derivative(1), cs.derivative(2)
        for _ in range(NEWTON_STEPS):
            r = cs(par) - p
            g1, g2 = d1(par), d2(par)
            num = np.einsum("ij,ij->i", r, g1)
            den = np.einsum("ij,ij->i", g1, g1) + np.einsum("ij,ij->i", r, g2)
            par = np.clip(par - num / np.where(den > 1e-300, den, np.inf), a, b)
        image[sl] = cs(par)
        frac[sl] = np.where(b > a, (par - a) / np.where(b > a, b - a, 1.0), 0.0)
    return image, frac, c


def polyline_images(path: ProgramPath, u: FloatArray) -> tuple[FloatArray, FloatArray, IntArray]:
    """Per sample at path parameter u_j: the point between the targets around it, the fraction, the segment."""
    u = np.asarray(u)
    if u.ndim != 1 or len(u) <= CHUNK:
        return _polyline_images(path, u)
    parts = [_polyline_images(path, u[a : a + CHUNK]) for a in range(0, len(u), CHUNK)]
    image, f, c = (np.concatenate(column) for column in zip(*parts, strict=True))
    return image, f, c


def _polyline_images(path: ProgramPath, u: FloatArray) -> tuple[FloatArray, FloatArray, IntArray]:
    assert path.u is not None
    tu = np.asarray(path.u)
    c = np.clip(np.searchsorted(tu, u, side="right") - 1, 0, len(tu) - 2)
    span = tu[c + 1] - tu[c]
    f = np.clip(np.where(span > 0, (u - tu[c]) / np.where(span > 0, span, 1.0), 0.0), 0.0, 1.0)
    a, b = take_rows(path.points, c), take_rows(path.points, c + 1)
    return a + f[:, None] * (b - a), f, c


def _contiguous(path: ProgramPath) -> ProgramPath:
    """``path`` with C-contiguous points (a parsed program's may be a strided view): its rows are gathered fast."""
    if path.points.flags.c_contiguous:
        return path
    return replace(path, points=np.ascontiguousarray(path.points))


def check(
    path: ProgramPath,
    cons: SampleConstraints,
    spline_pts: FloatArray,
    u: FloatArray,
    ocons: OrientationConstraints | None = None,
    *,
    only: BoolArray | None = None,
) -> PathCheck:
    """Margins of every demonstrated sample's image on ``path`` (position, and orientation when both are given).

    ``only`` (interpolating model): a sample mask; the other samples are not evaluated (NaN).
    """
    n = cons.n
    j = np.arange(n)
    quat = None
    path = _contiguous(path)
    if path.model == "blended-lines":
        foot, f, c, zone = blended_images(path, spline_pts)
        pos = cons.margin(j, foot)
        z = zone >= 0
        if z.any():  # each blend's triangle once, then a copy per sample in its zone (the same rows)
            inner = np.arange(1, path.kept - 1)
            tri = np.take(blend_triangle(path, inner), zone[z] - 1, axis=1)
            pos[z] = np.minimum(pos[z], cons.margin(j[z], tri).min(axis=0))
    elif path.model == "interpolating":
        image, f, c = interpolating_images(path, spline_pts, only)  # with only: the rows of its samples
        if only is None:
            pos = cons.margin(j, image)
        else:  # a re-check of the blocks that changed: the other samples are left NaN
            j = np.flatnonzero(only)
            pos = np.full(n, np.nan)
            pos[j] = cons.margin(j, image)
    else:
        image, f, c = polyline_images(path, u)
        pos = cons.margin(j, image)
    if path.quat is not None and ocons is not None:
        q = np.array(path.quat)
        quat = slerp_of_segments(q[:-1], q[1:], c, f)
        ori = _orientation_margin(ocons, j, quat)
        if len(j) < n and ori is not None:
            full = np.full(n, np.nan)
            full[j] = ori
            ori = full
    else:
        ori = None
    return PathCheck(position=pos, orientation=ori)


def images(path: ProgramPath, spline_pts: FloatArray, u: FloatArray) -> tuple[FloatArray, FloatArray | None]:
    """Each demonstrated sample's image on ``path`` (the point :func:`check` holds to its tolerance) and the
    orientation printed there (slerped between the printed quaternions), for the robot certificate of a program."""
    path = _contiguous(path)
    if path.model == "blended-lines":
        image, f, c, _ = blended_images(path, spline_pts)
    elif path.model == "interpolating":
        image, f, c = interpolating_images(path, spline_pts, None)
    else:
        image, f, c = polyline_images(path, u)
    quat = None
    if path.quat is not None:
        q = np.array(path.quat)
        quat = slerp_of_segments(q[:-1], q[1:], c, f)
    return np.asarray(image, dtype=np.float64), quat


@dataclass(frozen=True, slots=True, kw_only=True)
class Certificate:
    """What the check of a written program found, for its header and the manifest."""

    exporter: str
    files: tuple[str, ...]
    model: str
    assumptions: str
    points_kept: int
    samples_checked: int
    worst_margin_m: float
    worst_sample: int
    worst_t: float
    worst_orientation_margin_rad: float | None
    passed: bool
    extra: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready form for the manifest."""
        return {
            "exporter": self.exporter,
            "files": list(self.files),
            "path_model": self.model,
            "assumptions": self.assumptions,
            "points_kept": self.points_kept,
            "samples_checked": self.samples_checked,
            "worst_margin": self.worst_margin_m,
            "worst_sample": self.worst_sample,
            "worst_t": self.worst_t,
            "worst_orientation_margin_rad": self.worst_orientation_margin_rad,
            "passed": self.passed,
            "method": "re-read from the written file (numbers as printed), path model rebuilt, every demonstrated sample "
            "checked against its own exact constraint rows (plain h - G e)",
            **self.extra,
        }
