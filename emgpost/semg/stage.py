"""The σ stage of a job: σ at every pose sample, from a σ column or raw sEMG.

The job's options for it are :class:`emgpost.job.SigmaOptions`; the
result is a :class:`PoseSigma` whose ``report`` (a :class:`SigmaReport`) gives the
manifest's ``stiffness`` section. Raw sEMG goes through the calibration
(:mod:`emgpost.semg.calibration`) and :func:`emgpost.semg.emgsigma.sigma_from_emg`.

Missing data never loosens a tolerance: where σ is unknown (long EMG gaps,
pose samples outside the EMG recording) the caller gets ``known = False``
and uses the tightest tolerance there; the manifest says where and why.

The same rule holds for a σ signal a reader hands over (a CSV ``sigma``
column, a σ topic of a bag / MCAP file; :func:`emgpost.sigma.sigma_on_pose_clock`): σ is
unknown at pose samples outside the σ stream's time span, inside a gap of
the σ stream longer than the bridge (:data:`emgpost.sigma.SIGMA_BRIDGE_S`, reader option
``sigma_bridge``), and where σ is NaN (an empty CSV field) or outside
[0, 1]. Nothing is held, interpolated over a long gap or clipped into range:
a bad value means "unknown", and unknown means ρ_min.

An input with no stiffness signal at all (no σ column or topic, no sEMG) is
not an error either: σ is unknown at every sample, the tolerance is ρ_min
everywhere, the report's source is ``none`` with one ``no-source`` interval
over the whole demonstration, and its one note names the ways to give σ.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal, TypeAlias, cast

import numpy as np

from emgpost.errors import InputError, UsageError
from emgpost.job import SigmaOptions
from emgpost.sigma import interval_notes, unknown_intervals
from emgpost.types import Demonstration, EmgStream, FloatArray

if TYPE_CHECKING:  # the chain's modules are imported where raw sEMG is filtered: a σ column or topic needs none
    from emgpost.semg.calibration import Calibration
    from emgpost.semg.emgsigma import EmgSigma
    from emgpost.semg.filters import EmgChainOptions
    from emgpost.semg.quality import ChannelFlag

CalibrationMethod: TypeAlias = Literal["max", "robust"]

__all__ = ["EmgReport", "PoseSigma", "SigmaReport", "compute", "no_source_note"]


@dataclass(frozen=True, eq=False, slots=True, kw_only=True)
class EmgReport:
    """How σ was made from raw sEMG: the stream, its calibration and the filter chain."""

    stream: str  # the EMG source, as the reader names it
    channels: tuple[str, ...]
    rate_hz: float  # estimated from the EMG timestamps
    calibration: Calibration
    calibration_source: str  # "given e_max" or "MVC <source> (<method>)"
    chain: EmgChainOptions
    latency_s: float  # the causal chain's delay; 0 for the zero-phase one
    channel_flags: tuple[ChannelFlag, ...]


@dataclass(frozen=True, eq=False, slots=True, kw_only=True)
class SigmaReport:
    """Where σ came from, where it is unknown and why: the manifest's ``stiffness`` section (:meth:`as_manifest`)."""

    source: str  # "sEMG chain", "none", or what the reader handed over ("sigma column", "sigma topic /x", ...)
    unknown_samples: int
    unknown_intervals: tuple[dict[str, Any], ...]  # start_s, end_s, start_sample, end_sample, samples, reason, ...
    notes: tuple[str, ...]
    sigma_median: float | None  # over the known samples; None when none is known
    bridge_s: float | None = None  # a handed-over σ stream's bridge; None for the sEMG chain or σ per pose sample
    bridged_gaps: int = 0
    emg: EmgReport | None = None  # set when σ came from raw sEMG

    def intervals_of(self, reason: str) -> int:
        """How many pose samples are unknown for ``reason`` (a key of :data:`emgpost.sigma.REASONS`)."""
        return sum(int(iv["samples"]) for iv in self.unknown_intervals if iv["reason"] == reason)

    def as_manifest(self) -> dict[str, Any]:
        """The manifest's ``stiffness`` section, its keys in the order manifests have always had."""
        if self.emg is None:
            return {
                "source": self.source,
                "unknown_samples": self.unknown_samples,
                "unknown_intervals": list(self.unknown_intervals),
                "bridge_s": self.bridge_s,
                "bridged_gaps": self.bridged_gaps,
                "notes": list(self.notes),
                "sigma_median": self.sigma_median,
            }
        e, cal, chain = self.emg, self.emg.calibration, self.emg.chain
        return {
            "source": self.source,
            "emg": e.stream,
            "channels": list(e.channels),
            "emg_rate_hz": e.rate_hz,
            "calibration": {
                "source": e.calibration_source,
                "method": cal.method,
                "e_max": cal.e_max,
                "plain_max": cal.envelope_max,
                "squeezes": [
                    {"start_s": q.start, "end_s": q.end, "peak": q.peak, "plateau": q.plateau} for q in cal.squeezes
                ],
                "notes": list(cal.notes),
            },
            "chain": {
                "mains_hz": chain.mains_hz,
                "highpass_hz": chain.highpass_hz,
                "rms_window_s": chain.rms_window_s,
                "causal": chain.causal,
                "latency_s": e.latency_s,
            },
            "unknown_samples": self.unknown_samples,
            "unknown_intervals": list(self.unknown_intervals),
            "channel_flags": [
                {"channel": f.channel, "kind": f.kind, "start_s": f.start, "end_s": f.end, "samples": f.samples}
                for f in e.channel_flags
            ],
            "notes": list(self.notes),
            "sigma_median": self.sigma_median,
        }


