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

import numpy as np

from emgpost import spline as bs
from emgpost.engine import lsq, prefix
from emgpost.types import ConeBlock, FloatArray

HALF = 24  # spans of the window either side of the sample's: the edges' weight is about 0.54^24 ~ 4e-7
EDGE = 3  # spans either side of an edge whose samples bound the edge's control points
WINDOW = 2 * HALF + 1 + 2 * EDGE  # spans whose moments a window needs
MIN_SPANS = 4 * WINDOW  # below this, N's whole fit costs little more than the windows tried on it
PAIRS = 512  # (N, sample) pairs worked out at once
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
        self, fit: prefix.PrefixMoments, margin_at: object, blocks: tuple[ConeBlock, ...], slack: float
    ) -> None:
        self.fit, self.slack = fit, slack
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
        fit, d = self.fit, self.fit.d
        m = ns - bs.DEGREE + 1
        fit.ensure(int(m.max()))
        x = fit.u[js] * m
        sigma = np.minimum(np.floor(x).astype(np.intp), m - 1)
        tau = x - sigma
        count = 2 * HALF + 1
        j0 = np.clip(sigma - HALF, 0, m - count)
        j0 = np.where(j0 < EDGE, 0, j0)
        j0 = np.where(j0 + count > m - EDGE, m - count, j0)
        left, right = j0 > 0, j0 + count < m
        # spans j0 - EDGE .. j0 + count + EDGE (those outside 0..M-1 empty)
        ne = count + 2 * EDGE
        span = j0[:, None] - EDGE + np.arange(ne)[None, :]
        valid = (span >= 0) & (span < m[:, None])
        sp_ = np.clip(span, 0, m[:, None] - 1)
        mm = np.broadcast_to(m[:, None], span.shape)
        a = fit.starts(mm.ravel(), sp_.ravel()).reshape(span.shape)
        z = fit.starts(mm.ravel(), sp_.ravel() + 1).reshape(span.shape)
        a, z = np.where(valid, a, 0), np.where(valid, z, 0)
        mom, qmom = fit.moments(a.ravel(), z.ravel(), mm.ravel(), sp_.ravel())
        flat_m, flat_j = mm.ravel(), sp_.ravel()
        ends = np.flatnonzero((flat_j < 2) | (flat_j >= flat_m - 2))
        blocks, rhs_span = prefix.span_blocks(mom, qmom, ends, self._tables(flat_m[ends], flat_j[ends]))
        blocks = blocks.reshape(len(ns), ne, 4, 4)
        rhs_span = rhs_span.reshape(len(ns), ne, 4, d)
        # the window's system over its control points j0 .. j0 + count + 2 (local 0 .. y - 1)
        y = count + 3
        band = np.zeros((len(ns), 4, y))  # band[:, o, r] = H[r, r + o]
        rhs = np.zeros((len(ns), y, d))
        for aa in range(4):
            rhs[:, aa : aa + count] += rhs_span[:, EDGE : EDGE + count, aa]
            for o in range(4 - aa):
                band[:, o, aa : aa + count] += blocks[:, EDGE : EDGE + count, aa, aa + o]
        known = np.zeros((len(ns), y), dtype=bool)
        value = np.zeros((len(ns), y, d))
        bound = np.zeros((len(ns), y))
        for on, edge_spans, cps in (
            (left, slice(0, 2 * EDGE), slice(0, 3)),
            (right, slice(count, count + 2 * EDGE), slice(count, count + 3)),
        ):
            lo, hi = a[:, edge_spans][:, 0], z[:, edge_spans][:, -1]
            centre, radius, inv_diag = self._edge(blocks[:, edge_spans], on, lo, hi)
            # the edge's control points are local 3..5 of the 9 control points its spans touch
            known[:, cps] |= on[:, None]
            value[:, cps] = np.where(on[:, None, None], centre[:, None, :], value[:, cps])
            bound[:, cps] = np.where(on[:, None], radius[:, None] * np.sqrt(np.abs(inv_diag[:, 3:6])), 0.0)
        known[~left, 0] = True
        value[~left, 0] = fit.q0
        known[~right, y - 1] = True
        value[~right, y - 1] = fit.qn
        rhs -= _band_times(band, value * known[:, :, None])
        cs = self._tables(m, sigma)
        beta = np.zeros((len(ns), y))
        basis = np.einsum("pak,pk->pa", cs, tau[:, None] ** np.arange(4)[None, :])
        beta[np.arange(len(ns))[:, None], (sigma - j0)[:, None] + np.arange(4)[None, :]] = basis
        free = ~known
        masked = band.copy()
        for o in range(1, 4):
            masked[:, o, : y - o] *= free[:, : y - o] & free[:, o:]
        masked[:, 0] = np.where(known, 1.0, masked[:, 0])
        rhs[known] = value[known]
        both = np.concatenate([rhs, (beta * free)[:, :, None]], axis=2)
        try:
            sol = _solve_bands(masked, both)
        except np.linalg.LinAlgError:
            return np.full(len(ns), np.nan)
        p, yy = sol[:, :, :d], sol[:, :, d]
        g = _band_times(band, (yy * free)[:, :, None])[:, :, 0]
        err = np.einsum("pr,pr->p", np.abs(g) * known, bound)
        e = np.einsum("pr,prd->dp", beta, p) - fit.qt[:, js]
        est = np.asarray(self.margin_at(e, js), dtype=np.float64)
        res: FloatArray = est + SAFETY * self.L * err
        return res

    def _edge(
        self, blocks: FloatArray, on: np.ndarray, lo: np.ndarray, hi: np.ndarray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The samples [lo, hi) of an edge's spans (where ``on``): their weighted mean of q, the radius, diag(G_T⁻¹)."""
        gram = np.zeros((len(lo), 3 + 2 * EDGE, 3 + 2 * EDGE))
        upper = np.triu(blocks)  # interior spans' blocks hold their upper triangle only
        for t in range(2 * EDGE):
            gram[:, t : t + 4, t : t + 4] += upper[:, t] + np.triu(upper[:, t], 1).transpose(0, 2, 1)
        gram[~on] = np.eye(3 + 2 * EDGE)
        inv = np.linalg.inv(gram)
        s0 = self.c0[hi] - self.c0[lo]
        s1 = (self.c1[:, hi] - self.c1[:, lo]).T
        s2 = self.c2[hi] - self.c2[lo]
        with np.errstate(divide="ignore", invalid="ignore"):
            mean = s1 / s0[:, None]
            spread = np.maximum(s2 - np.einsum("pd,pd->p", s1, mean), 0.0) + 1e-12 * (1.0 + np.abs(s2))
        centre = self.centre[None, :] + mean
        radius = self.root_e + np.sqrt(spread)
        return centre, radius, np.einsum("pii->pi", inv)

    def _tables(self, m: np.ndarray, j: np.ndarray) -> FloatArray:
        """Each span's basis cubics (``lsq.span_polynomials(M)[j]``) for M above 8."""
        out = np.empty((len(m), 4, 4))
        out[:] = lsq.UNIFORM
        for e in range(2):
            out[j == e] = self._ends[e]
            out[j == m - 2 + e] = self._ends[7 + e]
        return out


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


def _solve_bands(band: FloatArray, rhs: FloatArray) -> FloatArray:
    """Solve each symmetric positive definite banded system (P, 4, y) for its columns (P, y, c), in one factorisation."""
    p, _, y = band.shape
    ab = np.zeros((4, p, y))  # upper form: ab[3 - o, j] = H[j - o, j]; no coupling from one system to the next
    for o in range(4):
        ab[3 - o, :, o:] = band[:, o, : y - o]
    chol = bs.cholesky_banded(ab.reshape(4, p * y))
    out: FloatArray = bs.cho_solve_banded(chol, rhs.reshape(p * y, -1)).reshape(rhs.shape)
    return out
