"""The prefix fits' shortcuts through the uniform cubics: span blocks and power coefficients as the plain products.

Interior spans (M > 8, two spans from either end) share the uniform B-spline cubics, so ``prefix`` works their
blocks of BᵀWB, their parts of BᵀWq and the fit's power coefficients out with one matrix product each and
only the end spans from their own tables. Here every span is worked out from its own table instead (what
``lsq.span_system`` does for one N) and the two must agree to rounding, for batches mixing small and large M.
"""

from __future__ import annotations

import numpy as np

from emgpost.engine import lsq, prefix
from emgpost.engine import search as fit

from .test_minimal_search import demo_of


def test_span_blocks_are_the_tables_products() -> None:
    rng = np.random.default_rng(5)
    ms = np.array([1, 2, 5, 8, 9, 10, 40, 3])
    total = int(ms.sum())
    mom = rng.uniform(0.1, 2.0, (total, 7))
    qmom = rng.normal(size=(total, 4, 3))
    c = prefix.span_tables(ms)
    ends = np.flatnonzero(prefix._end_spans(ms))
    assert len(ends) < total  # some spans take the uniform shortcut
    blocks, rhs = prefix.full_span_blocks(mom, qmom, c[ends], ends)
    hank = mom[:, np.arange(4)[:, None] + np.arange(4)[None, :]]
    np.testing.assert_allclose(blocks, c @ hank @ c.transpose(0, 2, 1), rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(rhs, c @ qmom, rtol=1e-13, atol=1e-13)
    # every span's own table is lsq's, whatever its M (beyond 8 spans the end tables are M = 9's, to rounding)
    start = 0
    for m in ms.tolist():
        np.testing.assert_allclose(c[start : start + m], lsq.span_polynomials(m), rtol=0, atol=1e-13)
        start += m


def test_power_coefficients_are_the_tables_products() -> None:
    demo = demo_of(1, sigma=True)
    u = fit.sample_parameters(demo.t)
    fast = prefix.PrefixMoments(u, demo.q, np.ones(demo.n))
    fits = fast.solve(np.array([3, 4, 9, 10, 11, 30, 95]))
    which = np.repeat(np.arange(len(fits.ns)), fits.ns - 2)
    first = fits.off[which] + np.arange(len(which)) - fits.span_off[which]
    win = fits.p[first[:, None] + np.arange(4)[None, :]]
    want = np.einsum("sap,sad->spd", fits.c, win)
    scale = float(np.abs(demo.q).max())
    np.testing.assert_allclose(fits.power(), want, rtol=0, atol=1e-13 * scale)
    np.testing.assert_array_equal(fits.power_rows(), fits.power().transpose(1, 2, 0))
    # one fit alone shares the batch's coefficients, and its errors are the batch's row
    idx = np.arange(0, demo.n, 5)
    np.testing.assert_array_equal(fast.errors(fits.one(5), idx)[0], fast.errors(fits, idx)[5])