@dataclass(frozen=True, eq=False, slots=True, kw_only=True)
class PoseSigma:
    """σ at each pose sample and where it can be trusted."""

    sigma: FloatArray  # (n,) in [0, 1]
    known: np.ndarray  # (n,) bool
    report: SigmaReport


def _window(stream: EmgStream, window: tuple[float, float]) -> EmgStream:
    t0, t1 = window
    if not t1 > t0:
        raise UsageError(f"--mvc-window must be START:END with END > START, got {t0}:{t1}")
    keep = (stream.t >= t0) & (stream.t <= t1)
    if keep.sum() < 2:
        raise InputError(
            f"{stream.source}: the MVC window {t0}-{t1} s holds no EMG samples "
            f"(the recording spans {stream.t[0]:.3f}-{stream.t[-1]:.3f} s)"
        )
    return EmgStream(
        t=stream.t[keep], x=stream.x[keep], channels=stream.channels, source=f"{stream.source} [{t0}-{t1} s]"
    )


def compute(demo: Demonstration, opts: SigmaOptions) -> PoseSigma:
    """σ for ``demo``: its σ column if it has one, else the sEMG chain (paper eqs. 1-2), else unknown everywhere."""
    if demo.sigma is not None:
        return _from_sigma(demo)
    if demo.emg is None:
        return _no_source(demo)
    from emgpost.semg.emgsigma import sigma_from_emg
    from emgpost.semg.filters import EmgChainOptions

    chain = EmgChainOptions(mains_hz=opts.mains_hz, causal=opts.causal)
    if opts.calibration not in ("robust", "max"):
        raise UsageError(f"unknown calibration {opts.calibration!r}; valid: robust, max")
    cal, source = _calibration(demo, opts, chain)
    stream = demo.emg
    try:
        res = sigma_from_emg(
            np.asarray(stream.x), stream.t, demo.t, cal, options=chain, expected_channels=opts.channels
        )
    except InputError as exc:
        raise InputError(f"{stream.source}: {exc}") from None
    return PoseSigma(
        sigma=np.asarray(res.sigma),
        known=np.asarray(res.known, dtype=bool),
        report=_emg_report(demo, stream, res, cal, source, chain),
    )


