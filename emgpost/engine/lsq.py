"""Least-squares fits for the N search from span moments: a few passes over the samples per N.

On the clamped uniform knots of the paper every knot span j holds four
non-zero basis functions, each a cubic in the span's local coordinate
τ = u·M - j in [0, 1) (M spans). So the span's block of BᵀWB is a fixed
combination of its seven moments Σ w τ^p (p <= 6), and its part of BᵀWq one
of Σ w τ^p q (p <= 3): the per-sample work of one N is a handful of
multiplications and one segmented sum, with no basis matrix built at all.
The fit itself is then evaluated per span as a cubic in τ (Horner).

This is the hot loop of the N search (the paper's linear search fits every
N from 3 up); ``fit.System`` builds the same normal equations from the
basis values and is what the constrained solve uses. The two agree to
rounding (tests/engine/test_lsq.py).
"""

from __future__ import annotations

import functools
from typing import Any, cast

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from emgpost import spline as bs
from emgpost.types import FloatArray

# Samples per pass: the products of one pass (about 20 rows) stay in a core's L2
# cache. At 600 000 samples this makes the normal equations 2-3x faster than one
# pass over everything.
CHUNK = 8192
_NODES = np.array([0.125, 0.375, 0.625, 0.875])  # where each span's cubics are sampled to recover them
_VANDER_INV = np.linalg.inv(np.vander(_NODES, 4, increasing=True))
# The uniform cubic B-spline pieces (rows: B_j..B_j+3, columns: 1, τ, τ², τ³).
UNIFORM = np.array([[1, -3, 3, -1], [4, 0, -6, 3], [1, 3, 3, -3], [0, 0, 0, 1]]) / 6.0


@functools.lru_cache(maxsize=64)
def span_polynomials(n_spans: int) -> FloatArray:
    """C with B_{j+a}(u) = Σ_p C[j, a, p] τ^p on span j, shape (M, 4, 4); read-only.

    Recovered exactly (to rounding) from Cox-de Boor values at four points per
    span. Only the two spans at each end differ from the uniform cubic, so for
    large M the interior spans share the uniform table.
    """
    m = n_spans
    knots = bs.clamped_uniform_knots(m + bs.DEGREE)
    spans = np.arange(m) if m <= 8 else np.r_[0:2, m - 2 : m]
    u = ((spans[:, None] + _NODES[None, :]) / m).ravel()
    first, vals = bs.basis_values(knots, bs.DEGREE, u)
    assert np.array_equal(first.reshape(-1, 4)[:, 0], spans)
    # vals[(j, i), a] = Σ_p V[i, p] C[j, a, p]  =>  C[j] = (V⁻¹ vals_j)ᵀ
    tables = np.einsum("pi,jia->jap", _VANDER_INV, vals.reshape(len(spans), 4, 4))
    if m <= 8:
        out = tables
    else:
        out = np.empty((m, 4, 4))
        out[:] = UNIFORM
        out[:2], out[m - 2 :] = tables[:2], tables[2:]
    out.setflags(write=False)
    return cast(FloatArray, out)


