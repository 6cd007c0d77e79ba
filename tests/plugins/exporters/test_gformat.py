"""The numpy %.Pg formatter of samples-csv (P = 12) and poses-csv (P = 17) writes exactly what Python's % operator
writes, for every P up to 17."""

from __future__ import annotations

import numpy as np
import pytest

from emgpost.export.gformat import format_table


def _python(table: np.ndarray, p: int) -> bytes:
    row = ",".join([f"%.{p}g"] * table.shape[1]) + "\n"
    return ((row * len(table)) % tuple(table.ravel())).encode()


def _hard_values() -> np.ndarray:
    rng = np.random.default_rng(5)
    p10 = np.array([10.0**k for k in range(-30, 31)])
    ties = rng.integers(10**8, 10**9, size=400).astype(np.float64) + 0.5  # exact halfway at the 9th digit
    ties12 = rng.integers(10**11, 10**12, size=400).astype(np.float64) + 0.5  # and at the 12th
    special = [
        0.0,
        -0.0,
        np.nan,
        np.inf,
        -np.inf,
        5e-324,
        2.2e-308,
        1.7976931348623157e308,
        1e-281,
        1e281,
        1 / 3,
        2 / 3,
        0.1,
        0.2,
        0.3,
        99999999.95,
        999999999999.5,
        99999999999.95,
        -9.99999999999e-5,
        123.456789012345,
        999999999.5,
        9.9999999995e-5,
        -1.23456789e-100,
        1.5e100,
    ]
    return np.concatenate(
        [
            p10,
            np.nextafter(p10, 0),
            np.nextafter(p10, np.inf),
            -p10 * 0.99999999995,
            ties,
            ties * 2.0**-20,
            ties12,
            ties12 * 2.0**-30,
            -ties12 * 2.0**-45,
            -ties * 2.0**7,
            special,
            rng.normal(size=3000) * 10.0 ** rng.integers(-12, 14, size=3000),
            np.round(rng.normal(size=2000) * 10.0 ** rng.integers(0, 9, size=2000))
            / 10.0 ** rng.integers(0, 9, size=2000),
            rng.normal(size=2000).astype(np.float32).astype(np.float64),
            np.arange(3000) / 1000.0,
            # 17 digits: every float64 written exactly, in the range poses-csv writes (1e-12 .. 1e3) and beyond
            rng.normal(size=3000) * 10.0 ** rng.integers(-30, 20, size=3000),
            np.nextafter(rng.integers(10**15, 10**16, size=400).astype(np.float64), np.inf) / 10.0**16,
            rng.integers(2**52, 2**53, size=400).astype(np.float64) * 2.0 ** rng.integers(-80, 4, size=400),
        ]
    )


@pytest.mark.parametrize("precision", [1, 3, 6, 9, 10, 11, 12, 13, 14, 15, 16, 17])
def test_every_value_reads_as_python_writes_it(precision: int) -> None:
    v = _hard_values()
    v = v[: v.size // 7 * 7]
    for table in (v.reshape(-1, 7), v[:, None], v.reshape(7, -1).T.copy()):
        assert format_table(table, precision) == _python(table, precision)


def test_shapes_and_limits() -> None:
    assert format_table(np.zeros((0, 3))) == b""
    assert format_table(np.array([[1.0, -2.5]])) == b"1,-2.5\n"
    with pytest.raises(ValueError):
        format_table(np.zeros(3))
    with pytest.raises(ValueError):
        format_table(np.zeros((2, 2)), 18)


@pytest.mark.parametrize("precision", [3, 9, 12])
def test_values_a_hair_from_a_rounding_tie_round_as_python_rounds_them(precision: int) -> None:
    """Next to a tie float64 cannot tell the side; the exact product must (and exact ties are Python's)."""
    rng = np.random.default_rng(precision)
    digits = rng.integers(10 ** (precision - 1), 10**precision, size=600).astype(np.float64) + 0.5
    scale = 10.0 ** rng.integers(-14, 3, size=600).astype(np.float64) / 10.0 ** (precision - 1)
    ties = digits * scale
    v = np.concatenate([ties, np.nextafter(ties, 0), np.nextafter(ties, np.inf), -np.nextafter(ties, np.inf)])
    table = v.reshape(-1, 4)
    assert format_table(table, precision) == _python(table, precision)
