"""σ on the pose clock: the summed envelope over e_max, resampled at the pose timestamps (paper eq. 2).

σ_k = clip(Σ_i e_i(k) / e_max, 0, 1), with the envelopes e_i of the filter
chain (:mod:`emgpost.semg.filters`, :mod:`emgpost.semg.envelope`) and e_max of the MVC calibration
(:mod:`emgpost.semg.calibration`). :func:`sigma_from_emg` returns an
:class:`EmgSigma`: σ, where it is known, and why not elsewhere.

- **Two clocks.** The EMG and the pose have their own timestamps and rates;
  the summed envelope is computed on a uniform grid of the EMG's own rate and
  linearly interpolated at the pose timestamps.
- **Bad input is reported, not hidden.** Gaps, NaN samples, flat and clipped
  channels (:mod:`emgpost.semg.quality`), pose samples outside the EMG range:
  short gaps are bridged, where σ cannot be known a ``known`` mask is false
  and a note names the interval. The caller sets the tightest tolerance there
  (σ is filled with 1.0, the safe side, so a caller that ignores the mask
  still gets a tight path).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import cast

import numpy as np
import numpy.typing as npt

from emgpost.errors import InputError
from emgpost.semg.calibration import Calibration, calibrate
from emgpost.semg.envelope import channel_envelopes, channel_major, channel_sum
from emgpost.semg.filters import DEFAULT_CHAIN, BoolArray, EmgChainOptions, cached_sos
from emgpost.semg.quality import (
    ChannelFlag,
    ClipRule,
    flag_channels,
    flag_notes,
    flag_runs,
    format_intervals,
    mains_channel_major,
    mains_mismatch,
    median,
    nan_flags,
)
from emgpost.types import FloatArray, IntArray, freeze

__all__ = ["EmgSigma", "sigma_from_emg"]


@dataclass(frozen=True, eq=False, slots=True, kw_only=True)
class EmgSigma:
    """σ from raw sEMG, resampled onto the pose timestamps, with what could not be trusted.

    Where ``known`` is false σ is 1.0 (the tightest tolerance, the safe side)
    and a note names the interval and the reason.
    """

    sigma: FloatArray  # (n_pose,) in [0, 1]
    known: BoolArray  # (n_pose,)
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


@dataclass(frozen=True, eq=False, slots=True)
class _Grid:
    """The EMG samples on a uniform grid of their own rate, time-major and channel-major."""

    tg: FloatArray  # (K,) s, the grid times
    fs: float  # Hz, refined from the whole span
    values: FloatArray  # (K, c) the samples, 0 where missing (x itself when nothing is)
    present: BoolArray | None  # (K, c) False where missing; None: nothing is
    xT: FloatArray  # (c, K) channel-major copy of values, for the checks, the mains test and the filters
    presT: BoolArray | None  # (c, K) channel-major present
    finite: BoolArray  # (n, c) the input samples that are finite
    finite_ch: BoolArray  # (c,) the channels without NaN/inf

    def whole(self, a: int, b: int) -> bool:
        """Nothing missing in grid samples [a, b)."""
        return self.presT is None or bool(self.presT[:, a:b].all())


def sigma_from_emg(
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
) -> EmgSigma:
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
        From :func:`~emgpost.semg.calibration.calibrate`. Its chain options are used unless ``options`` is given.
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
    EmgSigma

    Raises
    ------
    InputError
        Wrong shapes or channel count, bad timestamps, no overlap of the two
        clocks, e_max <= 0.
    """
    cal = e_max if isinstance(e_max, Calibration) else calibrate(float(e_max))
    opts = options if options is not None else (cal.options or DEFAULT_CHAIN)
    x = _emg_samples(emg, expected_channels)
    te = _check_times(t_emg, x.shape[0], "EMG")
    tp = _check_times(t_pose, None, "pose")
    notes = _chain_notes(cal.options, options)
    _check_overlap(te, tp)
    g = _on_grid(x, te)
    flags, nan_notes = nan_flags(g.finite, g.finite_ch, te)
    long_missing, gap_notes = _missing(g, max_bridge_s)
    flags += flag_channels(g.xT, g.presT, g.tg, g.fs, flat_s, flat_rel, ClipRule(clip_run, clip_count, full_scale))
    notes += nan_notes + gap_notes + flag_notes(flags, g.presT, g.tg.size)
    segments = flag_runs(~long_missing)  # the envelope per segment: filters must not ring across long gaps
    summed, short_notes = _summed_on_grid(g, segments, opts)
    notes += _mains_notes(g, segments, opts) + short_notes
    sigma, known, s_p, pose_notes = _at_pose_times(g, summed, te, tp, cal.e_max)
    return EmgSigma(
        sigma=sigma,
        known=known,
        e_max=cal.e_max,
        notes=tuple(notes + pose_notes),
        channel_flags=tuple(flags),
        fs_emg=g.fs,
        summed=np.where(known, s_p, np.nan),
        calibration=cal,
    )


