"""A certificate that the least-squares fit at N misses a sample's tolerance, from a window of spans around it.

The fit's control points solve a banded system whose inverse decays fast
away from its diagonal (about 0.54 per control point for the uniform cubic
B-spline): the fit at a sample hardly depends on data far from it. Take a
window of spans around the sample. The normal equations of the control
points inside it involve only its spans, and the three control points at
each of its edges (``B``); so with a guess c for those

    s(u_j) = β_jᵀ H_II⁻¹ (b_I - H_IB c) - gᵀ (p_B - c),    g = H_BI H_II⁻¹ β_j,

exactly. The first term is worked out in O(window) from the prefix moments
(``emgpost.engine.prefix``); the second is bounded: the fit's J1 is at most
that of the straight line between the pinned ends (a spline of every N), so
Σ w ||s - q||² over the three spans either side of an edge is too, and with
their Gram matrix G_T and c their weighted mean of q,

    ||p_k - c|| <= (√J1_line + √Σ_T w ||q - c||²) · √(G_T⁻¹)_kk.

The margin of the sample's rows moves by at most L ||δe|| (L the sum of
their rows' norms), so the estimate's margin plus L times the bound (twice,
for rounding in the bound itself) is no lower than the fit's margin at that
sample: when it is below zero by more than the screen's slack, N is
infeasible, decided in O(1) instead of O(N).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from emgpost import spline as bs
from emgpost.engine import lsq, prefix
from emgpost.types import ConeBlock, FloatArray

HALF = 24  # spans of the window either side of the sample's: the edges' weight is about 0.54^24 ~ 4e-7
EDGE = 3  # spans either side of an edge whose samples bound the edge's control points
COUNT = 2 * HALF + 1  # spans of a window
WINDOW = COUNT + 2 * EDGE  # spans whose moments a window needs
MIN_SPANS = 4 * WINDOW  # below this, N's whole fit costs little more than the windows tried on it
PAIRS = 512  # (N, sample) pairs worked out at once
# Above this (a lower bound of) a window system's condition number, rounding in the prefix moments could move
# its solution by more than the screen's slack (as for the whole fit in ``screen``): such a window says nothing.
COND_MAX = 1e3
SAFETY = 2.0  # the bound's own rounding (the inverses of small Gram matrices) is far below this factor


def lipschitz(blocks: tuple[ConeBlock, ...]) -> float:
    """A bound on how much any sample's margin moves per unit of ||e||: the largest sum of a sample's row norms."""
    out = 0.0
    for blk in blocks:
        for b in (blk, blk.parent):
            if b is None or not b.samples.shape[0]:
                continue
            g = b.G[:1] if b.G.strides[0] == 0 else b.G
            out = max(out, float(np.sqrt(np.einsum("kmd,kmd->km", g, g)).sum(axis=1).max()))
    return out


class LocalCheck:
    """Upper bounds of the least-squares fit's margin at given samples for given N, from windows of spans."""

    def __init__(
        self,
        fit: prefix.PrefixMoments,
        margin_at: Callable[[FloatArray, np.ndarray], FloatArray],
        blocks: tuple[ConeBlock, ...],
        slack: float,
        stretch: int = 1,
    ) -> None:
        self.fit, self.slack, self.stretch = fit, slack, stretch  # windows up to ``stretch`` times the blocks' reach
        self.margin_at = margin_at
        self.L = lipschitz(blocks)
        u, qt, w = fit.u, fit.qt, fit.w
        line = qt - (fit.q0[:, None] + u[None, :] * (fit.qn - fit.q0)[:, None])
        self.root_e = math.sqrt(float(np.einsum("n,dn,dn->", w, line, line)) * (1 + 1e-9))
        centre = qt.mean(axis=1)
        dq = qt - centre[:, None]
        self.centre = centre
        self.c0 = np.r_[0.0, np.cumsum(w)]
        self.c1 = np.concatenate([np.zeros((fit.d, 1)), np.cumsum(w * dq, axis=1)], axis=1)
        self.c2 = np.r_[0.0, np.cumsum(w * np.einsum("dn,dn->n", dq, dq))]
        self._ends = lsq.span_polynomials(9)

    def margins(self, ns: np.ndarray, js: np.ndarray) -> FloatArray:
        """For each pair (N, sample j): a number no lower than the fit's margin at j (nan: no window fits)."""
        out = np.full(len(ns), np.nan)
        ok = np.flatnonzero(ns - bs.DEGREE + 1 >= MIN_SPANS)
        for start in range(0, len(ok), PAIRS):
            sel = ok[start : start + PAIRS]
            out[sel] = self._margins(ns[sel], js[sel])
        return out

    def _margins(self, ns: np.ndarray, js: np.ndarray) -> FloatArray:
        if self.fit.compiled:
            e, err, cond = self.fit.windows(ns, js, self, self.stretch)
            est = np.asarray(self.margin_at(e, js), dtype=np.float64)
            out: FloatArray = np.where(cond <= COND_MAX, est + SAFETY * self.L * err, np.nan)
            return out
        fit, d = self.fit, self.fit.d
        w = self._window(ns, js)
        band, rhs = _system(w.blocks, w.rhs_span, d)
        known, value, bound = self._edges(w)
        y = band.shape[2]
        rhs -= _band_times(band, value * known[:, :, None])
        beta = np.zeros((len(ns), y))
        basis = np.einsum("pak,pk->pa", self._tables(w.m, w.sigma), w.tau[:, None] ** np.arange(4)[None, :])
        beta[np.arange(len(ns))[:, None], (w.sigma - w.j0)[:, None] + np.arange(4)[None, :]] = basis
        free = ~known
        masked = band.copy()  # the known control points' rows and columns as identity
        for o in range(1, 4):
            masked[:, o, : y - o] *= free[:, : y - o] & free[:, o:]
        masked[:, 0] = np.where(known, 1.0, masked[:, 0])
        rhs[known] = value[known]
        sol, cond = _solve_bands(masked, np.concatenate([rhs, (beta * free)[:, :, None]], axis=2), free)
        p, yy = sol[:, :, :d], sol[:, :, d]
        g = _band_times(band, (yy * free)[:, :, None])[:, :, 0]  # each edge control point's pull on the sample
        err = np.einsum("pr,pr->p", np.abs(g) * known, bound)
        e = np.einsum("pr,prd->dp", beta, p) - fit.qt[:, js]
        est = np.asarray(self.margin_at(e, js), dtype=np.float64)
        res: FloatArray = np.where(cond <= COND_MAX, est + SAFETY * self.L * err, np.nan)
        return res

    def _window(self, ns: np.ndarray, js: np.ndarray) -> _Window:
        """Each pair's window about its sample's span, and the blocks of the spans from EDGE before it to EDGE after."""
        fit = self.fit
        m = ns - bs.DEGREE + 1
        fit.ensure(int(m.max()), self.stretch)
        x = fit.u[js] * m
        sigma = np.minimum(np.floor(x).astype(np.intp), m - 1)
        j0 = np.clip(sigma - HALF, 0, m - COUNT)
        j0 = np.where(j0 < EDGE, 0, j0)  # an edge needs EDGE spans beyond it, else the window starts at the pinned end
        j0 = np.where(j0 + COUNT > m - EDGE, m - COUNT, j0)
        ne = COUNT + 2 * EDGE
        span = j0[:, None] - EDGE + np.arange(ne + 1)[None, :]  # and one past the last: the spans' bounds
        at = fit.starts(np.broadcast_to(m[:, None], span.shape).ravel(), np.clip(span, 0, m[:, None]).ravel())
        at = at.reshape(span.shape)
        span = span[:, :ne]
        valid = (span >= 0) & (span < m[:, None])
        a, z = np.where(valid, at[:, :-1], 0), np.where(valid, at[:, 1:], 0)
        flat_j = np.clip(span, 0, m[:, None] - 1).ravel()
        flat_m = np.broadcast_to(m[:, None], span.shape).ravel()
        mom, qmom = fit.moments(a.ravel(), z.ravel(), flat_m, flat_j)
        ends = np.flatnonzero((flat_j < 2) | (flat_j >= flat_m - 2))
        blocks, rhs_span = prefix.full_span_blocks(mom, qmom, self._tables(flat_m[ends], flat_j[ends]), ends)
        return _Window(
            m=m,
            sigma=sigma,
            tau=x - sigma,
            j0=j0,
            first=a,
            end=z,
            blocks=blocks.reshape(len(ns), ne, 4, 4),
            rhs_span=rhs_span.reshape(len(ns), ne, 4, fit.d),
        )

    def _edges(self, w: _Window) -> tuple[np.ndarray, FloatArray, FloatArray]:
        """Which of the window's control points are known (pinned, or an edge's), their values, and their bounds."""
        n_pairs, y = len(w.m), COUNT + 3
        left, right = w.j0 > 0, w.j0 + COUNT < w.m
        known = np.zeros((n_pairs, y), dtype=bool)
        value = np.zeros((n_pairs, y, self.fit.d))
        bound = np.zeros((n_pairs, y))
        for on, edge_spans, cps in (
            (left, slice(0, 2 * EDGE), slice(0, 3)),
            (right, slice(COUNT, COUNT + 2 * EDGE), slice(COUNT, COUNT + 3)),
        ):
            lo, hi = w.first[:, edge_spans][:, 0], w.end[:, edge_spans][:, -1]
            centre, radius, inv_diag = self._edge(w.blocks[:, edge_spans], on, lo, hi)
            # the edge's control points are local 3..5 of the 9 control points its spans touch
            known[:, cps] |= on[:, None]
            value[:, cps] = np.where(on[:, None, None], centre[:, None, :], value[:, cps])
            bound[:, cps] = np.where(on[:, None], radius[:, None] * np.sqrt(np.abs(inv_diag[:, 3:6])), 0.0)
        known[~left, 0] = True
        value[~left, 0] = self.fit.q0
        known[~right, y - 1] = True
        value[~right, y - 1] = self.fit.qn
        return known, value, bound

    def _edge(
        self, blocks: FloatArray, on: np.ndarray, lo: np.ndarray, hi: np.ndarray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The samples [lo, hi) of an edge's spans (where ``on``): their weighted mean of q, the radius, diag(G_T⁻¹)."""
        gram = np.zeros((len(lo), 3 + 2 * EDGE, 3 + 2 * EDGE))
        upper = np.triu(blocks)  # interior spans' blocks hold their upper triangle only
        for t in range(2 * EDGE):
            gram[:, t : t + 4, t : t + 4] += upper[:, t] + np.triu(upper[:, t], 1).transpose(0, 2, 1)
        gram[~on] = np.eye(3 + 2 * EDGE)
        inv_diag = _inverse_diagonal(gram)
        s0 = self.c0[hi] - self.c0[lo]
        s1 = (self.c1[:, hi] - self.c1[:, lo]).T
        s2 = self.c2[hi] - self.c2[lo]
        with np.errstate(divide="ignore", invalid="ignore"):
            mean = s1 / s0[:, None]
            spread = np.maximum(s2 - np.einsum("pd,pd->p", s1, mean), 0.0) + 1e-12 * (1.0 + np.abs(s2))
        centre = self.centre[None, :] + mean
        radius = self.root_e + np.sqrt(spread)
        return centre, radius, inv_diag

    def _tables(self, m: np.ndarray, j: np.ndarray) -> FloatArray:
        """Each span's basis cubics (``lsq.span_polynomials(M)[j]``) for M above 8."""
        out = np.empty((len(m), 4, 4))
        out[:] = lsq.UNIFORM
        for e in range(2):
            out[j == e] = self._ends[e]
            out[j == m - 2 + e] = self._ends[7 + e]
        return out


@dataclass(frozen=True, slots=True, eq=False)
class _Window:
    """Windows of several (N, sample) pairs: spans j0 .. j0 + COUNT - 1 of M spans, about the sample's span."""

    m: np.ndarray  # spans of each N
    sigma: np.ndarray  # the sample's span
    tau: FloatArray  # and its coordinate in it
    j0: np.ndarray  # the window's first span
    first: np.ndarray  # first sample of each span from j0 - EDGE to j0 + COUNT + EDGE - 1 (0 for none), (P, ne)
    end: np.ndarray  # and one past its last
    blocks: FloatArray  # their blocks of BᵀWB (upper triangle), (P, ne, 4, 4)
    rhs_span: FloatArray  # and parts of BᵀWq, (P, ne, 4, d)


def _inverse_diagonal(gram: FloatArray) -> FloatArray:
    """diag(G⁻¹) of each symmetric G, where G is well enough conditioned for it to be accurate, else nan.

    The inverse by LU where the 1-norm condition number is below 1e9 (its relative error is then below about
    1e-7); from the eigenvectors where LU meets a singular matrix, nan where the smallest eigenvalue may be lost
    to rounding (an edge whose spans hold too few samples).
    """
    try:
        inv = np.linalg.inv(gram)
    except np.linalg.LinAlgError:
        lam, vec = np.linalg.eigh(gram)
        lam[lam[:, 0] <= 1e-9 * lam[:, -1]] = np.nan
        out: FloatArray = np.einsum("pki,pi->pk", vec**2, 1.0 / lam)
        return out
    cond = np.abs(gram).sum(axis=1).max(axis=1) * np.abs(inv).sum(axis=1).max(axis=1)
    diag: FloatArray = np.einsum("pii->pi", inv).copy()
    diag[~(cond <= 1e9)] = np.nan
    return diag


def _system(blocks: FloatArray, rhs_span: FloatArray, d: int) -> tuple[FloatArray, FloatArray]:
    """The window's normal equations over its control points j0 .. j0 + COUNT + 2: band (P, 4, y) and rhs (P, y, d)."""
    y = COUNT + 3
    band = np.zeros((len(blocks), 4, y))  # band[:, o, r] = H[r, r + o]
    rhs = np.zeros((len(blocks), y, d))
    for a in range(4):
        rhs[:, a : a + COUNT] += rhs_span[:, EDGE : EDGE + COUNT, a]
        for o in range(4 - a):
            band[:, o, a : a + COUNT] += blocks[:, EDGE : EDGE + COUNT, a, a + o]
    return band, rhs


def _band_times(band: FloatArray, x: FloatArray) -> FloatArray:
    """H x for the symmetric H of each upper band ``band[:, o, r] = H[r, r + o]`` (P, 4, y) and x (P, y, c)."""
    y = band.shape[2]
    out = band[:, 0, :, None] * x
    for o in range(1, 4):
        b = band[:, o, : y - o, None]
        out[:, : y - o] += b * x[:, o:]
        out[:, o:] += b * x[:, : y - o]
    res: FloatArray = out
    return res


def _solve_bands(band: FloatArray, rhs: FloatArray, free: np.ndarray) -> tuple[FloatArray, FloatArray]:
    """Solve each symmetric positive definite banded system (P, 4, y) for its columns (P, y, c), in one factorisation.

    Also a lower bound of each system's condition number over its ``free`` rows (the others are identity rows);
    where one system is not positive definite each is solved on its own, and that one gets nan and condition inf.
    """
    p, _, y = band.shape
    ab = np.zeros((4, p, y))  # upper form: ab[3 - o, j] = H[j - o, j]; no coupling from one system to the next
    for o in range(4):
        ab[3 - o, :, o:] = band[:, o, : y - o]
    try:
        chol = bs.cholesky_banded(ab.reshape(4, p * y))
    except np.linalg.LinAlgError:
        if p == 1:
            raise
        out = np.full(rhs.shape, np.nan)
        cond = np.full(p, np.inf)
        for i in range(p):
            try:
                one, c = _solve_bands(band[i : i + 1], rhs[i : i + 1], free[i : i + 1])
            except np.linalg.LinAlgError:
                continue
            out[i], cond[i] = one[0], c[0]
        return out, cond
    sol: FloatArray = bs.cho_solve_banded(chol, rhs.reshape(p * y, -1)).reshape(rhs.shape)
    piv = np.abs(chol[-1].reshape(p, y))
    top = np.where(free, piv, 0.0).max(axis=1)
    low = np.where(free, piv, np.inf).min(axis=1)
    return sol, (top / low) ** 2
