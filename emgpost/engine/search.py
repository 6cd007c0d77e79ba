"""The first stage of Algorithm 1: the smallest N whose least-squares fit meets every row.

The second stage, the constrained smoothing problem at that N, is ``emgpost.engine.solve``.
Notation follows the paper: n+1 samples q_j at u*_j, N+1 control points of
which p_0 = q_0 and p_N = q_n are fixed (appendix B), cost
J = J1 + λ J2 with J1 = Σ w_j ||s(u*_j) - q_j||² and J2 = ∫₀¹ ||s''||² du.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Generator, Iterable, Sequence
from dataclasses import dataclass
from typing import Literal, cast

import numpy as np

from emgpost.engine import lsq, prefix
from emgpost.engine.screen import Screen, reference_margin
from emgpost.errors import InfeasibleError, InfeasibleFitError, UsageError
from emgpost.problem import MarginCheck
from emgpost.types import ConeBlock, FloatArray

MIN_N = 3  # a clamped cubic needs N+1 >= 4 control points
# The minimal search scans this far before it bounds itself by doubling: below it the scan costs less than the
# doubling's probes would (a probe that fits costs a check at every sample), and above it the bound stops a
# search that no N satisfies as early as the fast search stops.
PROBE_FROM = 256
METHODS = ("minimal", "fast", "linear")


def fit_loop() -> str:
    """Where ``Screen``'s fits run: "compiled" (prefixkernel.c, built at install) or "numpy" (no C compiler then)."""
    return "numpy" if prefix.kernel is None else "compiled"


def sample_parameters(t: FloatArray) -> FloatArray:
    """u*_j = (t_j - t_0)/(t_n - t_0): eq. (20), with the real timestamps so jitter is kept."""
    t = np.asarray(t, dtype=np.float64)
    return cast(FloatArray, (t - t[0]) / (t[-1] - t[0]))


@dataclass(frozen=True, slots=True, kw_only=True)
class SearchReport:
    """How N was found."""

    method: str  # "minimal" (the paper's N, found fast), "linear" (the paper's search) or "fast"
    N: int  # the N found (N+1 control points)
    solves: int  # least-squares solves done
    seconds: float
    # (N, worst margin) in the order tried; for an infeasible N the margin may be that of some of the
    # samples only (negative, and no lower than the true one)
    tried: tuple[tuple[int, float], ...]
    minimal: bool  # every N from the first tried up to N - 1 was tried and is infeasible: the paper's N
    coarse_solves: int = 0  # least-squares solves on a subsample (fast search's bracketing)


def search_n(
    u: FloatArray,
    q: FloatArray,
    w: FloatArray,
    blocks: tuple[ConeBlock, ...],
    *,
    n_start: int = MIN_N,
    method: Literal["minimal", "linear", "fast"] = "minimal",
    n_max: int | None = None,
    local: int = 4,
    coarse: int = 8,
    progress: Callable[[int, float], None] | None = None,
) -> SearchReport:
    """Smallest N (from ``n_start``) whose least-squares fit meets every row of ``blocks``.

    ``linear`` is Algorithm 1: N, N+1, ... until feasible (up to the largest N).
    ``minimal`` returns the same N: it tries every N from ``n_start`` up to
    ``PROBE_FROM``; beyond it, it doubles N until feasible, which bounds the
    search, then tries every N up to that bound; where doubling reaches the
    largest N and fails it tries a few N below it and then gives up, as
    ``fast`` does. Both decide each N with a ``Screen``: an
    O(N) fit that rules out most N on a few samples, and the plain fit
    wherever an N might be feasible. ``fast`` doubles N until feasible,
    bisects back to the first feasible N on the assumption of monotonicity,
    then checks the ``local`` values below it, because J1 (and so
    feasibility) is not monotone in N (paper, Fig. 5): O(log N) solves, and
    an N possibly larger than the linear search's. With ``coarse`` > 1 its
    doubling and bisection run on every ``coarse``-th sample (a cheap guess),
    and only the guess and its neighbours are solved on every sample; the N
    returned is always feasible on every sample.
    """
    n_samples = len(u)
    n_max = min(n_max or n_samples - 1, n_samples - 1)
    n_start = max(MIN_N, n_start)
    if n_start > n_max:
        raise UsageError(
            f"N start {n_start} is above the largest useful N {n_max} for {n_samples} samples; use a smaller --n-start"
        )
    if method not in METHODS:
        raise UsageError(f"unknown N search {method!r}; valid: {', '.join(METHODS)}")
    if method == "fast":
        return _fast(u, q, w, blocks, n_start, n_max, local, coarse, progress)
    screen = Screen(u, q, w, blocks)
    run = _Probes(screen, method, n_max, progress)
    first = min(n_max, max(n_start, PROBE_FROM)) if method == "minimal" else n_max
    found = run.first_feasible(range(n_start, first + 1), screen.scan)
    if found is None and first < n_max:
        found = run.first_feasible(range(first + 1, _upper(run, screen, first) + 1), screen.scan)
    while found is not None and found in screen.tentative:  # the scan ended on a doubling probe: check it plainly
        run.revise(found, screen.confirm(found))
        found = found if run.cache[found] >= 0 else run.first_feasible(range(found + 1, n_max + 1), screen.scan)
    if found is None:
        raise run.fail()
    return run.done(found)


