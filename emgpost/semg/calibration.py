"""The MVC calibration: e_max, the summed envelope at maximum voluntary contraction (paper eq. 2).

σ_k = clip(Σ_i e_i(k) / e_max, 0, 1) with e_max the maximum over time of the
summed envelopes during an MVC calibration ("squeeze three times").

Robust e_max: the plain max of the summed envelope sits on a noise peak of the
RMS estimate (shared/notes A.1: 2.11 against a plateau median of 1.76 on the
LibEMG MVC), so it reads σ 15–20 % low. ``method="robust"`` takes a high
percentile inside the detected squeeze plateaus instead.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

from emgpost.errors import InputError, UsageError
from emgpost.semg.envelope import channel_envelopes, channel_major, channel_sum, moving_mean
from emgpost.semg.filters import DEFAULT_CHAIN, EmgChainOptions, check_fs
from emgpost.semg.quality import flag_runs, mains_channel_major
from emgpost.types import FloatArray, IntArray

__all__ = ["Squeeze", "Calibration", "calibrate"]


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


def calibrate(
    mvc: npt.ArrayLike | float,
    fs: float | None = None,
    *,
    method: Literal["max", "robust"] = "robust",
    options: EmgChainOptions = DEFAULT_CHAIN,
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
        return _given(float(mvc))
    if fs is None:
        raise UsageError("calibrate() needs fs, the MVC recording's own sample rate in Hz")
    fs = check_fs(fs, "MVC fs")
    x = _mvc_samples(mvc, fs)
    _check_method(method, percentile)
    xT = channel_major(x)
    s = channel_sum(channel_envelopes(xT, fs, options, finite=True))
    env_max = float(np.max(s))

    # Detect on a smoothed envelope: the raw RMS fluctuates ~5 % at MVC and
    # would split one squeeze into many above a fixed threshold.
    ws = max(1, int(round(smooth_s * fs)))
    sm = moving_mean(s, None, ws | 1, False)
    rest, peak = _rest_and_peak(sm, rest_level, min_contrast, x.shape[0] / fs)
    squeezes, plateau_idx = _squeezes(s, sm, fs, rest, peak, threshold, merge_s, min_squeeze_s, plateau_frac)
    notes = _count_notes(squeezes, expected_squeezes) + _mains_notes(xT, fs, options)
    e_max = _checked_e_max(
        env_max if method == "max" else float(np.percentile(s[np.concatenate(plateau_idx)], percentile))
    )
    return Calibration(
        e_max=e_max,
        method=method,
        squeezes=tuple(squeezes),
        rest_level=rest,
        envelope_max=env_max,
        options=options,
        notes=tuple(notes),
    )


def _check_method(method: str, percentile: float) -> None:
    if method not in ("max", "robust"):
        raise UsageError(f"unknown e_max method {method!r}; valid: 'max', 'robust'")
    if not 50.0 <= percentile <= 100.0:
        raise UsageError(f"percentile must be in [50, 100], got {percentile!r}")


def _checked_e_max(e_max: float) -> float:
    if not (math.isfinite(e_max) and e_max > 0):
        raise InputError(
            f"e_max came out as {e_max!r} from the MVC recording; it must be > 0 (an all-zero or disconnected armband?)"
        )
    return e_max


def _given(e: float) -> Calibration:
    """The calibration of an e_max the caller knows."""
    if not (math.isfinite(e) and e > 0):
        raise InputError(
            f"e_max must be a finite number > 0, got {e!r}; it is the summed RMS "
            "envelope at maximum voluntary contraction, in the EMG's units"
        )
    # The chain behind a number is unknown: options=None, so sigma_from_emg()
    # uses its own options without a false "different chain" note.
    return Calibration(e_max=e, method="given", options=None)


def _mvc_samples(mvc: npt.ArrayLike, fs: float) -> FloatArray:
    """The MVC recording as a finite (n, c) float array, n >= 2."""
    x = np.asarray(mvc, dtype=np.float64)
    if x.ndim == 1:
        x = x[:, None]
    if x.ndim != 2 or x.shape[0] < 2:
        raise InputError(f"MVC recording must be (n, channels), got shape {x.shape}")
    if not np.all(np.isfinite(x)):
        bad = np.flatnonzero(~np.all(np.isfinite(x), axis=1))
        raise InputError(
            f"MVC recording has {bad.size} samples with NaN/inf (first at "
            f"{bad[0] / fs:.3f} s); re-record or cut them out before calibrating"
        )
    return x


def _rest_and_peak(
    sm: FloatArray, rest_level: float | None, min_contrast: float, duration: float
) -> tuple[float, float]:
    """The rest and peak levels of the smoothed summed envelope ``sm``; an InputError if it holds no contraction."""
    rest = float(np.percentile(sm, 5.0)) if rest_level is None else float(rest_level)
    # The peak is the 95th percentile, not the max: one onset spike must not
    # set the detection threshold (squeezes fill far more than 5 % of an MVC).
    peak = float(np.percentile(sm, 95.0))
    if not (math.isfinite(peak) and peak > 0) or peak < min_contrast * max(rest, 0.0) or peak <= rest:
        raise InputError(
            f"no contraction found in the MVC recording ({duration:.1f} s): the smoothed summed "
            f"envelope peaks at {peak:.4g} against a rest level of {rest:.4g} (needs {min_contrast}x). "
            "Record rest and three firm squeezes, or pass rest_level= if the trial holds no rest, "
            "or give e_max as a number"
        )
    return rest, peak


def _squeezes(
    s: FloatArray,
    sm: FloatArray,
    fs: float,
    rest: float,
    peak: float,
    threshold: float,
    merge_s: float,
    min_squeeze_s: float,
    plateau_frac: float,
) -> tuple[list[Squeeze], list[IntArray]]:
    """The squeezes in the summed envelope ``s`` (``sm`` smoothed), each with the sample indices of its plateau."""
    # 30 % of the way up, not halfway: real squeezes start with a spike and then
    # sag (Myo fist file: 310 at onset, 110-200 held), and halfway would split them.
    thr = rest + threshold * (peak - rest)
    above = sm >= thr
    for a, b in flag_runs(~above):  # bridge short dips inside one squeeze
        if a > 0 and b < above.size and (b - a) / fs < merge_s:
            above[a:b] = True
    squeezes: list[Squeeze] = []
    plateau_idx: list[IntArray] = []
    for a, b in flag_runs(above):
        if (b - a) / fs < min_squeeze_s:
            continue
        seg = sm[a:b]
        # Plateau: the hold without the ramps, i.e. where the smoothed level is
        # at least 70 % of the way from rest to this squeeze's median level.
        keep = a + np.flatnonzero(seg >= rest + plateau_frac * (float(np.median(seg)) - rest))
        plateau_idx.append(keep)
        squeezes.append(Squeeze(start=a / fs, end=b / fs, peak=float(s[a:b].max()), plateau=float(np.median(s[keep]))))
    if not squeezes:
        raise InputError(
            f"no contraction of at least {min_squeeze_s} s found in the MVC recording; "
            "hold each squeeze longer or lower min_squeeze_s"
        )
    return squeezes, plateau_idx


def _count_notes(squeezes: list[Squeeze], expected: int | None) -> list[str]:
    """A note if the protocol's count of squeezes was not found."""
    if expected is None or len(squeezes) == expected:
        return []
    return [
        f"found {len(squeezes)} squeezes in the MVC recording, expected "
        f"{expected} (at " + ", ".join(f"{q.start:.1f}–{q.end:.1f} s" for q in squeezes) + "); check the recording"
    ]


def _mains_notes(xT: FloatArray, fs: float, options: EmgChainOptions) -> list[str]:
    """A note if the MVC recording (channel-major ``xT``) carries mains the notch does not remove."""
    if not (fs / 2.0 > 62.0 and xT.shape[-1] >= int(2 * fs)):
        return []  # too slow to show 60 Hz, or too short for 0.5 Hz bins
    rep = mains_channel_major(xT, fs)
    if rep.frequency is None or rep.frequency == options.mains_hz:
        return []
    return [
        f"the MVC recording carries {rep.frequency:.0f} Hz mains but the notch is at "
        f"{options.mains_hz} Hz: e_max reads high; calibrate with "
        f"EmgChainOptions(mains_hz={rep.frequency:.0f})"
    ]
