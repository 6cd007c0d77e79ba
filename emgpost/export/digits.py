"""What the numpy float formatters (``gformat``, ``reprformat``) share: digit tables and exact products by 10^k."""

from __future__ import annotations

import numpy as np

_NUM = np.arange(10_000)
# Four digit characters of 0..9999 packed into one uint32 (memory order = text order).
DIG4 = (
    np.ascontiguousarray(
        (np.stack([_NUM // 1000, _NUM // 100 % 10, _NUM // 10 % 10, _NUM % 10], axis=1) + ord("0")).astype(np.uint8)
    )
    .view(np.uint32)[:, 0]
    .copy()
)
DIG1 = np.frombuffer("".join(f"\0\0\0{i}" for i in range(10)).encode(), dtype=np.uint32).copy()  # digit in byte 3
# Trailing zeros of each four-digit group (0000 has four): the number of its last digits that are all zero.
TZ4 = np.cumprod(np.stack([_NUM % 10 ** (j + 1) == 0 for j in range(4)], axis=1), axis=1).sum(axis=1).astype(np.int64)

SPLIT = 134217729.0  # 2^27 + 1: Veltkamp's split of a float64 into two 26-bit halves
EXACT = 22  # 10^k is a float64 exactly up to here
KMAX = 2 * EXACT  # the largest k of scaled_exact
POW = np.array([float(f"1e{k}") for k in range(KMAX + 1)])  # correctly rounded; exact up to 1e22
_POW_HI = SPLIT * POW - (SPLIT * POW - POW)
_POW_LO = POW - _POW_HI


def two_product(a: np.ndarray, k: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """a·10^k = p + err exactly, 0 <= k <= 22 (Dekker; 10^k's halves from a table)."""
    b, bh, bl = POW[k], _POW_HI[k], _POW_LO[k]
    p = a * b
    c = SPLIT * a
    ah = c - (c - a)
    al = a - ah
    err = ((ah * bh - p) + ah * bl + al * bh) + al * bl
    return p, err


def scaled_exact(a: np.ndarray, k: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """a·10^k as hi + lo for 0 <= k <= 44: exact to 22, beyond that (a second product) to about 2^-106 of it."""
    first = np.minimum(k, EXACT)
    hi, lo = two_product(a, first)
    two = np.flatnonzero(k > EXACT)
    if two.size:
        rest = k[two] - EXACT
        h2, l2 = two_product(hi[two], rest)
        hi[two], lo[two] = h2, l2 + lo[two] * POW[rest]
    return hi, lo
