"""Span-moment least squares and the cone-block fast paths agree with the plain formulations."""

from __future__ import annotations

import numpy as np
import pytest

from emgpost import problem
from emgpost import spline as bs
from emgpost.engine import lsq
from emgpost.engine import search as fit
from emgpost.jobs.plugins import Host
from emgpost.testing.synth import experiment1_demo
from emgpost.types import ConeBlock, Demonstration, ToleranceProfile

from .. import fitref


@pytest.fixture(scope="module")
def demo() -> Demonstration:
    s = experiment1_demo(duration=6.0, rate=500.0, seed=4)
    return Demonstration(t=s.t, q=s.q, axes=("x", "y", "z"), sigma=s.sigma)


@pytest.mark.parametrize("weighted", [False, True])
@pytest.mark.parametrize("n", [3, 4, 5, 6, 7, 8, 9, 12, 40, 150])
def test_moment_fit_matches_the_design_matrix_fit(demo: Demonstration, n: int, weighted: bool) -> None:
    u = fit.sample_parameters(demo.t)
    w = np.random.default_rng(n).uniform(0.5, 2.0, demo.n) if weighted else np.ones(demo.n)
    ref = fitref.System(u, demo.q, w, n)
    p_ref = ref.solve(0.0)
    mf = lsq.MomentFit(u, demo.q, w)
    p, tau, bounds = mf.solve(n)
    np.testing.assert_allclose(p[1:-1], p_ref, atol=1e-11 * np.abs(p_ref).max())
    np.testing.assert_array_equal(p[0], demo.q[0])
    e_ref = ref.errors(p_ref)
    np.testing.assert_allclose(mf.errors(p, tau, bounds).T, e_ref, atol=1e-12)
    np.testing.assert_allclose(mf.errors(p, tau, bounds, 7).T, e_ref[::7], atol=1e-12)
    # the smoothing fit too: normal equations plus λ times the closed-form Gram band
    lam = 1e-4
    band, rhs, _, _ = mf.normal(n)
    p_s = mf.pinned_solve(band + lam * lsq.gram_band_uniform(n), rhs)
    np.testing.assert_allclose(p_s[1:-1], ref.solve(lam), atol=1e-10 * np.abs(p_ref).max())


@pytest.mark.parametrize("n", [3, 4, 5, 7, 8, 9, 10, 11, 60])
def test_closed_form_gram_band(n: int) -> None:
    gram = bs.gram_second_derivative(bs.clamped_uniform_knots(n + 1))
    band = lsq.gram_band_uniform(n)
    diagonals = np.array([np.r_[gram.diagonal(o), np.zeros(o)] for o in range(4)])  # band[o, r] = G[r, r + o]
    np.testing.assert_allclose(band, diagonals, rtol=0, atol=1e-12 * np.abs(band).max())
    p = np.random.default_rng(n).normal(size=(n + 1, 3))
    assert lsq.band_quadratic(band, p) == pytest.approx(float(np.einsum("id,id->", p, gram @ p)), rel=1e-12)


@pytest.mark.parametrize("m", [1, 2, 3, 4, 5, 8, 9, 10, 20, 300])
def test_span_polynomials_are_the_basis(m: int) -> None:
    """Each span's cubics (the closed-form interior, the recovered ends) give Cox-de Boor's values."""
    c = lsq.span_polynomials(m)
    u = np.sort(np.random.default_rng(m).uniform(0, 1, 4000))
    first, vals = bs.basis_values(bs.clamped_uniform_knots(m + 3), 3, u)
    tau = u * m - first
    poly = np.einsum("kap,kp->ka", c[first], tau[:, None] ** np.arange(4))
    np.testing.assert_allclose(poly, vals, atol=1e-13)
    if m > 8:
        np.testing.assert_array_equal(c[2 : m - 2], np.broadcast_to(lsq.UNIFORM, (m - 4, 4, 4)))


def _slow_margin(blk: ConeBlock, e: np.ndarray) -> np.ndarray:
    """h - G e per sample, then the cone margin, with nothing clever."""
    s = blk.h - np.einsum("kmd,kd->km", np.asarray(blk.G), e[blk.samples])
    if blk.kind == "nonneg":
        return s.min(axis=1)
    if blk.kind == "zero":
        return -np.abs(s).max(axis=1)
    return s[:, 0] - np.linalg.norm(s[:, 1:], axis=1)


