"""Checks on the raw EMG: NaN runs, flat and clipped channels, powerline interference.

Bad input is reported, not hidden: a flat channel (a lifted electrode) adds
nothing to Σe and a clipped one reads low, so σ reads low there; a notch at
the wrong mains frequency leaves the interference in Σe, so σ reads high. Each
finding is a :class:`ChannelFlag` or a :class:`MainsReport` and a note that
names the channel, the interval and the fix. The σ step
(:mod:`emgpost.semg.emgsigma`) and the calibration (:mod:`emgpost.semg.calibration`)
run these checks; the chain itself does not.

Also the interval helpers those notes share (:func:`flag_runs`, :func:`format_intervals`) and a
faster ``np.median`` (:func:`median`).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal, cast

import numpy as np
import numpy.typing as npt

from emgpost.errors import InputError, UsageError
from emgpost.semg.envelope import channel_major, cumsum0
from emgpost.semg.filters import BoolArray, check_fs
from emgpost.types import FloatArray

__all__ = [
    "ChannelFlag",
    "ClipRule",
    "MainsReport",
    "detect_mains",
    "flag_channels",
    "flag_notes",
    "flag_runs",
    "format_intervals",
    "mains_channel_major",
    "mains_mismatch",
    "median",
    "median_sorted",
    "nan_flags",
    "welch_band",
]

_FLOOR_BAND = (35.0, 75.0)  # Hz: the local floor; both mains lines (±1.5 Hz) lie inside it


@dataclass(frozen=True, slots=True, kw_only=True)
class ChannelFlag:
    """Something wrong with one channel over an interval (EMG clock, seconds)."""

    channel: int  # 0-based
    kind: Literal["flat", "clipped", "nan"]
    start: float
    end: float
    samples: int  # how many samples are affected


@dataclass(frozen=True, slots=True)
class ClipRule:
    """When a channel is clipped: ``run`` or more consecutive samples at an extreme code (its min/max, or
    ``full_scale`` = (lo, hi) codes if given), or ``count`` or more piled up within one code of it."""

    run: int = 3
    count: int = 8
    full_scale: tuple[float, float] | None = None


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
    fs = check_fs(fs)
    x = np.asarray(x, dtype=np.float64)
    if x.ndim == 1:
        x = x[:, None]
    if x.ndim != 2 or not np.all(np.isfinite(x)):
        raise InputError(f"detect_mains needs a finite (n,) or (n, c) array, got shape {x.shape}")
    return mains_channel_major(channel_major(x), fs, threshold)


def mains_mismatch(rep: MainsReport, mains_hz: float | None) -> tuple[float, float, int] | None:
    """(frequency, ratio, channel) of a clear mains line other than the notch's ``mains_hz``, else None."""
    if rep.frequency is None or rep.frequency == mains_hz:
        return None
    if rep.frequency == 60.0:
        return rep.frequency, rep.ratio_60, rep.channel_60
    return rep.frequency, rep.ratio_50, rep.channel_50


# --------------------------------------------------------------------------- the mains test


@functools.lru_cache(maxsize=8)
def _welch_window(nper: int, fs: float) -> tuple[FloatArray, FloatArray]:
    """The PSD-scaled periodic Hann window and the one-sided frequencies of scipy's welch (via ShortTimeFFT).

    Computed in scipy's own steps (general_cosine on nper + 1 points less the last, the PSD factor
    1/√(Σw²·T) summed left to right, rfftfreq), so the bits are its bits without importing scipy.signal
    (tests/semg/test_iir.py compares them).
    """
    fac = np.linspace(-np.pi, np.pi, nper + 1, dtype=np.float64)
    w = np.zeros(nper + 1)
    w += 0.5 * np.cos(0 * fac)
    w += 0.5 * np.cos(1 * fac)
    w = w[:-1]
    scale = 1 / np.sqrt(sum(w.real**2 + w.imag**2) / (1 / fs))
    return cast(FloatArray, w * scale), cast(FloatArray, np.fft.rfftfreq(nper, 1 / fs))


