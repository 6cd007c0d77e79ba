"""Spline core against scipy, numerical integration and the paper's appendix B."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.integrate import quad
from scipy.interpolate import BSpline as ScipyBSpline

from emgpost import spline as bs
from emgpost.engine.search import sample_parameters

from .. import fitref


@pytest.mark.parametrize("n", [3, 4, 5, 9, 40, 257])
@pytest.mark.parametrize("nu", [0, 1, 2, 3])
def test_evaluation_matches_scipy(n: int, nu: int, rng: np.random.Generator) -> None:
    coef = rng.normal(size=(n + 1, 3))
    s = bs.BSpline.uniform(coef)
    ref = ScipyBSpline(s.knots, coef, 3)
    u = np.concatenate([np.linspace(0, 1, 2001), rng.uniform(0, 1, 500), s.knots])
    for got in (s.evaluate(u, nu), s(u, nu)):  # this module's Cox-de Boor, and what __call__ uses
        want = ref(u, nu)
        assert np.abs(got - want).max() <= 1e-12 * max(1.0, np.abs(want).max())


def test_knots_are_the_papers() -> None:
    n = 10  # N = 10: internal knots j/(N-2), j = 0..N-2, ends repeated 4 times
    k = bs.clamped_uniform_knots(n + 1)
    assert len(k) == n + 1 + 4
    np.testing.assert_allclose(k[3:-3], np.arange(n - 1) / (n - 2), atol=1e-15)
    assert np.all(k[:4] == 0) and np.all(k[-4:] == 1)


def test_design_matrix_is_sparse_and_partition_of_unity(rng: np.random.Generator) -> None:
    knots = bs.clamped_uniform_knots(31)
    u = np.sort(rng.uniform(0, 1, 1000))
    b = bs.design_matrix(knots, 3, u)
    assert sp.issparse(b) and b.shape == (1000, 31)
    assert b.getnnz(axis=1).max() <= 4
    np.testing.assert_allclose(np.asarray(b.sum(axis=1)).ravel(), 1.0, atol=1e-14)
    assert b.min() >= 0


@pytest.mark.parametrize("n", [3, 4, 7, 30])
def test_gram_matches_numerical_integration(n: int, rng: np.random.Generator) -> None:
    coef = rng.normal(size=(n + 1, 2))
    s = bs.BSpline.uniform(coef)
    ref = ScipyBSpline(s.knots, coef, 3)
    breaks = np.unique(s.knots)
    numeric = sum(
        quad(lambda x: float(np.sum(ref(x, 2) ** 2)), a, b, epsabs=0, epsrel=1e-13)[0]
        for a, b in zip(breaks[:-1], breaks[1:], strict=True)
    )
    assert s.curvature_cost() == pytest.approx(numeric, rel=1e-11)
    g = bs.gram_second_derivative(s.knots)
    assert abs(g - g.T).max() < 1e-9 * abs(g).max()
    dense = g.toarray()
    assert np.all(dense[np.abs(np.subtract.outer(np.arange(n + 1), np.arange(n + 1))) > 3] == 0)  # bandwidth p


# -- the paper's appendix B, as printed, and what is wrong with it -----------------


def _u(j: int, n: int) -> float:
    return 0.0 if j < 0 else 1.0 if j > n - 2 else j / (n - 2)


def paper_a(n: int) -> np.ndarray:
    """Appendix B's tridiagonal A, as printed."""
    a = np.zeros((n - 1, n - 1))
    for j in range(n - 1):
        a[j, j] = 2 * ((_u(j, n) - _u(j - 1, n)) + (_u(j + 1, n) - _u(j, n)))
        if j + 1 < n - 1:
            a[j, j + 1] = a[j + 1, j] = _u(j + 1, n) - _u(j, n)
    return a


def paper_c_row(j: int, n: int, *, printed: bool) -> tuple[float, float, float]:
    """(c_j1, c_j2, c_j3); ``printed`` uses u_{j+1,j-1} twice in c_j1 as the paper does."""
    a = _u(j + 1, n) - _u(j - 1, n)
    b = a if printed else _u(j + 1, n) - _u(j - 2, n)
    c = _u(j + 2, n) - _u(j - 1, n)
    return 6 / (a * b), -6 / a * (1 / b + 1 / c), 6 / (a * c)


