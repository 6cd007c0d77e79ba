"""Each demonstrated sample's own constraint, evaluated at any point a program path puts there.

The fit is held to the constraint rows of the job's set (box, ball,
cylinder, or a third party's), per sample and in that sample's own frame,
against the demonstrated sample q_j. A robot program is held to the same
rows: for sample j and a point p of the controller path, the margin is that
of e = p - q_j in the exact rows (before the fit's safety shrink and before
any inscribed polytope), computed plainly from h - G e as
:mod:`emgpost.engine.verify` does. A margin >= 0 means p lies in sample j's
tolerance region; the rows are orthonormal, so a margin is a distance in
the units of q (metres, radians).

The rows are stored over every sample, sample-minor ((d, m, n) and (m, n),
zero where a block has no row for a sample), so the reduction's checks of a
run of consecutive samples read slices, not gathered copies.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from emgpost.types import ConeBlock, FloatArray, IntArray

if TYPE_CHECKING:  # annotations only: numpy.typing is not imported when the exporters register
    import numpy.typing as npt


@dataclass(frozen=True, eq=False, slots=True)
class _Rows:
    kind: str
    has: np.ndarray  # (n,) bool: the block constrains sample j
    gt: FloatArray  # (d, m, n), or (d, m, 1) when every sample has the same rows
    ht: FloatArray  # (m, n)
    pairs: bool  # nonneg rows k and k + m/2 are g and -g with the same h (a slab: |g e| <= h)

    def at(self, j: IntArray | slice) -> tuple[npt.NDArray[np.bool_], FloatArray, FloatArray] | None:
        """(which of samples j the block constrains, h (m, L), G (d, m, L or 1)) there; None if it constrains none."""
        if isinstance(j, slice):
            has = self.has[j]
            if not has.any():
                return None
            return has, self.ht[:, j], self.gt if self.gt.shape[2] == 1 else self.gt[:, :, j]
        # np.take: the same copies as fancy indexing, two to four times faster on these layouts
        has = np.take(self.has, j)
        if not has.any():
            return None
        return has, np.take(self.ht, j, axis=1), self.gt if self.gt.shape[2] == 1 else np.take(self.gt, j, axis=2)


# Samples per pass of margin and reach: their temporaries (a few arrays of this many points per row) stay in the
# core's cache, so that the time per sample is the same at 600 000 samples as at 60 000 (it grew 1.6-2.5 times
# over whole arrays). Every step is per sample, so the results are the same bits.
CHUNK = 8192
PACKED_FROM = 256  # scattered samples from this many on are read from the packed record (fewer: the arrays)


def _slice_if_run(j: IntArray | range) -> IntArray | slice:
    """A run of consecutive samples as a slice (views, not gathered copies); any other index array as it is."""
    if isinstance(j, range):
        return slice(j.start, j.stop)
    if j.size and j.ndim == 1 and int(j[-1]) - int(j[0]) == j.size - 1 and np.all(np.diff(j) == 1):
        return slice(int(j[0]), int(j[-1]) + 1)
    return j


def by_chunks(fn: Callable[..., FloatArray], *rows: FloatArray) -> FloatArray:
    """``fn(*rows)`` for a function of each row alone, CHUNK rows at a time (the same bits, in cache)."""
    n = len(rows[0]) if rows[0].ndim else 0
    if n <= CHUNK or any(r.ndim == 0 or len(r) != n for r in rows):
        return fn(*rows)
    return np.concatenate([fn(*(r[a : a + CHUNK] for r in rows)) for a in range(0, n, CHUNK)])


def take_rows(a: FloatArray, index: IntArray) -> FloatArray:
    """``a[index]`` along the first axis: np.take makes the same copy, two to four times faster than fancy indexing.

    Only of a C-contiguous array: np.take first copies any other whole, which per chunk would be quadratic.
    """
    return np.take(a, index, axis=0) if a.flags.c_contiguous else a[index]


def _products(gt: FloatArray, x: FloatArray) -> list[FloatArray]:
    """Row i of G x for every row, x (..., L, d) against G (d, m, L): a multiply-add per axis (d and m are tiny)."""
    return [sum(gt[k, i] * x[..., k] for k in range(gt.shape[0])) for i in range(gt.shape[1])]


@dataclass(frozen=True, eq=False, slots=True)
class SampleConstraints:
    """The exact rows of every sample, for margins at arbitrary points."""

    target: FloatArray  # (n, d) q_j the errors are taken against
    rows: tuple[_Rows, ...]
    labels: tuple[str, ...]
    # (n, K) every sample's target and rows in one record, built on the first scattered read (see _packed)
    _pack: list[FloatArray] = field(default_factory=list, repr=False)

    @classmethod
    def of(cls, blocks: tuple[ConeBlock, ...], target: FloatArray) -> SampleConstraints:
        """Index ``blocks`` by sample for a demonstration with targets ``target`` (n, d)."""
        target = np.ascontiguousarray(target, dtype=np.float64)
        n, d = target.shape
        out = []
        for blk in blocks:
            s = np.asarray(blk.samples, dtype=np.int64)
            m = blk.G.shape[1]
            has = np.zeros(n, bool)
            has[s] = True
            g0 = blk.shared_G
            if g0 is not None:
                gt = np.ascontiguousarray(np.asarray(g0).T[:, :, None])  # (d, m, 1)
            else:
                gt = np.zeros((d, m, n))
                gt[:, :, s] = np.transpose(blk.G, (2, 1, 0))
            ht = np.zeros((m, n))
            ht[:, s] = np.asarray(blk.h).T
            half = m // 2
            pairs = (
                blk.kind == "nonneg"
                and m % 2 == 0
                and m > 0
                and np.array_equal(gt[:, :half], -gt[:, half:])
                and np.array_equal(ht[:half], ht[half:])
            )
            out.append(_Rows(kind=blk.kind, has=has, gt=gt, ht=ht, pairs=bool(pairs)))
        return cls(target, tuple(out), tuple(b.label for b in blocks))

    @property
    def n(self) -> int:
        """Number of samples."""
        return int(self.target.shape[0])

    def margin(self, j: IntArray | slice, p: FloatArray) -> FloatArray:
        """Worst margin of each point ``p[..., i, :]`` against sample ``j[i]``'s rows; +inf where a sample has none.

        ``j`` is an index array or a slice of consecutive samples; ``p`` may
        have leading batch axes: (..., len(j), d) gives (..., len(j)).
        """
        run = range(self.n)[j] if isinstance(j, slice) else None
        js: IntArray | range = (
            run if run is not None and run.step == 1 else np.asarray(j if run is None else run, dtype=np.int64)
        )
        p = np.asarray(p, dtype=np.float64)
        count = len(js) if isinstance(js, range) or js.ndim == 1 else 0
        if count <= CHUNK:
            return self._margin(_slice_if_run(js), p)
        out = np.empty(p.shape[:-1])
        for a in range(0, count, CHUNK):
            out[..., a : a + CHUNK] = self._margin(_slice_if_run(js[a : a + CHUNK]), p[..., a : a + CHUNK, :])
        return out

    def _packed(self) -> FloatArray:
        """Every sample's target and per-sample rows side by side, sample-major: (n, K), built once.

        Scattered samples (every 16th of a chord, the samples a blend can
        reach) read one record of a few cache lines each instead of a line
        from each of some 30 sample-minor arrays: on a 10 min demonstration
        those reads, not the arithmetic, were the margin's cost.
        """
        if not self._pack:
            cols = [self.target.T]
            for r in self.rows:
                cols += [r.has[None].astype(np.float64), r.ht]
                if r.gt.shape[2] != 1:
                    cols.append(r.gt.reshape(-1, r.gt.shape[2]))
            pack = np.empty((self.n, sum(len(c) for c in cols)))
            for a in range(0, self.n, CHUNK):  # a block of samples at a time: the writes stay in cache
                at = 0
                for c in cols:
                    pack[a : a + CHUNK, at : at + len(c)] = c[:, a : a + CHUNK].T
                    at += len(c)
            self._pack.append(pack)
        return self._pack[0]

    def _gathered(
        self, j: IntArray | slice
    ) -> tuple[FloatArray, list[tuple[npt.NDArray[np.bool_], FloatArray, FloatArray] | None]]:
        """q_j and every block's ``at(j)``: for scattered samples read from the packed record (the same values)."""
        if isinstance(j, slice) or j.ndim != 1 or len(j) < PACKED_FROM:
            return self._target(j), [r.at(j) for r in self.rows]
        rec = np.ascontiguousarray(take_rows(self._packed(), j).T)  # (K, L): each column of the record a row
        d = self.target.shape[1]
        out: list[tuple[npt.NDArray[np.bool_], FloatArray, FloatArray] | None] = []
        at = d
        for r in self.rows:
            m = r.ht.shape[0]
            has = rec[at] != 0.0
            ht = rec[at + 1 : at + 1 + m]
            at += 1 + m
            gt = r.gt
            if gt.shape[2] != 1:
                gt = rec[at : at + gt.shape[0] * m].reshape(gt.shape[0], m, -1)
                at += gt.shape[0] * m
            out.append((has, ht, gt) if has.any() else None)
        return rec[:d].T, out

    def _margin(self, j: IntArray | slice, p: FloatArray) -> FloatArray:
        target, blocks = self._gathered(j)
        e = p - target
        out = np.full(e.shape[:-1], np.inf)
        for r, at in zip(self.rows, blocks, strict=True):
            if at is None:
                continue
            has, ht, gt = at
            if r.pairs:  # rows k and k + m/2 are g and -g with the same h: their worse one is h - |g e|
                half = [ht[i] - np.abs(x) for i, x in enumerate(_products(gt[:, : ht.shape[0] // 2], e))]
                mm = half[0] if len(half) == 1 else np.minimum.reduce(half)
            else:
                s = [ht[i] - x for i, x in enumerate(_products(gt, e))]
                if r.kind == "nonneg":
                    mm = s[0] if len(s) == 1 else np.minimum.reduce(s)
                elif r.kind == "zero":
                    mm = -np.maximum.reduce([np.abs(x) for x in s])
                else:
                    mm = s[0] - np.sqrt(sum(x * x for x in s[1:]))
            out = np.minimum(out, mm) if has.all() else np.where(has, np.minimum(out, mm), out)
        return out

    def reach(self, j: IntArray, origin: FloatArray, direction: FloatArray, req: FloatArray) -> FloatArray:
        """Largest t >= 0 with margin_j(origin_i + t direction_i) >= req_i, per row i (inf: unbounded; -inf: not even t = 0).

        ``direction`` may be (k, len(j), d): the reach along each of k directions
        from the same origins, (k, len(j)).

        Exact for every cone kind: a non-negative row is affine in t, a
        second-order cone gives a quadratic whose first positive root ends
        the (convex) feasible interval that starts at t = 0.
        """
        j = np.asarray(j, dtype=np.int64)
        origin = np.asarray(origin, dtype=np.float64)
        u = np.asarray(direction, dtype=np.float64)
        req = np.broadcast_to(np.asarray(req, dtype=np.float64), j.shape)
        if len(j) <= CHUNK:
            return self._reach(j, origin, u, req)
        out = np.empty(u.shape[:-1])
        for a in range(0, len(j), CHUNK):
            c = slice(a, a + CHUNK)
            out[..., c] = self._reach(j[c], origin[c], u[..., c, :], req[c])
        return out

    def _target(self, j: IntArray | slice) -> FloatArray:
        """q_j of samples j (rows gathered by np.take: the same copy as fancy indexing, faster)."""
        return self.target[j] if isinstance(j, slice) else take_rows(self.target, j)

    def _reach(self, j: IntArray, origin: FloatArray, u: FloatArray, req: FloatArray) -> FloatArray:
        target, blocks = self._gathered(j)
        o = origin - target
        out = np.full(u.shape[:-1], np.inf)
        out[..., self.margin(j, np.asarray(origin)) < req] = -np.inf
        for r, at in zip(self.rows, blocks, strict=True):
            if at is None:
                continue
            has, ht, gt = at
            m = ht.shape[0]
            s0 = ht - np.array(_products(gt, o))  # (m, L) slack at t = 0
            w = np.array(_products(gt, u))  # (m, ..., L): slack lost per unit t
            s0 = s0.reshape((m,) + (1,) * (w.ndim - 2) + s0.shape[1:])
            with np.errstate(divide="ignore", invalid="ignore"):
                if r.kind == "nonneg":
                    t = np.where(w > 0, (s0 - req) / np.where(w > 0, w, 1.0), np.inf).min(axis=0)
                elif r.kind == "zero":
                    t = np.zeros(w.shape[1:])
                else:
                    a0, b0, a, b = s0[0] - req, w[0], s0[1:], w[1:]
                    A = b0 * b0 - (b * b).sum(axis=0)
                    B = -2.0 * (a0 * b0 - (a * b).sum(axis=0))
                    C = a0 * a0 - (a * a).sum(axis=0)
                    disc = B * B - 4 * A * C
                    sq = np.sqrt(np.maximum(disc, 0.0))
                    r1 = np.where(A != 0, (-B - sq) / (2 * A), np.where(B != 0, -C / B, np.inf))
                    r2 = np.where(A != 0, (-B + sq) / (2 * A), np.inf)
                    roots = np.stack([r1, r2])
                    roots = np.where(
                        (roots > 0) & np.isfinite(roots) & (disc >= 0)[None] | ((A == 0)[None] & (roots > 0)),
                        roots,
                        np.inf,
                    )
                    t = roots.min(axis=0)
                    t = np.minimum(t, np.where(b0 > 0, a0 / np.where(b0 > 0, b0, 1.0), np.inf))
            out = np.where(has & (out > -np.inf), np.minimum(out, np.maximum(t, 0.0)), out)
        return out

    def all_margins(self, p: FloatArray) -> FloatArray:
        """``margin`` of point p[j] against sample j, for every sample (p is (n, d))."""
        return self.margin(slice(0, self.n), p)