def _check_overlap(te: FloatArray, tp: FloatArray) -> None:
    if tp[-1] < te[0] or tp[0] > te[-1]:
        raise InputError(
            f"the EMG covers {te[0]:.3f}–{te[-1]:.3f} s and the pose "
            f"{tp[0]:.3f}–{tp[-1]:.3f} s: no overlap. Both clocks must share an epoch; "
            "check the timestamp source or offset of each stream"
        )


def _emg_samples(emg: npt.ArrayLike, expected_channels: int | None) -> FloatArray:
    """The EMG as an (n, c) float array with the armband's channel count."""
    x = np.asarray(emg, dtype=np.float64)
    if x.ndim == 1:
        x = x[:, None]
    if x.ndim != 2:
        raise InputError(f"EMG must be (n, channels), got shape {x.shape}")
    if expected_channels is not None and x.shape[1] != expected_channels:
        raise InputError(
            f"EMG has {x.shape[1]} channels, expected {expected_channels}; check the "
            "armband's channel mask or the column selection of the reader, or pass "
            "expected_channels="
        )
    return x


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
        raise InputError(
            f"{what} timestamps must increase strictly; t[{i + 1}] = {t[i + 1]!r} follows t[{i}] = {t[i]!r}"
        )
    return t


def _chain_notes(calibrated: EmgChainOptions | None, options: EmgChainOptions | None) -> list[str]:
    """A note if the calibration went through another chain than the one ``options`` asks for."""
    # causal or not changes the delay, not the gain: only the filters and window must match.
    if (
        calibrated is not None
        and options is not None
        and dataclasses.replace(calibrated, causal=options.causal) != options
    ):
        return [
            f"the calibration used other chain options ({calibrated}) than this σ ({options}); "
            "σ is a ratio of the two, so it may be off: recalibrate with the same options"
        ]
    return []


def _on_grid(x: FloatArray, te: FloatArray) -> _Grid:
    """The samples ``x`` at times ``te`` on a uniform grid of the EMG's own rate, lost samples marked missing."""
    # The rate is refined from the whole span so rounding does not drift over a long recording.
    # Count samples step by step (1 per normal step, more across a gap) so a
    # rate a little off the median step (1000.3 Hz stamped to 1 µs) cannot drift.
    dte = np.diff(te)
    dt = median(dte.copy())
    steps = np.maximum(1, np.round(dte / dt)).astype(np.int64)
    k = np.concatenate([[0], np.cumsum(steps)])
    fs = float(k[-1] / (te[-1] - te[0])) if k[-1] > 0 else 1.0 / dt
    k = np.round((te - te[0]) * fs).astype(np.int64)
    if np.any(np.diff(k) <= 0):
        raise InputError(
            "EMG timestamps jitter by more than half a sample period; resample the "
            "stream to a regular clock before computing σ"
        )
    n_grid = int(k[-1]) + 1
    tg = te[0] + np.arange(n_grid) / fs
    c = x.shape[1]
    finite = np.isfinite(x)
    finite_ch: BoolArray = np.ones(x.shape[1], dtype=bool) if finite.all() else np.asarray(finite.all(axis=0))
    # No lost sample (k is 0..n_grid-1) and nothing NaN, the usual case: the grid is x itself.
    all_present = n_grid == x.shape[0] and bool(finite_ch.all())
    present: BoolArray | None
    if all_present:
        grid, present = x, None
    elif n_grid == x.shape[0]:
        grid, present = np.where(finite, x, 0.0), finite
    else:
        grid = np.zeros((n_grid, c))
        present = np.zeros((n_grid, c), dtype=bool)
        grid[k] = np.where(finite, x, 0.0)
        present[k] = finite
    # One channel-major copy serves the checks, the mains test and the filters.
    xT = channel_major(grid)
    presT = None if present is None else np.ascontiguousarray(present.T)
    return _Grid(tg=tg, fs=fs, values=grid, present=present, xT=xT, presT=presT, finite=finite, finite_ch=finite_ch)


def _missing(g: _Grid, max_bridge_s: float) -> tuple[BoolArray, list[str]]:
    """The grid samples where σ is unknown (a gap longer than ``max_bridge_s`` on any channel), with notes.

    Short runs are bridged: mean-filled for the filters and left out of the RMS mean.
    """
    fs, tg = g.fs, g.tg
    K = tg.size
    max_bridge = max(0, int(math.floor(max_bridge_s * fs + 1e-9)))
    long_missing = np.zeros(K, dtype=bool)
    bridged, long_iv = [], []
    if g.presT is not None:
        any_missing: BoolArray = ~np.asarray(g.presT.all(axis=0))
        for row in g.presT:
            for a, b in flag_runs(~row):
                if b - a > max_bridge:
                    long_missing[a:b] = True
        for a, b in flag_runs(any_missing):
            if long_missing[a:b].any():
                long_iv.append((float(tg[max(a - 1, 0)]), float(tg[min(b, K - 1)])))
            else:
                bridged.append((a, b))
    notes: list[str] = []
    if bridged:
        ms = sum(b - a for a, b in bridged) / fs * 1e3
        notes.append(
            f"{len(bridged)} short EMG gaps (≤ {max_bridge_s * 1e3:.0f} ms, {ms:.0f} ms in all) "
            "bridged by the RMS window"
        )
    if long_iv:
        notes.append(
            f"EMG missing for more than {max_bridge_s * 1e3:.0f} ms at {format_intervals(long_iv)} (EMG clock): σ unknown there"
        )
    return long_missing, notes


