"""Trajectory evaluation, the verification's re-evaluation and the banded solves without scipy.interpolate and scipy.linalg.

``emgpost.spline.compiled_spline`` and ``emgpost.engine.verify.errors_of`` call scipy's compiled de Boor
loaded alone, ``emgpost.spline.solveh_banded`` LAPACK through scipy.linalg's compiled wrapper loaded
alone; they must give scipy's bits, and a job must import neither package.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from scipy.interpolate import BSpline as ScipyBSpline

from emgpost.engine import verify
from emgpost.spline import BSpline, compiled_spline

from ..conftest import ROOT


@pytest.mark.parametrize("degree", [1, 2, 3, 5])
@pytest.mark.parametrize("n_ctrl", [8, 41, 300])
def test_values_and_derivatives_are_scipys_bits(degree: int, n_ctrl: int) -> None:
    rng = np.random.default_rng(n_ctrl + degree)
    s = BSpline.uniform(rng.normal(size=(n_ctrl, 3)), degree=degree)
    u = np.concatenate([[0.0, 1.0], rng.uniform(0.0, 1.0, 5000), np.linspace(0.0, 1.0, 101)])
    base = ScipyBSpline(s.knots, s.coef, s.degree, extrapolate=False)
    for nu in range(degree + 1):
        want = (base.derivative(nu) if nu else base)(u)
        np.testing.assert_array_equal(compiled_spline(s.knots, s.coef, s.degree, nu)(u), want)
        np.testing.assert_array_equal(s(u, nu), want)
    np.testing.assert_array_equal(verify.errors_of(s, u, np.ones((u.size, 3))), base(u) - 1.0)


def test_outside_the_parameter_range_is_nan_as_scipys() -> None:
    s = BSpline.uniform(np.arange(12.0).reshape(6, 2))
    u = np.array([-0.1, 0.5, 1.1])
    got = verify.errors_of(s, u, np.zeros((3, 2)))
    want = ScipyBSpline(s.knots, s.coef, s.degree, extrapolate=False)(u)
    np.testing.assert_array_equal(np.isnan(got), np.isnan(want))
    np.testing.assert_array_equal(got[1], want[1])


def test_a_job_imports_of_scipy_only_scipy_sparse(tmp_path) -> None:
    """The default job on a CSV (fit, verification, metrics, samples) in a new interpreter."""
    code = (
        "import json, sys\nfrom emgpost.app import cli\n"
        f"rc = cli.main(['run', '-q', {str(ROOT / 'fixtures' / 'demo_small.csv')!r}, '--out', {str(tmp_path / 'o')!r}])\n"
        "print(json.dumps([rc, sorted(m for m in sys.modules if m.startswith('scipy.interpolate')),\n"
        "  sorted({m.split('.')[1] for m in sys.modules if m.startswith('scipy.') and not m.split('.')[1][0] == '_'}),\n"
        "  [p for p in ('scipy.interpolate', 'scipy.linalg', 'scipy.ndimage', 'scipy.signal') if p in sys.modules]]))"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=False)
    assert proc.returncode == 0, proc.stderr[-3000:]
    rc, mods, packages, packages_imported = json.loads(proc.stdout.strip().splitlines()[-1])
    assert rc == 0
    assert mods == ["scipy.interpolate._dierckx"], mods
    # scipy.sparse (the fit's rows), and compiled modules loaded alone (de Boor, LAPACK, the box filter)
    assert packages == ["interpolate", "linalg", "ndimage", "sparse", "version"], packages
    assert not packages_imported, packages_imported  # of those, only the compiled modules loaded alone


@pytest.mark.parametrize(("bandwidth", "n"), [(1, 2), (1, 50), (3, 4), (3, 500), (5, 40)])
def test_banded_solve_is_scipys_bits(bandwidth: int, n: int) -> None:
    from scipy.linalg import solveh_banded as scipy_solveh

    from emgpost.spline import solveh_banded

    rng = np.random.default_rng(n + bandwidth)
    ab = rng.uniform(-1, 1, (bandwidth + 1, n))
    ab[-1] = 2.0 * (bandwidth + 1) + rng.uniform(0, 1, n)  # diagonally dominant: positive definite
    for b in (rng.normal(size=n), rng.normal(size=(n, 3))):
        np.testing.assert_array_equal(solveh_banded(ab, b), scipy_solveh(ab, b, lower=False, check_finite=False))


def test_banded_solve_of_a_matrix_not_positive_definite_raises_linalgerror() -> None:
    from emgpost.spline import solveh_banded

    ab = np.array([[0.0, 1.0, 1.0], [1.0, -1.0, 1.0]])
    with pytest.raises(np.linalg.LinAlgError, match="leading minor"):
        solveh_banded(ab, np.ones(3))
    ab = np.array([[0.0, 0.0, 3.0, 1.0], [0.0, 2.0, 0.0, 1.0], [1.0, 1.0, -5.0, 1.0]])
    with pytest.raises(np.linalg.LinAlgError, match="leading minor"):
        solveh_banded(ab, np.ones(4))


@pytest.mark.parametrize(("bandwidth", "n"), [(1, 2), (3, 4), (3, 500), (5, 40)])
def test_banded_cholesky_and_its_solve_are_scipys_bits(bandwidth: int, n: int) -> None:
    from scipy.linalg import cho_solve_banded as scipy_solve
    from scipy.linalg import cholesky_banded as scipy_chol

    from emgpost.spline import cho_solve_banded, cholesky_banded

    rng = np.random.default_rng(7 * n + bandwidth)
    ab = rng.uniform(-1, 1, (bandwidth + 1, n))
    ab[-1] = bandwidth + 2 + rng.uniform(0, 1, n)  # diagonally dominant: positive definite
    b = rng.normal(size=(n, 2))
    c = cholesky_banded(ab)
    np.testing.assert_array_equal(c, scipy_chol(ab, lower=False, check_finite=False))
    np.testing.assert_array_equal(cho_solve_banded(c, b), scipy_solve((c, False), b, check_finite=False))
    ab[-1, n // 2] = -1.0  # not positive definite: numpy's LinAlgError, as scipy raises
    with pytest.raises(np.linalg.LinAlgError):
        cholesky_banded(ab)
