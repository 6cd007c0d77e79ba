"""The sEMG chain: raw armband EMG to the stiffness index σ on the pose clock.

Paper (Biagiotti et al. 2023, sec. II-A eqs. 1–2 and sec. IV-A): each raw
channel goes through a 50 Hz notch, a 20 Hz high-pass and a 200 ms RMS window;
σ_k = clip(Σ_i e_i(k) / e_max, 0, 1) with e_max the maximum over time of the
summed envelopes during an MVC calibration ("squeeze three times").

What is added here, and why:

- **Zero phase offline.** A causal chain delays the envelope by about half the
  RMS window (100 ms) plus the filters' group delay, so σ would be late against
  the pose. Offline the default is ``sosfiltfilt`` and a centred window;
  ``causal=True`` is for live use and :func:`causal_latency` states its delay.
- **Robust e_max.** The plain max of the summed envelope sits on a noise peak
  of the RMS estimate (shared/notes A.1: 2.11 against a plateau median of 1.76
  on the LibEMG MVC), so it reads σ 15–20 % low. ``method="robust"`` takes a
  high percentile inside the detected squeeze plateaus instead.
- **Two clocks.** The EMG and the pose have their own timestamps and rates;
  the summed envelope is computed on the EMG grid and linearly interpolated at
  the pose timestamps.
- **Bad input is reported, not hidden.** Gaps, NaN samples, flat and clipped
  channels, pose samples outside the EMG range: short gaps are bridged, where
  σ cannot be known a ``known`` mask is false and a note names the interval.
  The caller sets the tightest tolerance there (σ is filled with 1.0, the safe
  side, so a caller that ignores the mask still gets a tight path).

Everything is vectorised over channels; units follow the input (mV, volts or
ADC codes all work, because σ is a ratio against an e_max in the same units).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

from emgpost import lazy
from emgpost.errors import InputError, UsageError
from emgpost.types import freeze

_fft = lazy.module("scipy.fft")  # scipy.fft and scipy.signal: imported when the sEMG chain runs, not with the module
signal = lazy.module("scipy.signal")

__all__ = [
    "EmgChainOptions", "Squeeze", "Calibration", "ChannelFlag", "StiffnessResult", "MainsReport",
    "chain_sos", "envelope", "summed_envelope", "causal_latency", "calibrate", "stiffness",
    "detect_mains", "feedback_level", "StreamingStiffness",
    "FEEDBACK_MIN", "FEEDBACK_MAX",
]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

FEEDBACK_MIN, FEEDBACK_MAX = 100, 255  # the paper's bracelet intensity range (sec. IV-A)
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


_DEFAULT = EmgChainOptions()


def _check_fs(fs: float, what: str = "fs") -> float:
    fs = float(fs)
    if not (math.isfinite(fs) and fs > 0):
        raise UsageError(f"{what} must be a positive sample rate in Hz, got {fs!r}")
    return fs


def chain_sos(fs: float, options: EmgChainOptions = _DEFAULT) -> FloatArray:
    """Second-order sections of notch(es) + high-pass at ``fs``, shape (k, 6) (a fresh copy).

    Raises UsageError if the high-pass or the mains frequency is at or above
    the Nyquist frequency (e.g. a 200 Hz Myo with a 20 Hz high-pass is fine,
    a 100 Hz stream with a 60 Hz notch is not).
    """
    return _chain_sos(_check_fs(fs), options).copy()


@functools.lru_cache(maxsize=32)
def _chain_sos(fs: float, options: EmgChainOptions) -> FloatArray:
    # scipy's filter design costs ~2 ms; one job designs the same chain for the MVC, the demo and the pad length.
    nyq = fs / 2.0
    if options.highpass_hz >= nyq:
        raise UsageError(f"high-pass {options.highpass_hz} Hz is not below the Nyquist frequency "
                         f"{nyq} Hz of a {fs} Hz recording; lower highpass_hz")
    sections = [signal.butter(options.highpass_order, options.highpass_hz, btype="highpass",
                              fs=fs, output="sos")]
    if options.mains_hz is not None:
        if options.mains_hz >= nyq:
            raise UsageError(f"mains notch {options.mains_hz} Hz is not below the Nyquist frequency "
                             f"{nyq} Hz; use mains_hz=None for a recording this slow")
        f0s = [options.mains_hz]
        if options.notch_harmonics:
            # Strictly below Nyquist: iirnotch needs 0 < w0 < 1 (normalised).
            f0s = [options.mains_hz * k for k in range(1, int(nyq // options.mains_hz) + 1)
                   if options.mains_hz * k < nyq * (1 - 1e-9)]
        for f0 in f0s:
            # Same bandwidth at every harmonic (Q scaled by f0/f1): mains lines are
            # equally narrow, and a constant Q would cut 16 % of the EMG band at 1 kHz.
            b, a = signal.iirnotch(f0, options.notch_q * f0 / options.mains_hz, fs=fs)
            sections.append(signal.tf2sos(b, a))
    return np.vstack(sections)


# --------------------------------------------------------------------------- envelope
#
# The chain works channel-major, (c, n) with time along the last, contiguous
# axis: scipy filters and transforms along the last axis, and running sums along
# a contiguous axis are twice as fast as down the columns of an (n, c) array.
# Every step is element-wise or a sum along time, so the layout changes no bit.


def _cumsum0(v: npt.NDArray[np.float64] | npt.NDArray[np.bool_]) -> FloatArray:
    """Running sums along the last axis with a leading 0: (..., n) -> (..., n + 1)."""
    c = np.empty(v.shape[:-1] + (v.shape[-1] + 1,))
    c[..., 0] = 0.0
    np.cumsum(v, axis=-1, out=c[..., 1:])
    return c


def _moving_mean(v: FloatArray, m: FloatArray | None, w: int, causal: bool) -> FloatArray:
    """Mean of ``v`` over the present samples (mask ``m``, None: all present) in a window of ``w``, along the last axis.

    Centred: [i - h, i + h]; trailing: [i - w + 1, i]. Near the ends the window is
    truncated and the mean taken over what is there, so the edges are not biased low.
    """
    n = v.shape[-1]
    lead = v.shape[:-1]
    c = _cumsum0(v if m is None else v * m)
    if causal:
        lo_off, hi_off = -w + 1, 1
    else:
        h = (w - 1) // 2
        lo_off, hi_off = -h, h + 1
    # Window sums c[hi] - c[lo] with hi = min(i + hi_off, n), lo = max(i + lo_off, 0): slices where
    # neither bound is clipped, indices only at the ends; the same subtractions as one gather.
    a, b = min(max(-lo_off, 0), n), max(min(n - hi_off + 1, n), 0)
    a = min(a, b)
    i_end = np.concatenate([np.arange(a), np.arange(b, n)])
    lo_e, hi_e = np.maximum(i_end + lo_off, 0), np.minimum(i_end + hi_off, n)
    s = np.empty(lead + (n,))
    np.subtract(c[..., a + hi_off:b + hi_off], c[..., a + lo_off:b + lo_off], out=s[..., a:b])
    s[..., i_end] = c[..., hi_e] - c[..., lo_e]
    if m is None:
        k = np.empty(n)
        k[a:b] = hi_off - lo_off
        k[i_end] = hi_e - lo_e
        out = np.divide(s, k, out=s)
    else:
        cm = _cumsum0(m)
        k = np.empty_like(s)
        k[..., a:b] = cm[..., a + hi_off:b + hi_off] - cm[..., a + lo_off:b + lo_off]
        k[..., i_end] = cm[..., hi_e] - cm[..., lo_e]
        with np.errstate(invalid="ignore", divide="ignore"):
            out = np.where(k > 0, s / np.where(k > 0, k, 1.0), np.nan)
    return np.maximum(out, 0.0, out=out)  # cumsum cancellation can leave -1e-18


def _filter(xT: FloatArray, sos: FloatArray, causal: bool) -> FloatArray:
    """The notch/high-pass chain along the last axis of a channel-major (c, n) array."""
    if causal:
        # Start from the steady state of the first sample: a raw code offset
        # (e.g. 2048) would otherwise ring through the high-pass for ~50 ms.
        zi = signal.sosfilt_zi(sos)[:, None, :] * xT[:, 0][None, :, None]
        y, _ = signal.sosfilt(sos, xT, axis=-1, zi=zi)
        return y
    return signal.sosfiltfilt(sos, xT, axis=-1)


def _envelope_cm(xT: FloatArray, fs: float, options: EmgChainOptions, x: FloatArray | None = None,
                 mb: npt.NDArray[np.bool_] | None = None, *, finite: bool = False) -> FloatArray:
    """RMS envelope, channel-major (c, n), of the channel-major raw EMG ``xT``.

    With a mask ``mb`` ((n, c), False: missing) the time-major ``x`` it belongs to
    is needed too: the fill mean is summed down its columns, in the order the
    results have always had. ``finite``: the caller has checked the samples.
    """
    m = None
    xs = xT
    if mb is not None:
        m = mb.astype(np.float64)
        xs_t = np.where(mb, x, 0.0)
        if mb.any():  # zero-fill around the mean, not around 0 codes
            mean = np.sum(xs_t, axis=0) / np.maximum(np.sum(m, axis=0), 1.0)
            xs_t = np.where(mb, x, mean)
        xs = np.ascontiguousarray(xs_t.T)
        m = np.ascontiguousarray(m.T)
    if not finite and not np.isfinite(xs).all():
        raise InputError("EMG has NaN or infinite samples; pass them as missing through stiffness() "
                         "or mask them")
    sos = _chain_sos(fs, options)
    pad_needed = 3 * (2 * len(sos) + 1)
    if not options.causal and xs.shape[-1] <= pad_needed:
        raise InputError(f"EMG segment of {xs.shape[-1]} samples is too short for the zero-phase "
                         f"filters (needs > {pad_needed}); record longer or use causal=True")
    y = _filter(xs, sos, options.causal)
    y2 = np.multiply(y, y)
    e = _moving_mean(y2, m, options.window_samples(fs), options.causal)
    return np.sqrt(e, out=e)


def _channel_major(x: FloatArray) -> FloatArray:
    """``np.ascontiguousarray(x.T)`` for an (n, c) array, in blocks of rows.

    A block's rows stay in cache while they are scattered into the c output
    rows: 0.4 ms instead of 1.3 ms for 60 000 x 8 samples.
    """
    n, c = x.shape
    if n < 8192 or not x.flags.c_contiguous:
        return np.ascontiguousarray(x.T)
    out = np.empty((c, n))
    step = 4096
    for a in range(0, n, step):
        out[:, a:a + step] = x[a:a + step].T
    return out


def _time_major(e: FloatArray) -> FloatArray:
    """``np.ascontiguousarray(e.T)`` for a (c, n) array, in blocks of columns (see _channel_major)."""
    c, n = e.shape
    if n < 8192:
        return np.ascontiguousarray(e.T)
    out = np.empty((n, c))
    step = 4096
    for a in range(0, n, step):
        out[a:a + step] = e[:, a:a + step].T
    return out


def _grid_index(tg: FloatArray, fs: float, t: FloatArray) -> IntArray:
    """``np.searchsorted(tg, t, side="right") - 1`` on the uniform grid ``tg`` (step 1/fs).

    Computed from the grid step, then checked against tg itself
    (tg[i] <= t < tg[i + 1] has one solution); only the samples that fail are
    searched. Half the time of the search for 60 000 pose samples.
    """
    K = tg.size
    r = np.floor((t - tg[0]) * fs)
    np.clip(r, -1, K - 1, out=r)
    i = r.astype(np.int64)
    ok = (tg[np.maximum(i, 0)] <= t) | (i < 0)
    ok &= (tg[np.minimum(i + 1, K - 1)] > t) | (i >= K - 1)
    if not ok.all():
        bad = ~ok
        i[bad] = np.searchsorted(tg, t[bad], side="right") - 1
    return i


def _as_emg(x: npt.ArrayLike) -> FloatArray:
    x = np.asarray(x, dtype=np.float64)
    if x.ndim == 1:
        x = x[:, None]
    if x.ndim != 2:
        raise InputError(f"EMG must be (n,) or (n, channels), got shape {x.shape}")
    return x


def _mask(mask: npt.ArrayLike | None, shape: tuple[int, ...]) -> npt.NDArray[np.bool_] | None:
    mb = None if mask is None else np.asarray(mask, dtype=bool).reshape(shape)
    return None if mb is None or mb.all() else mb  # nothing missing: the mask changes nothing


def envelope(x: npt.ArrayLike, fs: float, options: EmgChainOptions = _DEFAULT, *,
             mask: npt.ArrayLike | None = None) -> FloatArray:
    """RMS envelope e_i per channel: notch, high-pass, RMS window (paper sec. IV-A).

    Parameters
    ----------
    x : (n,) or (n, c) array
        Uniformly sampled raw EMG, any linear unit. Must be finite where ``mask`` is true.
    fs : float
        Sample rate in Hz.
    options : EmgChainOptions
    mask : (n, c) bool array, optional
        False marks missing samples (short gaps): they are filled with the
        channel mean for the filters and left out of the RMS mean, so the
        envelope bridges them.

    Returns
    -------
    (n, c) float array, same units as ``x`` (1-D input gives (n, 1)).
    """
    fs = _check_fs(fs)
    x = _as_emg(x)
    e = _envelope_cm(_channel_major(x), fs, options, x, _mask(mask, x.shape))
    return _time_major(e)


def _channel_sum_numpy(e: FloatArray) -> FloatArray:
    return _time_major(e).sum(axis=1)


def _channel_sum_rows(e: FloatArray) -> FloatArray:
    c = e.shape[0]
    if c < 8:
        s = e[0].copy()
        for i in range(1, c):
            s += e[i]
        return s
    r = e[:8]
    if c >= 16:
        r = r + e[8:16]
        for i in range(16, c - c % 8, 8):
            r += e[i:i + 8]
    s = (r[0] + r[1]) + (r[2] + r[3])
    s += (r[4] + r[5]) + (r[6] + r[7])
    for i in range(c - c % 8, c):
        s += e[i]
    return s


def _channel_sum_probe() -> bool:
    rng = np.random.default_rng(5)
    for c in (1, 2, 7, 8, 9, 16, 19):
        e = rng.random((c, 64)) * 10.0 ** rng.integers(-3, 4, (c, 1))
        if not np.array_equal(_channel_sum_rows(e), _channel_sum_numpy(e)):
            return False
    return True


def _channel_sum(e: FloatArray) -> FloatArray:
    """Σ over channels of a channel-major (c, n) envelope, bit for bit the row sums of its (n, c) form.

    The row sums of an (n, c) array run left to right for c < 8 and in numpy's
    pairwise order (8 partial sums, then a fixed tree) above; the same order on
    whole channel rows saves the transposed copy and n tiny reductions
    (~2 ms for 60 s x 8 ch). A numpy with another order is caught at import
    and gets the plain transposed sum.
    """
    if _CHANNEL_SUM_ROWS and e.shape[0] <= 128:
        return _channel_sum_rows(e)
    return _channel_sum_numpy(e)


_CHANNEL_SUM_ROWS = _channel_sum_probe()


def summed_envelope(x: npt.ArrayLike, fs: float, options: EmgChainOptions = _DEFAULT) -> FloatArray:
    """Σ_i e_i(k), the numerator of eq. (2), shape (n,)."""
    fs = _check_fs(fs)
    x = _as_emg(x)
    return _channel_sum(_envelope_cm(_channel_major(x), fs, options))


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


def causal_latency(fs: float, options: EmgChainOptions = _DEFAULT) -> float:
    """Delay in seconds of the causal chain's envelope against the true amplitude.

    Half the trailing window, (w − 1)/2 samples, plus the notch and high-pass
    group delay averaged over the EMG band, weighted by the filters' |H|² and
    the nominal sEMG spectrum (A.2 shape, f_l = 55 Hz, f_h = 120 Hz). For the
    defaults at 1 kHz that is about 100 ms + 2 ms. Zero-phase (offline) chains
    have no delay; this function states what ``causal=True`` costs.
    """
    fs = _check_fs(fs)
    sos = chain_sos(fs, options)
    f = np.linspace(1.0, fs / 2.0 * 0.999, 4000)
    tau, h2 = _group_delay(sos, f, fs)
    psd = _PSD_FH**4 * f**2 / ((f**2 + _PSD_FL**2) * (f**2 + _PSD_FH**2) ** 2)
    wgt = h2 * psd
    filt = float(np.sum(tau * wgt) / np.sum(wgt))
    return (options.window_samples(fs) - 1) / 2.0 / fs + filt


# --------------------------------------------------------------------------- calibration


@dataclass(frozen=True, slots=True, kw_only=True)
class Squeeze:
    """One detected contraction of an MVC recording (times from its first sample)."""

    start: float  # s, the smoothed summed envelope crosses the detection threshold upwards
    end: float  # s, ... and downwards
    peak: float  # max of the summed envelope inside, input units
    plateau: float  # median of the summed envelope over the plateau samples, input units


@dataclass(frozen=True, eq=False, slots=True, kw_only=True)
class Calibration:
    """e_max and how it was found.

    ``method`` is "max" (paper eq. 2), "robust" (percentile inside the
    plateaus) or "given" (a number from the caller). ``options`` is the chain
    the MVC went through: σ must use the same chain, or the ratio is off.
    """

    e_max: float  # input units of the summed envelope, > 0
    method: Literal["max", "robust", "given"]
    squeezes: tuple[Squeeze, ...] = ()
    rest_level: float | None = None  # summed-envelope level at rest, input units
    envelope_max: float | None = None  # the plain max, for comparison
    options: EmgChainOptions | None = None
    notes: tuple[str, ...] = ()


def _runs(flag: npt.NDArray[np.bool_]) -> list[tuple[int, int]]:
    """[start, end) index pairs of the True runs of a 1-D bool array."""
    d = np.diff(np.concatenate([[0], flag.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist()))


def calibrate(
    mvc: npt.ArrayLike | float,
    fs: float | None = None,
    *,
    method: Literal["max", "robust"] = "robust",
    options: EmgChainOptions = _DEFAULT,
    percentile: float = 95.0,
    expected_squeezes: int | None = 3,
    min_squeeze_s: float = 0.5,
    smooth_s: float = 0.5,
    min_contrast: float = 2.0,
    threshold: float = 0.3,
    merge_s: float = 0.3,
    plateau_frac: float = 0.7,
    rest_level: float | None = None,
) -> Calibration:
    """e_max from an MVC recording, or from a number.

    Parameters
    ----------
    mvc : (n, c) array or float
        The calibration recording (raw EMG, same units and channels as the
        demonstration), or e_max itself (``method`` is then "given").
    fs : float
        The MVC recording's own sample rate in Hz (not the demonstration's).
    method : "robust" or "max"
        "max": the paper's max over time of the summed envelope (eq. 2); reads
        σ low. "robust": the ``percentile`` of the summed envelope over the
        samples of the detected squeeze plateaus.
    expected_squeezes : int or None
        The protocol's count (the paper: 3). A different count is a note, not an error.
    min_squeeze_s, smooth_s, min_contrast, threshold, merge_s, plateau_frac
        Squeeze detection: the summed envelope is smoothed over ``smooth_s``;
        rest is its 5th percentile and the peak its 95th; squeezes are runs of
        at least ``min_squeeze_s`` above ``threshold`` of the way from rest to
        peak, dips shorter than ``merge_s`` bridged. The plateau of a squeeze
        is where it is at least ``plateau_frac`` of the way from rest to its
        median level. If the peak is not ``min_contrast`` times the rest level
        there is no contraction.
    rest_level : float, optional
        The summed-envelope level at rest, for trials cut to the contraction
        (no rest inside, like the LibEMG MVC files); 0.0 is a safe choice then.

    Raises
    ------
    InputError
        No contraction found, e_max <= 0 or not finite, NaN in the recording.
    """
    if isinstance(mvc, (int, float, np.floating, np.integer)):
        e = float(mvc)
        if not (math.isfinite(e) and e > 0):
            raise InputError(f"e_max must be a finite number > 0, got {e!r}; it is the summed RMS "
                             "envelope at maximum voluntary contraction, in the EMG's units")
        # The chain behind a number is unknown: options=None, so stiffness()
        # uses its own options without a false "different chain" note.
        return Calibration(e_max=e, method="given", options=None)
    if fs is None:
        raise UsageError("calibrate() needs fs, the MVC recording's own sample rate in Hz")
    fs = _check_fs(fs, "MVC fs")
    x = np.asarray(mvc, dtype=np.float64)
    if x.ndim == 1:
        x = x[:, None]
    if x.ndim != 2 or x.shape[0] < 2:
        raise InputError(f"MVC recording must be (n, channels), got shape {x.shape}")
    if not np.all(np.isfinite(x)):
        bad = np.flatnonzero(~np.all(np.isfinite(x), axis=1))
        raise InputError(f"MVC recording has {bad.size} samples with NaN/inf (first at "
                         f"{bad[0] / fs:.3f} s); re-record or cut them out before calibrating")
    if method not in ("max", "robust"):
        raise UsageError(f"unknown e_max method {method!r}; valid: 'max', 'robust'")
    if not 50.0 <= percentile <= 100.0:
        raise UsageError(f"percentile must be in [50, 100], got {percentile!r}")
    xT = _channel_major(x)
    s = _channel_sum(_envelope_cm(xT, fs, options, finite=True))
    env_max = float(np.max(s))

    # Detect on a smoothed envelope: the raw RMS fluctuates ~5 % at MVC and
    # would split one squeeze into many above a fixed threshold.
    ws = max(1, int(round(smooth_s * fs)))
    sm = _moving_mean(s, None, ws | 1, False)
    rest = float(np.percentile(sm, 5.0)) if rest_level is None else float(rest_level)
    # The peak is the 95th percentile, not the max: one onset spike must not
    # set the detection threshold (squeezes fill far more than 5 % of an MVC).
    peak = float(np.percentile(sm, 95.0))
    notes: list[str] = []
    if not (math.isfinite(peak) and peak > 0) or peak < min_contrast * max(rest, 0.0) or peak <= rest:
        raise InputError(
            f"no contraction found in the MVC recording ({x.shape[0] / fs:.1f} s): the smoothed summed "
            f"envelope peaks at {peak:.4g} against a rest level of {rest:.4g} (needs {min_contrast}x). "
            "Record rest and three firm squeezes, or pass rest_level= if the trial holds no rest, "
            "or give e_max as a number")
    # 30 % of the way up, not halfway: real squeezes start with a spike and then
    # sag (Myo fist file: 310 at onset, 110-200 held), and halfway would split them.
    thr = rest + threshold * (peak - rest)
    above = sm >= thr
    for a, b in _runs(~above):  # bridge short dips inside one squeeze
        if a > 0 and b < above.size and (b - a) / fs < merge_s:
            above[a:b] = True
    squeezes: list[Squeeze] = []
    plateau_idx: list[npt.NDArray[np.int64]] = []
    for a, b in _runs(above):
        if (b - a) / fs < min_squeeze_s:
            continue
        seg = sm[a:b]
        # Plateau: the hold without the ramps, i.e. where the smoothed level is
        # at least 70 % of the way from rest to this squeeze's median level.
        keep = a + np.flatnonzero(seg >= rest + plateau_frac * (float(np.median(seg)) - rest))
        plateau_idx.append(keep)
        squeezes.append(Squeeze(start=a / fs, end=b / fs, peak=float(s[a:b].max()),
                                plateau=float(np.median(s[keep]))))
    if not squeezes:
        raise InputError(f"no contraction of at least {min_squeeze_s} s found in the MVC recording; "
                         "hold each squeeze longer or lower min_squeeze_s")
    if expected_squeezes is not None and len(squeezes) != expected_squeezes:
        notes.append(f"found {len(squeezes)} squeezes in the MVC recording, expected "
                     f"{expected_squeezes} (at " + ", ".join(f"{q.start:.1f}–{q.end:.1f} s" for q in squeezes)
                     + "); check the recording")
    if fs / 2.0 > 62.0 and x.shape[0] >= int(2 * fs):
        rep = _mains(xT, fs)
        if rep.frequency is not None and rep.frequency != options.mains_hz:
            notes.append(f"the MVC recording carries {rep.frequency:.0f} Hz mains but the notch is at "
                         f"{options.mains_hz} Hz: e_max reads high; calibrate with "
                         f"EmgChainOptions(mains_hz={rep.frequency:.0f})")
    if method == "max":
        e_max = env_max
    else:
        e_max = float(np.percentile(s[np.concatenate(plateau_idx)], percentile))
    if not (math.isfinite(e_max) and e_max > 0):
        raise InputError(f"e_max came out as {e_max!r} from the MVC recording; it must be > 0 "
                         "(an all-zero or disconnected armband?)")
    return Calibration(e_max=e_max, method=method, squeezes=tuple(squeezes), rest_level=rest,
                       envelope_max=env_max, options=options, notes=tuple(notes))


# --------------------------------------------------------------------------- σ on the pose clock


@dataclass(frozen=True, slots=True, kw_only=True)
class ChannelFlag:
    """Something wrong with one channel over an interval (EMG clock, seconds)."""

    channel: int  # 0-based
    kind: Literal["flat", "clipped", "nan"]
    start: float
    end: float
    samples: int  # how many samples are affected


@dataclass(frozen=True, eq=False, slots=True, kw_only=True)
class StiffnessResult:
    """σ resampled onto the pose timestamps, with what could not be trusted.

    Where ``known`` is false σ is 1.0 (the tightest tolerance, the safe side)
    and a note names the interval and the reason.
    """

    sigma: FloatArray  # (n_pose,) in [0, 1]
    known: npt.NDArray[np.bool_]  # (n_pose,)
    e_max: float  # the calibration used, units of the summed envelope
    notes: tuple[str, ...] = ()
    channel_flags: tuple[ChannelFlag, ...] = ()
    fs_emg: float = 0.0  # Hz, estimated from the EMG timestamps
    summed: FloatArray | None = None  # (n_pose,) Σ e_i at the pose times, NaN where unknown
    calibration: Calibration | None = None

    def __post_init__(self) -> None:
        freeze(self, "sigma", "summed")
        freeze(self, "known", dtype=np.bool_)
        if self.known.shape != self.sigma.shape:
            raise ValueError(f"known must have shape {self.sigma.shape}, got {self.known.shape}")

    def channels(self, kind: str) -> tuple[int, ...]:
        """Sorted channels with at least one flag of ``kind`` ("flat", "clipped", "nan")."""
        return tuple(sorted({f.channel for f in self.channel_flags if f.kind == kind}))


def _check_times(t: npt.ArrayLike, n: int | None, what: str) -> FloatArray:
    t = np.asarray(t, dtype=np.float64)
    if t.ndim != 1 or (n is not None and t.shape[0] != n):
        raise InputError(f"{what} timestamps must be 1-D with {n} entries, got shape {t.shape}")
    if t.size < 2:
        raise InputError(f"{what} needs at least 2 samples, got {t.size}")
    if not np.all(np.isfinite(t)):
        raise InputError(f"{what} timestamps contain NaN/inf at index {int(np.flatnonzero(~np.isfinite(t))[0])}")
    d = np.diff(t)
    if np.any(d <= 0):
        i = int(np.flatnonzero(d <= 0)[0])
        raise InputError(f"{what} timestamps must increase strictly; t[{i + 1}] = {t[i + 1]!r} "
                         f"follows t[{i}] = {t[i]!r}")
    return t


def _fmt(iv: Sequence[tuple[float, float]], limit: int = 6) -> str:
    s = ", ".join(f"{a:.3f}–{b:.3f} s" for a, b in iv[:limit])
    return s + (f" and {len(iv) - limit} more" if len(iv) > limit else "")


def _median(v: FloatArray) -> float:
    """``np.median`` of a 1-D array, reordering ``v`` in place.

    One selection instead of the two numpy does for an even count (numpy's
    two-point partition is ~4x slower than a one-point one); the upper middle
    value is the least of what lies above the lower one. NaN propagates as in numpy.
    """
    n = v.size
    if n == 0:
        return float("nan")
    h = n // 2
    if n % 2:
        v.partition(h)
        return float(v[h:].min())  # == v[h] unless a NaN sits above it
    v.partition(h - 1)
    lo, hi = v[h - 1], v[h:].min()
    return float(np.mean(np.array([lo, hi])))


def _median_sorted(v: FloatArray) -> float:
    """``np.median`` of an already sorted, finite 1-D array."""
    h = v.size // 2
    return float(v[h]) if v.size % 2 else float(np.mean(v[h - 1:h + 1]))


def _edge_counts(v: FloatArray, edge: float, inward: float, tol: float, step: float) -> tuple[int, int, int]:
    """(#at, #near, #inner) of the clip test for one edge, from the channel's sorted values ``v``.

    Samples at, near and just inside an edge all lie within ``reach`` of it, at
    one end of the sorted values: only that end is evaluated, with the test's
    own expressions. The first sample left out is checked to be beyond reach
    (d is monotone in v, so then every other one is too); else all of ``v``.
    """
    reach = max(tol, 5.5 * step)
    if inward < 0:
        i0 = int(np.searchsorted(v, edge - 2.0 * reach, side="left"))
        if i0 > 0 and not (v[i0 - 1] - edge) * inward > reach:
            i0 = 0
        part = v[i0:]
    else:
        i1 = int(np.searchsorted(v, edge + 2.0 * reach, side="right"))
        if i1 < v.size and not (v[i1] - edge) * inward > reach:
            i1 = v.size
        part = v[:i1]
    d = (part - edge) * inward
    at = int(np.count_nonzero(np.abs(part - edge) <= tol))
    near = int(np.count_nonzero((d >= -tol) & (d <= 1.5 * step)))
    inner = int(np.count_nonzero((d > 1.5 * step) & (d <= 5.5 * step)))
    return at, near, inner


def _flag_channels(xT: FloatArray, presT: npt.NDArray[np.bool_] | None, tg: FloatArray, fs: float,
                   flat_s: float, flat_rel: float, clip_run: int, clip_count: int,
                   full_scale: tuple[float, float] | None) -> list[ChannelFlag]:
    """Flat (near-zero variance over >= flat_s) and clipped (runs at the extreme code) channels.

    ``xT`` is the channel-major (c, k) grid, ``presT`` its presence mask (None: all present).
    """
    flags: list[ChannelFlag] = []
    w = max(2, int(round(flat_s * fs)))
    nc, k = xT.shape
    if k < w:
        return flags
    whole = presT is None or bool(presT.all())  # the usual case: no masks to apply, every window full
    # One sort per channel gives the median offset, the range and the code step.
    if whole:
        srt = np.sort(xT, axis=-1)
        vals = list(srt)
        off = np.array([_median_sorted(v) for v in vals])
    else:
        vals = [np.sort(xT[ch][presT[ch]]) for ch in range(nc)]
        off = np.array([_median_sorted(v) if v.size else 0.0 for v in vals])
    # Remove each channel's offset first: running sums of raw codes around 2048
    # would lose the small variances to cancellation.
    xs = xT - off[:, None]
    if not whole:
        xs = np.where(presT, xs, 0.0)
    c1 = _cumsum0(xs)
    c2 = _cumsum0(np.multiply(xs, xs))
    if whole:
        n_w = np.float64(w)  # the window counts are exact integers either way
    else:
        cn = np.zeros((nc, k + 1))
        np.cumsum(presT, axis=-1, out=cn[:, 1:])
        n_w = cn[:, w:] - cn[:, :-w]
    with np.errstate(invalid="ignore", divide="ignore"):
        mu = np.subtract(c1[:, w:], c1[:, :-w])
        mu /= n_w
        var = np.subtract(c2[:, w:], c2[:, :-w])
        var /= n_w
        var -= mu * mu
        np.maximum(var, 0.0, out=var)
    full = None if whole else n_w >= 0.9 * w  # judge only (nearly) complete windows
    # A window is flat if var <= thr + 1e-30 (1 + mu²), thr from the median spread
    # below. That bound grows with mu² and with the median, which is at most the
    # largest spread: if even the loosest bound (with a margin for rounding) is
    # under every window's variance, nothing is flat, and the median (a selection
    # over all windows) is not needed. The usual case for a working armband.
    mu_hi, mu_lo = float(np.max(mu)), float(np.min(mu))
    mu2_max = max(mu_hi * mu_hi, mu_lo * mu_lo)
    var_lo = float(np.min(var))
    if whole:
        loose = (flat_rel * math.sqrt(float(np.max(var)))) ** 2 + 1e-30 * (1.0 + mu2_max)
        if math.isfinite(loose) and var_lo > loose * (1.0 + 1e-9):
            return flags + _clip_flags(xT, presT, vals, whole, tg, clip_run, clip_count, full_scale)
    # The median spread: sqrt is monotone, so the median of sqrt(var) comes from
    # the middle values of var (np.median of the square roots, bit for bit).
    vv = var.ravel().copy() if full is None else var[full]
    if vv.size == 0:
        ref = float("nan")
    elif vv.size % 2:
        ref = math.sqrt(_median(vv))
    else:
        h = vv.size // 2
        vv.partition(h - 1)
        ref = float(np.mean(np.sqrt(np.array([vv[h - 1], vv[h:].min()]))))
    # Flat relative to the armband's typical spread; an exact zero is flat whatever the scale.
    scale = np.abs(xs).max() if np.isfinite(ref) and ref == 0 else ref
    thr = (flat_rel * scale) ** 2 if np.isfinite(scale) else 0.0
    # The bound grows with mu², so if no window's variance reaches it at the
    # largest mu², none is flat (one pass instead of four).
    if var_lo > thr + 1e-30 * (1.0 + mu2_max):
        flat_win = None
    else:
        flat_win = var <= thr + 1e-30 * (1.0 + mu * mu)
        if full is not None:
            flat_win &= full
    if flat_win is not None and flat_win.any():
        # A flagged window [i, i + w) flags all w samples it covers: sample j is
        # covered if any window starting in [j - w + 1, j] is flagged.
        cw = np.concatenate([np.zeros((nc, 1)), np.cumsum(flat_win, axis=-1)], axis=-1)
        j = np.arange(k)
        hi_i, lo_i = np.minimum(j, flat_win.shape[-1] - 1) + 1, np.maximum(j - w + 1, 0)
        covered = (cw[:, hi_i] - cw[:, np.minimum(lo_i, hi_i)]) > 0.5
        for ch in range(nc):
            cov = covered[ch] if presT is None else covered[ch] & presT[ch]
            for a, b in _runs(cov):
                flags.append(ChannelFlag(channel=ch, kind="flat", start=float(tg[a]), end=float(tg[b - 1]),
                                         samples=b - a))
    return flags + _clip_flags(xT, presT, vals, whole, tg, clip_run, clip_count, full_scale)


def _clip_flags(xT: FloatArray, presT: npt.NDArray[np.bool_] | None, vals: list[FloatArray], whole: bool,
                tg: FloatArray, clip_run: int, clip_count: int,
                full_scale: tuple[float, float] | None) -> list[ChannelFlag]:
    """Clipped channels: runs at an extreme code or a pile-up next to it (``vals``: sorted present samples)."""
    flags: list[ChannelFlag] = []
    nc, k = xT.shape
    for ch in range(nc):
        v = vals[ch]
        if v.size == 0:
            continue
        lo, hi = (float(v[0]), float(v[-1])) if full_scale is None else full_scale
        if lo == hi:
            continue  # constant: flat, not clipped
        tol = 1e-9 * max(abs(lo), abs(hi), 1.0)
        # The code step (LSB) is the smallest gap between distinct values. The
        # gaps next to the extremes bound it from above, and a larger step only
        # widens "near": if even then no edge can have a run or a pile-up, the
        # channel is clean without the exact step (the usual case).
        gaps = []
        j_top = int(np.searchsorted(v, v[-1], side="left"))
        if j_top > 0:
            gaps.append(float(v[j_top] - v[j_top - 1]))
        j_bot = int(np.searchsorted(v, v[0], side="right"))
        if j_bot < v.size:
            gaps.append(float(v[j_bot] - v[j_bot - 1]))
        step_up = min(gaps) if gaps else 1.0
        maybe = False
        for edge, inward in ((hi, -1.0), (lo, 1.0)):
            n_at, n_near, _ = _edge_counts(v, edge, inward, tol, step_up)
            if (n_at > 0 and n_at >= clip_run) or n_near >= clip_count:
                maybe = True
        if not maybe:
            continue
        dv = np.diff(v)
        dv = dv[dv > 0]
        step = float(dv.min()) if dv.size else 1.0
        col = xT[ch] if whole else np.where(presT[ch], xT[ch], np.nan)
        hit = np.zeros(k, dtype=bool)
        for edge, inward in ((hi, -1.0), (lo, 1.0)):
            at = np.abs(col - edge) <= tol
            runs = [(a, b) for a, b in _runs(at) if b - a >= clip_run]
            # A rail shows as a pile-up in the histogram: more samples within one
            # code of the extreme than in the four codes further in. A natural tail
            # thins out towards its extreme; real clipping (PLUX emg_fatigue) often
            # has no runs, because the signal crosses the rail fast.
            d = (col - edge) * inward  # >= 0 inside the range
            near = (d >= -tol) & (d <= 1.5 * step)
            inner = (d > 1.5 * step) & (d <= 5.5 * step)
            pile = int(near.sum()) >= clip_count and near.sum() > 2 * inner.sum()
            if runs:
                for a, b in runs:
                    hit[a:b] = True
            if pile:
                hit |= near
        if hit.any():
            idx = np.flatnonzero(hit)
            flags.append(ChannelFlag(channel=ch, kind="clipped", start=float(tg[idx[0]]),
                                     end=float(tg[idx[-1]]), samples=int(idx.size)))
    return flags


def stiffness(
    emg: npt.ArrayLike,
    t_emg: npt.ArrayLike,
    t_pose: npt.ArrayLike,
    e_max: float | Calibration,
    *,
    options: EmgChainOptions | None = None,
    expected_channels: int | None = 8,
    max_bridge_s: float = 0.05,
    flat_s: float = 0.2,
    flat_rel: float = 1e-3,
    clip_run: int = 3,
    clip_count: int = 8,
    full_scale: tuple[float, float] | None = None,
) -> StiffnessResult:
    """σ_k = clip(Σ_i e_i / e_max, 0, 1) at the pose timestamps (paper eq. 2).

    The envelopes are computed at the EMG rate on the EMG clock and linearly
    interpolated at ``t_pose``; both clocks must share an epoch.

    Parameters
    ----------
    emg : (n, c) array
        Raw EMG in the calibration's units; NaN marks a missing sample.
    t_emg : (n,) array
        EMG timestamps in s, strictly increasing; the rate is estimated from them.
        Missing samples (BLE packet loss) show up as gaps.
    t_pose : (m,) array
        Pose timestamps in s, strictly increasing.
    e_max : float or Calibration
        From :func:`calibrate`. Its chain options are used unless ``options`` is given.
    expected_channels : int or None
        The armband's channel count (8 for a gForcePro); a mismatch is an InputError.
    max_bridge_s : float
        Gaps (and NaN runs) up to this long are bridged; longer ones make σ unknown there.
    flat_s, flat_rel
        A channel is flat where its standard deviation over ``flat_s`` is below
        ``flat_rel`` times the median over all channels (or exactly zero).
    clip_run, clip_count, full_scale
        A channel is clipped where ``clip_run`` or more consecutive samples sit
        at its min/max (or at ``full_scale`` = (lo, hi) codes if given), or where
        at least ``clip_count`` samples pile up within one code of an extreme
        (more than twice as many as in the next four codes inwards).

    Returns
    -------
    StiffnessResult

    Raises
    ------
    InputError
        Wrong shapes or channel count, bad timestamps, no overlap of the two
        clocks, e_max <= 0.
    """
    cal = e_max if isinstance(e_max, Calibration) else calibrate(float(e_max))
    opts = options if options is not None else (cal.options or _DEFAULT)
    x = np.asarray(emg, dtype=np.float64)
    if x.ndim == 1:
        x = x[:, None]
    if x.ndim != 2:
        raise InputError(f"EMG must be (n, channels), got shape {x.shape}")
    if expected_channels is not None and x.shape[1] != expected_channels:
        raise InputError(f"EMG has {x.shape[1]} channels, expected {expected_channels}; check the "
                         "armband's channel mask or the column selection of the reader, or pass "
                         "expected_channels=")
    te = _check_times(t_emg, x.shape[0], "EMG")
    tp = _check_times(t_pose, None, "pose")
    notes: list[str] = []
    # causal or not changes the delay, not the gain: only the filters and window must match.
    if cal.options is not None and options is not None and \
            dataclasses.replace(cal.options, causal=options.causal) != options:
        notes.append(f"the calibration used other chain options ({cal.options}) than this σ ({options}); "
                     "σ is a ratio of the two, so it may be off: recalibrate with the same options")
    if tp[-1] < te[0] or tp[0] > te[-1]:
        raise InputError(f"the EMG covers {te[0]:.3f}–{te[-1]:.3f} s and the pose "
                         f"{tp[0]:.3f}–{tp[-1]:.3f} s: no overlap. Both clocks must share an epoch; "
                         "check the timestamp source or offset of each stream")

    # Put the samples on a uniform grid of the EMG's own rate. The rate is refined
    # from the whole span so rounding does not drift over a long recording.
    # Count samples step by step (1 per normal step, more across a gap) so a
    # rate a little off the median step (1000.3 Hz stamped to 1 µs) cannot drift.
    dte = np.diff(te)
    dt = _median(dte.copy())
    steps = np.maximum(1, np.round(dte / dt)).astype(np.int64)
    k = np.concatenate([[0], np.cumsum(steps)])
    fs = float(k[-1] / (te[-1] - te[0])) if k[-1] > 0 else 1.0 / dt
    k = np.round((te - te[0]) * fs).astype(np.int64)
    if np.any(np.diff(k) <= 0):
        raise InputError("EMG timestamps jitter by more than half a sample period; resample the "
                         "stream to a regular clock before computing σ")
    K = int(k[-1]) + 1
    tg = te[0] + np.arange(K) / fs
    c = x.shape[1]
    finite = np.isfinite(x)
    finite_ch = np.ones(x.shape[1], dtype=bool) if finite.all() else finite.all(axis=0)
    # No lost sample (k is 0..K-1) and nothing NaN, the usual case: the grid is x itself.
    all_present = K == x.shape[0] and bool(finite_ch.all())
    if all_present:
        grid, present = x, None
    elif K == x.shape[0]:
        grid, present = np.where(finite, x, 0.0), finite
    else:
        grid = np.zeros((K, c))
        present = np.zeros((K, c), dtype=bool)
        grid[k] = np.where(finite, x, 0.0)
        present[k] = finite
    # One channel-major copy serves the checks, the mains test and the filters.
    xT = _channel_major(grid)
    presT = None if present is None else np.ascontiguousarray(present.T)

    flags: list[ChannelFlag] = []
    for ch in np.flatnonzero(~finite_ch).tolist():
        bad = np.flatnonzero(~finite[:, ch])
        flags.append(ChannelFlag(channel=ch, kind="nan", start=float(te[bad[0]]),
                                 end=float(te[bad[-1]]), samples=int(bad.size)))
        notes.append(f"channel {ch}: {bad.size} NaN/inf samples between {te[bad[0]]:.3f} and "
                     f"{te[bad[-1]]:.3f} s, treated as missing")

    # Missing runs: short ones are bridged (mean-filled for the filters and left
    # out of the RMS mean); long ones on any channel make σ unknown there.
    max_bridge = max(0, int(math.floor(max_bridge_s * fs + 1e-9)))
    long_missing = np.zeros(K, dtype=bool)
    bridged, long_iv = [], []
    if presT is not None:
        any_missing = ~presT.all(axis=0)
        for ch in range(c):
            for a, b in _runs(~presT[ch]):
                if b - a > max_bridge:
                    long_missing[a:b] = True
        for a, b in _runs(any_missing):
            if long_missing[a:b].any():
                long_iv.append((float(tg[max(a - 1, 0)]), float(tg[min(b, K - 1)])))
            else:
                bridged.append((a, b))
    if bridged:
        ms = sum(b - a for a, b in bridged) / fs * 1e3
        notes.append(f"{len(bridged)} short EMG gaps (≤ {max_bridge_s * 1e3:.0f} ms, {ms:.0f} ms in all) "
                     "bridged by the RMS window")
    if long_iv:
        notes.append(f"EMG missing for more than {max_bridge_s * 1e3:.0f} ms at {_fmt(long_iv)} "
                     "(EMG clock): σ unknown there")

    flags += _flag_channels(xT, presT, tg, fs, flat_s, flat_rel, clip_run, clip_count, full_scale)
    for ch in sorted({f.channel for f in flags if f.kind == "flat"}):
        iv = [(f.start, f.end) for f in flags if f.kind == "flat" and f.channel == ch]
        n_flat = sum(f.samples for f in flags if f.kind == "flat" and f.channel == ch)
        n_present = K if presT is None else int(presT[ch].sum())
        what = "the whole recording" if n_flat >= 0.99 * n_present else _fmt(iv)
        notes.append(f"channel {ch} is flat over {what} (disconnected or lifted electrode?): it adds "
                     "nothing to Σe, so σ reads low there")
    for f in flags:
        if f.kind == "clipped":
            notes.append(f"channel {f.channel} clips at its range limit ({f.samples} samples between "
                         f"{f.start:.3f} and {f.end:.3f} s): its envelope, and σ, read low there")

    # Envelope per segment between long gaps (filters must not ring across them).
    summed = np.full(K, np.nan)
    pad_needed = 3 * (2 * len(_chain_sos(fs, opts)) + 1) + 1
    segments = _runs(~long_missing)

    def whole(a: int, b: int) -> bool:
        return presT is None or bool(presT[:, a:b].all())

    if segments and fs / 2.0 > 62.0:
        # A 50 Hz notch on a 60 Hz recording leaves the mains in Σe: say so.
        a, b = max(segments, key=lambda ab: ab[1] - ab[0])
        if b - a >= int(2 * fs):
            seg = xT[:, a:b] if whole(a, b) else \
                np.where(presT[:, a:b], xT[:, a:b], np.median(grid[a:b], axis=0)[:, None])
            rep = _mains(seg, fs)
            if rep.frequency is not None and rep.frequency != opts.mains_hz:
                ratio, chan = ((rep.ratio_60, rep.channel_60) if rep.frequency == 60.0
                               else (rep.ratio_50, rep.channel_50))
                notes.append(f"the EMG carries {rep.frequency:.0f} Hz mains ({ratio:.0f}x the floor on "
                             f"channel {chan}) but the notch is at {opts.mains_hz} Hz: σ reads high; set "
                             f"EmgChainOptions(mains_hz={rep.frequency:.0f}) for this recording and its MVC")
    for a, b in segments:
        if b - a <= pad_needed:
            notes.append(f"EMG segment {tg[a]:.3f}–{tg[b - 1]:.3f} s is too short to filter: σ unknown there")
            continue
        if whole(a, b):
            e = _envelope_cm(xT[:, a:b], fs, opts, finite=True)
        else:
            e = _envelope_cm(xT[:, a:b], fs, opts, grid[a:b], present[a:b], finite=True)
        summed[a:b] = _channel_sum(e)
    known_g = np.isfinite(summed)

    # Linear interpolation at the pose times; known only if both neighbours are.
    inside = (tp >= tg[0]) & (tp <= tg[-1])
    j = np.clip(_grid_index(tg, fs, tp), 0, K - 2)
    frac = np.clip((tp - tg[j]) / (tg[j + 1] - tg[j]), 0.0, 1.0)
    both = known_g[j] & (known_g[j + 1] | (frac == 0.0))
    s_lo, s_hi = summed[j], summed[j + 1]
    if not known_g.all():
        s_lo, s_hi = np.nan_to_num(s_lo), np.nan_to_num(s_hi)
    s_p = s_lo + frac * (s_hi - s_lo)
    known = inside & both
    sigma = np.where(known, np.clip(s_p / cal.e_max, 0.0, 1.0), 1.0)
    out = [(a, b) for a, b in _runs(~inside)]
    if out:
        notes.append(f"{int((~inside).sum())} pose samples lie outside the EMG range "
                     f"{te[0]:.3f}–{te[-1]:.3f} s (pose {_fmt([(tp[a], tp[b - 1]) for a, b in out])}): "
                     "σ unknown there")
    gap_runs = _runs(inside & ~both)
    if gap_runs:
        notes.append(f"σ unknown at {int((inside & ~both).sum())} pose samples inside the EMG range "
                     f"(pose {_fmt([(tp[a], tp[b - 1]) for a, b in gap_runs])}): missing EMG")
    return StiffnessResult(sigma=sigma, known=known, e_max=cal.e_max, notes=tuple(notes),
                           channel_flags=tuple(flags), fs_emg=fs,
                           summed=np.where(known, s_p, np.nan), calibration=cal)


# --------------------------------------------------------------------------- mains


@dataclass(frozen=True, slots=True, kw_only=True)
class MainsReport:
    """Which powerline frequency the recording carries.

    ``ratio_50`` / ``ratio_60`` are the peak PSD within ±1.5 Hz of the
    frequency over the median PSD of 35–75 Hz (the local floor), largest over
    channels. ``frequency`` is the larger one if it is at least ``threshold``
    (a clear line), else None.
    """

    frequency: float | None
    ratio_50: float
    ratio_60: float
    channel_50: int
    channel_60: int


def detect_mains(x: npt.ArrayLike, fs: float, *, threshold: float = 5.0) -> MainsReport:
    """Report whether 50 or 60 Hz powerline interference dominates ``x`` ((n,) or (n, c)).

    Use it to choose ``EmgChainOptions(mains_hz=...)``: a 50 Hz notch on a 60 Hz
    recording (e.g. the LibEMG fixture) leaves the interference in place.
    """
    fs = _check_fs(fs)
    x = np.asarray(x, dtype=np.float64)
    if x.ndim == 1:
        x = x[:, None]
    if x.ndim != 2 or not np.all(np.isfinite(x)):
        raise InputError(f"detect_mains needs a finite (n,) or (n, c) array, got shape {x.shape}")
    return _mains(_channel_major(x), fs, threshold)


_FLOOR_BAND = (35.0, 75.0)  # Hz: the local floor; both mains lines (±1.5 Hz) lie inside it


@functools.lru_cache(maxsize=8)
def _welch_window(nper: int, fs: float) -> tuple[FloatArray, FloatArray] | None:
    # scipy's welch (via ShortTimeFFT, scipy >= 1.12) windows each segment with
    # the PSD-scaled periodic Hann window; taking it from ShortTimeFFT keeps its bits.
    if not hasattr(signal, "ShortTimeFFT"):
        return None
    win = signal.get_window("hann_periodic", nper)
    sft = signal.ShortTimeFFT(win, nper - nper // 2, fs, fft_mode="onesided", mfft=nper,
                              scale_to="psd", phase_shift=None)
    return np.array(sft.win), np.array(sft.f)


def _welch_band(xT: FloatArray, fs: float, nper: int) -> tuple[FloatArray, FloatArray]:
    """Welch PSD ((c, f) with its f) of the channel rows of ``xT``, in the floor band only.

    The same numbers as ``signal.welch(xT, fs, nperseg=nper, detrend="constant")``
    at those frequencies: all segments of all channels go through one rfft, and
    only the ~80 bins the mains test reads are squared and averaged, in scipy's
    order (segment mean, window, rfft, |.|², one-sided doubling, mean over
    segments along a contiguous axis). scipy loops over segments in Python.
    """
    n = xT.shape[-1]
    w = _welch_window(nper, fs) if n >= 16 else None
    if w is None:
        f, p = signal.welch(xT, fs=fs, nperseg=nper, axis=-1, detrend="constant")
        band = (f >= _FLOOR_BAND[0]) & (f <= _FLOOR_BAND[1])
        return f[band], p[:, band]
    win, f = w
    hop = nper - nper // 2
    n_seg = (n - nper // 2) // hop
    seg = np.lib.stride_tricks.sliding_window_view(xT, nper, axis=-1)[..., :n_seg * hop:hop, :]
    d = np.subtract(seg, np.mean(seg, axis=-1, keepdims=True))
    d *= win
    spec = _fft.rfft(d, n=nper, axis=-1)
    band = np.flatnonzero((f >= _FLOOR_BAND[0]) & (f <= _FLOOR_BAND[1]))
    sb = spec[..., band[0]:band[-1] + 1] if band.size else spec[..., :0]
    p = sb.real ** 2 + sb.imag ** 2
    interior = (band >= 1) & (band < (f.size - 1 if nper % 2 == 0 else f.size))
    p[..., interior] *= 2
    p = np.ascontiguousarray(np.swapaxes(p, -1, -2))  # (c, f, segments): scipy averages along a contiguous axis
    return f[band], p.mean(axis=-1)


def _mains(xT: FloatArray, fs: float, threshold: float = 5.0) -> MainsReport:
    """detect_mains on a finite channel-major (c, n) array."""
    if fs / 2.0 <= 62.0:
        raise UsageError(f"a {fs} Hz recording cannot show 60 Hz mains (Nyquist {fs / 2} Hz)")
    nper = min(xT.shape[-1], int(round(2.0 * fs)))  # 0.5 Hz bins
    # "constant" detrend: "linear" costs a least-squares fit per segment (0.8 s for 60 s x 8 ch)
    f, p = _welch_band(xT, fs, nper)
    p = p.T
    floor = np.median(p, axis=0)
    floor = np.where(floor > 0, floor, np.finfo(float).tiny)

    def ratio(f0: float) -> tuple[float, int]:
        r = p[np.abs(f - f0) <= 1.5].max(axis=0) / floor
        i = int(np.argmax(r))
        return float(r[i]), i

    r50, c50 = ratio(50.0)
    r60, c60 = ratio(60.0)
    best = 50.0 if r50 >= r60 else 60.0
    freq = best if max(r50, r60) >= threshold else None
    return MainsReport(frequency=freq, ratio_50=r50, ratio_60=r60, channel_50=c50, channel_60=c60)


# --------------------------------------------------------------------------- feedback


def feedback_level(sigma: npt.ArrayLike) -> IntArray:
    """Bracelet vibration intensity for σ: 100 at σ = 0 to 255 at σ = 1, linear (sec. IV-A).

    σ is clipped to [0, 1] first; NaN (σ unknown) gives the maximum, the warning level.
    """
    s = np.asarray(sigma, dtype=np.float64)
    s = np.where(np.isnan(s), 1.0, np.clip(s, 0.0, 1.0))
    return np.rint(FEEDBACK_MIN + (FEEDBACK_MAX - FEEDBACK_MIN) * s).astype(np.int64)


class StreamingStiffness:
    """Causal σ for live feedback: feed blocks of raw samples, read the current σ.

    Uses the causal chain (``sosfilt`` with carried state, trailing RMS window),
    so σ lags the muscle by :attr:`latency` seconds (about 0.1 s with the defaults).
    The first sample primes the filter state (no start-up ringing from a DC offset).
    """

    def __init__(self, fs: float, e_max: float | Calibration, *, n_channels: int = 8,
                 options: EmgChainOptions | None = None) -> None:
        cal = e_max if isinstance(e_max, Calibration) else calibrate(float(e_max))
        base = options if options is not None else (cal.options or _DEFAULT)
        self.options = EmgChainOptions(mains_hz=base.mains_hz, notch_q=base.notch_q,
                                       notch_harmonics=base.notch_harmonics,
                                       highpass_hz=base.highpass_hz,
                                       highpass_order=base.highpass_order,
                                       rms_window_s=base.rms_window_s, causal=True)
        self.fs = _check_fs(fs)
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
            self._zi = signal.sosfilt_zi(self._sos)[:, :, None] * b[0][None, None, :]
        y, self._zi = signal.sosfilt(self._sos, b, axis=0, zi=self._zi)
        sq = np.vstack([self._hist, y * y])
        cs = np.concatenate([np.zeros((1, self.n_channels)), np.cumsum(sq, axis=0)])
        h, m = self._hist.shape[0], b.shape[0]
        end = h + 1 + np.arange(m)
        start = np.maximum(end - self._w, 0)
        ms = np.maximum((cs[end] - cs[start]) / (end - start)[:, None], 0.0)
        sig = np.clip(np.sqrt(ms).sum(axis=1) / self.e_max, 0.0, 1.0)
        self._hist = sq[-(self._w - 1):] if self._w > 1 else sq[:0]
        self.sigma = float(sig[-1])
        return sig

    def update(self, block: npt.ArrayLike) -> float:
        """Feed a block; return the current σ (after its last sample)."""
        self.process(block)
        return self.sigma