def _mains_notes(g: _Grid, segments: list[tuple[int, int]], opts: EmgChainOptions) -> list[str]:
    """A note if the longest segment carries mains the notch does not remove (a 50 Hz notch on a 60 Hz recording)."""
    if not segments or not g.fs / 2.0 > 62.0:
        return []
    a, b = max(segments, key=lambda ab: ab[1] - ab[0])
    if b - a < int(2 * g.fs):
        return []
    if g.whole(a, b):
        seg = g.xT[:, a:b]
    else:
        assert g.presT is not None
        seg = np.where(g.presT[:, a:b], g.xT[:, a:b], np.median(g.values[a:b], axis=0)[:, None])
    wrong = mains_mismatch(mains_channel_major(seg, g.fs), opts.mains_hz)
    if wrong is None:
        return []
    freq, ratio, chan = wrong
    return [
        f"the EMG carries {freq:.0f} Hz mains ({ratio:.0f}x the floor on "
        f"channel {chan}) but the notch is at {opts.mains_hz} Hz: σ reads high; set "
        f"EmgChainOptions(mains_hz={freq:.0f}) for this recording and its MVC"
    ]


def _summed_on_grid(g: _Grid, segments: list[tuple[int, int]], opts: EmgChainOptions) -> tuple[FloatArray, list[str]]:
    """Σ_i e_i on the grid, NaN outside the segments long enough to filter, with a note for each short one."""
    summed = np.full(g.tg.size, np.nan)
    pad_needed = 3 * (2 * len(cached_sos(g.fs, opts)) + 1) + 1
    notes: list[str] = []
    for a, b in segments:
        if b - a <= pad_needed:
            notes.append(f"EMG segment {g.tg[a]:.3f}–{g.tg[b - 1]:.3f} s is too short to filter: σ unknown there")
            continue
        if g.whole(a, b):
            e = channel_envelopes(g.xT[:, a:b], g.fs, opts, finite=True)
        else:
            assert g.present is not None
            e = channel_envelopes(g.xT[:, a:b], g.fs, opts, g.values[a:b], g.present[a:b], finite=True)
        summed[a:b] = channel_sum(e)
    return summed, notes


def _at_pose_times(
    g: _Grid, summed: FloatArray, te: FloatArray, tp: FloatArray, e_max: float
) -> tuple[FloatArray, BoolArray, FloatArray, list[str]]:
    """(σ, known, Σe) at the pose times ``tp``, linearly interpolated, known only if both neighbours are; notes."""
    tg, K = g.tg, g.tg.size
    known_g = np.isfinite(summed)
    inside = (tp >= tg[0]) & (tp <= tg[-1])
    j = np.clip(grid_index(tg, g.fs, tp), 0, K - 2)
    frac = np.clip((tp - tg[j]) / (tg[j + 1] - tg[j]), 0.0, 1.0)
    both = known_g[j] & (known_g[j + 1] | (frac == 0.0))
    s_lo, s_hi = summed[j], summed[j + 1]
    if not known_g.all():
        s_lo, s_hi = np.nan_to_num(s_lo), np.nan_to_num(s_hi)
    s_p = s_lo + frac * (s_hi - s_lo)
    known = inside & both
    sigma = np.where(known, np.clip(s_p / e_max, 0.0, 1.0), 1.0)
    notes: list[str] = []
    out = flag_runs(~inside)
    if out:
        notes.append(
            f"{int((~inside).sum())} pose samples lie outside the EMG range "
            f"{te[0]:.3f}–{te[-1]:.3f} s (pose {format_intervals([(tp[a], tp[b - 1]) for a, b in out])}): "
            "σ unknown there"
        )
    gap_runs = flag_runs(inside & ~both)
    if gap_runs:
        notes.append(
            f"σ unknown at {int((inside & ~both).sum())} pose samples inside the EMG range "
            f"(pose {format_intervals([(tp[a], tp[b - 1]) for a, b in gap_runs])}): missing EMG"
        )
    return sigma, known, s_p, notes


def grid_index(tg: FloatArray, fs: float, t: FloatArray) -> IntArray:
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
    return cast(IntArray, i)
