"""The window certificate (``engine/local.py``): never below the plain fit's margin, and the search stays exact.

Each check compares with ``lsq.MomentFit``'s fit at every sample, the fit the plain linear search decides
on, or with the exhaustive linear search on ``tests/fitref.py``'s design-matrix fit.
"""

from __future__ import annotations

import numpy as np
import pytest

from emgpost import problem
from emgpost.engine import local, lsq, prefix, screen
from emgpost.engine import search as fit
from emgpost.jobs.plugins import Host
from emgpost.testing.synth import experiment1_demo
from emgpost.types import ConeBlock, Demonstration

from .test_minimal_search import exhaustive_n, rows


def long_demo(seed: int, *, duration: float = 24.0, rate: float = 250.0, gaps: bool = False) -> Demonstration:
    s = experiment1_demo(duration=duration, rate=rate, seed=seed)
    keep = np.ones(len(s.t), dtype=bool)
    if gaps:  # holes in the clock: windows with spans that hold few samples or none
        rng = np.random.default_rng(seed)
        for start in rng.integers(10, len(s.t) - 100, 8):
            keep[start : start + int(rng.integers(5, 60))] = False
    return Demonstration(t=s.t[keep], q=s.q[keep], axes=("x", "y", "z"), sigma=s.sigma[keep])


def true_margin(moments: lsq.MomentFit, margins: screen.SampleMargins, n: int, j: int) -> float:
    try:
        p, tau, bounds = moments.solve(n)
    except np.linalg.LinAlgError:
        return -np.inf
    e = moments.errors(p, tau, bounds)
    return float(margins.at(e[:, [j]], np.array([j]))[0])


def check_pairs(
    u: np.ndarray, q: np.ndarray, w: np.ndarray, blocks: tuple[ConeBlock, ...], ns: np.ndarray, js: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    margins = screen.SampleMargins(blocks, len(u))
    check = local.LocalCheck(prefix.PrefixMoments(u, q, w), margins.at, blocks, 1e-9)
    got = check.margins(ns, js)
    moments = lsq.MomentFit(u, q, w)
    want = np.array([true_margin(moments, margins, int(n), int(j)) for n, j in zip(ns, js, strict=True)])
    return got, want


@pytest.mark.parametrize(
    ("seed", "cset", "gaps", "polytope"),
    [(1, "box", False, False), (2, "ball", True, False), (3, "cylinder", False, False), (4, "ball", False, True)],
)
def test_window_margin_is_never_below_the_fits(
    host: Host, monkeypatch: pytest.MonkeyPatch, seed: int, cset: str, gaps: bool, polytope: bool
) -> None:
    """Also on the polytope inscribed in the ball, the rows a QP-only backend's search runs on."""
    monkeypatch.setattr(local, "MIN_SPANS", local.WINDOW)  # windows on every N they fit
    demo = long_demo(seed, gaps=gaps)
    u, w = fit.sample_parameters(demo.t), 0.5 + np.random.default_rng(seed).random(demo.n)
    blocks = rows(host, demo, cset, 0.0006, 0.0025)
    if polytope:
        blocks = problem.inscribe(blocks)[0]
        assert any(b.parent is not None for b in blocks)
    rng = np.random.default_rng(seed)
    ns = rng.integers(local.WINDOW + 2, 400, 60)
    js = np.r_[rng.integers(0, demo.n, 54), 0, 1, 2, demo.n - 3, demo.n - 2, demo.n - 1]  # and the pinned ends
    got, want = check_pairs(u, demo.q, w, blocks, ns, js)
    known = ~np.isnan(got)
    # the windows answer most pairs (with holes in the clock, a window with an empty span says nothing)
    assert known.sum() >= (20 if gaps else 40)
    finite = known & np.isfinite(want)
    assert finite.sum() >= 10
    assert np.all(got[finite] >= want[finite] - 1e-12)
    # and the bound is tight enough to rule out N: within 1 mm of the fit's own margin where a window fits
    close = np.abs(got[finite] - want[finite]) < 1e-3
    assert close.mean() > 0.9


def test_window_margin_holds_against_a_far_excursion(host: Host, monkeypatch: pytest.MonkeyPatch) -> None:
    """Built to defeat the window: a huge excursion far from the sample pulls the edges' bound up.

    The straight line's J1 grows with it, so the bound grows and the window stops ruling N out, but it
    never claims a margin below the fit's.
    """
    monkeypatch.setattr(local, "MIN_SPANS", local.WINDOW)
    demo = long_demo(5)
    q = demo.q.copy()
    q[demo.n // 5 : demo.n // 5 + 40] += np.array([50.0, -30.0, 20.0])  # 50 m, over 40 samples
    demo = Demonstration(t=demo.t, q=q, axes=demo.axes, sigma=demo.sigma)
    u, w = fit.sample_parameters(demo.t), np.ones(demo.n)
    blocks = rows(host, demo, "ball", 0.0006, 0.0025)
    rng = np.random.default_rng(5)
    ns = rng.integers(local.WINDOW + 2, 300, 30)
    js = np.r_[rng.integers(demo.n // 2, demo.n, 24), rng.integers(demo.n // 5 - 20, demo.n // 5 + 60, 6)]
    got, want = check_pairs(u, q, w, blocks, ns, js)
    finite = ~np.isnan(got) & np.isfinite(want)
    assert finite.any()
    assert np.all(got[finite] >= want[finite] - 1e-12)
    bound = got[finite] - want[finite]
    assert bound.max() > 1e-4  # the excursion does loosen the bound (the test would not notice otherwise)


@pytest.mark.parametrize(
    ("seed", "cset", "polytope"), [(0, "box", False), (1, "ball", False), (2, "cylinder", False), (3, "ball", True)]
)
def test_search_with_windows_is_the_linear_search(
    host: Host, monkeypatch: pytest.MonkeyPatch, seed: int, cset: str, polytope: bool
) -> None:
    """With windows on every N they fit (not only from 4 windows' spans up), the N is still the exhaustive one."""
    monkeypatch.setattr(local, "MIN_SPANS", local.WINDOW)
    demo = long_demo(seed, duration=30.0, rate=200.0)
    u, w = fit.sample_parameters(demo.t), np.ones(demo.n)
    blocks = rows(host, demo, cset, 0.0006, 0.0025)
    if polytope:
        blocks = problem.inscribe(blocks)[0]
    made: list[screen.Screen] = []
    original = screen.Screen.__init__

    def keep(self: screen.Screen, *args: object) -> None:
        original(self, *args)  # type: ignore[arg-type]
        made.append(self)

    monkeypatch.setattr(screen.Screen, "__init__", keep)
    got = fit.search_n(u, demo.q, w, blocks)
    want = exhaustive_n(u, demo.q, w, blocks, fit.MIN_N)
    assert want == got.N and got.minimal
    assert want > local.WINDOW + 20  # the case reaches N where windows apply
    assert made and made[0].local_decided > 0  # and the windows did rule some N out
    for n, margin in got.tried:
        if n < got.N:
            assert margin < 0
