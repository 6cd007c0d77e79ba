"""The compiled fit loop (emgpost/engine/prefixkernel.c) against the numpy path it replaces.

``PrefixMoments`` builds its prefix sums, fits every N of a batch and evaluates the fits at samples either in
numpy or through the compiled loop. The two sum in other orders (and the loop factors the banded system itself
instead of calling LAPACK), so they agree to rounding: fits within 1e-12 of q's size, errors likewise, the
same singular N. On top of them the N search must return the same N after trying the same N in the same order.
"""

from __future__ import annotations

import numpy as np
import pytest

from emgpost.engine import prefix
from emgpost.engine import search as fit
from emgpost.jobs.plugins import Host

from .test_minimal_search import demo_of, rows

pytestmark = pytest.mark.skipif(prefix.kernel is None, reason="the compiled loop is not built in this install")


def _pair(u: np.ndarray, q: np.ndarray, w: np.ndarray) -> tuple[prefix.PrefixMoments, prefix.PrefixMoments]:
    compiled, plain = prefix.PrefixMoments(u, q, w), prefix.PrefixMoments(u, q, w, compiled=False)
    assert compiled.compiled and not plain.compiled
    return compiled, plain


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
@pytest.mark.parametrize("gaps", [False, True])
def test_fits_and_errors_agree_with_numpy(seed: int, gaps: bool) -> None:
    demo = demo_of(seed, sigma=True, gaps=gaps)
    u = fit.sample_parameters(demo.t)
    w = np.random.default_rng(seed).uniform(0.5, 2.0, demo.n)  # weights other than one reach every moment
    compiled, plain = _pair(u, demo.q, w)
    scale = float(np.abs(demo.q).max())
    ns = np.r_[3:12, 20, 31, 64, 97, 150, demo.n // 4, demo.n // 2]
    a, b = compiled.solve(ns, 2), plain.solve(ns, 2)
    assert compiled.k == plain.k
    np.testing.assert_array_equal(a.off, b.off)
    np.testing.assert_array_equal(a.span_off, b.span_off)
    ok = np.isfinite(b.cond)
    np.testing.assert_array_equal(np.isfinite(a.cond), ok)  # the same N are singular
    # rounding grows with the condition number; the search trusts the prefix fits only up to screen.COND_MAX
    trusted = np.repeat(ok & (b.cond <= 1e3), ns + 1)
    np.testing.assert_allclose(a.p[trusted], b.p[trusted], rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(a.cond[ok], b.cond[ok], rtol=1e-9)
    idx = np.unique(np.r_[0, np.random.default_rng(seed).integers(0, demo.n, 200), demo.n - 1])
    good = np.flatnonzero(ok)
    for fits in (b, b.one(int(good[0])), b.one(int(good[-1]))):
        got, want = compiled.errors(fits, idx), plain.errors(fits, idx)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-13 * scale * max(1.0, float(np.abs(b.p).max())))


@pytest.mark.parametrize("d", [1, 2, 7, 9])
def test_any_number_of_axes(d: int) -> None:
    """Joints (a Panda's 7) take the loop's general path; above 8 axes the numpy path runs."""
    demo = demo_of(3, sigma=False)
    u = fit.sample_parameters(demo.t)
    rng = np.random.default_rng(d)
    q = demo.q[:, rng.integers(0, 3, d)] * rng.uniform(0.5, 2.0, d) + rng.normal(0.0, 1e-3, (demo.n, d))
    compiled = prefix.PrefixMoments(u, q, np.ones(demo.n))
    plain = prefix.PrefixMoments(u, q, np.ones(demo.n), compiled=False)
    assert compiled.compiled == (d <= prefix.KERNEL_MAX_AXES)
    ns = np.array([3, 4, 17, 60, demo.n // 3])
    a, b = compiled.solve(ns), plain.solve(ns)
    scale = float(np.abs(q).max())
    np.testing.assert_allclose(a.p, b.p, rtol=0, atol=1e-12 * scale)
    idx = np.arange(0, demo.n, 3)
    np.testing.assert_allclose(compiled.errors(a, idx), plain.errors(b, idx), rtol=0, atol=1e-12 * scale)


def test_prefix_sums_agree_within_each_block() -> None:
    demo = demo_of(4, sigma=True)
    u = fit.sample_parameters(demo.t)
    compiled, plain = _pair(u, demo.q, np.ones(demo.n))
    compiled.ensure(40), plain.ensure(40)
    np.testing.assert_array_equal(compiled._starts, plain._starts)
    # what a piece reads is a difference of two rows of one block: those must agree, not the rows themselves
    rng = np.random.default_rng(0)
    for blk in rng.integers(0, compiled.k, 20).tolist():
        lo, hi = int(compiled._starts[blk]), int(compiled._starts[blk + 1])
        if hi == lo:
            continue
        a, z = sorted(rng.integers(lo, hi + 1, 2).tolist())
        diff_c = compiled._pre[z + blk] - compiled._pre[a + blk]
        diff_p = plain._pre[z + blk] - plain._pre[a + blk]
        np.testing.assert_allclose(diff_c, diff_p, rtol=1e-12, atol=1e-12 * float(np.abs(diff_p).max() + 1))


@pytest.mark.parametrize("cset", ["box", "ball", "cylinder"])
def test_the_search_tries_and_returns_the_same_n(host: Host, monkeypatch: pytest.MonkeyPatch, cset: str) -> None:
    demo = demo_of(2, sigma=True, gaps=True)
    u, w = fit.sample_parameters(demo.t), np.ones(demo.n)
    blocks = rows(host, demo, cset, 2e-3, 10e-3)
    compiled = fit.search_n(u, demo.q, w, blocks)
    monkeypatch.setattr(prefix, "kernel", None)  # the numpy path, as an install without a C compiler runs it
    plain = fit.search_n(u, demo.q, w, blocks)
    assert compiled.N == plain.N and compiled.minimal and plain.minimal
    assert [n for n, _ in compiled.tried] == [n for n, _ in plain.tried]
    for (_, m1), (_, m2) in zip(compiled.tried, plain.tried, strict=True):
        assert m1 == pytest.approx(m2, rel=1e-9, abs=1e-12)


def test_bad_buffers_are_refused() -> None:
    assert prefix.kernel is not None
    demo = demo_of(0, sigma=False)
    u = fit.sample_parameters(demo.t)
    compiled = prefix.PrefixMoments(u, demo.q, np.ones(demo.n))
    fits = compiled.solve(np.array([5, 9]))
    idx = np.arange(0, demo.n, 7)
    out = np.empty((3, 2, len(idx)))
    basis = prefix._KERNEL_BASIS
    with pytest.raises(ValueError, match="idx must be"):
        prefix.kernel.errors(u, compiled.qt, fits.p, fits.off, fits.ns, basis, idx.astype(np.float64), out)
    with pytest.raises(IndexError, match="out of range"):
        prefix.kernel.errors(u, compiled.qt, fits.p, fits.off, fits.ns, basis, idx + demo.n, out)
    with pytest.raises(ValueError, match="outside p"):
        prefix.kernel.errors(u, compiled.qt, fits.p[:5], fits.off, fits.ns, basis, idx, out)
    with pytest.raises(ValueError, match="out must be"):
        prefix.kernel.errors(u, compiled.qt, fits.p, fits.off, fits.ns, basis, idx, np.empty((3, 1, len(idx))))
    with pytest.raises(ValueError, match="not C-contiguous"):
        prefix.kernel.errors(u, compiled.qt, fits.p, fits.off, fits.ns, basis, idx, out[:, :1])


@pytest.mark.parametrize("k_blocks", [64, 2048])
def test_span_moments_agree_with_numpy_and_its_block_tree(k_blocks: int) -> None:
    """Any spans' moments (what the windows of ``local`` read) as numpy's, whose tree sums runs of blocks."""
    demo = demo_of(5, sigma=True, gaps=True)
    u = fit.sample_parameters(demo.t)
    compiled, plain = _pair(u, demo.q, np.ones(demo.n))
    compiled._build(k_blocks), plain._build(k_blocks)
    assert (plain._tree is not None) == (k_blocks >= prefix.TREE_MIN_K) and compiled._tree is None
    rng = np.random.default_rng(k_blocks)
    m_of = rng.integers(1, 400, 300)
    j_of = (rng.random(300) * m_of).astype(np.intp)
    a, z = plain.starts(m_of, j_of), plain.starts(m_of, j_of + 1)
    z[:5] = a[:5]  # and spans that hold no sample
    got, want = compiled.moments(a, z, m_of, j_of), plain.moments(a, z, m_of, j_of)
    for g, w in zip(got, want, strict=True):
        np.testing.assert_allclose(g, w, rtol=1e-11, atol=1e-11 * float(np.abs(w).max()))
        assert not np.any(g[z <= a])


@pytest.mark.parametrize(("cset", "gaps"), [("box", False), ("ball", True), ("cylinder", True)])
def test_window_certificates_agree_with_numpy(host: Host, cset: str, gaps: bool) -> None:
    """engine/local's windows (fit, edges' bounds, condition) through the compiled loop, as numpy works them out."""
    from emgpost.engine import local, screen

    from .test_local_window import long_demo

    demo = long_demo(7, gaps=gaps)
    u, w = fit.sample_parameters(demo.t), np.ones(demo.n)
    blocks = rows(host, demo, cset, 2e-3, 10e-3)
    margins = screen.SampleMargins(blocks, demo.n)
    rng = np.random.default_rng(3)
    ns = rng.integers(local.WINDOW + 2, demo.n // 3, 400)
    js = rng.integers(0, demo.n, 400)
    js[:20] = 0  # windows at the pinned ends
    js[20:40] = demo.n - 1
    got = [
        local.LocalCheck(prefix.PrefixMoments(u, demo.q, w, compiled=c), margins.at, blocks, 1e-9, 2)
        for c in (True, False)
    ]
    for check in got:
        check.fit.ensure(int(ns.max()), 2)
    monkey = local.MIN_SPANS
    try:
        local.MIN_SPANS = local.WINDOW  # windows on every N they fit
        a, b = (check.margins(ns, js) for check in got)
    finally:
        local.MIN_SPANS = monkey
    assert got[0].fit.compiled and not got[1].fit.compiled
    # nan: no certificate (an edge too thin to bound, an ill-conditioned window); inf: a sample no row holds
    assert np.count_nonzero(np.isnan(a) != np.isnan(b)) <= 4  # a threshold met to rounding may fall either way
    np.testing.assert_array_equal(np.isinf(a), np.isinf(b))
    both = np.isfinite(a) & np.isfinite(b)
    assert both.mean() > 0.5
    scale = float(np.abs(demo.q).max())
    np.testing.assert_allclose(a[both], b[both], rtol=0, atol=1e-12 * scale)