@pytest.mark.parametrize("n", [5, 8, 20])
def test_paper_a_and_c(n: int, rng: np.random.Generator) -> None:
    """Findings recorded in docs/math.md:

    1. c_{j,1} and c_{j,2} have u_{j+1,j-1} where u_{j+1,j-2} belongs
       (the first-derivative knot span t_{j+4} - t_{j+1});
    2. with that corrected, C is exactly the second-derivative operator, and
       A = 6 × the exact mass matrix of the degree-1 basis of s'', so the
       paper's J2 is 6 ∫||s''||²;
    3. P̂ must hold c_{0,1} q_0 (printed: c_{0,2} q_0) and N-3 zero rows
       (printed: N-4); eq. (23) needs Q̂, not Q, and B_N^p, not B_n^p, in q̂_j.
    """
    coef = rng.normal(size=(n + 1, 3))
    s = bs.BSpline.uniform(coef)
    d2 = (bs.derivative_operator(s.knots[1:-1], 2) @ bs.derivative_operator(s.knots, 3)).toarray()
    full = {printed: np.zeros((n - 1, n + 1)) for printed in (True, False)}
    for printed, mat in full.items():
        for j in range(n - 1):
            mat[j, j : j + 3] = paper_c_row(j, n, printed=printed)
    np.testing.assert_allclose(full[False], d2, rtol=1e-12, atol=1e-9)
    assert np.abs(full[True] - d2).max() > 1.0  # the printed C is not the operator
    exact = s.curvature_cost()
    r = full[False] @ coef
    assert np.trace(r.T @ paper_a(n) @ r) == pytest.approx(6 * exact, rel=1e-12)
    # P̂: the known end points moved to a constant term: row 0 carries c_{0,1} q_0.
    c_int, p_hat = full[False][:, 1:-1], full[False][:, [0, n]] @ coef[[0, n]]
    assert np.allclose(c_int @ coef[1:-1] + p_hat, r)
    assert np.allclose(p_hat[0], full[False][0, 0] * coef[0]) and np.count_nonzero(np.abs(p_hat).sum(axis=1) > 0) == 2
    assert paper_c_row(0, n, printed=False)[0] != paper_c_row(0, n, printed=False)[1]


def test_closed_form_matches_dense_normal_equations(rng: np.random.Generator) -> None:
    t = np.sort(rng.uniform(0, 10, 400))
    q = np.column_stack([np.sin(t), np.cos(2 * t), t / 10]) + rng.normal(scale=1e-3, size=(400, 3))
    u = sample_parameters(t)
    w = rng.uniform(0.5, 2.0, 400)
    for lam in (0.0, 1e-5, 1e-2):
        system = fitref.System(u, q, w, 25)
        p = system.solve(lam)
        s = system.spline(p)
        # dense reference: minimise over interior points with everything explicit
        b = bs.design_matrix(s.knots, 3, u).toarray()
        g = bs.gram_second_derivative(s.knots).toarray()
        bi, bb = b[:, 1:-1], b[:, [0, -1]]
        pb = q[[0, -1]]
        h = bi.T @ (w[:, None] * bi) + lam * g[1:-1, 1:-1]
        rhs = bi.T @ (w[:, None] * (q - bb @ pb)) - lam * g[1:-1][:, [0, -1]] @ pb
        np.testing.assert_allclose(p, np.linalg.solve(h, rhs), rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(s(np.array([0.0, 1.0])), q[[0, -1]], atol=1e-14)
        # gradient of J vanishes: perturbing any control point raises J
        j0 = sum(system.costs(p) * np.array([1, lam]))
        for i in (0, 11, 22):
            dp = np.zeros_like(p)
            dp[i, 1] = 1e-6
            assert sum(system.costs(p + dp) * np.array([1, lam])) >= j0
