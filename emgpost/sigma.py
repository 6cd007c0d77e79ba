"""σ handed over by a reader, on the pose clock; where it is unknown, and why.

A σ signal from a CSV ``sigma`` column or a σ topic of a bag / MCAP file
follows the rule of the raw-sEMG path (:mod:`emgpost.semg.stage`): σ is
*unknown* at pose samples

- before the first or after the last σ sample (``before-stream``,
  ``after-stream``): nothing is held at an end value;
- inside a gap of the σ stream longer than the bridge (``gap``;
  :data:`SIGMA_BRIDGE_S` = 0.1 s, reader option ``sigma_bridge``): shorter
  gaps are interpolated over, longer ones are not;
- made from a σ sample that is NaN (``nan``; an empty CSV field) or
  outside [0, 1] (``out-of-range``): nothing is clipped into range.

Unknown σ means the tightest tolerance, ρ_min; the manifest's ``stiffness``
section lists the intervals (pose clock) with their reason.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from emgpost.errors import UsageError
from emgpost.types import FloatArray

SIGMA_BRIDGE_S = 0.1  # s: the longest gap of a σ stream that is interpolated over

# Why σ is unknown at a pose sample (the ``reason`` of an unknown interval).
REASONS: dict[str, str] = {
    "before-stream": "before the first sigma sample",
    "after-stream": "after the last sigma sample",
    "gap": "inside a gap of the sigma stream longer than the bridge",
    "nan": "sigma is NaN (missing)",
    "out-of-range": "sigma outside [0, 1]",
    "outside-emg": "outside the EMG recording",
    "emg-missing": "EMG missing (a gap longer than the bridge, or a segment too short to filter)",
    "no-source": "the input has no stiffness signal (no sigma column or topic, no sEMG)",
}


@dataclass(frozen=True, eq=False, slots=True, kw_only=True)
class SigmaOnClock:
    """A reader's σ on the pose clock: NaN where unknown, and why."""

    sigma: FloatArray  # (n,) in [0, 1], NaN where unknown
    intervals: list[dict[str, Any]]  # unknown runs: start_s, end_s, start_sample, end_sample, samples, reason
    notes: list[str]  # about the stream (sparse sampling, short gaps bridged); the intervals speak for themselves
    bridged_gaps: int = 0  # gaps of the σ stream (longer than its usual spacing, <= bridge) interpolated over
    bridge_s: float | None = None  # None: σ was per pose sample, no time base of its own
    # the σ values as given (finite ones): how many, how many outside [0, 1], their range; what a unit check needs
    # after the out-of-range ones became NaN (emgpost.jobs.plausible: all outside is σ in percent, not outliers)
    values: dict[str, float] | None = None


def _fmt_t(x: float) -> str:
    return f"{x:.3f}"


def unknown_intervals(t: FloatArray, reason: np.ndarray) -> list[dict[str, Any]]:
    """Runs of equal non-empty ``reason`` (one string per pose sample, "" = known) as manifest intervals."""
    codes = np.asarray(reason, dtype=object)
    n = codes.size
    if n == 0:
        return []
    # run boundaries in one pass (a per-sample loop costs ~5 ms at 60 000 samples), then one entry per run
    starts = np.flatnonzero(np.concatenate(([True], codes[1:] != codes[:-1])))
    ends = np.append(starts[1:], n) - 1
    out: list[dict[str, Any]] = []
    for i, j in zip(starts.tolist(), ends.tolist(), strict=True):
        if not codes[i]:
            continue
        out.append(
            {
                "start_s": float(t[i]),
                "end_s": float(t[j]),
                "start_sample": i,
                "end_sample": j,
                "samples": j - i + 1,
                "reason": str(codes[i]),
            }
        )
    return out


def interval_notes(intervals: list[dict[str, Any]], what: str) -> list[str]:
    """One note per reason: how many samples, where, why."""
    notes = []
    for code in REASONS:
        runs = [iv for iv in intervals if iv["reason"] == code]
        if not runs:
            continue
        k = sum(iv["samples"] for iv in runs)
        where = ", ".join(
            (f"{_fmt_t(iv['start_s'])}–{_fmt_t(iv['end_s'])} s" if iv["samples"] > 1 else f"{_fmt_t(iv['start_s'])} s")
            for iv in runs[:8]
        )
        more = f" and {len(runs) - 8} more" if len(runs) > 8 else ""
        notes.append(
            f"σ unknown at {k} pose sample(s) ({where}{more}): {REASONS[code]} ({what}); "
            "treated as unknown, tolerance ρ_min there"
        )
    return notes


