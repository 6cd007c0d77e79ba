"""σ live: the causal chain fed block by block, and the bracelet's feedback level (paper sec. IV-A).

:class:`StreamingSigma` keeps the filter state and the tail of the RMS window
between blocks, so σ after each sample is what a live system can know: late by
:func:`~emgpost.semg.filters.causal_latency` (about 0.1 s with the defaults),
never ahead. :func:`feedback_level` maps σ to the vibration intensity.
"""

from __future__ import annotations

import dataclasses
from typing import cast

import numpy as np
import numpy.typing as npt

from emgpost.errors import InputError
from emgpost.semg import iir
from emgpost.semg.calibration import Calibration, calibrate
from emgpost.semg.filters import (
    DEFAULT_CHAIN,
    EmgChainOptions,
    causal_latency,
    chain_sos,
    check_fs,
)
from emgpost.types import FloatArray, IntArray

__all__ = ["StreamingSigma", "feedback_level", "FEEDBACK_MIN", "FEEDBACK_MAX"]

FEEDBACK_MIN, FEEDBACK_MAX = 100, 255  # the paper's bracelet intensity range (sec. IV-A)


def feedback_level(sigma: npt.ArrayLike) -> IntArray:
    """Bracelet vibration intensity for σ: 100 at σ = 0 to 255 at σ = 1, linear (sec. IV-A).

    σ is clipped to [0, 1] first; NaN (σ unknown) gives the maximum, the warning level.
    """
    s = np.asarray(sigma, dtype=np.float64)
    s = np.where(np.isnan(s), 1.0, np.clip(s, 0.0, 1.0))
    return np.rint(FEEDBACK_MIN + (FEEDBACK_MAX - FEEDBACK_MIN) * s).astype(np.int64)


class StreamingSigma:
    """Causal σ for live feedback: feed blocks of raw samples, read the current σ.

    Uses the causal chain (``sosfilt`` with carried state, trailing RMS window),
    so σ lags the muscle by :attr:`latency` seconds (about 0.1 s with the defaults).
    The first sample primes the filter state (no start-up ringing from a DC offset).
    """

    def __init__(
        self, fs: float, e_max: float | Calibration, *, n_channels: int = 8, options: EmgChainOptions | None = None
    ) -> None:
        cal = e_max if isinstance(e_max, Calibration) else calibrate(float(e_max))
        base = options if options is not None else (cal.options or DEFAULT_CHAIN)
        self.options = dataclasses.replace(base, causal=True)
        self.fs = check_fs(fs)
        self.e_max = cal.e_max
        self.n_channels = int(n_channels)
        self.latency = causal_latency(self.fs, self.options)  # s
        self._sos = chain_sos(self.fs, self.options)
        self._w = self.options.window_samples(self.fs)
        self.reset()

    def reset(self) -> None:
        """Forget all history."""
        self._zi: FloatArray | None = None
        self._hist = np.zeros((0, self.n_channels))  # last w - 1 squared filtered samples
        self.sigma = 0.0

    def process(self, block: npt.ArrayLike) -> FloatArray:
        """σ after each sample of ``block`` ((m, c) raw EMG), shape (m,)."""
        b = np.asarray(block, dtype=np.float64)
        if b.ndim == 1:
            b = b[None, :] if b.size == self.n_channels else b[:, None]
        if b.ndim != 2 or b.shape[1] != self.n_channels:
            raise InputError(f"block must be (m, {self.n_channels}), got shape {b.shape}")
        if b.shape[0] == 0:
            return np.zeros(0)
        if not np.all(np.isfinite(b)):
            raise InputError("block has NaN/inf samples; drop or repeat them before streaming")
        if self._zi is None:
            self._zi = iir.sosfilt_zi(self._sos)[:, :, None] * b[0][None, None, :]
        y, self._zi = iir.sosfilt(self._sos, b, axis=0, zi=self._zi)
        sq = np.vstack([self._hist, y * y])
        cs = np.concatenate([np.zeros((1, self.n_channels)), np.cumsum(sq, axis=0)])
        h, m = self._hist.shape[0], b.shape[0]
        end = h + 1 + np.arange(m)
        start = np.maximum(end - self._w, 0)
        ms = np.maximum((cs[end] - cs[start]) / (end - start)[:, None], 0.0)
        sig = np.clip(np.sqrt(ms).sum(axis=1) / self.e_max, 0.0, 1.0)
        self._hist = sq[-(self._w - 1) :] if self._w > 1 else sq[:0]
        self.sigma = float(sig[-1])
        return cast(FloatArray, sig)

    def update(self, block: npt.ArrayLike) -> float:
        """Feed a block; return the current σ (after its last sample)."""
        self.process(block)
        return self.sigma
