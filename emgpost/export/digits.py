"""Digit tables the numpy float formatters (``gformat``, ``reprformat``) share: four digits written at a time."""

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
