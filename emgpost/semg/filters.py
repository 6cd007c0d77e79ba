"""The sEMG chain's first stage: the per-channel filters, 50 Hz notch and 20 Hz high-pass, and their delay.

Paper (Biagiotti et al. 2023, sec. II-A eq. 1 and sec. IV-A): each raw channel
goes through a notch at the mains frequency and a high-pass before the RMS
envelope (:mod:`emgpost.semg.envelope`); :class:`EmgChainOptions` holds the
settings of the whole chain, the RMS window included.

Zero phase offline: a causal chain delays the envelope by about half the RMS
window (100 ms) plus the filters' group delay, so σ would be late against the
pose. Offline the default is ``sosfiltfilt`` and a centred window;
``causal=True`` is for live use (:mod:`emgpost.semg.streaming`) and
:func:`causal_latency` states its delay.

Everything is vectorised over channels; units follow the input (mV, volts or
ADC codes all work, because σ is a ratio against an e_max in the same units).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import cast

import numpy as np
import numpy.typing as npt

from emgpost.errors import UsageError
from emgpost.semg import iir
from emgpost.types import FloatArray

__all__ = [
    "DEFAULT_CHAIN",
    "EmgChainOptions",
    "apply_filters",
    "cached_sos",
    "causal_latency",
    "chain_sos",
    "check_fs",
]

BoolArray = npt.NDArray[np.bool_]

# Nominal sEMG spectrum P(f) ∝ f_h⁴ f² / ((f² + f_l²)(f² + f_h²)²) (shared/notes A.2, item 1):
# it weights the filters' group delay where the EMG power is, for the stated latency.
_PSD_FL, _PSD_FH = 55.0, 120.0  # Hz


# --------------------------------------------------------------------------- options


@dataclass(frozen=True, slots=True, kw_only=True)
class EmgChainOptions:
    """The per-channel filter chain. Defaults are the paper's (sec. IV-A).

    mains_hz
        Powerline notch frequency: 50.0 (Europe, the paper) or 60.0 (the
        Americas; the LibEMG fixture). ``None`` disables the notch.
    notch_q
        Quality factor of ``scipy.signal.iirnotch``; 30 gives a 1.7 Hz wide
        notch at 50 Hz, enough for the ±0.1 Hz drift of real mains.
    notch_harmonics
        Also notch 2f, 3f, ... strictly below the Nyquist frequency (an open
        electrode picks up strong harmonics), each with the fundamental's
        bandwidth. Off by default, as in the paper.
    highpass_hz, highpass_order
        Butterworth high-pass (SOS) against baseline wander and motion
        artefacts: 20 Hz, 4th order.
    rms_window_s
        RMS window length, 0.2 s. Rounded to an odd number of samples so the
        centred window is symmetric.
    causal
        False (offline default): zero-phase filters and a centred window, so
        σ is not late against the pose. True: ``sosfilt`` and a trailing
        window, as a live system must; delayed by :func:`causal_latency`.
    """

    mains_hz: float | None = 50.0
    notch_q: float = 30.0
    notch_harmonics: bool = False
    highpass_hz: float = 20.0
    highpass_order: int = 4
    rms_window_s: float = 0.2
    causal: bool = False

    def __post_init__(self) -> None:
        if self.mains_hz is not None and not (math.isfinite(self.mains_hz) and self.mains_hz > 0):
            raise UsageError(f"mains_hz must be a positive frequency (50 or 60) or None, got {self.mains_hz!r}")
        if not (math.isfinite(self.notch_q) and self.notch_q > 0):
            raise UsageError(f"notch_q must be > 0, got {self.notch_q!r}")
        if not (math.isfinite(self.highpass_hz) and self.highpass_hz > 0):
            raise UsageError(f"highpass_hz must be > 0, got {self.highpass_hz!r}")
        if int(self.highpass_order) != self.highpass_order or not 1 <= self.highpass_order <= 10:
            raise UsageError(f"highpass_order must be an integer in 1..10, got {self.highpass_order!r}")
        if not (math.isfinite(self.rms_window_s) and self.rms_window_s > 0):
            raise UsageError(f"rms_window_s must be > 0 s, got {self.rms_window_s!r}")

    def window_samples(self, fs: float) -> int:
        """RMS window length in samples at ``fs``: odd, at least 1."""
        w = max(1, int(round(self.rms_window_s * fs)))
        return w if w % 2 else w + 1


DEFAULT_CHAIN = EmgChainOptions()


def check_fs(fs: float, what: str = "fs") -> float:
    """``fs`` as a float, or UsageError if it is not a positive sample rate."""
    fs = float(fs)
    if not (math.isfinite(fs) and fs > 0):
        raise UsageError(f"{what} must be a positive sample rate in Hz, got {fs!r}")
    return fs


def chain_sos(fs: float, options: EmgChainOptions = DEFAULT_CHAIN) -> FloatArray:
    """Second-order sections of notch(es) + high-pass at ``fs``, shape (k, 6) (a fresh copy).

    Raises UsageError if the high-pass or the mains frequency is at or above
    the Nyquist frequency (e.g. a 200 Hz Myo with a 20 Hz high-pass is fine,
    a 100 Hz stream with a 60 Hz notch is not).
    """
    return cached_sos(check_fs(fs), options).copy()


@functools.lru_cache(maxsize=32)
def cached_sos(fs: float, options: EmgChainOptions) -> FloatArray:
    """:func:`chain_sos` for a checked ``fs``, shared between callers (read it, never write to it)."""
    # The design costs ~1 ms; one job designs the same chain for the MVC, the demo and the pad length.
    nyq = fs / 2.0
    if options.highpass_hz >= nyq:
        raise UsageError(
            f"high-pass {options.highpass_hz} Hz is not below the Nyquist frequency "
            f"{nyq} Hz of a {fs} Hz recording; lower highpass_hz"
        )
    sections = [iir.butter_highpass_sos(options.highpass_order, options.highpass_hz, fs)]
    if options.mains_hz is not None:
        if options.mains_hz >= nyq:
            raise UsageError(
                f"mains notch {options.mains_hz} Hz is not below the Nyquist frequency "
                f"{nyq} Hz; use mains_hz=None for a recording this slow"
            )
        f0s = [options.mains_hz]
        if options.notch_harmonics:
            # Strictly below Nyquist: iirnotch needs 0 < w0 < 1 (normalised).
            f0s = [
                options.mains_hz * k
                for k in range(1, int(nyq // options.mains_hz) + 1)
                if options.mains_hz * k < nyq * (1 - 1e-9)
            ]
        for f0 in f0s:
            # Same bandwidth at every harmonic (Q scaled by f0/f1): mains lines are
            # equally narrow, and a constant Q would cut 16 % of the EMG band at 1 kHz.
            b, a = iir.iirnotch(f0, options.notch_q * f0 / options.mains_hz, fs)
            sections.append(iir.tf2sos(b, a))
    return np.vstack(sections)


def apply_filters(xT: FloatArray, sos: FloatArray, causal: bool) -> FloatArray:
    """The notch/high-pass chain along the last axis of a channel-major (c, n) array."""
    if causal:
        # Start from the steady state of the first sample: a raw code offset
        # (e.g. 2048) would otherwise ring through the high-pass for ~50 ms.
        zi = iir.sosfilt_zi(sos)[:, None, :] * xT[:, 0][None, :, None]
        y, _ = iir.sosfilt(sos, xT, axis=-1, zi=zi)
        return cast(FloatArray, y)
    return iir.sosfiltfilt(sos, xT)


def _group_delay(sos: FloatArray, f: FloatArray, fs: float) -> tuple[FloatArray, FloatArray]:
    """Group delay (s) and |H|² of a SOS cascade at frequencies ``f``.

    Computed directly (τ = Re[Σ k p_k z^-k / Σ p_k z^-k] of numerator minus
    denominator) because scipy.signal.group_delay warns at the notch zeros,
    which pytest turns into errors; the notch points get zero weight anyway.
    """
    z = np.exp(-1j * 2 * np.pi * f / fs)
    k = np.arange(3)
    powers = z[:, None] ** k[None, :]
    tau = np.zeros_like(f)
    h2 = np.ones_like(f)
    for sec in sos:
        num, den = powers @ sec[:3], powers @ sec[3:]
        with np.errstate(divide="ignore", invalid="ignore"):
            g_num = np.real((powers * k) @ sec[:3] / num)
            g_den = np.real((powers * k) @ sec[3:] / den)
        tau += np.where(np.abs(num) > 1e-9, g_num, 0.0) - g_den
        h2 *= np.abs(num) ** 2 / np.abs(den) ** 2
    return tau / fs, h2


def causal_latency(fs: float, options: EmgChainOptions = DEFAULT_CHAIN) -> float:
    """Delay in seconds of the causal chain's envelope against the true amplitude.

    Half the trailing window, (w − 1)/2 samples, plus the notch and high-pass
    group delay averaged over the EMG band, weighted by the filters' |H|² and
    the nominal sEMG spectrum (A.2 shape, f_l = 55 Hz, f_h = 120 Hz). For the
    defaults at 1 kHz that is about 100 ms + 2 ms. Zero-phase (offline) chains
    have no delay; this function states what ``causal=True`` costs.
    """
    fs = check_fs(fs)
    sos = chain_sos(fs, options)
    f = np.linspace(1.0, fs / 2.0 * 0.999, 4000)
    tau, h2 = _group_delay(sos, f, fs)
    psd = _PSD_FH**4 * f**2 / ((f**2 + _PSD_FL**2) * (f**2 + _PSD_FH**2) ** 2)
    wgt = h2 * psd
    filt = float(np.sum(tau * wgt) / np.sum(wgt))
    return (options.window_samples(fs) - 1) / 2.0 / fs + filt
