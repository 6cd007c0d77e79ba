"""Least-squares fits for any N in O(N) each, from prefix sums of the samples' moments.

``lsq.MomentFit`` builds each N's normal equations in a few passes over all n
samples: the per-span moments Σ w τ^p and Σ w τ^p q depend on N through
τ = u·M - j. Here the samples are cut once into K blocks of equal width in u
and every block's moments about its own centre, y = u·K - b - ½ in [-½, ½],
are summed as running (prefix) sums. A span of any N is then a run of whole
blocks plus a part of a block at each end, and a part is the difference of
two prefix sums of the same block. Moments in y turn into moments in τ
exactly, through τ = (M/K)·y + s (s the block centre in the span's
coordinate) and the binomial expansion, so one N costs O(K + M) arithmetic
and no pass over the samples. Every term of the expansion is at most
(1 + M/K)^p, so with M <= K the rounding stays within 64 times that of a
direct sum; a caller may ask for ``stretch`` times that reach (the N search
asks for 2: terms up to 5^6 times a moment, and the fits still within 1e-12
of q's size of MomentFit's, tests/engine/test_prefix_tree.py, a thousand
times below what the search tells apart), and the first build is as coarse
as that allows, since every fit costs a piece per block.
The blocks are rebuilt (one O(n) pass) with K = 4M to 8M when M outgrows
them. With thousands of blocks a small M's span meets
hundreds of them; their totals are then kept in a tree of aligned runs of
2^L blocks (each about its own centre, built in O(K)), so a span costs its
two end pieces and O(log K) runs.

The fit is the same least-squares fit as ``MomentFit``'s to rounding; the N
search uses it to rule out N and decides every feasible N on
``MomentFit`` itself (``emgpost.engine.screen``).

The prefix sums, the fits, their errors at samples, span moments and the windows of ``engine.local`` run in a
compiled loop (``prefixkernel.c``) where setup.py could build it: the numpy code here is the path of an install
without a C compiler, and what the compiled loop is tested against (tests/engine/test_prefix_kernel.py).
"""

from __future__ import annotations

from dataclasses import dataclass
from math import comb
from types import ModuleType
from typing import Protocol

import numpy as np
import scipy.sparse as sp

from emgpost import spline as bs
from emgpost.engine import lsq
from emgpost.types import FloatArray

kernel: ModuleType | None  # the compiled fit loop (setup.py builds it where a C compiler is found); else numpy's
try:
    from emgpost.engine import prefixkernel as kernel
except ImportError:  # pragma: no cover - an install without a C compiler
    kernel = None

# Spans per block at most: the expansion's terms are at most (1 + SPANS_PER_BLOCK)^6 = 729 times the moment they
# add to, which keeps the fit within about 1e-12 of q's size of MomentFit's. Beyond it the blocks are rebuilt
# with GROWTH times fewer spans per block, so N can grow that much before the next O(n) build.
SPANS_PER_BLOCK = 2
GROWTH = 8
# With this many blocks or more, whole blocks inside a span are summed as aligned runs of 2^L blocks (a tree of
# their totals, O(K) to build): a span then costs O(log K) pieces instead of one per block. Fewer blocks are
# cheap enough one by one (the paper's demonstrations up to a few minutes build fewer), and so are spans of a
# few blocks each: the tree is used where a batch's spans meet more than TREE_GAIN blocks on average. (It sums
# in another order: the fits move by rounding, and the margins the search reports for infeasible N with them.)
TREE_MIN_K = 1024
TREE_GAIN = 8
# The first build's blocks: about this many samples each (the paper's demonstrations need N near n/300).
SAMPLES_PER_BLOCK = 512
_P = np.arange(7)
# BINOM[p, i] = C(p, i) for i <= p, else 0
BINOM = np.array([[comb(p, i) if i <= p else 0 for i in range(7)] for p in range(7)], dtype=np.float64)


def span_tables(ms: np.ndarray) -> FloatArray:
    """``lsq.span_polynomials`` of every M in ``ms``, concatenated, (ΣM, 4, 4).

    Beyond 8 spans only the two at each end differ from the uniform cubic, and in τ they do not depend on M.
    """
    out = np.empty((int(ms.sum()), 4, 4))
    out[:] = lsq.UNIFORM
    ends = lsq.span_polynomials(9)
    start = 0
    for m in ms.tolist():
        if m <= 8:
            out[start : start + m] = lsq.span_polynomials(m)
        else:
            out[start : start + 2], out[start + m - 2 : start + m] = ends[:2], ends[7:]
        start += m
    return out


