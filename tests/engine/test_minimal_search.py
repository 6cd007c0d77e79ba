"""The default N search returns the paper's N: the smallest N from the first whose least-squares fit is feasible.

The exhaustive linear search here is written on ``tests/fitref.py``'s design-matrix fit, independent of the
span-moment and prefix-sum fits the search uses; the search's own answers come from ``search_n``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from emgpost import problem
from emgpost.app import cli
from emgpost.engine import lsq, prefix, screen
from emgpost.engine import search as fit
from emgpost.jobs.plugins import Host
from emgpost.testing.synth import experiment1_demo
from emgpost.types import ConeBlock, Demonstration, ToleranceProfile

from .. import fitref
from ..conftest import EXAMPLE


def demo_of(seed: int, *, sigma: bool, gaps: bool = False) -> Demonstration:
    s = experiment1_demo(duration=6.0 + 2 * (seed % 3), rate=(150.0, 250.0, 400.0)[seed % 3], seed=seed)
    keep = np.ones(len(s.t), dtype=bool)
    if gaps:  # bursts and holes in the clock: spans with few samples, some with none
        rng = np.random.default_rng(seed)
        for start in rng.integers(10, len(s.t) - 60, 4):
            keep[start : start + int(rng.integers(5, 40))] = False
    return Demonstration(t=s.t[keep], q=s.q[keep], axes=("x", "y", "z"), sigma=s.sigma[keep] if sigma else None)


def rows(host: Host, demo: Demonstration, cset: str, lo: float, hi: float) -> tuple[ConeBlock, ...]:
    u = fit.sample_parameters(demo.t)
    sigma = demo.sigma if demo.sigma is not None else np.ones(demo.n)
    rho = host.registry.mappers["linear"].map(sigma, lo, hi, {})
    blocks = host.registry.constraint_sets[cset].rows(demo, u, ToleranceProfile(rho=rho), {}).blocks
    return problem.shrink(blocks, 1e-6)


def exhaustive_n(u: np.ndarray, q: np.ndarray, w: np.ndarray, blocks: tuple[ConeBlock, ...], n_start: int) -> int:
    """Algorithm 1 as written: N, N+1, ... on the design-matrix fit, until one meets every row."""
    for n in range(n_start, len(u)):
        try:
            s = fitref.System(u, q, w, n)
            margin = problem.worst_margin(blocks, s.errors(s.solve(0.0)))
        except np.linalg.LinAlgError:
            continue
        if margin >= 0:
            return n
    raise AssertionError("no feasible N")


CASES = [
    (seed, cset, tol, sigma)
    for seed in range(6)
    for cset in ("box", "ball", "cylinder")
    for tol in ((0.0006, 0.0025), (0.004, 0.02))
    for sigma in (True, False)
]


@pytest.mark.parametrize(("seed", "cset", "tol", "sigma"), CASES)
def test_minimal_is_the_linear_search_n(
    host: Host, seed: int, cset: str, tol: tuple[float, float], sigma: bool
) -> None:
    demo = demo_of(seed, sigma=sigma)
    u, w = fit.sample_parameters(demo.t), np.ones(demo.n)
    blocks = rows(host, demo, cset, *tol)
    n_start = 3 + seed % 4
    want = exhaustive_n(u, demo.q, w, blocks, n_start)
    got = fit.search_n(u, demo.q, w, blocks, n_start=n_start)
    linear = fit.search_n(u, demo.q, w, blocks, n_start=n_start, method="linear")
    assert (want, want) == (got.N, linear.N)
    assert got.method == "minimal" and got.minimal and linear.minimal
    tried = dict(got.tried)
    assert set(range(n_start, want + 1)) <= set(tried)
    assert all(tried[n] < 0 for n in range(n_start, want)) and tried[want] >= 0
    # the N returned is decided on the plain fit: its margin is the plain search's
    assert tried[want] == screen.reference_margin(u, demo.q, w, blocks)(want)


@pytest.mark.parametrize("seed", range(4))
def test_holes_in_the_clock(host: Host, seed: int) -> None:
    """Spans with few or no samples: near-singular N go to the plain fit, singular ones are infeasible."""
    demo = demo_of(seed, sigma=True, gaps=True)
    u, w = fit.sample_parameters(demo.t), np.ones(demo.n)
    blocks = rows(host, demo, "ball", 0.002, 0.01)
    want = exhaustive_n(u, demo.q, w, blocks, 3)
    got = fit.search_n(u, demo.q, w, blocks)
    assert want == got.N and got.minimal


def test_the_fast_search_says_when_it_is_not_minimal(host: Host) -> None:
    demo = demo_of(1, sigma=True)
    u, w = fit.sample_parameters(demo.t), np.ones(demo.n)
    blocks = rows(host, demo, "cylinder", 0.0015, 0.006)
    fast = fit.search_n(u, demo.q, w, blocks, method="fast")
    minimal = fit.search_n(u, demo.q, w, blocks)
    assert fast.N >= minimal.N
    assert fast.minimal == all(n in dict(fast.tried) for n in range(3, fast.N))


@pytest.mark.parametrize("weighted", [False, True])
@pytest.mark.parametrize("gaps", [False, True])
def test_prefix_fits_are_the_moment_fits(weighted: bool, gaps: bool) -> None:
    """Every N of a batch, small and large, as MomentFit fits it, to rounding; and its errors at any samples."""
    demo = demo_of(2, sigma=True, gaps=gaps)
    u = fit.sample_parameters(demo.t)
    w = np.random.default_rng(3).uniform(0.5, 2.0, demo.n) if weighted else np.ones(demo.n)
    ref, fast = lsq.MomentFit(u, demo.q, w), prefix.PrefixMoments(u, demo.q, w)
    scale = float(np.abs(demo.q).max())
    idx = np.unique(np.r_[0, np.arange(1, demo.n, 7), demo.n - 1])
    for ns in ([3], list(range(3, 12)), list(range(12, 80, 3)), [150, 40, 400, 41]):
        fits = fast.solve(np.array(ns))
        errs = fast.errors(fits, idx)
        for i, n in enumerate(ns):
            try:
                p, tau, bounds = ref.solve(n)
            except np.linalg.LinAlgError:
                assert not fits.cond[i] <= screen.COND_MAX
                continue
            if fits.cond[i] > screen.COND_MAX:
                continue  # the search decides such an N on MomentFit
            np.testing.assert_allclose(fits.of(i), p, rtol=0, atol=1e-12 * scale)
            np.testing.assert_allclose(errs[i], ref.errors(p, tau, bounds)[:, idx], rtol=0, atol=1e-12 * scale)


def test_screen_margins_are_no_lower_than_the_true_ones(host: Host) -> None:
    demo = demo_of(4, sigma=True)
    u, w = fit.sample_parameters(demo.t), np.ones(demo.n)
    blocks = rows(host, demo, "box", 0.0015, 0.006)
    plain = screen.reference_margin(u, demo.q, w, blocks, prescreen=1)
    scr = screen.Screen(u, demo.q, w, blocks)
    for n, margin in scr.scan(range(3, 60)):
        true = plain(n)
        assert (margin >= 0) == (true >= 0), n
        if margin < 0:
            assert margin >= true - 1e-12 or math.isinf(true), n
        else:
            assert margin == true


def _manifest(tmp_path: Path, name: str, *args: str) -> dict:
    out = tmp_path / name
    assert cli.main(["run", str(EXAMPLE), "--out", str(out), "-q", "-e", "spline-json", *args]) == 0
    doc: dict = json.loads((out / "manifest.json").read_text())
    return doc


def test_the_job_reports_the_minimal_n_and_the_same_fit_as_the_linear_search(tmp_path: Path) -> None:
    minimal = _manifest(tmp_path, "minimal")
    linear = _manifest(tmp_path, "linear", "--search", "linear")
    fast = _manifest(tmp_path, "fast", "--search", "fast")
    assert minimal["search"]["method"] == "minimal" and minimal["search"]["minimal"] is True
    assert linear["search"]["minimal"] is True and isinstance(fast["search"]["minimal"], bool)
    assert minimal["search"]["N"] == linear["search"]["N"] <= fast["search"]["N"]
    assert minimal["cost"]["J"] == pytest.approx(linear["cost"]["J"], rel=1e-9)