def no_source_note(demo: Demonstration) -> str:
    """The one note of a run without a stiffness signal: what it means, and the ways to give σ for this input."""
    if isinstance(demo.meta.get("topics"), dict):  # a bag or MCAP recording
        how = (
            "a σ topic (--reader-option sigma_topic=/TOPIC), an EMG topic (--reader-option emg_topic=/TOPIC), "
            "or a constant (--reader-option constant_sigma=0.5; 1 keeps ρ_min, 0 gives ρ_max)"
        )
    else:
        stem = demo.source.stem if demo.source is not None else "<name>"
        how = (
            f"a sigma column (σ in [0, 1]), raw sEMG columns emg0..emg7 [mV], or an EMG companion file "
            f"{stem}.emg.csv beside the input (or --reader-option emg=PATH; its MVC calibration in {stem}.mvc.csv)"
        )
    return (
        f"no stiffness signal in {demo.source.name if demo.source is not None else 'the input'}: σ is unknown at "
        f"every sample, so the tolerance is the tightest, ρ_min, everywhere; to teach stiffness give {how}"
    )


def _no_source(demo: Demonstration) -> PoseSigma:
    """No σ and no sEMG: σ unknown at every sample (ρ_min everywhere), never an error; unknown is tight."""
    reason = np.full(demo.n, "no-source", dtype=object)
    report = SigmaReport(
        source="none",
        unknown_samples=demo.n,
        unknown_intervals=tuple(unknown_intervals(np.asarray(demo.t), reason)),
        notes=(no_source_note(demo),),
        sigma_median=None,
    )
    return PoseSigma(sigma=np.ones(demo.n), known=np.zeros(demo.n, dtype=bool), report=report)


def _calibration(demo: Demonstration, opts: SigmaOptions, chain: EmgChainOptions) -> tuple[Calibration, str]:
    """e_max (given, or from the MVC recording or window) and where it came from, for the report."""
    from emgpost.semg.calibration import calibrate

    if opts.e_max is not None:
        if not (math.isfinite(opts.e_max) and opts.e_max > 0):
            raise UsageError(f"--e-max must be a positive number (mV of summed RMS envelope), got {opts.e_max}")
        return calibrate(float(opts.e_max)), "given e_max"
    mvc = demo.mvc
    if opts.mvc_window is not None:
        assert demo.emg is not None
        mvc = _window(demo.emg, opts.mvc_window)
    if mvc is None:
        raise InputError(
            f"{demo.source}: raw sEMG but no MVC calibration; give the calibration recording "
            f"(<name>.mvc.csv beside the input, --reader-option mvc=PATH), the part of this recording "
            f"that holds the squeezes (--mvc-window START:END), or a known --e-max"
        )
    try:
        cal = calibrate(
            np.asarray(mvc.x),
            mvc.rate,
            method=cast(CalibrationMethod, opts.calibration),  # checked against the choices with the options
            options=chain,
            expected_squeezes=opts.expected_squeezes,
        )
    except InputError as exc:
        raise InputError(f"{mvc.source}: {exc}") from None
    return cal, f"MVC {mvc.source} ({opts.calibration})"


def _emg_report(
    demo: Demonstration, stream: EmgStream, res: EmgSigma, cal: Calibration, source: str, chain: EmgChainOptions
) -> SigmaReport:
    """The manifest's account of σ from raw sEMG: the calibration, the chain, and where σ is unknown."""
    from emgpost.semg.filters import causal_latency

    known = np.asarray(res.known, dtype=bool)
    notes = list(res.notes) + _saturation_notes(np.asarray(res.sigma)[known], cal.e_max, source)
    tp = np.asarray(demo.t)
    inside = (tp >= stream.t[0]) & (tp <= stream.t[-1])
    why = np.where(known, "", np.where(inside, "emg-missing", "outside-emg")).astype(object)
    return SigmaReport(
        source="sEMG chain",
        unknown_samples=int((~known).sum()),
        unknown_intervals=tuple(unknown_intervals(tp, why)),
        notes=tuple(notes),
        sigma_median=float(np.median(res.sigma[known])) if known.any() else None,
        emg=EmgReport(
            stream=stream.source,
            channels=tuple(stream.channels),
            rate_hz=res.fs_emg,
            calibration=cal,
            calibration_source=source,
            chain=chain,
            latency_s=causal_latency(res.fs_emg, chain) if chain.causal else 0.0,
            channel_flags=tuple(res.channel_flags),
        ),
    )


