"""Whether the least-squares fit at N meets every row, decided cheaply for the N that clearly do not.

The paper's search asks this of every N from the first up, and all but the
last answer are no. A no needs one sample outside its tolerance, so each N is
fitted in O(N) from prefix sums (``emgpost.engine.prefix``) and checked first at
the samples that failed at the N before it (a violation rarely moves far when
N grows by one), then at every 8th sample, then at every sample. Only an N
that passes all of these, or fails by less than rounding could explain, is
decided on ``lsq.MomentFit``'s fit and checked at every sample by
``problem.MarginCheck``: what the search returns is decided exactly as the
plain linear search decides it.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Container, Generator, Iterable

import numpy as np

from emgpost.engine import local, lsq, prefix
from emgpost.problem import MarginCheck, sample_groups
from emgpost.types import ConeBlock, FloatArray

# Above this (a lower bound of) the interior block's condition number, rounding in the prefix sums could
# move the fit by more than ``Screen.slack``: such an N is decided on MomentFit's fit.
COND_MAX = 1e3
STRETCH = 2  # fits up to this many times the blocks' reach (rounding still far below ``slack``): half the blocks
WATCH = 256  # samples remembered from the N before
LEARN = 16  # of the failing samples of one check, the worst this many are remembered
STRIDES = (64, 8)  # then every 64th sample, then every 8th
FIRST_BATCH = 8  # N fitted together at first, doubling up to
MIN_BATCH = 8  # and never fewer (a batch costs about a hundred numpy calls),
BATCH = 256  # N fitted together at most,
BATCH_PIECES = 1 << 13  # and about this many pieces (blocks and spans) at most
LOCAL_GROUP = 64  # N tried in windows together at most
HOT = 6  # the samples that failed last, tried in a window (``local``) before N's whole fit


def reference_margin(
    u: FloatArray,
    q: FloatArray,
    w: FloatArray,
    blocks: tuple[ConeBlock, ...],
    prescreen: int = 8,
    moments: lsq.MomentFit | None = None,
) -> Callable[[int], float]:
    """Worst margin of the least-squares fit for N (``lsq.MomentFit``'s), as a function of N.

    Every ``prescreen``-th sample is checked first and, if one already fails, that (no lower than the
    true) margin is returned without evaluating the rest; -inf where the system is singular. ``moments``:
    the demonstration's ``lsq.MomentFit`` if one is made already (its per-sample rows are an O(n) pass).
    """
    moments = moments or lsq.MomentFit(u, q, w)
    every = MarginCheck(blocks)
    sparse = MarginCheck(blocks, prescreen) if prescreen > 1 and len(u) >= 40 * prescreen else None

    def margin(n: int) -> float:
        try:
            p, tau, bounds = moments.solve(n)
        except np.linalg.LinAlgError:
            return -math.inf  # too few samples per span: B has dependent columns
        if sparse is not None:
            worst = sparse(moments.errors(p, tau, bounds, prescreen))
            if worst < 0:
                return worst
        return every(moments.errors(p, tau, bounds))

    return margin


class SampleMargins:
    """Each sample's worst margin over ``blocks`` (inf where no row holds it), at any samples."""

    def __init__(self, blocks: tuple[ConeBlock, ...], n: int) -> None:
        self.n = n
        # (block, its span or None, each sample's entry in it or None, its group: blocks on the same samples, a
        # cylinder's slab and disc, share one gather of their errors)
        self._parts: list[tuple[ConeBlock, tuple[int, int] | None, np.ndarray | None, int]] = []
        held = [blk for blk in blocks if blk.samples.shape[0]]
        for blk, group in zip(held, sample_groups(tuple(held)), strict=True):
            span = blk.sample_span
            pos = None
            if span is None:  # entry of each sample in the block, -1 where it has none
                pos = np.full(n, -1, dtype=np.int64)
                pos[blk.samples] = np.arange(blk.samples.shape[0])
            self._parts.append((blk, span, pos, group))

    def at(self, e: FloatArray, idx: np.ndarray) -> FloatArray:
        """Margins of the samples ``idx`` (sorted, distinct) given their errors ``e`` (d, len(idx))."""
        out = np.full(len(idx), math.inf)
        seen: dict[int, tuple[np.ndarray, np.ndarray, FloatArray]] = {}
        for blk, span, pos, group in self._parts:
            if group not in seen:
                if span is not None:
                    ent = idx - span[0]
                    keep = np.flatnonzero((ent >= 0) & (ent < span[1] - span[0]))
                else:
                    assert pos is not None
                    ent = pos[idx]
                    keep = np.flatnonzero(ent >= 0)
                seen[group] = keep, ent[keep], e[:, keep]
            keep, ent, sub = seen[group]
            if len(keep):
                out[keep] = np.minimum(out[keep], blk.margin_cols(sub, ent))
        return out

    def every(self, et: FloatArray) -> FloatArray:
        """Margins of all n samples given their errors ``et`` (d, n)."""
        out = np.full(self.n, math.inf)
        seen: dict[int, FloatArray] = {}
        for blk, span, _, group in self._parts:
            if span is not None:
                np.minimum(
                    out[span[0] : span[1]], blk.margin_cols(et[:, span[0] : span[1]]), out=out[span[0] : span[1]]
                )
            else:
                if group not in seen:
                    seen[group] = blk.errors_of(et)
                out[blk.samples] = np.minimum(out[blk.samples], blk.margin_cols(seen[group]))
        return out


class Screen:
    """The worst margin of the least-squares fit at N, as ``reference_margin`` gives it where it matters.

    For an N whose fit fails by more than ``slack`` at some sample, the margin returned is the worst of
    the samples checked (negative, and no lower than the true worst margin); for any other N it is
    ``reference_margin``'s, so feasibility is decided exactly as the plain search decides it.
    """

    def __init__(self, u: FloatArray, q: FloatArray, w: FloatArray, blocks: tuple[ConeBlock, ...]) -> None:
        self.fit = prefix.PrefixMoments(u, q, w)
        self.moments = lsq.MomentFit(u, q, w)
        self.reference = reference_margin(u, q, w, blocks, moments=self.moments)
        self.margins = SampleMargins(blocks, len(u))
        # Rounding moves the two fits apart by about 1e-14 of q's size; a hundred thousand times that
        # is still far below any tolerance, and an N failing by less goes to the reference.
        self.slack = 1e-9 * (1.0 + float(np.max(np.abs(q))))
        self.strides = [np.arange(0, len(u), s) for s in STRIDES if len(u) >= 8 * s]
        self.watch = np.empty(0, dtype=np.intp)  # sorted
        self._order = self.watch  # the same samples, oldest first
        self.reference_solves = 0
        self._blocks = blocks
        self._local: local.LocalCheck | None = None  # made on first use: an O(n) pass small N never need
        self.hot: list[int] = []  # the samples that failed most recently, the latest first
        self.local_decided = 0  # N found infeasible from a window alone
        self.tentative: set[int] = set()  # N found feasible on the O(N) fit only (``probe``)

    def __call__(self, n: int) -> float:
        return next(self.probe([n]))[1]

    def probe(self, ns: Iterable[int]) -> Generator[tuple[int, float]]:
        """``scan`` for a few N far apart (doubling), fitted together.

        They only bound the scan below them, so one that meets every row on the O(N) fit is not checked on
        the plain fit (it joins ``tentative``, and ``confirm`` checks it if the scan ends there). Those beyond
        twice the blocks' reach are not worth a finer build: the plain fit decides them.
        """
        ns = list(ns)
        near = [n for n in ns if n - 2 <= STRETCH * self.fit.reach]
        fitted = self.scan(near, size=len(near), stretch=STRETCH, confirm=False, windows=False)
        for n in ns:
            yield next(fitted) if n in near else (n, self._reference(n))

    def confirm(self, n: int) -> float:
        """The plain fit's margin of a ``tentative`` N."""
        self.tentative.discard(n)
        return self._reference(n)

    def scan(
        self,
        ns: Iterable[int],
        size: int = FIRST_BATCH,
        stretch: int = STRETCH,
        confirm: bool = True,
        windows: bool = True,
    ) -> Generator[tuple[int, float]]:
        """(N, margin) for each N of ``ns`` in turn, fitted ``size`` (then more) at a time; stop iterating when done."""
        it = iter(ns)
        while chunk := list(itertools.islice(it, max(size, LOCAL_GROUP) if windows else size)):
            arr = np.asarray(chunk, dtype=np.intp)
            got = np.full(len(chunk), np.nan)  # margins from windows, nan where none is known
            tried: dict[int, list[int]] = {}  # the samples tried in windows on each N
            fitted: dict[int, tuple[prefix.Fits, int, tuple[float, int], np.ndarray]] = {}
            for i, n in enumerate(chunk):
                if windows and i not in fitted and not got[i] < -self.slack:
                    self._try_windows(arr, i, got, tried, fitted)
                if not got[i] < -self.slack and i not in fitted:
                    group = np.flatnonzero(~(got[i:] < -self.slack))[:size] + i
                    fits = self.fit.solve(arr[group], stretch)
                    watched = self.watch
                    ahead, where = self._watched(fits, watched)
                    fitted.update(
                        {int(g): (fits, j, (float(ahead[j]), int(where[j])), watched) for j, g in enumerate(group)}
                    )
                    size = max(MIN_BATCH, min(2 * size, BATCH, BATCH_PIECES // (max(self.fit.k, n) + n)))
                if got[i] < -self.slack:
                    yield n, float(got[i])
                else:
                    fits, j, ahead_at, watched = fitted.pop(i)
                    yield n, self._decide(fits, j, ahead_at, watched, confirm)

    def _try_windows(
        self, arr: np.ndarray, i: int, got: FloatArray, tried: dict[int, list[int]], fitted: Container[int]
    ) -> None:
        """Windows about the samples that failed last, not tried on the i-th N yet, for it and the N after it."""
        if arr[i] - 2 < local.MIN_SPANS:
            return  # a window would cost about as much as this N's whole fit
        new = [h for h in self.hot[:HOT] if h not in tried.get(i, ())]
        if not new:
            return
        group = np.flatnonzero(~(got[i : i + LOCAL_GROUP] < -self.slack)) + i
        group = np.array([g for g in group.tolist() if g not in fitted], dtype=np.intp)
        got[group] = self._windows(arr[group], new)
        for g in group.tolist():
            tried[g] = [*tried.get(g, ()), *new]

    def _windows(self, ns: np.ndarray, samples: list[int]) -> FloatArray:
        """Each N's margin where a window about one of ``samples`` shows it below -slack, else nan."""
        out = np.full(len(ns), np.nan)
        todo = np.flatnonzero(ns - 2 >= local.MIN_SPANS)
        for j in samples:
            if not len(todo):
                break
            if self._local is None:
                self._local = local.LocalCheck(self.fit, self.margins.at, self._blocks, self.slack, STRETCH)
            got = self._local.margins(ns[todo], np.full(len(todo), j))
            hit = got < -self.slack
            out[todo[hit]] = got[hit]
            todo = todo[~hit]
        self.local_decided += int(np.count_nonzero(out < -self.slack))
        return out

    def _watched(self, fits: prefix.Fits, idx: np.ndarray) -> tuple[FloatArray, np.ndarray]:
        """Each fit's worst margin at the samples ``idx`` (inf for none), and the sample where it is.

        The samples that failed last are tried first: a fit failing there by more than the slack is decided on
        them (its margin is theirs, no lower than the true one), and only the others are checked at all of ``idx``.
        """
        b = len(fits.ns)
        if not len(idx):
            return np.full(b, math.inf), np.zeros(b, dtype=np.intp)
        hot = np.intersect1d(np.asarray(self.hot[:HOT], dtype=np.intp), idx)
        out, at = self._worst_at(fits, hot) if len(hot) < len(idx) else (np.full(b, math.inf), np.zeros(b, np.intp))
        rest = np.flatnonzero(~(out < -self.slack))
        if len(rest) == b:
            return self._worst_at(fits, idx)
        if len(rest):
            out[rest], at[rest] = self._worst_at(fits.some(rest), idx)
        return out, at

    def _worst_at(self, fits: prefix.Fits, idx: np.ndarray) -> tuple[FloatArray, np.ndarray]:
        """Each fit's worst margin at the samples ``idx`` (at least one), and the sample where it is."""
        e = self.fit.errors(fits, idx)  # (B, d, k)
        b, d, k = e.shape
        m = self.margins.at(e.transpose(1, 0, 2).reshape(d, b * k), np.tile(idx, b)).reshape(b, k)
        worst = np.argmin(m, axis=1)
        out: FloatArray = m[np.arange(b), worst]
        return out, idx[worst]

    def _failed_at(self, sample: int) -> None:
        """``sample`` failed last: windows about it are tried first."""
        self.hot = [sample, *(h for h in self.hot if h != sample)][:HOT]

    def _decide(
        self, fits: prefix.Fits, j: int, ahead_at: tuple[float, int], watched: np.ndarray, confirm: bool
    ) -> float:
        """The margin of the j-th fit, given its worst margin ``ahead`` at the samples ``watched`` and where it is."""
        ahead, at = ahead_at
        n = int(fits.ns[j])
        if not fits.cond[j] <= COND_MAX:
            return self._reference(n)
        if ahead < -self.slack:
            self._failed_at(at)
            return ahead
        one = fits.one(j)
        if self.watch is not watched:  # samples learnt since the batch was checked
            worst_of, where = self._watched(one, self.watch)
            worst = float(worst_of[0])
            if worst < -self.slack:
                self._failed_at(int(where[0]))
            if worst < -self.slack:
                return worst
        for idx in self.strides:
            worst = self._check(self.fit.errors(one, idx)[0], idx)
            if worst < -self.slack:
                return worst
        tau, bounds = self.moments.spans(n - 2)
        worst = self._check(self.moments.errors(fits.of(j), tau, bounds), None)
        if worst < -self.slack:
            return worst
        if worst >= 0 and not confirm:
            self.tentative.add(n)
            return worst
        return self._reference(n)

    def _reference(self, n: int) -> float:
        self.reference_solves += 1
        return self.reference(n)

    def _check(self, e: FloatArray, idx: np.ndarray | None) -> float:
        """Worst margin at ``idx`` (None: every sample); the worst failing samples join the watch list."""
        m = self.margins.every(e) if idx is None else self.margins.at(e, idx)
        bad = np.flatnonzero(m < 0)
        if not len(bad):
            return float(m.min()) if len(m) else math.inf
        if len(bad) > LEARN:
            bad = bad[np.argpartition(m[bad], LEARN)[:LEARN]]
        worst = float(m[bad].min())
        new = bad if idx is None else idx[bad]
        self._failed_at(int(new[np.argmin(m[bad])]))
        self._order = np.r_[self._order[~np.isin(self._order, new)], new][-WATCH:]
        self.watch = np.sort(self._order)
        return worst
