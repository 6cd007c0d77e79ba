"""What every figure of the report shares: the colours, input text made safe for matplotlib, and decimation to
about the pixels a line can show (a 60 s demo at 1 kHz has 60 000 samples; a figure is about 1000 px wide)."""

from __future__ import annotations

import re
from typing import Any

import numpy as np

MAX_POINTS = 2000  # per plotted line
DEMO = "#8a8a8a"
TUBE = "#cfe3f5"
FIT = "#1f77b4"
LIMIT = "#d62728"


def label(text: Any) -> str:
    """Input text as a matplotlib label: no mathtext, one line."""
    return re.sub(r"[\x00-\x1f\x7f]", " ", str(text)).replace("$", r"\$")


def keep(n: int, most: int = MAX_POINTS) -> np.ndarray:
    """Indices of at most ``most`` evenly spread samples of ``n``, first and last included."""
    return np.arange(n) if n <= most else np.unique(np.linspace(0, n - 1, most).round().astype(int))


def peaks(t: np.ndarray, y: np.ndarray, most: int = MAX_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """(t, y) with at most ``most`` points that keep every local peak: the largest y of each of ``most`` runs of
    consecutive samples, at its own time. Evenly spread samples would drop the peaks a share-of-ρ plot is for."""
    n = len(y)
    if n <= most:
        return t, y
    edges = np.linspace(0, n, most + 1).round().astype(int)
    at = edges[:-1] + np.array([int(np.argmax(y[a:b])) for a, b in zip(edges[:-1], edges[1:], strict=True)])
    return t[at], y[at]


def envelope(t: np.ndarray, y: np.ndarray, most: int = MAX_POINTS // 2) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t, low, high) of ``most`` runs of consecutive samples: a noisy signal drawn as the band it fills at each
    pixel, its peaks included (every n-th sample would show a lower, arbitrary peak)."""
    n = len(y)
    if n <= most:
        return t, y, y
    starts = np.linspace(0, n, most + 1).round().astype(int)[:-1]
    return t[starts], np.minimum.reduceat(y, starts), np.maximum.reduceat(y, starts)


def extremes(y: np.ndarray, most: int = MAX_POINTS // 2) -> np.ndarray:
    """Indices, in time order, of the smallest and the largest sample of each of ``most`` runs of consecutive
    samples, the first and last sample included: a line through them has the curve's envelope at every pixel (its
    peaks and dips), in about 2 ``most`` points whatever the number of samples."""
    n = len(y)
    if n <= 2 * most:
        return np.arange(n)
    size = -(-n // most)
    runs = -(-n // size)
    padded = np.concatenate([y, np.full(runs * size - n, y[-1])]).reshape(runs, size)
    base = np.arange(runs) * size
    found = np.concatenate([base + padded.argmin(axis=1), base + padded.argmax(axis=1), [0, n - 1]])
    return np.unique(np.minimum(found, n - 1))