@pytest.mark.parametrize("cset", ["box", "ball", "cylinder"])
@pytest.mark.parametrize("inscribed", [False, True])
def test_margin_check_matches_plain_evaluation(host: Host, demo: Demonstration, cset: str, inscribed: bool) -> None:
    u = fit.sample_parameters(demo.t)
    rho = np.full(demo.n, 0.004)
    blocks = problem.shrink(
        host.registry.constraint_sets[cset].rows(demo, u, ToleranceProfile(rho=rho), {}).blocks, 1e-6
    )
    if inscribed:
        blocks, _ = problem.inscribe(blocks)
    rng = np.random.default_rng(1)
    for scale in (0.001, 0.003, 0.006):
        e = rng.normal(scale=scale, size=(demo.n, 3))
        if inscribed:  # signs agree with the facets; values are lower bounds where a sample is surely inside
            slow = min(float(blk.slack(e).min()) for blk in blocks)
        else:
            slow = min(float(_slow_margin(blk, e).min()) for blk in blocks)
        fast = problem.worst_margin(blocks, e)
        assert (fast >= 0) == (slow >= 0)
        if slow < 0:
            assert fast == pytest.approx(slow, abs=1e-15)
        for step in (3, 8):
            sub = problem.MarginCheck(blocks, step)(np.ascontiguousarray(e[::step].T))
            keep = [blk.take(np.flatnonzero(blk.samples % step == 0)) for blk in blocks]
            ref = (
                min(float(_slow_margin(b, e).min(initial=np.inf)) for b in keep)
                if not inscribed
                else min(float(b.slack(e).min(initial=np.inf)) for b in keep)
            )
            assert (sub >= 0) == (ref >= 0)
            if ref < 0:
                assert sub == pytest.approx(ref, abs=1e-15)


def test_shared_rows_and_pairs_are_detected_and_exact() -> None:
    rng = np.random.default_rng(2)
    k, d = 500, 3
    eye = np.eye(d)
    rho = rng.uniform(0.001, 0.01, (k, d))
    box = ConeBlock(
        kind="nonneg",
        label="box",
        samples=np.arange(1, k + 1),
        G=np.broadcast_to(np.vstack([eye, -eye]), (k, 2 * d, d)),
        h=np.hstack([rho, rho]),
    )
    assert box.shared_G is not None and box.paired and box.sample_span == (1, k + 1)
    assert box.G.base is not None  # the broadcast view was kept, not copied per sample
    g = rng.normal(size=(k, 4, d))
    scattered = ConeBlock(
        kind="nonneg", label="scattered", samples=np.arange(0, 2 * k, 2), G=g, h=rng.uniform(size=(k, 4))
    )
    assert scattered.shared_G is None and not scattered.paired and scattered.sample_span is None
    t_hat = rng.normal(size=(k, d))
    t_hat /= np.linalg.norm(t_hat, axis=1)[:, None]
    slab = ConeBlock(
        kind="nonneg",
        label="slab",
        samples=np.arange(0, 2 * k, 2),
        G=np.stack([t_hat, -t_hat], axis=1),
        h=np.column_stack([rho[:, 0], rho[:, 0]]),
    )  # per-sample ± pairs, like a cylinder's axial rows
    assert slab.shared_G is None and slab.paired
    disc_g = np.zeros((k, 3, d))
    disc_g[:, 1:] = rng.normal(size=(k, 2, d))
    disc = ConeBlock(
        kind="soc",
        label="disc",
        samples=np.arange(1, k + 1),
        G=disc_g,
        h=np.column_stack([rho[:, 1], np.zeros((k, 2))]),
    )  # t does not depend on e, like the radial rows
    assert disc.zero_t_row
    e = rng.normal(scale=0.005, size=(2 * k + 2, d))
    for blk in (box, scattered, slab, disc):
        np.testing.assert_allclose(blk.margin(e), _slow_margin(blk, e), atol=1e-15)
        idx = np.array([3, 7, 100])
        np.testing.assert_allclose(
            blk.slack_at(idx, e), (blk.h - np.einsum("kmd,kd->km", blk.G, e[blk.samples]))[idx], atol=1e-15
        )
        sub = blk.take(idx)
        np.testing.assert_allclose(sub.margin(e), _slow_margin(blk, e)[idx], atol=1e-15)
