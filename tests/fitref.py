"""The reference formulation of the least-squares system, for the tests only.

``System`` builds the design and normal matrices of one demonstration and one N
from the basis values; the fit itself uses ``emgpost.engine.lsq.MomentFit``, which
builds the same normal equations from span moments. The tests hold the two
together (tests/engine/test_lsq.py, tests/engine/test_spline.py, tests/jobs/test_pipeline.py).
"""

from __future__ import annotations

import functools

import numpy as np
import scipy.sparse as sp

from emgpost import spline as bs
from emgpost.engine.search import MIN_N
from emgpost.errors import UsageError
from emgpost.problem import BasisRows
from emgpost.types import FloatArray


class Workspace:
    """What every N of one demonstration shares: weighted samples and a scratch buffer."""

    def __init__(self, q: FloatArray, w: FloatArray) -> None:
        self.unit_w = bool(np.all(w == 1.0))
        self.wqt = np.ascontiguousarray((w[:, None] * q).T)  # (d, n)
        self._buf: FloatArray | None = None

    def buffer(self, rows: int) -> np.ndarray:
        """A reusable (rows, n) scratch array (allocating 10 MB per N costs page faults)."""
        n = self.wqt.shape[1]
        if self._buf is None or self._buf.shape != (rows, n):
            self._buf = np.empty((rows, n))
        return self._buf


class System:
    """Design and normal matrices for one demonstration and one N, from the basis values.

    The reference formulation: the search and the solve use ``lsq.MomentFit``,
    which builds the same normal equations from span moments; the tests hold
    the two together.
    """

    def __init__(self, u: FloatArray, q: FloatArray, w: FloatArray, n: int, work: Workspace | None = None) -> None:
        if n < MIN_N:
            raise UsageError(f"N must be at least {MIN_N} (N+1 control points of a cubic), got {n}")
        self.u, self.q, self.w, self.N = u, q, w, n
        ws = work or Workspace(q, w)
        self.knots = bs.clamped_uniform_knots(n + 1)
        first, vals = bs.uniform_basis_values(n + 1, u)
        self.first, self.vals = first, vals
        self.rows = BasisRows(first=first - 1, vals=vals, n_int=n - 1)
        self.p_bnd = np.vstack([q[0], q[-1]])
        # BᵀWB and BᵀW(q - boundary part) straight from the 4 non-zeros per row.
        # u is sorted, so the samples of one span are contiguous: one reduceat
        # sums every product per span, with no sparse matrix product. Rows are
        # quantities, columns samples, so every operation runs on contiguous memory.
        m, d = n + 1, q.shape[1]
        vt = np.ascontiguousarray(vals.T)  # (4, n)
        wv = vt if ws.unit_w else w[None, :] * vt
        pairs = [(a, o) for o in range(4) for a in range(4 - o)]
        prods = ws.buffer(len(pairs) + 4 * d)
        for i, (a, o) in enumerate(pairs):
            np.multiply(wv[a], vt[a + o], out=prods[i])
        for a in range(4):
            np.multiply(vt[a][None, :], ws.wqt, out=prods[len(pairs) + a * d : len(pairs) + (a + 1) * d])
        starts = np.flatnonzero(np.r_[True, first[1:] != first[:-1]])
        sums = np.add.reduceat(prods, starts, axis=1)
        spans = first[starts]
        band = np.zeros((4, m))  # band[o, r] = (BᵀWB)[r, r + o]
        r_full = np.zeros((m, d))
        for i, (a, o) in enumerate(pairs):
            band[o, spans + a] += sums[i]
        for a in range(4):
            r_full[spans + a] += sums[len(pairs) + a * d : len(pairs) + (a + 1) * d].T
        # The fixed end points: take their part out of the right-hand side (only
        # the samples of the first and last span see them).
        for mask, col, point in ((first == 0, 0, q[0]), (first + 3 == n, 3, q[-1])):
            idx = np.flatnonzero(mask)
            if len(idx):
                coef = w[idx] * vals[idx, col]
                for a in range(4):
                    np.add.at(r_full, first[idx] + a, -np.outer(coef * vals[idx, a], point))  # indices repeat
        self.r0 = r_full[1:n]
        ni = n - 1
        self.h0 = sp.csc_matrix(
            sp.diags(
                [band[o, 1 : 1 + ni - o] for o in range(1, 4) if ni - o > 0][::-1]
                + [band[0, 1:n]]
                + [band[o, 1 : 1 + ni - o] for o in range(1, 4) if ni - o > 0],
                [-o for o in range(1, 4) if ni - o > 0][::-1] + [0] + [o for o in range(1, 4) if ni - o > 0],
                shape=(ni, ni),
            )
        )

    @functools.cached_property
    def gram(self) -> sp.csc_matrix:
        """Exact Gram matrix of B''_i over all N+1 control points."""
        return bs.gram_second_derivative(self.knots)

    def hessian(self, lam: float) -> sp.csc_matrix:
        """H = BᵀWB + λ G over the interior control points (bandwidth 3)."""
        if lam == 0:
            return self.h0
        return sp.csc_matrix(self.h0 + lam * self.gram[1:-1, 1:-1])

    def rhs(self, lam: float) -> FloatArray:
        """Right-hand side of eq. (23) with the fixed end points moved over."""
        if lam == 0:
            return self.r0
        return self.r0 - lam * (self.gram[1:-1][:, [0, self.N]] @ self.p_bnd)

    def spline(self, p_int: FloatArray) -> bs.BSpline:
        """The spline with these interior control points and the fixed ends."""
        return bs.BSpline(knots=self.knots, coef=np.vstack([self.q[0], p_int, self.q[-1]]))

    def solve(self, lam: float) -> FloatArray:
        """Closed-form interior control points (eq. 23), banded Cholesky."""
        return bs.solve_banded_spd(self.hessian(lam), self.rhs(lam), bs.DEGREE)

    def errors(self, p_int: FloatArray) -> FloatArray:
        """e_j = s(u*_j) - q_j for all samples, (n, d)."""
        coef = np.vstack([self.q[0], p_int, self.q[-1]])
        return self.design @ coef - self.q

    @functools.cached_property
    def design(self) -> sp.csr_matrix:
        """B over all N+1 control points, (n, N+1), 4 non-zeros per row."""
        n = len(self.u)
        cols = (self.first[:, None] + np.arange(4)[None, :]).ravel()
        return sp.csr_matrix((self.vals.ravel(), cols, np.arange(0, 4 * n + 1, 4)), shape=(n, self.N + 1))

    def costs(self, p_int: FloatArray) -> tuple[float, float]:
        """(J1, J2) for these interior control points."""
        e = self.errors(p_int)
        coef = np.vstack([self.q[0], p_int, self.q[-1]])
        return float(np.sum(self.w[:, None] * e * e)), float(np.einsum("id,id->", coef, self.gram @ coef))