class MomentFit:
    """Least-squares fits of one demonstration for any N, sharing the per-sample data.

    ``u`` sorted in [0, 1], ``q`` (n, d) samples, ``w`` (n,) weights; the end
    control points are pinned to q_0 and q_n as in appendix B.
    """

    def __init__(self, u: FloatArray, q: FloatArray, w: FloatArray) -> None:
        self.u = np.ascontiguousarray(u, dtype=np.float64)
        self.n, self.d = q.shape
        d = self.d
        self.q0, self.qn = q[0].copy(), q[-1].copy()
        self.qt = np.ascontiguousarray(q.T)  # (d, n): every operation below runs on contiguous rows
        w = np.asarray(w, dtype=np.float64)
        self.w = None if np.all(w == 1.0) else np.ascontiguousarray(w)
        # Rows summed per span: [w, w q_i (d), w τ^p (p = 1..6), w τ^p q_i (p = 1..3, d)].
        # The first 1 + d do not depend on N and are filled once.
        self._fixed = np.empty((1 + d, self.n))
        self._fixed[0] = w
        self._fixed[1:] = self.qt * w[None, :]
        self._buf = np.empty((6 + 3 * d, 0))

    def spans(self, m: int) -> tuple[np.ndarray, np.ndarray]:
        """(τ per sample, first sample of each span (M+1 entries, the last = n))."""
        x = self.u * m
        bounds = np.searchsorted(x, np.arange(m + 1))  # floor(x) >= j  <=>  x >= j, for integer j
        last = bounds[m]  # samples at u = 1 belong to the last span, at τ = 1
        bounds[m] = self.n
        tau = np.subtract(x, np.floor(x), out=np.empty_like(x))
        tau[last:] = x[last:] - (m - 1)
        return tau, bounds

    def normal(self, n: int) -> tuple[FloatArray, FloatArray, FloatArray, np.ndarray]:
        """BᵀWB and BᵀWq over all N+1 control points for N, from the span moments.

        Returns ``(band, rhs, tau, bounds)``: ``band[o, r] = (BᵀWB)[r, r + o]``
        (4, N+1), ``rhs`` (N+1, d), and τ and the span bounds for ``errors``.
        """
        m = n - bs.DEGREE + 1  # spans
        tau, bounds = self.spans(m)
        d = self.d
        nrow = 1 + d + 6 + 3 * d
        sums = np.zeros((nrow, m))
        counts = np.diff(bounds)
        # rows 0..d: w and w q (fixed); then w τ^p (p = 1..6); then w τ^p q_i (p = 1..3)
        pw, rq = 1 + d, 1 + d + 6
        chunks = _span_chunks(bounds)
        longest = max(int(bounds[j1] - bounds[j0]) for j0, j1 in chunks)
        if self._buf.shape[1] < longest:
            self._buf = np.empty((6 + 3 * d, longest))
        for j0, j1 in chunks:
            a, b = int(bounds[j0]), int(bounds[j1])
            if a == b:
                continue
            buf = self._buf[:, : b - a]
            t = tau[a:b]
            if self.w is None:
                buf[0] = t
            else:
                np.multiply(self.w[a:b], t, out=buf[0])
            for p in range(1, 6):
                np.multiply(buf[p - 1], t, out=buf[p])
            for i in range(d):
                for p in range(3):
                    np.multiply(buf[p], self.qt[i, a:b], out=buf[6 + 3 * i + p])
            starts = bounds[j0:j1] - a
            ne = counts[j0:j1] > 0
            if ne.all():
                sums[:pw, j0:j1] = np.add.reduceat(self._fixed[:, a:b], starts, axis=1)
                sums[pw:, j0:j1] = np.add.reduceat(buf, starts, axis=1)
            else:  # reduceat gives an empty segment the next element, not 0
                cols = np.arange(j0, j1)[ne]
                sums[:pw, cols] = np.add.reduceat(self._fixed[:, a:b], starts[ne], axis=1)
                sums[pw:, cols] = np.add.reduceat(buf, starts[ne], axis=1)
        mom = np.concatenate([sums[:1], sums[pw:rq]]).T  # (M, 7): Σ w τ^p
        qmom = np.empty((m, 4, d))  # Σ w τ^p q
        qmom[:, 0] = sums[1:pw].T
        qmom[:, 1:] = sums[rq:].reshape(d, 3, m).transpose(2, 1, 0)
        band, rhs = span_system(mom, qmom)
        return band, rhs, tau, bounds

    def pinned_solve(self, band: FloatArray, rhs: FloatArray) -> FloatArray:
        """Control points (N+1, d) minimising with p_0 = q_0 and p_N = q_n fixed (appendix B).

        ``band``/``rhs`` as from ``normal`` (plus λ times the Gram band for the
        smoothing fit). Raises ``LinAlgError`` when the interior block is not
        positive definite (too few samples for N).
        """
        rhs = pinned_rhs(band, rhs, self.q0, self.qn)
        p = np.empty_like(rhs)
        p[0], p[-1] = self.q0, self.qn
        p[1:-1] = sla.solveh_banded(interior_band(band), rhs[1:-1], lower=False, check_finite=False)
        return p

    def solve(self, n: int) -> tuple[FloatArray, FloatArray, np.ndarray]:
        """The least-squares fit with N+1 control points: ``(P, tau, bounds)``."""
        band, rhs, tau, bounds = self.normal(n)
        return self.pinned_solve(band, rhs), tau, bounds

    def errors(self, p: FloatArray, tau: FloatArray, bounds: np.ndarray, step: int = 1) -> FloatArray:
        """e = s(u*_j) - q_j on every ``step``-th sample, (d, ceil(n/step)), rows contiguous."""
        m = len(bounds) - 1
        c = span_polynomials(m)
        # Power coefficients of s on every span: S[p, i, j] = Σ_a C[j, a, p] P[j + a, i]
        win = np.lib.stride_tricks.sliding_window_view(p, 4, axis=0)  # (M, d, 4)
        coef = np.ascontiguousarray(np.einsum("jap,jda->pdj", c, win))  # (4, d, M)
        counts = np.diff(bounds)
        if step > 1:
            t = tau[::step]
            span_of = np.repeat(np.arange(m), counts)[::step]
            out = np.empty((self.d, len(t)))
            for i in range(self.d):
                _horner(out[i], [coef[k, i][span_of] for k in range(4)], t)
                out[i] -= self.qt[i, ::step]
            return out
        out = np.empty((self.d, self.n))
        for j0, j1 in _span_chunks(bounds):
            a, b = int(bounds[j0]), int(bounds[j1])
            if a == b:
                continue
            t, cnt = tau[a:b], counts[j0:j1]
            for i in range(self.d):
                _horner(out[i, a:b], [np.repeat(coef[k, i, j0:j1], cnt) for k in range(4)], t)
                out[i, a:b] -= self.qt[i, a:b]
        return out