def _uniform_gram() -> FloatArray:
    """G[a, b, k] with Σ_(p+r=k) U[a, p] U[b, r] for the uniform cubics U: a span's BᵀWB block from its moments."""
    u = lsq.UNIFORM
    g = np.zeros((4, 4, 7))
    for p in range(4):
        for r in range(4):
            g[:, :, p + r] += np.outer(u[:, p], u[:, r])
    return g


_UNIFORM_GRAM = _uniform_gram()


def _end_spans(ms: np.ndarray) -> np.ndarray:
    """Which spans of the concatenation are not uniform: every span of an M <= 8, else two at each end."""
    local = np.arange(int(ms.sum())) - np.repeat(np.cumsum(ms) - ms, ms)
    m_of = np.repeat(ms, ms)
    out: np.ndarray = (m_of <= 8) | (local < 2) | (local >= m_of - 2)
    return out


# A uniform span's block of BᵀWB, flattened, is its moments Σ w τ^k (k <= 6) times this (7, 16) map: the sum of
# U[a, p] U[b, r] over p + r = k, for the uniform cubics U
_UNIFORM_GRAM_FLAT = _UNIFORM_GRAM.transpose(2, 0, 1).reshape(7, 16)


KERNEL_MAX_AXES = 8  # the compiled loop's fixed scratch; more axes take the numpy path
# what the compiled loop reads its basis from: span_polynomials(m) for m = 1..9, then the uniform cubics and their
# moment-to-block map
_KERNEL_BASIS = np.concatenate(
    [*(lsq.span_polynomials(m).ravel() for m in range(1, 10)), lsq.UNIFORM.ravel(), _UNIFORM_GRAM_FLAT.ravel()]
)

ROWS_PER_PRODUCT = 2048  # a thin product of more rows than this goes to BLAS's threads, 10-100 times slower here


def _times(a: FloatArray, b: FloatArray) -> FloatArray:
    """a @ b for a tall thin ``a`` (rows, k) and a small ``b`` (k, m), a few thousand rows at a time."""
    out = np.empty((a.shape[0], b.shape[1]))
    for start in range(0, a.shape[0], ROWS_PER_PRODUCT):
        np.matmul(a[start : start + ROWS_PER_PRODUCT], b, out=out[start : start + ROWS_PER_PRODUCT])
    return out


def full_span_blocks(
    mom: FloatArray, qmom: FloatArray, c: FloatArray, ends: np.ndarray | None = None
) -> tuple[FloatArray, FloatArray]:
    """Each span's block of BᵀWB ((S, 4, 4)) and part of BᵀWq ((S, 4, d)) from its moments, in two products.

    Interior spans share the uniform cubics: their blocks are fixed linear maps of the moments; the spans
    ``ends`` (all, for None) are worked out from their own cubics ``c`` (one table per entry of ``ends``).
    """
    blocks = _times(mom, _UNIFORM_GRAM_FLAT).reshape(-1, 4, 4)
    s, d = qmom.shape[0], qmom.shape[2]
    rhs_span = _times(qmom.transpose(0, 2, 1).reshape(s * d, 4), lsq.UNIFORM.T).reshape(s, d, 4).transpose(0, 2, 1)
    sel = slice(None) if ends is None else ends
    hank = mom[sel][:, np.arange(4)[:, None] + np.arange(4)[None, :]]
    blocks[sel] = c @ hank @ c.transpose(0, 2, 1)
    rhs_span[sel] = c @ qmom[sel]
    return blocks, rhs_span


class WindowEdges(Protocol):
    """What a window needs of the demonstration beyond the prefix sums (``engine.local.LocalCheck`` holds it)."""

    c0: FloatArray  # running sums of w, (n + 1,)
    c1: FloatArray  # of w (q - centre), (d, n + 1)
    c2: FloatArray  # of w |q - centre|², (n + 1,)
    centre: FloatArray  # (d,)
    root_e: float  # √J1 of the straight line between the pinned ends