def _upper(run: _Probes, screen: Screen, n_start: int) -> int:
    """A feasible N by doubling from ``n_start`` (all the probes fitted together), as ``_Probes.double`` finds it."""
    probes = [n_start]
    while probes[-1] < run.n_max:
        probes.append(min(2 * probes[-1], run.n_max))
    top = run.first_feasible(probes, screen.probe)
    if top is None:
        lo = probes[-2] if len(probes) > 1 else n_start
        rescue = [n for k in range(1, 6) if lo < (n := run.n_max - (run.n_max - lo) // 2**k) < run.n_max]
        top = run.first_feasible(list(dict.fromkeys(rescue)), screen.probe)
    if top is None:
        raise run.fail()
    return top


def _fast(
    u: FloatArray,
    q: FloatArray,
    w: FloatArray,
    blocks: tuple[ConeBlock, ...],
    n_start: int,
    n_max: int,
    local: int,
    coarse: int,
    progress: Callable[[int, float], None] | None,
) -> SearchReport:
    """``search_n``'s ``fast``: doubling and bisection (on a subsample first), then ``local`` N below."""
    run = _Probes(reference_margin(u, q, w, blocks), "fast", n_max, progress)
    if run.feasible(n_start):
        return run.done(n_start)
    guess, coarse_probes = None, 0
    if coarse > 1 and len(u) >= 40 * coarse:
        guess, coarse_probes = _coarse_guess(u, q, w, blocks, coarse, n_start, run)
    best = run.walk_up(guess) if guess is not None else run.bracket(run.feasible, n_start)
    for n in range(best - 1, max(n_start, best - local) - 1, -1):
        if run.feasible(n):
            best = n
    return dataclasses.replace(run.done(best), coarse_solves=coarse_probes)


class _Probes:
    """The N tried so far, each with its worst margin, in order: what the search reports."""

    def __init__(
        self,
        margin_of: Callable[[int], float],
        method: str,
        n_max: int,
        progress: Callable[[int, float], None] | None,
    ) -> None:
        self.margin_of, self.method, self.n_max, self.progress = margin_of, method, n_max, progress
        self.tried: list[tuple[int, float]] = []
        self.cache: dict[int, float] = {}
        self.t0 = time.perf_counter()

    def feasible(self, n: int) -> bool:
        """Whether the least-squares fit at N meets every row (solved once per N)."""
        if n not in self.cache:
            self._record(n, self.margin_of(n))
        return self.cache[n] >= 0

    def first_feasible(
        self, ns: Sequence[int], scan: Callable[[Iterable[int]], Generator[tuple[int, float]]]
    ) -> int | None:
        """The first N of ``ns`` whose fit meets every row, the N not tried yet fitted through ``scan``."""
        todo = scan(n for n in ns if n not in self.cache)
        for n in ns:
            if n not in self.cache:
                got, margin = next(todo)
                assert got == n
                self._record(n, margin)
            if self.cache[n] >= 0:
                todo.close()
                return n
        return None

    def revise(self, n: int, margin: float) -> None:
        """N's margin, known better now (a doubling probe checked on the plain fit)."""
        self.cache[n] = margin
        self.tried = [(k, margin if k == n else m) for k, m in self.tried]

    def _record(self, n: int, margin: float) -> None:
        self.cache[n] = margin
        self.tried.append((n, margin))
        if self.progress:
            self.progress(n, margin)

    def done(self, n: int) -> SearchReport:
        first = self.tried[0][0]
        return SearchReport(
            method=self.method,
            N=n,
            solves=len(self.tried),
            seconds=time.perf_counter() - self.t0,
            tried=tuple(self.tried),
            minimal=all(self.cache.get(k, 0.0) < 0 for k in range(first, n)),
        )

    def fail(self) -> InfeasibleFitError:
        best = max(self.tried, key=lambda it: it[1])
        return InfeasibleFitError(
            f"no N up to {self.n_max} gives a least-squares fit within the tolerances "
            f"(best: N={best[0]} with worst margin {best[1]:.3g} in the units of q); the tolerance is tighter "
            "than the sample noise allows: loosen it, or check the input for jumps",
            tried=tuple(self.tried),
            n_max=self.n_max,
        )

    def bracket(self, test: Callable[[int], bool], start: int) -> int:
        """Doubling from ``start`` (infeasible), then bisection: the first N that passes ``test``."""
        lo, hi = self.double(test, start)
        while hi - lo > 1:
            mid = (lo + hi) // 2
            if test(mid):
                hi = mid
            else:
                lo = mid
        return hi

    def double(self, test: Callable[[int], bool], start: int) -> tuple[int, int]:
        """Doubling from ``start`` (infeasible): (the last N that failed ``test``, the first that passed)."""
        n_max = self.n_max
        lo, hi = start, start
        while True:
            hi = min(2 * hi, n_max)
            if test(hi):
                break
            if hi == n_max:
                # The largest N is often singular (a knot span without samples) though N a little
                # below it fit: the linear search would find those, so try a few on the way up first.
                rescue = [n for k in range(1, 6) if lo < (n := n_max - (n_max - lo) // 2**k) < n_max]
                hi = next((n for n in dict.fromkeys(rescue) if test(n)), 0)
                if not hi:
                    raise self.fail()
                break
            lo = hi
        return lo, hi

    def walk_up(self, guess: int) -> int:
        """The first feasible N from a subsample's ``guess``, in growing steps (the subsample can be optimistic)."""
        hi = guess
        step = max(1, guess // 32)
        while not self.feasible(hi):
            if hi >= self.n_max:
                raise self.fail()
            hi = min(self.n_max, hi + step)
            step *= 2
        return hi


def _coarse_guess(
    u: FloatArray,
    q: FloatArray,
    w: FloatArray,
    blocks: tuple[ConeBlock, ...],
    coarse: int,
    n_start: int,
    run: _Probes,
) -> tuple[int | None, int]:
    """A guess of N bracketed on every ``coarse``-th sample, and how many subsample solves it took.

    Each probe costs 1/coarse of a full one. The guess is only a starting point;
    every N reported is checked on every sample.
    """
    n_samples = len(u)
    idx = np.unique(np.r_[np.arange(0, n_samples, coarse), n_samples - 1])
    sub = subsample(blocks, idx, n_samples)
    sub_margin = reference_margin(u[idx], q[idx], w[idx], sub)
    sub_cache: dict[int, bool] = {}

    def sub_test(n: int) -> bool:
        if n not in sub_cache:
            sub_cache[n] = n <= len(idx) - 1 and sub_margin(n) >= 0
        return sub_cache[n]

    try:
        guess = run.bracket(sub_test, n_start)
    except InfeasibleError:
        return None, 0  # no guess: the search brackets on every sample, and reports no subsample solves
    return guess, len(sub_cache)


def subsample(blocks: tuple[ConeBlock, ...], idx: np.ndarray, n_samples: int) -> tuple[ConeBlock, ...]:
    """The blocks' rows for the samples ``idx`` (sorted), renumbered to positions in ``idx``."""
    pos = np.full(n_samples, -1)
    pos[idx] = np.arange(len(idx))
    out = []
    for blk in blocks:
        keep = np.flatnonzero(pos[blk.samples] >= 0)
        out.append(blk.take(keep, pos[blk.samples[keep]]))
    return tuple(out)


def least_squares_errors(moments: lsq.MomentFit, n: int) -> FloatArray | None:
    """e = s(u*_j) - q_j of the least-squares fit with N+1 control points, (d, samples); None if it is singular."""
    try:
        p, tau, bounds = moments.solve(n)
    except np.linalg.LinAlgError:  # scipy.linalg's LinAlgError is numpy's
        return None
    return moments.errors(p, tau, bounds)


def least_squares_margin(u: FloatArray, q: FloatArray, w: FloatArray, blocks: tuple[ConeBlock, ...], n: int) -> float:
    """Worst margin of ``blocks`` on every sample for the least-squares fit with N+1 control points (-inf: singular)."""
    e = least_squares_errors(lsq.MomentFit(u, q, w), n)
    return -math.inf if e is None else MarginCheck(blocks)(e)


@dataclass(frozen=True, slots=True)
class Loosening:
    """What an infeasible search knows: the true worst margin of each N it tried, and a factor that would do."""

    margins: dict[int, float]  # N -> worst margin on every sample at the given tolerance (only solvable N)
    N: int | None = None  # the N whose least-squares fit meets the tolerance times ``factor``
    factor: float | None = None  # the smallest such factor (to ``rel``); None: none up to ``largest``


def tolerance_factor(
    u: FloatArray,
    q: FloatArray,
    w: FloatArray,
    rows_at: Callable[[float], tuple[ConeBlock, ...]],
    candidates: tuple[int, ...],
    *,
    largest: float = 1e6,
    rel: float = 1e-4,
) -> Loosening:
    """The smallest factor s on every tolerance, and an N of ``candidates``, whose least-squares fit meets ``rows_at(s)``.

    ``rows_at(s)`` are the rows of the tolerance times s. For rows h - G e in a cone with h proportional to
    the tolerance (box, ball, cylinder), the fit that meets them at s meets them at any larger s, so s is
    found by doubling and bisection (to ``rel``). This is what an infeasible search knows: the least-squares
    fits of the N it tried, not of every N.
    """
    moments = lsq.MomentFit(u, q, w)
    errs = {}
    for n in sorted(set(candidates)):
        e = least_squares_errors(moments, n)
        if e is not None and np.all(np.isfinite(e)):
            errs[n] = e
    at_one = MarginCheck(rows_at(1.0))
    margins = {n: at_one(e) for n, e in errs.items()}
    if not errs:
        return Loosening(margins)

    def feasible_at(s: float) -> int | None:
        check = MarginCheck(rows_at(s))
        ok = [n for n, e in errs.items() if check(e) >= 0]
        return min(ok) if ok else None

    lo, hi = 1.0, 2.0
    while (n_ok := feasible_at(hi)) is None:
        if hi >= largest:
            return Loosening(margins)
        lo, hi = hi, min(2 * hi, largest)
    while hi / lo > 1 + rel:
        mid = math.sqrt(lo * hi)
        if (n_mid := feasible_at(mid)) is None:
            lo = mid
        else:
            hi, n_ok = mid, n_mid
    return Loosening(margins, n_ok, hi)