def span_system(mom: FloatArray, qmom: FloatArray) -> tuple[FloatArray, FloatArray]:
    """BᵀWB as ``band[o, r] = (BᵀWB)[r, r + o]`` (4, N+1) and BᵀWq (N+1, d) from each span's moments.

    ``mom[j, p]`` = Σ w τ^p (p <= 6) and ``qmom[j, p]`` = Σ w τ^p q (p <= 3, (d,)) over the samples of span j.
    """
    m, d = qmom.shape[0], qmom.shape[2]
    hank = mom[:, np.arange(4)[:, None] + np.arange(4)[None, :]]  # (M, 4, 4): Σ w τ^(p+r)
    c = span_polynomials(m)
    blocks = c @ hank @ c.transpose(0, 2, 1)  # (M, 4, 4): the span's block of BᵀWB
    rhs_span = c @ qmom  # (M, 4, d): its part of BᵀWq
    band = np.zeros((4, m + 3))
    rhs = np.zeros((m + 3, d))
    for a in range(4):
        rhs[a : a + m] += rhs_span[:, a]
        for o in range(4 - a):
            band[o, a : a + m] += blocks[:, a, a + o]
    return band, rhs


def pinned_rhs(band: FloatArray, rhs: FloatArray, q0: FloatArray, qn: FloatArray) -> FloatArray:
    """``rhs`` with the fixed end control points' columns (0 and N) moved over (a copy)."""
    n = band.shape[1] - 1
    rhs = rhs.copy()
    for o in range(1, 4):
        rhs[o] -= band[o, 0] * q0
        rhs[n - o] -= band[o, n - o] * qn
    return rhs


def _span_chunks(bounds: np.ndarray) -> list[tuple[int, int]]:
    """Runs of whole spans [j0, j1) of about ``CHUNK`` samples (one span may hold more)."""
    m, n = len(bounds) - 1, int(bounds[-1])
    edges = np.unique(np.r_[0, np.searchsorted(bounds, np.arange(CHUNK, n, CHUNK)), m])
    return list(zip(edges[:-1].tolist(), edges[1:].tolist(), strict=True))


def _horner(out: FloatArray, c: list[FloatArray], t: FloatArray) -> None:
    """out = c0 + c1 t + c2 t² + c3 t³, in place."""
    np.multiply(c[3], t, out=out)
    out += c[2]
    out *= t
    out += c[1]
    out *= t
    out += c[0]


def interior_band(band: FloatArray) -> FloatArray:
    """The interior rows/columns 1..N-1 of ``band`` in solveh_banded's upper form."""
    ni = band.shape[1] - 2
    ab = np.zeros((4, ni))  # ab[3 - o, j] = H[j - o, j]
    for o in range(4):
        if ni - o > 0:
            ab[3 - o, o:] = band[o, 1 : 1 + ni - o]
    return ab


def band_matrix(ab: FloatArray) -> sp.csc_matrix:
    """The symmetric sparse matrix of an upper-form band ``ab`` (4, n)."""
    ni = ab.shape[1]
    offs = [o for o in range(4) if ni - o > 0]
    diags: list[Any] = [ab[3 - o, o:] for o in offs]  # scipy-stubs types diags' bands narrower than numpy arrays
    return sp.csc_matrix(sp.diags(diags[:0:-1] + diags, [-o for o in offs[:0:-1]] + offs, shape=(ni, ni)))


@functools.lru_cache(maxsize=16)
def gram_band_uniform(n: int) -> FloatArray:
    """``gram_band`` of ∫₀¹ B''_i B''_k du on the clamped uniform knots of N, in closed form.

    On span j, B''_{j+a} = M² (2 C[j,a,2] + 6 C[j,a,3] τ) with du = dτ/M, so
    each span's block is a 2x2 moment form of the linear pieces; O(N), no
    quadrature. Agrees with ``spline.gram_second_derivative`` to rounding.
    ``band[o, r] = G[r, r + o]`` over all N+1 control points, (4, N+1).
    """
    m = n - bs.DEGREE + 1
    c = span_polynomials(m)
    alpha, beta = 2.0 * m * m * c[:, :, 2], 6.0 * m * m * c[:, :, 3]  # (M, 4)
    blocks = (
        alpha[:, :, None] * alpha[:, None, :]
        + 0.5 * (alpha[:, :, None] * beta[:, None, :] + beta[:, :, None] * alpha[:, None, :])
        + beta[:, :, None] * beta[:, None, :] / 3.0
    ) / m
    band = np.zeros((4, m + 3))
    for a in range(4):
        for o in range(4 - a):
            band[o, a : a + m] += blocks[:, a, a + o]
    band.setflags(write=False)
    return band


def band_quadratic(band: FloatArray, p: FloatArray) -> float:
    """tr(Pᵀ H P) for the symmetric H with ``band[o, r] = H[r, r + o]``; P (N+1, d)."""
    total = float(np.einsum("r,rd,rd->", band[0], p, p))
    for o in range(1, 4):
        if len(p) > o:
            total += 2.0 * float(np.einsum("r,rd,rd->", band[o, : len(p) - o], p[:-o], p[o:]))
    return total
