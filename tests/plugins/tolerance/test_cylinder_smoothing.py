"""The cylinder's tangent smoothing without importing scipy.ndimage gives scipy.ndimage's bits."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.ndimage import uniform_filter1d

from emgpost_constraints import cylinder


@pytest.mark.parametrize(("n", "size"), [(1, 1), (7, 3), (500, 50), (60_000, 100), (1000, 1000)])
def test_box_twice_is_uniform_filter1d_twice(n: int, size: int) -> None:
    q = np.cumsum(np.random.default_rng(n).normal(size=(n, 3)), axis=0)
    want = uniform_filter1d(uniform_filter1d(q, size, axis=0, mode="nearest"), size, axis=0, mode="nearest")
    got = cylinder._box_twice(q, size)
    assert got.dtype == want.dtype
    np.testing.assert_array_equal(got, want)
