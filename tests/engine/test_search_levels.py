"""The N search's coarse blocks: small N fitted on fewer blocks give the same fits and the same N.

On long demonstrations the fine blocks number thousands (``screen.LEVEL_MIN_K``) and the small N are fitted
on ``screen.LEVEL_K`` blocks instead; here both constants are lowered so that short demonstrations take that
path, and the answers are checked against MomentFit's fits and the exhaustive linear search.
"""

from __future__ import annotations

import numpy as np
import pytest

from emgpost.engine import lsq, prefix, screen
from emgpost.engine import search as fit
from emgpost.jobs.plugins import Host

from .test_minimal_search import demo_of, exhaustive_n, rows


@pytest.mark.parametrize("gaps", [False, True])
@pytest.mark.parametrize("k", [1, 4, 16])
def test_coarse_blocks_fit_as_moment_fit(gaps: bool, k: int) -> None:
    demo = demo_of(2, sigma=True, gaps=gaps)
    u, w = fit.sample_parameters(demo.t), np.ones(demo.n)
    fine = prefix.PrefixMoments(u, demo.q, w)
    fine.ensure(400)
    coarse = fine.with_blocks(k)
    assert (coarse.k, fine.k) == (k, 256)
    ref = lsq.MomentFit(u, demo.q, w)
    scale = float(np.abs(demo.q).max())
    ns = np.arange(3, 2 * k + 3)
    fits = coarse.solve(ns)
    for i, n in enumerate(ns.tolist()):
        try:
            p, _, _ = ref.solve(n)
        except np.linalg.LinAlgError:
            assert not fits.cond[i] <= screen.COND_MAX
            continue
        if fits.cond[i] <= screen.COND_MAX:
            np.testing.assert_allclose(fits.of(i), p, rtol=0, atol=1e-12 * scale)


@pytest.mark.parametrize(("seed", "gaps"), [(0, False), (1, True), (3, False), (5, True)])
def test_search_on_coarse_blocks_is_the_linear_search(
    host: Host, monkeypatch: pytest.MonkeyPatch, seed: int, gaps: bool
) -> None:
    monkeypatch.setattr(screen, "LEVEL_MIN_K", 16)
    monkeypatch.setattr(screen, "LEVEL_K", 8)  # M up to 16 on 8 blocks, past them on the fine ones
    demo = demo_of(seed, sigma=True, gaps=gaps)
    u, w = fit.sample_parameters(demo.t), np.ones(demo.n)
    blocks = rows(host, demo, "ball", 0.0006, 0.0025)
    want = exhaustive_n(u, demo.q, w, blocks, 3)
    got = fit.search_n(u, demo.q, w, blocks)
    assert want == got.N and got.minimal
    scr = screen.Screen(u, demo.q, w, blocks)
    scr.fit.ensure(64)
    assert scr.fit.k == 32 and scr._level(16).k == 8 and scr._level(17) is scr.fit
    plain = screen.reference_margin(u, demo.q, w, blocks, prescreen=1)
    scanned = dict(scr.scan(range(3, want + 1)))
    assert scr._coarse is not None  # the first batches were fitted on the coarse blocks
    for n, margin in scanned.items():
        true = plain(n)
        assert (margin >= 0) == (true >= 0), n
        assert margin >= true - 1e-12 or np.isinf(true), n