def welch_band(xT: FloatArray, fs: float, nper: int) -> tuple[FloatArray, FloatArray]:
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
        from scipy import signal  # a recording of under 16 samples only

        f, p = signal.welch(xT, fs=fs, nperseg=nper, axis=-1, detrend="constant")
        keep = (f >= _FLOOR_BAND[0]) & (f <= _FLOOR_BAND[1])
        return f[keep], p[:, keep]
    win, f = w
    hop = nper - nper // 2
    n_seg = (n - nper // 2) // hop
    seg = np.lib.stride_tricks.sliding_window_view(xT, nper, axis=-1)[..., : n_seg * hop : hop, :]
    d = np.subtract(seg, np.mean(seg, axis=-1, keepdims=True))
    d *= win
    spec = np.fft.rfft(d, n=nper, axis=-1)  # pocketfft, as scipy.fft: the same bits (tests/semg/test_iir.py)
    band = np.flatnonzero((f >= _FLOOR_BAND[0]) & (f <= _FLOOR_BAND[1]))
    sb = spec[..., band[0] : band[-1] + 1] if band.size else spec[..., :0]
    p = sb.real**2 + sb.imag**2
    interior = (band >= 1) & (band < (f.size - 1 if nper % 2 == 0 else f.size))
    p[..., interior] *= 2
    p = np.ascontiguousarray(np.swapaxes(p, -1, -2))  # (c, f, segments): scipy averages along a contiguous axis
    return f[band], p.mean(axis=-1)


def mains_channel_major(xT: FloatArray, fs: float, threshold: float = 5.0) -> MainsReport:
    """detect_mains on a finite channel-major (c, n) array."""
    if fs / 2.0 <= 62.0:
        raise UsageError(f"a {fs} Hz recording cannot show 60 Hz mains (Nyquist {fs / 2} Hz)")
    nper = min(xT.shape[-1], int(round(2.0 * fs)))  # 0.5 Hz bins
    # "constant" detrend: "linear" costs a least-squares fit per segment (0.8 s for 60 s x 8 ch)
    f, p = welch_band(xT, fs, nper)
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


# --------------------------------------------------------------------------- intervals and medians


def flag_runs(flag: npt.NDArray[np.bool_]) -> list[tuple[int, int]]:
    """[start, end) index pairs of the True runs of a 1-D bool array."""
    d = np.diff(np.concatenate([[0], flag.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist(), strict=True))


def format_intervals(iv: Sequence[tuple[float, float]], limit: int = 6) -> str:
    s = ", ".join(f"{a:.3f}–{b:.3f} s" for a, b in iv[:limit])
    return s + (f" and {len(iv) - limit} more" if len(iv) > limit else "")


def median(v: FloatArray) -> float:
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


def median_sorted(v: FloatArray) -> float:
    """``np.median`` of an already sorted, finite 1-D array."""
    h = v.size // 2
    return float(v[h]) if v.size % 2 else float(np.mean(v[h - 1 : h + 1]))


# --------------------------------------------------------------------------- NaN, flat, clipped


def nan_flags(finite: BoolArray, finite_ch: BoolArray, te: FloatArray) -> tuple[list[ChannelFlag], list[str]]:
    """A flag and a note for each channel with NaN/inf samples (``finite``: (n, c) per sample, ``te``: their times)."""
    flags: list[ChannelFlag] = []
    notes: list[str] = []
    for ch in np.flatnonzero(~finite_ch).tolist():
        bad = np.flatnonzero(~finite[:, ch])
        flags.append(
            ChannelFlag(channel=ch, kind="nan", start=float(te[bad[0]]), end=float(te[bad[-1]]), samples=int(bad.size))
        )
        notes.append(
            f"channel {ch}: {bad.size} NaN/inf samples between {te[bad[0]]:.3f} and "
            f"{te[bad[-1]]:.3f} s, treated as missing"
        )
    return flags, notes


def flag_notes(flags: Sequence[ChannelFlag], presT: BoolArray | None, k: int) -> list[str]:
    """The notes of the flat and clipped flags on a grid of ``k`` samples (``presT``: (c, k) presence, None: all)."""
    notes: list[str] = []
    for ch in sorted({f.channel for f in flags if f.kind == "flat"}):
        iv = [(f.start, f.end) for f in flags if f.kind == "flat" and f.channel == ch]
        n_flat = sum(f.samples for f in flags if f.kind == "flat" and f.channel == ch)
        n_present = k if presT is None else int(presT[ch].sum())
        what = "the whole recording" if n_flat >= 0.99 * n_present else format_intervals(iv)
        notes.append(
            f"channel {ch} is flat over {what} (disconnected or lifted electrode?): it adds "
            "nothing to Σe, so σ reads low there"
        )
    for f in flags:
        if f.kind == "clipped":
            notes.append(
                f"channel {f.channel} clips at its range limit ({f.samples} samples between "
                f"{f.start:.3f} and {f.end:.3f} s): its envelope, and σ, read low there"
            )
    return notes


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


def flag_channels(
    xT: FloatArray,
    presT: BoolArray | None,
    tg: FloatArray,
    fs: float,
    flat_s: float,
    flat_rel: float,
    clip: ClipRule,
) -> list[ChannelFlag]:
    """Flat (near-zero variance over >= flat_s) and clipped (``clip``) channels.

    ``xT`` is the channel-major (c, k) grid, ``presT`` its presence mask (None: all present).
    """
    w = max(2, int(round(flat_s * fs)))
    nc, k = xT.shape
    if k < w:
        return []
    whole = presT is None or bool(presT.all())  # the usual case: no masks to apply, every window full
    # One sort per channel gives the median offset, the range and the code step.
    if whole:
        srt = np.sort(xT, axis=-1)
        vals = list(srt)
        off = np.array([median_sorted(v) for v in vals])
    else:
        assert presT is not None
        vals = [np.sort(xT[ch][presT[ch]]) for ch in range(nc)]
        off = np.array([median_sorted(v) if v.size else 0.0 for v in vals])
    return _flat_flags(xT, presT, off, whole, tg, w, flat_rel) + _clip_flags(xT, presT, vals, whole, tg, clip)


def _window_moments(
    xT: FloatArray, presT: BoolArray | None, off: FloatArray, whole: bool, w: int
) -> tuple[FloatArray, FloatArray, FloatArray, BoolArray | None]:
    """(offset-free samples, mean, variance, full) of every window of ``w`` present samples, per channel.

    ``full`` marks the (nearly) complete windows, the only ones judged; None if all are.
    """
    nc, k = xT.shape
    # Remove each channel's offset first: running sums of raw codes around 2048
    # would lose the small variances to cancellation.
    xs = xT - off[:, None]
    n_w: FloatArray | np.float64
    full: BoolArray | None = None
    if whole:
        n_w = np.float64(w)  # the window counts are exact integers either way
    else:
        assert presT is not None  # whole whenever nothing is missing
        xs = np.where(presT, xs, 0.0)
        cn = np.zeros((nc, k + 1))
        np.cumsum(presT, axis=-1, out=cn[:, 1:])
        n_w = cn[:, w:] - cn[:, :-w]
        full = n_w >= 0.9 * w  # judge only (nearly) complete windows
    c1 = cumsum0(xs)
    c2 = cumsum0(np.multiply(xs, xs))
    with np.errstate(invalid="ignore", divide="ignore"):
        mu = np.subtract(c1[:, w:], c1[:, :-w])
        mu /= n_w
        var = np.subtract(c2[:, w:], c2[:, :-w])
        var /= n_w
        var -= mu * mu
        np.maximum(var, 0.0, out=var)
    return xs, mu, var, full


def _flat_threshold(xs: FloatArray, var: FloatArray, full: BoolArray | None, flat_rel: float) -> float:
    """The variance below which a window is flat: ``flat_rel`` of the median spread, squared."""
    # The median spread: sqrt is monotone, so the median of sqrt(var) comes from
    # the middle values of var (np.median of the square roots, bit for bit).
    vv = var.ravel().copy() if full is None else var[full]
    if vv.size == 0:
        ref = float("nan")
    elif vv.size % 2:
        ref = math.sqrt(median(vv))
    else:
        h = vv.size // 2
        vv.partition(h - 1)
        ref = float(np.mean(np.sqrt(np.array([vv[h - 1], vv[h:].min()]))))
    # Flat relative to the armband's typical spread; an exact zero is flat whatever the scale.
    scale = np.abs(xs).max() if np.isfinite(ref) and ref == 0 else ref
    return (flat_rel * scale) ** 2 if np.isfinite(scale) else 0.0


def _flat_flags(
    xT: FloatArray, presT: BoolArray | None, off: FloatArray, whole: bool, tg: FloatArray, w: int, flat_rel: float
) -> list[ChannelFlag]:
    """Runs of samples covered by a window whose variance is near zero against the armband's typical spread."""
    xs, mu, var, full = _window_moments(xT, presT, off, whole, w)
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
            return []
    thr = _flat_threshold(xs, var, full, flat_rel)
    # The bound grows with mu², so if no window's variance reaches it at the
    # largest mu², none is flat (one pass instead of four).
    if var_lo > thr + 1e-30 * (1.0 + mu2_max):
        return []
    flat_win = var <= thr + 1e-30 * (1.0 + mu * mu)
    if full is not None:
        flat_win &= full
    if not flat_win.any():
        return []
    # A flagged window [i, i + w) flags all w samples it covers: sample j is
    # covered if any window starting in [j - w + 1, j] is flagged.
    nc, k = xT.shape
    cw = np.concatenate([np.zeros((nc, 1)), np.cumsum(flat_win, axis=-1)], axis=-1)
    j = np.arange(k)
    hi_i, lo_i = np.minimum(j, flat_win.shape[-1] - 1) + 1, np.maximum(j - w + 1, 0)
    covered = (cw[:, hi_i] - cw[:, np.minimum(lo_i, hi_i)]) > 0.5
    flags: list[ChannelFlag] = []
    for ch in range(nc):
        cov = covered[ch] if presT is None else covered[ch] & presT[ch]
        for a, b in flag_runs(cov):
            flags.append(ChannelFlag(channel=ch, kind="flat", start=float(tg[a]), end=float(tg[b - 1]), samples=b - a))
    return flags


def _clip_flags(
    xT: FloatArray,
    presT: BoolArray | None,
    vals: list[FloatArray],
    whole: bool,
    tg: FloatArray,
    clip: ClipRule,
) -> list[ChannelFlag]:
    """Clipped channels: runs at an extreme code or a pile-up next to it (``vals``: sorted present samples)."""
    flags: list[ChannelFlag] = []
    for ch in range(xT.shape[0]):
        v = vals[ch]
        if v.size == 0:
            continue
        lo, hi = (float(v[0]), float(v[-1])) if clip.full_scale is None else clip.full_scale
        if lo == hi:
            continue  # constant: flat, not clipped
        tol = 1e-9 * max(abs(lo), abs(hi), 1.0)
        if not _may_clip(v, lo, hi, tol, clip):
            continue
        dv = np.diff(v)
        dv = dv[dv > 0]
        step = float(dv.min()) if dv.size else 1.0
        col = xT[ch] if whole or presT is None else np.where(presT[ch], xT[ch], np.nan)
        hit = _clipped(col, lo, hi, tol, step, clip)
        if hit.any():
            idx = np.flatnonzero(hit)
            flags.append(
                ChannelFlag(
                    channel=ch, kind="clipped", start=float(tg[idx[0]]), end=float(tg[idx[-1]]), samples=int(idx.size)
                )
            )
    return flags


def _may_clip(v: FloatArray, lo: float, hi: float, tol: float, clip: ClipRule) -> bool:
    """Whether a channel (``v``: its sorted present samples) can have a run or a pile-up at an extreme at all."""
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
        if (n_at > 0 and n_at >= clip.run) or n_near >= clip.count:
            maybe = True
    return maybe


def _clipped(col: FloatArray, lo: float, hi: float, tol: float, step: float, clip: ClipRule) -> BoolArray:
    """The samples of one channel (NaN: missing) in a run at an extreme code or in a pile-up next to it."""
    hit = np.zeros(col.shape[0], dtype=bool)
    for edge, inward in ((hi, -1.0), (lo, 1.0)):
        at = np.abs(col - edge) <= tol
        runs = [(a, b) for a, b in flag_runs(at) if b - a >= clip.run]
        # A rail shows as a pile-up in the histogram: more samples within one
        # code of the extreme than in the four codes further in. A natural tail
        # thins out towards its extreme; real clipping (PLUX emg_fatigue) often
        # has no runs, because the signal crosses the rail fast.
        d = (col - edge) * inward  # >= 0 inside the range
        near = (d >= -tol) & (d <= 1.5 * step)
        inner = (d > 1.5 * step) & (d <= 5.5 * step)
        pile = int(near.sum()) >= clip.count and near.sum() > 2 * inner.sum()
        if runs:
            for a, b in runs:
                hit[a:b] = True
        if pile:
            hit |= near
    return hit