SATURATED_SHARE = 0.5  # σ pinned at 1 (or near 0) over more than this share of the known samples is worth a warning
LOW_SIGMA = 0.01  # "near 0": the tolerance within 1 % of ρ_max


def _saturation_notes(sigma: FloatArray, e_max: float, source: str) -> list[str]:
    """A calibration that leaves σ at 1 (every envelope above e_max) or at 0 teaches no stiffness at all."""
    if sigma.size == 0:
        return []
    high, low = float(np.mean(sigma >= 1.0)), float(np.mean(sigma < LOW_SIGMA))
    fix = (
        "give a larger --e-max" if source == "given e_max" else "check the MVC recording (--mvc-window, --calibration)"
    )
    if high > SATURATED_SHARE:
        return [
            f"warning: σ is saturated at 1 over {100 * high:.0f} % of the samples: e_max {e_max:.4g} ({source}) is below "
            f"the demonstration's own envelope, so the tolerance is ρ_min nearly everywhere; {fix}"
        ]
    if low > SATURATED_SHARE:
        fix = (
            "give a smaller --e-max"
            if source == "given e_max"
            else "check the MVC recording (--mvc-window, --calibration)"
        )
        return [
            f"warning: σ is below {LOW_SIGMA:g} over {100 * low:.0f} % of the samples: e_max {e_max:.4g} ({source}) dwarfs the "
            f"demonstration's envelope, so the tolerance is ρ_max nearly everywhere; {fix}"
        ]
    return []


def _from_sigma(demo: Demonstration) -> PoseSigma:
    """σ handed over by the reader (a column, a topic, a constant): unknown where the reader says or the value is bad."""
    assert demo.sigma is not None
    t = np.asarray(demo.t)
    s = np.asarray(demo.sigma, dtype=np.float64)
    given_info = demo.meta.get("sigma")
    info: dict[str, Any] = given_info if isinstance(given_info, dict) else {}
    source = str(info.get("source") or "sigma column")
    reason = np.full(demo.n, "", dtype=object)
    for iv in info.get("unknown_intervals") or ():  # the reader's reasons: outside the stream, long gaps, bad values
        reason[int(iv["start_sample"]) : int(iv["end_sample"]) + 1] = str(iv["reason"])
    # A reader that did not check: NaN and values outside [0, 1] are unknown too, never clipped.
    reason[(reason == "") & np.isnan(s)] = "nan"
    reason[(reason == "") & ~np.isnan(s) & ((s < 0) | (s > 1))] = "out-of-range"
    known = reason == ""
    given = {(iv["start_sample"], iv["end_sample"], iv["reason"]): iv for iv in info.get("unknown_intervals") or ()}
    intervals = [
        {**given.get((iv["start_sample"], iv["end_sample"], iv["reason"]), {}), **iv}
        for iv in unknown_intervals(t, reason)
    ]  # keeps what the reader added (e.g. CSV lines)
    notes = interval_notes(intervals, source) + [str(n) for n in info.get("notes") or ()]
    if demo.emg is not None:
        notes.append(f"the input has both a {source} and raw sEMG; the {source} was used")
    report = SigmaReport(
        source=source,
        unknown_samples=int((~known).sum()),
        unknown_intervals=tuple(intervals),
        notes=tuple(notes),
        sigma_median=float(np.median(s[known])) if known.any() else None,
        bridge_s=info.get("bridge_s"),
        bridged_gaps=int(info.get("bridged_gaps") or 0),
    )
    return PoseSigma(sigma=np.where(known, s, 1.0), known=np.asarray(known, dtype=bool), report=report)
