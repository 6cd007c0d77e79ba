"""Clamped uniform B-splines: knots, basis, design matrices, Gram matrix, evaluation.

The paper's trajectory (sec. III-A, appendix A) is a cubic B-spline on
[0, 1] with N+1 control points and uniform internal knots u_j = j/(N-2),
the end knots repeated p+1 times. Everything here is vectorised over samples
and returns sparse matrices; there is no per-sample Python loop.

Paper cross-check (see docs/math.md and tests/engine/test_spline.py): appendix B's
matrix A is 6x the exact mass matrix of the degree-1 basis of s'' and its C has
a misprinted denominator, so ``gram_second_derivative`` is computed from first
principles (2-point Gauss-Legendre per span, exact for the piecewise-linear
s'') rather than from the printed matrices.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from emgpost.types import FloatArray, IntArray, freeze

DEGREE = 3


def clamped_uniform_knots(n_ctrl: int, degree: int = DEGREE) -> FloatArray:
    """Knot vector on [0, 1] for ``n_ctrl`` = N+1 control points.

    Internal knots are uniform, j/(N-p+1) for j = 1..N-p (appendix A), and the
    ends are repeated p+1 times; length n_ctrl + p + 1.
    """
    n_spans = n_ctrl - degree
    if n_spans < 1:
        raise ValueError(f"a degree-{degree} spline needs at least {degree + 1} control points, got {n_ctrl}")
    inner = np.linspace(0.0, 1.0, n_spans + 1)
    return np.concatenate([np.zeros(degree), inner, np.ones(degree)])


def find_spans(knots: FloatArray, degree: int, u: FloatArray) -> IntArray:
    """Index i with knots[i] <= u < knots[i+1] (the last span includes u = 1)."""
    n_ctrl = len(knots) - degree - 1
    span = np.searchsorted(knots, u, side="right") - 1
    return np.clip(span, degree, n_ctrl - 1).astype(np.int64)


def basis_values(knots: FloatArray, degree: int, u: FloatArray) -> tuple[IntArray, FloatArray]:
    """The p+1 non-zero basis functions at each u (Cox-de Boor, NURBS book A2.2).

    Returns ``(first, vals)``: ``vals[s, r]`` is B_{first[s]+r}(u[s]).
    """
    u = np.asarray(u, dtype=np.float64)
    span = find_spans(knots, degree, u)
    m = u.shape[0]
    vals = np.zeros((m, degree + 1))
    vals[:, 0] = 1.0
    left = np.zeros((m, degree + 1))
    right = np.zeros((m, degree + 1))
    for j in range(1, degree + 1):
        left[:, j] = u - knots[span + 1 - j]
        right[:, j] = knots[span + j] - u
        saved = np.zeros(m)
        for r in range(j):
            temp = vals[:, r] / (right[:, r + 1] + left[:, j - r])
            vals[:, r] = saved + right[:, r + 1] * temp
            saved = left[:, j - r] * temp
        vals[:, j] = saved
    return span - degree, vals


def uniform_basis_values(n_ctrl: int, u: FloatArray) -> tuple[IntArray, FloatArray]:
    """``basis_values`` for the clamped uniform cubic knots, in closed form where possible.

    On a span whose six surrounding knots are all distinct (every span but the
    two at each end) the four non-zero basis functions are the uniform cubic
    B-spline pieces in the local coordinate s in [0, 1); only the end spans
    need the Cox-de Boor recursion. Same result to rounding, several times faster.
    """
    u = np.asarray(u, dtype=np.float64)
    n_spans = n_ctrl - DEGREE
    x = u * n_spans
    k = np.clip(np.floor(x), 0, n_spans - 1).astype(np.int64)
    s = x - k
    s2, s3 = s * s, s * s * s
    vals = np.empty((u.shape[0], 4))
    vals[:, 0] = (1 - s) ** 3 / 6
    vals[:, 1] = (3 * s3 - 6 * s2 + 4) / 6
    vals[:, 2] = (-3 * s3 + 3 * s2 + 3 * s + 1) / 6
    vals[:, 3] = s3 / 6
    ends = (k < 2) | (k > n_spans - 3)
    if ends.any():
        _, vals[ends] = basis_values(clamped_uniform_knots(n_ctrl), DEGREE, u[ends])
    return k, vals


def design_matrix(knots: FloatArray, degree: int, u: FloatArray) -> sp.csr_matrix:
    """Sparse (len(u), n_ctrl) matrix of basis values, p+1 non-zeros per row."""
    n_ctrl = len(knots) - degree - 1
    first, vals = basis_values(knots, degree, u)
    m = vals.shape[0]
    cols = first[:, None] + np.arange(degree + 1)[None, :]
    indptr = np.arange(0, m * (degree + 1) + 1, degree + 1)
    return sp.csr_matrix((vals.ravel(), cols.ravel(), indptr), shape=(m, n_ctrl))


def derivative_operator(knots: FloatArray, degree: int) -> sp.csr_matrix:
    """D with (D @ P) the control points of s' on ``knots[1:-1]`` (degree p-1).

    Q_i = p (P_{i+1} - P_i) / (t_{i+p+1} - t_{i+1}); shape (n_ctrl-1, n_ctrl).
    """
    n_ctrl = len(knots) - degree - 1
    i = np.arange(n_ctrl - 1)
    scale = degree / (knots[i + degree + 1] - knots[i + 1])
    return sp.csr_matrix(
        (np.concatenate([-scale, scale]), (np.concatenate([i, i]), np.concatenate([i, i + 1]))),
        shape=(n_ctrl - 1, n_ctrl),
    )


def gram_second_derivative(knots: FloatArray, degree: int = DEGREE) -> sp.csc_matrix:
    """Exact G with ∫₀¹ ||s''(u)||² du = tr(Pᵀ G P), symmetric, bandwidth p.

    s'' has degree p-2, so the integrand has degree 2(p-2) and (p-1)-point
    Gauss-Legendre per knot span is exact (2 points for a cubic).
    """
    if degree < 2:
        raise ValueError("the curvature cost needs degree >= 2")
    d1 = derivative_operator(knots, degree)
    d2 = derivative_operator(knots[1:-1], degree - 1) @ d1
    k2 = knots[2:-2]
    breaks = np.unique(knots)
    a, b = breaks[:-1], breaks[1:]
    x, w = np.polynomial.legendre.leggauss(degree - 1)
    nodes = (0.5 * (b - a)[:, None] * x[None, :] + 0.5 * (a + b)[:, None]).ravel()
    weights = (0.5 * (b - a)[:, None] * w[None, :]).ravel()
    basis = design_matrix(k2, degree - 2, nodes)
    mass = basis.T @ sp.diags(weights) @ basis
    return sp.csc_matrix(d2.T @ mass @ d2)


def band_of(matrix: sp.csc_matrix | sp.csr_matrix, bandwidth: int) -> FloatArray:
    """Upper band storage for ``scipy.linalg.solveh_banded`` (rows = bandwidth+1)."""
    n = matrix.shape[0]
    dia = sp.dia_matrix(matrix)
    band = np.zeros((bandwidth + 1, n))
    for offset, row in zip(dia.offsets, dia.data, strict=True):
        if 0 <= offset <= bandwidth:
            # dia stores diagonal k at columns k..n-1 of its data row.
            band[bandwidth - offset, offset:] = row[offset:]
    return band


def solve_banded_spd(matrix: sp.csc_matrix | sp.csr_matrix, rhs: FloatArray, bandwidth: int) -> FloatArray:
    """Solve ``matrix @ x = rhs`` by banded Cholesky (raises LinAlgError if not SPD)."""
    return sla.solveh_banded(band_of(matrix, bandwidth), rhs, lower=False, check_finite=False)


@dataclass(frozen=True, eq=False, slots=True, kw_only=True)
class BSpline:
    """A B-spline curve s(u) = Σ P_i B_i(u) on [0, 1]."""

    knots: FloatArray  # (n_ctrl + degree + 1,) dimensionless
    coef: FloatArray  # (n_ctrl, d) control points in units of the demonstration
    degree: int = DEGREE
    _compiled: dict[int, Any] = field(init=False, repr=False, compare=False)  # nu -> scipy's spline of s^(nu)

    def __post_init__(self) -> None:
        freeze(self, "knots", "coef")
        object.__setattr__(self, "_compiled", {})
        if self.coef.ndim != 2 or self.coef.shape[0] != len(self.knots) - self.degree - 1:
            raise ValueError(
                f"{len(self.knots)} knots and degree {self.degree} need "
                f"{len(self.knots) - self.degree - 1} control points, got {self.coef.shape}"
            )

    @classmethod
    def uniform(cls, coef: FloatArray, degree: int = DEGREE) -> BSpline:
        """The clamped uniform spline with these control points."""
        return cls(knots=clamped_uniform_knots(len(coef), degree), coef=coef, degree=degree)

    @property
    def n_ctrl(self) -> int:
        """N + 1."""
        return int(self.coef.shape[0])

    def derivative(self, order: int = 1) -> BSpline:
        """The spline of d^order s / du^order (degree drops by ``order``)."""
        spline: BSpline = self
        for _ in range(order):
            if spline.degree == 0:
                return BSpline(
                    knots=spline.knots[1:-1], coef=np.zeros((spline.n_ctrl - 1, self.coef.shape[1])), degree=0
                )
            d = derivative_operator(spline.knots, spline.degree)
            spline = BSpline(knots=spline.knots[1:-1], coef=d @ spline.coef, degree=spline.degree - 1)
        return spline

    def __call__(self, u: FloatArray, nu: int = 0) -> FloatArray:
        """s^(nu)(u), shape (len(u), d), evaluated by scipy's compiled de Boor.

        Trajectories are sampled at the demonstration's rate several times per
        job (metrics, exports); scipy's evaluator is 4x faster than building
        the design matrix. ``evaluate`` is this module's own, for the tests
        that hold the two against each other.
        """
        u = np.atleast_1d(np.asarray(u, dtype=np.float64))
        if nu > self.degree:
            return np.zeros((u.shape[0], self.coef.shape[1]))
        if nu not in self._compiled:
            from scipy.interpolate import BSpline as ScipyBSpline

            base = ScipyBSpline(self.knots, self.coef, self.degree, extrapolate=False)
            self._compiled[nu] = base.derivative(nu) if nu else base
        out = self._compiled[nu](np.clip(u, 0.0, 1.0))
        return np.ascontiguousarray(out)

    def evaluate(self, u: FloatArray, nu: int = 0) -> FloatArray:
        """s^(nu)(u) from this module's design matrix (Cox-de Boor), (len(u), d)."""
        spline = self.derivative(nu) if nu else self
        u = np.atleast_1d(np.asarray(u, dtype=np.float64))
        return design_matrix(spline.knots, spline.degree, u) @ spline.coef

    def curvature_cost(self) -> float:
        """J2 = ∫₀¹ ||s''(u)||² du, exactly."""
        g = gram_second_derivative(self.knots, self.degree)
        return float(np.einsum("id,id->", self.coef, g @ self.coef))
