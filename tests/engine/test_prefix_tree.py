"""The prefix fits with the block tree: a span's whole blocks summed as aligned runs, the same fits and the same N.

With ``prefix.TREE_MIN_K`` blocks or more the whole blocks inside a span are summed from a tree of their totals
(O(log K) pieces a span). Short demonstrations have fewer blocks, so here they are built fine on purpose, or
the threshold is lowered, and the answers checked against MomentFit's fits and the exhaustive linear search.
"""

from __future__ import annotations

import numpy as np
import pytest

from emgpost.engine import lsq, prefix, screen
from emgpost.engine import search as fit
from emgpost.jobs.plugins import Host

from .test_minimal_search import demo_of, exhaustive_n, rows


@pytest.mark.parametrize("gaps", [False, True])
@pytest.mark.parametrize("top", [2048, 8192])
def test_tree_fits_are_the_moment_fits(gaps: bool, top: int) -> None:
    """Small N (spans of hundreds of blocks), N near the blocks' reach, weights, and empty blocks (gaps)."""
    demo = demo_of(2, sigma=True, gaps=gaps)
    u = fit.sample_parameters(demo.t)
    w = np.random.default_rng(5).uniform(0.5, 2.0, demo.n)
    fast = prefix.PrefixMoments(u, demo.q, w)
    fast.ensure(top)
    assert fast.k >= prefix.TREE_MIN_K
    ref = lsq.MomentFit(u, demo.q, w)
    scale = float(np.abs(demo.q).max())
    ns = np.r_[3:30, 31:200:7, 401, top // 2 + 2, top + 2]
    ns = ns[ns < demo.n // 3]
    fits = fast.solve(ns)
    idx = np.arange(0, demo.n, 5)
    errs = fast.errors(fits, idx)
    checked = 0
    for i, n in enumerate(ns.tolist()):
        try:
            p, tau, bounds = ref.solve(n)
        except np.linalg.LinAlgError:
            assert not fits.cond[i] <= screen.COND_MAX
            continue
        if fits.cond[i] <= screen.COND_MAX:
            np.testing.assert_allclose(fits.of(i), p, rtol=0, atol=1e-12 * scale)
            np.testing.assert_allclose(errs[i], ref.errors(p, tau, bounds)[:, idx], rtol=0, atol=1e-12 * scale)
            checked += 1
    assert checked >= len(ns) - 3


def test_tree_totals_are_the_sums_of_their_blocks() -> None:
    """Span moments from the tree's runs are those summed block by block on blocks twice as wide."""
    demo = demo_of(1, sigma=True, gaps=True)
    u = fit.sample_parameters(demo.t)
    fast = prefix.PrefixMoments(u, demo.q, np.ones(demo.n))
    fast.ensure(2048)
    ref = prefix.PrefixMoments(u, demo.q, np.ones(demo.n))
    ref.ensure(1024)  # half as many blocks (each a run of two of ``fast``'s), summed one by one
    assert (fast.k, ref.k) == (prefix.TREE_MIN_K, prefix.TREE_MIN_K // 2)
    ms = np.array([1, 2, 5, 17, 100])
    got, want = fast.span_moments(ms), ref.span_moments(ms)
    for g, r in zip(got, want, strict=True):
        np.testing.assert_allclose(g, r, rtol=1e-11, atol=1e-12 * float(np.abs(r).max()))


@pytest.mark.parametrize(
    ("seed", "gaps", "cset"), [(0, False, "ball"), (1, True, "box"), (3, False, "cylinder"), (5, True, "ball")]
)
def test_search_with_the_tree_is_the_linear_search(
    host: Host, monkeypatch: pytest.MonkeyPatch, seed: int, gaps: bool, cset: str
) -> None:
    monkeypatch.setattr(prefix, "TREE_MIN_K", 2)  # these demonstrations' 8 to 64 blocks summed as runs too,
    monkeypatch.setattr(prefix, "TREE_GAIN", 0)  # every batch's spans, however few blocks they meet
    demo = demo_of(seed, sigma=True, gaps=gaps)
    u, w = fit.sample_parameters(demo.t), np.ones(demo.n)
    blocks = rows(host, demo, cset, 0.0006, 0.0025)
    want = exhaustive_n(u, demo.q, w, blocks, 3)
    got = fit.search_n(u, demo.q, w, blocks)
    assert want == got.N and got.minimal
    plain = screen.reference_margin(u, demo.q, w, blocks, prescreen=1)
    for n, margin in got.tried:
        true = plain(n)
        assert (margin >= 0) == (true >= 0), n
        assert margin >= true - 1e-12 or np.isinf(true), n


def test_the_first_build_takes_the_probes_stretch() -> None:
    """Doubling probes up to twice the reach: the blocks are halved for them, and fits up to there are not rebuilt."""
    demo = demo_of(2, sigma=True)
    u, w = fit.sample_parameters(demo.t), np.ones(demo.n)
    few, many = prefix.PrefixMoments(u, demo.q, w), prefix.PrefixMoments(u, demo.q, w)
    few.ensure(94, screen.STRETCH)
    many.ensure(4094, screen.STRETCH)
    assert (few.k, many.k) == (32, prefix.TREE_MIN_K)  # not 64 nor 2048 blocks: within twice their reach
    ref = lsq.MomentFit(u, demo.q, w)
    scale = float(np.abs(demo.q).max())
    for fast, ns in (
        (few, np.arange(3, 2 * few.reach + 3, 5)),
        (many, np.array([3, 6, 12, 24, 48, 96, 192, 384, 768, 1536])),
    ):
        ns = ns[ns < demo.n // 2]
        k = fast.k
        fits = fast.solve(ns, screen.STRETCH)
        assert fast.k == k  # no rebuild
        for i, n in enumerate(ns.tolist()):
            if fits.cond[i] <= screen.COND_MAX:
                np.testing.assert_allclose(fits.of(i), ref.solve(n)[0], rtol=0, atol=1e-12 * scale)