class PrefixMoments:
    """Least-squares fits of one demonstration for any N from block prefix sums (O(N) per N).

    ``u`` sorted in [0, 1], ``q`` (n, d), ``w`` (n,); the end control points are
    pinned to q_0 and q_n as in ``lsq.MomentFit``.
    """

    def __init__(self, u: FloatArray, q: FloatArray, w: FloatArray, *, compiled: bool = True) -> None:
        self.u = np.ascontiguousarray(u, dtype=np.float64)
        self.n, self.d = q.shape
        # the compiled fit loop where it is built (False: numpy's, which it agrees with to rounding)
        self.compiled = compiled and kernel is not None and self.d <= KERNEL_MAX_AXES
        self.q0, self.qn = q[0].copy(), q[-1].copy()
        self.qt = np.ascontiguousarray(q.T)
        self.w = np.ascontiguousarray(w, dtype=np.float64)
        self.k = 0  # blocks of the prefix sums built so far (0: none)
        self._starts = np.empty(0, dtype=np.intp)  # first sample of each block, and n
        self._block = np.empty(0, dtype=np.intp)  # each sample's block
        self._pre = np.empty((0, 0))
        self._tree: FloatArray | None = None  # totals of aligned runs of 2^L blocks (``_block_tree``)
        self._tree_offsets: np.ndarray | None = None

    def _build(self, k: int) -> None:
        """Prefix sums in each of K blocks of [w y^p (p <= 6), w y^p q_i (p <= 3, then axis i)].

        ``_pre`` holds, per block b, a zero row and then the sums up to each of its samples: sample i's in
        row i + b + 1, so the sum over samples [lo, hi) of block b is ``_pre[hi + b] - _pre[lo + b]``. (Rows,
        not columns: gathering whole rows is an order of magnitude faster than gathering columns.)
        """
        n, d, rows = self.n, self.d, 7 + 4 * self.d
        starts = np.r_[np.searchsorted(self.u, np.arange(k) / k), n]  # equal for empty blocks
        block = np.repeat(np.arange(k), np.diff(starts))
        if self.compiled:
            assert kernel is not None
            pre = np.empty((n + k, rows))
            kernel.build(self.u, self.w, self.qt, starts, k, pre)  # zero rows exactly zero: the same differences
            self._built(k, starts, block, pre)
            return
        pre = np.zeros((n + k, rows))
        # whole blocks of about lsq.CHUNK samples at a time, so the temporaries stay small
        edges = np.unique(np.r_[0, np.searchsorted(starts, np.arange(lsq.CHUNK, n, lsq.CHUNK)), k])
        for b0, b1 in zip(edges[:-1].tolist(), edges[1:].tolist(), strict=True):
            a, z = int(starts[b0]), int(starts[b1])
            if a == z:
                continue
            y = self.u[a:z] * k - (block[a:z] + 0.5)
            vals = np.empty((rows, z - a))
            np.copyto(vals[0], self.w[a:z])
            for p in range(1, 7):
                np.multiply(vals[p - 1], y, out=vals[p])
            for p in range(4):
                np.multiply(vals[p], self.qt[:, a:z], out=vals[7 + d * p : 7 + d * (p + 1)])
            # Each block's first sample takes away the previous block's total: the running sum restarts at
            # (about) zero in every block, so a difference of two sums in one block loses no digits to the
            # blocks before it. What is left of the restart is that block's zero row.
            first = np.unique(starts[b0:b1]) - a
            first = first[first < z - a]
            totals = np.add.reduceat(vals, first, axis=1)
            vals[:, first[1:]] -= totals[:, :-1]
            np.cumsum(vals, axis=1, out=vals)
            zero = np.zeros((rows, len(first)))
            zero[:, 1:] = vals[:, first[1:] - 1] - totals[:, :-1]
            ends = np.r_[first[1:], z - a]
            for i, (lo, hi) in enumerate(zip(first.tolist(), ends.tolist(), strict=True)):
                b = int(block[a + lo])
                pre[a + lo + b] = zero[:, i]
                pre[a + lo + b + 1 : a + hi + b + 1] = vals[:, lo:hi].T
        self._built(k, starts, block, pre)

    def _built(self, k: int, starts: np.ndarray, block: np.ndarray, pre: FloatArray) -> None:
        self.k, self._starts, self._block, self._pre = k, starts, block, pre
        self._tree = self._tree_offsets = None
        if not self.compiled and k >= TREE_MIN_K and k & (k - 1) == 0:  # the compiled loop sums blocks one by one
            self._tree, self._tree_offsets = _block_tree(
                pre[starts[1:] + np.arange(k)] - pre[starts[:-1] + np.arange(k)], self.d
            )

    @property
    def reach(self) -> int:
        """The largest M the blocks built so far serve (before any build: the first build's)."""
        k = self.k or 1 << max(0, (self.n // SAMPLES_PER_BLOCK - 1).bit_length())
        return SPANS_PER_BLOCK * k

    def bounds(self, ms: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Span bounds of every M in ``ms``, concatenated: (first sample of each span and n per M, M of each entry).

        ``MomentFit``'s bounds: the first sample with u·M >= j, for j = 0..M (the last is n).
        """
        m_of = np.repeat(ms, ms + 1)
        j = np.arange(len(m_of)) - np.repeat(np.cumsum(ms + 1) - (ms + 1), ms + 1)
        return self.starts(m_of, j), m_of

    def starts(self, m_of: np.ndarray, j: np.ndarray) -> np.ndarray:
        """The first sample with u·M >= j of each (M, j), 0 <= j <= M (n for j = M): ``MomentFit``'s span bounds."""
        jf = j.astype(np.float64)
        b = np.searchsorted(self.u, jf / m_of)
        # j/M is rounded: move each bound to where u·M itself crosses j, as MomentFit's floor(u·M) does
        for _ in range(2):
            down = (b > 0) & (self.u[np.maximum(b - 1, 0)] * m_of >= jf)
            up = (b < self.n) & (self.u[np.minimum(b, self.n - 1)] * m_of < jf)
            if not (down.any() or up.any()):
                break
            b = b - down + up
        b[j == m_of] = self.n
        out: np.ndarray = b
        return out

    def ensure(self, top: int, stretch: int = 1) -> None:
        """Blocks fine enough for M up to ``top`` (``stretch`` times the reach allowed), rebuilt if not."""
        if self.k == 0 or top > stretch * self.reach:
            k = GROWTH * top // SPANS_PER_BLOCK
            if self.k == 0:  # every later fit costs a piece per block: take ``stretch`` at its word
                k = top // (SPANS_PER_BLOCK * stretch)
                if top // SPANS_PER_BLOCK >= TREE_MIN_K:
                    k = max(TREE_MIN_K, k)
                k = max(self.n // SAMPLES_PER_BLOCK, k)
            self._build(min(1 << max(0, (k - 1).bit_length()), 1 << max(0, self.n.bit_length())))

    def span_moments(self, ms: np.ndarray, stretch: int = 1) -> tuple[FloatArray, FloatArray]:
        """Σ w τ^p (p <= 6) and Σ w τ^p q (p <= 3) per span of every M in ``ms``: (ΣM, 7) and (ΣM, 4, d).

        The spans of the first M come first, then those of the next, and so on.
        """
        self.ensure(int(ms.max()), stretch)
        bounds, _ = self.bounds(ms)
        total = int(ms.sum())
        which = np.repeat(np.arange(len(ms)), ms)  # each span's M
        at = np.arange(total) + which  # each span's first bound in ``bounds``
        per = np.cumsum(ms) - ms
        return self.moments(bounds[at], bounds[at + 1], ms[which], np.arange(total) - per[which])

    def moments(
        self, a: np.ndarray, z: np.ndarray, m_of: np.ndarray, j_of: np.ndarray
    ) -> tuple[FloatArray, FloatArray]:
        """``span_moments`` of the spans j_of of M m_of holding the samples [a, z) each (blocks built for them)."""
        if self.compiled:
            assert kernel is not None
            mom, qmom = np.empty((len(a), 7)), np.empty((len(a), 4, self.d))
            a, z, m_of, j_of = (np.ascontiguousarray(x, dtype=np.intp) for x in (a, z, m_of, j_of))
            kernel.moments(self._pre, self._starts, self._block, self.u, self.q0, a, z, m_of, j_of, self.k, mom, qmom)
            return mom, qmom
        k, d = self.k, self.d
        total = len(a)
        spans = np.flatnonzero(z > a)
        a, z = a[spans], z[spans]
        b0 = self._block[a]
        count = self._block[z - 1] - b0 + 1
        if self._tree is not None and int(count.sum()) > TREE_GAIN * len(spans):
            gathered, owner, s, width = self._tree_pieces(a, z, m_of[spans], j_of[spans])
        else:
            # Each non-empty span is cut at the block starts inside it: one piece per block it meets.
            first = np.cumsum(count) - count
            owner = np.repeat(np.arange(len(spans)), count)
            blk = b0[owner] + np.arange(len(owner)) - first[owner]
            lo = np.maximum(self._starts[blk], a[owner])
            hi = np.minimum(self._starts[blk + 1], z[owner])
            gathered = np.take(self._pre, hi + blk, axis=0)
            gathered -= np.take(self._pre, lo + blk, axis=0)
            # τ = r (y + s) on the piece's block, r = M/K: Σ w (y + s)^p from the Σ w y^i by the Pascal
            # recurrence v_k <- s v_k + v_(k+1) (its row 0 after p steps), and the factor r^p once per span below.
            span_of = spans[owner]
            s = (blk + 0.5) - j_of[span_of] * (k / m_of[span_of])
            width = None
        piece = np.ascontiguousarray(gathered.T)  # (rows, pieces): Σ w y^p, Σ w y^p q
        v, qv = piece[:7], piece[7:].reshape(4, d, -1)
        shifted = np.empty((len(s), 7 + 4 * d))  # (pieces, rows), as the sum below takes them
        buf = np.empty((6 + 3 * d, len(s)))  # scratch: no temporaries in the loop
        vbuf, qbuf = buf[:6], buf[6:].reshape(3, d, -1)
        shifted[:, 0], shifted[:, 7 : 7 + d] = v[0], qv[0].T
        for p in range(1, 7):
            np.multiply(v[: 7 - p], s, out=vbuf[: 7 - p])
            np.add(vbuf[: 7 - p], v[1 : 8 - p], out=v[: 7 - p])
            shifted[:, p] = v[0]
            if p < 4:
                np.multiply(qv[: 4 - p], s, out=qbuf[: 4 - p])
                np.add(qbuf[: 4 - p], qv[1 : 5 - p], out=qv[: 4 - p])
                shifted[:, 7 + d * p : 7 + d * (p + 1)] = qv[0].T
        if width is not None:  # a tree node W blocks wide: τ = r W (y + s) in its own y
            shifted[:, :7] *= width[:, None] ** _P[None, :]
            shifted[:, 7:] *= np.repeat(width[:, None] ** _P[None, :4], d, axis=1)
        # the pieces of each span are consecutive: their sum is one sparse product
        count = np.bincount(owner, minlength=len(spans))
        add = sp.csr_matrix(
            (np.ones(len(s)), np.arange(len(s)), np.r_[0, np.cumsum(count)]), shape=(len(spans), len(s))
        )
        sums = np.asarray(add @ shifted)  # (spans, rows)
        rp = (m_of[spans] / k)[:, None] ** np.arange(7)[None, :]  # r^p of each span's M
        mom = np.zeros((total, 7))
        qmom = np.zeros((total, 4, d))
        mom[spans] = sums[:, :7] * rp
        qmom[spans] = sums[:, 7:].reshape(-1, 4, d) * rp[:, :4, None]
        return mom, qmom

    def _tree_pieces(
        self, a: np.ndarray, z: np.ndarray, m_of: np.ndarray, j_of: np.ndarray
    ) -> tuple[FloatArray, np.ndarray, FloatArray, FloatArray]:
        """``moments``' pieces with the tree: each span's parts of its end blocks, and its whole blocks between as
        O(log K) aligned runs. Rows (pieces, rows) about each piece's centre, its span, shift s and width in blocks.
        """
        assert self._tree is not None and self._tree_offsets is not None
        k = self.k
        b0, b1 = self._block[a], self._block[z - 1]
        two = b1 > b0
        ends_span = np.r_[np.arange(len(a)), np.flatnonzero(two)]
        ends_blk = np.r_[b0, b1[two]]
        lo = np.maximum(self._starts[ends_blk], a[ends_span])
        hi = np.minimum(self._starts[ends_blk + 1], z[ends_span])
        rows = [np.take(self._pre, hi + ends_blk, axis=0) - np.take(self._pre, lo + ends_blk, axis=0)]
        owner, centre, width = [ends_span], [ends_blk + 0.5], [np.ones(len(ends_span))]
        # the whole blocks b0 + 1 .. b1 - 1: the largest aligned run at the front, until none is left
        run_span = np.flatnonzero(b1 - b0 > 1)
        at, stop = b0[run_span] + 1, b1[run_span]
        while len(run_span):  # at >= 1: its lowest set bit is the widest run aligned there
            level = np.minimum(np.frexp(at & -at)[1] - 1, np.frexp(stop - at)[1] - 1)
            idx = at >> level
            rows.append(self._tree[self._tree_offsets[level] + idx])
            wide = (1 << level).astype(np.float64)
            owner.append(run_span)
            centre.append((idx + 0.5) * wide)
            width.append(wide)
            at = at + (1 << level)
            left = at < stop
            run_span, at, stop = run_span[left], at[left], stop[left]
        own = np.concatenate(owner)
        order = np.argsort(own, kind="stable")
        own = own[order]
        w = np.concatenate(width)[order]
        # τ = (M/K)(x - j K/M) in blocks x from 0; a piece's own y is (x - centre)/W: τ = (M/K) W (y + s)
        s = (np.concatenate(centre)[order] - j_of[own] * (k / m_of[own])) / w
        return np.concatenate(rows)[order], own, s, w

    def solve(self, ns: np.ndarray, stretch: int = 1) -> Fits:
        """The least-squares fits of every N in ``ns`` (each at least 3) with the ends pinned, in one banded solve.

        The interior systems of all N are the diagonal blocks of one banded matrix. Where one of them is
        not positive definite each N is solved on its own, and that one gets ``cond`` inf.
        """
        ns = np.asarray(ns, dtype=np.intp)
        ms = ns - bs.DEGREE + 1
        if self.compiled:
            return self._compiled_solve(ns, ms, stretch)
        mom, qmom = self.span_moments(ms, stretch)
        c = span_tables(ms)
        width = ns + 1
        off = np.cumsum(width) - width  # each N's first control point in the concatenation
        span_off = np.cumsum(ms) - ms
        ends = np.flatnonzero(_end_spans(ms))
        blocks, rhs_span = full_span_blocks(mom, qmom, c[ends], ends)
        which = np.repeat(np.arange(len(ns)), ms)
        col = off[which] + np.arange(len(which)) - span_off[which]  # each span's first control point
        size = int(width.sum())
        at = (col[None, :] + np.arange(4)[:, None]).ravel()  # column of (a, span), a-major
        band = np.empty((4, size))
        for o in range(4):
            sel = at[: (4 - o) * len(col)]
            band[o] = np.bincount(sel, weights=blocks[:, np.arange(4 - o), np.arange(o, 4)].T.ravel(), minlength=size)
        rhs = np.empty((size, self.d))
        for i in range(self.d):
            rhs[:, i] = np.bincount(at, weights=rhs_span[:, :, i].T.ravel(), minlength=size)
        for o in range(1, 4):  # move each N's columns 0 and N to the right-hand side
            rhs[off + o] -= band[o, off][:, None] * self.q0
            rhs[off + ns - o] -= band[o, off + ns - o][:, None] * self.qn
        p = np.empty((int(width.sum()), self.d))
        p[off], p[off + ns] = self.q0, self.qn
        cond = _interior_solve(band, rhs, p, off, ns)
        return Fits(ns=ns, p=p, off=off, span_off=span_off, c=c, cond=cond)

    def _compiled_solve(self, ns: np.ndarray, ms: np.ndarray, stretch: int) -> Fits:
        """``solve`` through the compiled loop: each N's span moments, banded system and Cholesky solve in one pass."""
        assert kernel is not None
        self.ensure(int(ms.max()), stretch)
        width = ns + 1
        p = np.empty((int(width.sum()), self.d))
        cond = np.empty(len(ns))
        kernel.fit_batch(
            self._pre, self._starts, self._block, self.u, self.q0, self.qn, ns, _KERNEL_BASIS, self.k, p, cond,
        )  # fmt: skip
        return Fits(ns=ns, p=p, off=np.cumsum(width) - width, span_off=np.cumsum(ms) - ms, c=span_tables(ms), cond=cond)

    def windows(
        self, ns: np.ndarray, js: np.ndarray, edges: WindowEdges, stretch: int = 1
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``engine.local``'s window fits through the compiled loop, for the pairs (N, sample j): the error at j
        (d, P), the bound of the edges' pull on it (P,) and each window system's condition bound (P,)."""
        assert kernel is not None
        ns, js = np.ascontiguousarray(ns, dtype=np.intp), np.ascontiguousarray(js, dtype=np.intp)
        self.ensure(int(ns.max()) - bs.DEGREE + 1, stretch)
        e, err, cond = np.empty((self.d, len(ns))), np.empty(len(ns)), np.empty(len(ns))
        kernel.windows(
            self._pre, self._starts, self._block, self.u, self.q0, self.qn, _KERNEL_BASIS, self.k,
            self.qt, edges.c0, edges.c1, edges.c2, edges.centre, edges.root_e, ns, js, e, err, cond,
        )  # fmt: skip
        return e, err, cond

    def errors(self, fits: Fits, idx: np.ndarray) -> FloatArray:
        """e = s(u*_j) - q_j of each fit at the samples ``idx``, (len(fits.ns), d, len(idx)).

        Evaluated per span as ``MomentFit.errors`` does: span floor(u·M) (the last one for u = 1), τ = u·M - span.
        """
        if self.compiled:
            assert kernel is not None
            got = np.empty((self.d, len(fits.ns), len(idx)))
            kernel.errors(self.u, self.qt, fits.p, fits.off, fits.ns, _KERNEL_BASIS, np.asarray(idx, np.intp), got)
            return got.transpose(1, 0, 2)
        ms = (fits.ns - bs.DEGREE + 1)[:, None]
        x = self.u[idx][None, :] * ms
        span = np.minimum(np.floor(x).astype(np.intp), ms - 1)
        tau = x - span
        coef = fits.power_rows()[:, :, span + fits.span_off[:, None]]  # (4, d, B, k)
        out = coef[3] * tau
        for power in (2, 1, 0):
            out += coef[power]
            if power:
                out *= tau
        out -= self.qt[:, None, idx]
        res: FloatArray = out.transpose(1, 0, 2)  # (d, B, k) underneath: the batch's samples side by side per axis
        return res


def _shift_matrix(c: float, d: int) -> FloatArray:
    """The map of a child's rows (moments in its y) to its parent's, twice as wide, whose y is (y + c) / 2."""
    one = np.array([[comb(p, i) * c ** (p - i) / 2.0**p if i <= p else 0.0 for i in range(7)] for p in range(7)])
    out = np.zeros((7 + 4 * d, 7 + 4 * d))
    out[:7, :7] = one
    out[7:, 7:] = np.kron(one[:4, :4], np.eye(d))
    return out


def _block_tree(totals: FloatArray, d: int) -> tuple[FloatArray, np.ndarray]:
    """Totals of every aligned run of 2^L of the K blocks (K a power of two) about its own centre, level by level.

    Level 0 is the blocks' own totals; a run's is its two halves' moved to its centre (O(K) in all). Each term
    of the move is at most 1/2^p of the moment it adds to, so no digits are lost.
    """
    left, right = _shift_matrix(-0.5, d).T, _shift_matrix(0.5, d).T
    levels = [totals]
    while len(levels[-1]) > 1:
        lv = levels[-1]
        levels.append(lv[0::2] @ left + lv[1::2] @ right)
    offsets = np.cumsum([0, *(len(lv) for lv in levels[:-1])])
    return np.concatenate(levels), offsets


def _interior_solve(band: FloatArray, rhs: FloatArray, p: FloatArray, off: np.ndarray, ns: np.ndarray) -> FloatArray:
    """Fill the interior control points of every N into ``p``; a lower bound of each block's condition number.

    The interior systems are the diagonal blocks of one banded matrix, factored at once; where one is not
    positive definite each N is solved on its own and that one is left unfilled, with condition inf.
    """
    inner = ns - 1
    first = np.repeat(off + 1, inner)
    icol = first + np.arange(int(inner.sum())) - np.repeat(np.cumsum(inner) - inner, inner)
    ab = np.empty((4, len(icol)))  # upper form: ab[3 - o, j] = H[j - o, j]
    for o in range(4):
        ab[3 - o] = band[o, icol - o]
        ab[3 - o, icol - first < o] = 0.0  # no coupling between one N's block and the next
    seg = np.cumsum(inner) - inner
    try:
        chol = bs.cholesky_banded(ab)
    except np.linalg.LinAlgError:
        cond = np.full(len(ns), np.inf)
        for i in range(len(ns)):
            part = slice(int(seg[i]), int(seg[i] + inner[i]))
            try:
                one = bs.cholesky_banded(ab[:, part])
            except np.linalg.LinAlgError:
                continue
            p[icol[part]] = bs.cho_solve_banded(one, rhs[icol[part]])
            piv = np.abs(one[-1])
            cond[i] = (piv.max() / piv.min()) ** 2
        return cond
    p[icol] = bs.cho_solve_banded(chol, rhs[icol])
    piv = np.abs(chol[-1])
    out: FloatArray = (np.maximum.reduceat(piv, seg) / np.minimum.reduceat(piv, seg)) ** 2
    return out


@dataclass(frozen=True, slots=True, eq=False)
class Fits:
    """Least-squares fits of several N, concatenated (``PrefixMoments.solve``)."""

    ns: np.ndarray  # the N, (B,)
    p: FloatArray  # control points of every N, (Σ(N+1), d)
    off: np.ndarray  # the first row of each N's in ``p``
    span_off: np.ndarray  # the first span of each N's in ``c``
    c: FloatArray  # each span's basis cubics (lsq.span_polynomials), (Σ(N-2), 4, 4)
    cond: FloatArray  # a lower bound of each interior block's condition number; inf: not positive definite
    _power: FloatArray | None = None
    _rows: FloatArray | None = None
    _whole: Fits | None = None  # the batch a fit of ``one`` belongs to: its spans are numbered in the batch's

    def power(self) -> FloatArray:
        """Each span's fit as a cubic in τ: ``[span, power, axis]``, (ΣM, 4, d); worked out once."""
        if self._whole is not None:
            return self._whole.power()
        if self._power is None:
            which = np.repeat(np.arange(len(self.ns)), self.ns - bs.DEGREE + 1)
            first = self.off[which] + np.arange(len(which)) - self.span_off[which]  # each span's first control point
            win = self.p[first[:, None] + np.arange(4)[None, :]]  # (ΣM, 4 [a], d)
            s, d = win.shape[0], win.shape[2]
            # interior spans share the uniform cubics: one (ΣM·d, 4) @ (4, 4) product; the end spans on their own
            out = _times(win.transpose(0, 2, 1).reshape(s * d, 4), lsq.UNIFORM).reshape(s, d, 4).transpose(0, 2, 1)
            ends = np.flatnonzero(_end_spans(self.ns - bs.DEGREE + 1))
            out[ends] = self.c[ends].transpose(0, 2, 1) @ win[ends]
            object.__setattr__(self, "_power", out)
        assert self._power is not None
        return self._power

    def power_rows(self) -> FloatArray:
        """``power`` as ``[power, axis, span]`` (4, d, ΣM), contiguous: what evaluating at many samples gathers from."""
        if self._whole is not None:
            return self._whole.power_rows()
        if self._rows is None:
            object.__setattr__(self, "_rows", np.ascontiguousarray(self.power().transpose(1, 2, 0)))
        assert self._rows is not None
        return self._rows

    def of(self, i: int) -> FloatArray:
        """The control points (N+1, d) of the i-th N."""
        return self.p[int(self.off[i]) : int(self.off[i] + self.ns[i] + 1)]

    def some(self, which: np.ndarray | slice) -> Fits:
        """The fits ``which`` (indices into ``ns``) of the batch, sharing its control points and coefficients."""
        return Fits(
            ns=self.ns[which],
            p=self.p,
            off=self.off[which],
            span_off=self.span_off[which],
            c=self.c,
            cond=self.cond[which],
            _whole=self._whole or self,  # the batch's coefficients, worked out only if asked for
        )

    def one(self, i: int) -> Fits:
        """The i-th fit alone."""
        return self.some(slice(i, i + 1))