def sigma_on_pose_clock(
    t: FloatArray,
    values: FloatArray,
    ts: FloatArray | None = None,
    *,
    bridge_s: float = SIGMA_BRIDGE_S,
    what: str = "sigma",
) -> SigmaOnClock:
    """σ at the pose times ``t`` from σ ``values`` at times ``ts`` (``None``: one value per pose sample).

    Linear between two σ samples at most ``bridge_s`` apart; unknown (NaN,
    with an interval naming the reason) outside ``ts[0]..ts[-1]``, inside
    longer gaps, and wherever a σ sample used is NaN or outside [0, 1].
    ``what`` names the signal in the notes (e.g. ``sigma topic /emg/sigma``).
    """
    t = np.asarray(t, dtype=np.float64)
    v = np.asarray(values, dtype=np.float64)
    if not (math.isfinite(bridge_s) and bridge_s >= 0):
        raise UsageError(f"sigma_bridge must be a non-negative number of seconds, got {bridge_s}")
    bad_nan = np.isnan(v)
    bad_range = ~bad_nan & ((v < 0) | (v > 1))
    stats = _value_stats(v)
    code = np.where(bad_nan, "nan", np.where(bad_range, "out-of-range", ""))
    if ts is None:
        if v.shape != t.shape:
            raise ValueError(f"{what}: {v.shape[0]} values for {t.shape[0]} pose samples")
        reason = code.astype(object)
        sigma = np.where(reason == "", v, np.nan)
        intervals = unknown_intervals(t, reason)
        return SigmaOnClock(sigma=sigma.astype(np.float64), intervals=intervals, notes=[], bridge_s=None, values=stats)
    ts = np.asarray(ts, dtype=np.float64)
    m = ts.shape[0]
    if m == 0 or v.shape != ts.shape:
        raise ValueError(f"{what}: {v.shape[0]} values for {m} times")
    reason = np.full(t.shape, "", dtype=object)
    before, after = t < ts[0], t > ts[-1]
    reason[before], reason[after] = "before-stream", "after-stream"
    inside = ~(before | after)
    sigma, bridged = _interpolate(t, ts, v, code, reason, inside, bridge_s)
    intervals = unknown_intervals(t, reason)
    notes: list[str] = []
    if m > 1 and float(np.median(np.diff(ts))) > bridge_s:
        notes.append(
            f"the {what} is sampled every {float(np.median(np.diff(ts))):.3f} s (median), more sparsely than "
            f"the {bridge_s:g} s bridge, so σ is unknown between its samples; set the reader option "
            "sigma_bridge=SECONDS if interpolating over that spacing is right"
        )
    if bridged:
        notes.append(f"{bridged} short gap(s) of the {what} (≤ {bridge_s:g} s bridge) interpolated over")
    return SigmaOnClock(
        sigma=sigma, intervals=intervals, notes=notes, bridged_gaps=bridged, bridge_s=bridge_s, values=stats
    )


def _value_stats(v: FloatArray) -> dict[str, float] | None:
    """The finite σ values as given: how many, how many outside [0, 1], their range (None: none is finite)."""
    fin = v[np.isfinite(v)]
    if not fin.size:
        return None
    return {
        "finite": int(fin.size),
        "outside": int(np.count_nonzero((fin < 0) | (fin > 1))),
        "min": float(fin.min()),
        "max": float(fin.max()),
    }


def _interpolate(
    t: FloatArray,
    ts: FloatArray,
    v: FloatArray,
    code: np.ndarray,
    reason: np.ndarray,
    inside: np.ndarray,
    bridge_s: float,
) -> tuple[FloatArray, int]:
    """σ at the pose times ``t`` inside the stream, linear between σ samples at most ``bridge_s`` apart, and how
    many short gaps were bridged; writes the reason of every unknown sample inside into ``reason``."""
    m = ts.shape[0]
    sigma = np.full(t.shape, np.nan)
    if m == 1:
        hit = inside  # t == ts[0]
        reason[hit] = code[0]
        sigma[hit & (reason == "")] = v[0]
        return sigma, 0
    j = np.clip(np.searchsorted(ts, t, side="right") - 1, 0, m - 2)
    lo, hi = ts[j], ts[j + 1]
    at_lo, at_hi = t == lo, t == hi
    between = inside & ~at_lo & ~at_hi
    # The σ samples each pose sample is made from: one where the times match, else both neighbours.
    c_lo, c_hi = code[j], code[j + 1]
    r = np.where(at_lo, c_lo, np.where(at_hi, c_hi, np.where(c_lo != "", c_lo, c_hi)))
    dt = hi - lo
    long_gap = between & (dt > bridge_s) & (r == "")
    r = np.where(long_gap, "gap", r)
    reason[inside] = r[inside]
    ok = inside & (reason == "")
    frac = np.clip((t - lo) / dt, 0.0, 1.0)
    sigma[ok] = (v[j] + frac * (v[j + 1] - v[j]))[ok]
    sigma[ok & at_lo] = v[j][ok & at_lo]
    sigma[ok & at_hi] = v[j + 1][ok & at_hi]
    # Short gaps interpolated over: σ intervals clearly longer than the usual spacing, used by a pose sample.
    d = np.diff(ts)
    usual = float(np.median(d))
    used = np.unique(j[ok & between])
    return sigma, (int(np.count_nonzero(d[used] > 1.5 * usual)) if used.size else 0)


def reader_meta(sig: SigmaOnClock, source: str) -> dict[str, Any]:
    """What a reader puts into ``Demonstration.meta["sigma"]`` so :func:`compute` reports the unknown intervals."""
    return {
        "source": source,
        "bridge_s": sig.bridge_s,
        "bridged_gaps": sig.bridged_gaps,
        "unknown_intervals": sig.intervals,
        "notes": list(sig.notes),
        **({"values": dict(sig.values)} if sig.values is not None else {}),
    }
