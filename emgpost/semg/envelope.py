"""The sEMG chain's second stage: the RMS envelope e_i of each filtered channel, and their sum Σ_i e_i.

Paper sec. II-A eq. 1: the filtered channel (:mod:`emgpost.semg.filters`) is
squared, averaged over the RMS window and square-rooted; the summed envelope is
the numerator of σ (:mod:`emgpost.semg.emgsigma`), e_max its value at maximum
voluntary contraction (:mod:`emgpost.semg.calibration`).

The chain works channel-major, (c, n) with time along the last, contiguous
axis: scipy filters and transforms along the last axis, and running sums along
a contiguous axis are twice as fast as down the columns of an (n, c) array.
Every step is element-wise or a sum along time, so the layout changes no bit.
"""

from __future__ import annotations

from typing import cast

import numpy as np
import numpy.typing as npt

from emgpost.errors import InputError
from emgpost.semg.filters import DEFAULT_CHAIN, EmgChainOptions, apply_filters, cached_sos, check_fs
from emgpost.types import FloatArray

__all__ = [
    "channel_envelopes",
    "channel_major",
    "channel_sum",
    "cumsum0",
    "envelope",
    "moving_mean",
    "summed_envelope",
]


def cumsum0(v: npt.NDArray[np.float64] | npt.NDArray[np.bool_]) -> FloatArray:
    """Running sums along the last axis with a leading 0: (..., n) -> (..., n + 1)."""
    c = np.empty(v.shape[:-1] + (v.shape[-1] + 1,))
    c[..., 0] = 0.0
    np.cumsum(v, axis=-1, out=c[..., 1:])
    return c


def moving_mean(v: FloatArray, m: FloatArray | None, w: int, causal: bool) -> FloatArray:
    """Mean of ``v`` over the present samples (mask ``m``, None: all present) in a window of ``w``, along the last axis.

    Centred: [i - h, i + h]; trailing: [i - w + 1, i]. Near the ends the window is
    truncated and the mean taken over what is there, so the edges are not biased low.
    """
    n = v.shape[-1]
    lead = v.shape[:-1]
    c = cumsum0(v if m is None else v * m)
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
    np.subtract(c[..., a + hi_off : b + hi_off], c[..., a + lo_off : b + lo_off], out=s[..., a:b])
    s[..., i_end] = c[..., hi_e] - c[..., lo_e]
    if m is None:
        k = np.empty(n)
        k[a:b] = hi_off - lo_off
        k[i_end] = hi_e - lo_e
        out = np.divide(s, k, out=s)
    else:
        cm = cumsum0(m)
        k = np.empty_like(s)
        k[..., a:b] = cm[..., a + hi_off : b + hi_off] - cm[..., a + lo_off : b + lo_off]
        k[..., i_end] = cm[..., hi_e] - cm[..., lo_e]
        with np.errstate(invalid="ignore", divide="ignore"):
            out = np.where(k > 0, s / np.where(k > 0, k, 1.0), np.nan)
    return np.maximum(out, 0.0, out=out)  # cumsum cancellation can leave -1e-18


def channel_envelopes(
    xT: FloatArray,
    fs: float,
    options: EmgChainOptions,
    x: FloatArray | None = None,
    mb: npt.NDArray[np.bool_] | None = None,
    *,
    finite: bool = False,
) -> FloatArray:
    """RMS envelope, channel-major (c, n), of the channel-major raw EMG ``xT``.

    With a mask ``mb`` ((n, c), False: missing) the time-major ``x`` it belongs to
    is needed too: the fill mean is summed down its columns, in the order the
    results have always had. ``finite``: the caller has checked the samples.
    """
    m = None
    xs = xT
    if mb is not None:
        assert x is not None, "a mask needs the time-major samples it belongs to"
        m = mb.astype(np.float64)
        xs_t = np.where(mb, x, 0.0)
        if mb.any():  # zero-fill around the mean, not around 0 codes
            mean = np.sum(xs_t, axis=0) / np.maximum(np.sum(m, axis=0), 1.0)
            xs_t = np.where(mb, x, mean)
        xs = np.ascontiguousarray(xs_t.T)
        m = np.ascontiguousarray(m.T)
    if not finite and not np.isfinite(xs).all():
        raise InputError("EMG has NaN or infinite samples; pass them as missing through sigma_from_emg() or mask them")
    sos = cached_sos(fs, options)
    pad_needed = 3 * (2 * len(sos) + 1)
    if not options.causal and xs.shape[-1] <= pad_needed:
        raise InputError(
            f"EMG segment of {xs.shape[-1]} samples is too short for the zero-phase "
            f"filters (needs > {pad_needed}); record longer or use causal=True"
        )
    y = apply_filters(xs, sos, options.causal)
    y2 = np.multiply(y, y)
    e = moving_mean(y2, m, options.window_samples(fs), options.causal)
    return np.sqrt(e, out=e)


def channel_major(x: FloatArray) -> FloatArray:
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
        out[:, a : a + step] = x[a : a + step].T
    return out


def _time_major(e: FloatArray) -> FloatArray:
    """``np.ascontiguousarray(e.T)`` for a (c, n) array, in blocks of columns (see channel_major)."""
    c, n = e.shape
    if n < 8192:
        return np.ascontiguousarray(e.T)
    out = np.empty((n, c))
    step = 4096
    for a in range(0, n, step):
        out[a : a + step] = e[:, a : a + step].T
    return out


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


def envelope(
    x: npt.ArrayLike, fs: float, options: EmgChainOptions = DEFAULT_CHAIN, *, mask: npt.ArrayLike | None = None
) -> FloatArray:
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
    fs = check_fs(fs)
    x = _as_emg(x)
    e = channel_envelopes(channel_major(x), fs, options, x, _mask(mask, x.shape))
    return _time_major(e)


def channel_sum(e: FloatArray) -> FloatArray:
    """Σ over channels of a channel-major (c, n) envelope, bit for bit the row sums of its (n, c) form.

    numpy sums a contiguous row of c < 8 values left to right and of 8..128
    values in 8 interleaved partial sums joined by a fixed tree; the same order
    on whole channel rows saves the transposed copy and n tiny reductions
    (0.9 ms against 8.9 ms for 60 s x 8 ch). Above 128 numpy splits the row
    recursively, so wide arrays take the transposed sum.
    """
    c = e.shape[0]
    if c > 128:
        return cast(FloatArray, _time_major(e).sum(axis=1))
    if c < 8:
        s = e[0].copy()
        for i in range(1, c):
            s += e[i]
        return cast(FloatArray, s)
    r = e[:8]
    if c >= 16:
        r = r + e[8:16]
        for i in range(16, c - c % 8, 8):
            r += e[i : i + 8]
    s = (r[0] + r[1]) + (r[2] + r[3])
    s += (r[4] + r[5]) + (r[6] + r[7])
    for i in range(c - c % 8, c):
        s += e[i]
    return cast(FloatArray, s)


def summed_envelope(x: npt.ArrayLike, fs: float, options: EmgChainOptions = DEFAULT_CHAIN) -> FloatArray:
    """Σ_i e_i(k), the numerator of eq. (2), shape (n,)."""
    fs = check_fs(fs)
    x = _as_emg(x)
    return channel_sum(channel_envelopes(channel_major(x), fs, options))
