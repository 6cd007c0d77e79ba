"""The stiffness stage of a job: σ on the pose clock, from a σ column or raw sEMG.

Missing data never loosens a tolerance: where σ is unknown (long EMG gaps,
pose samples outside the EMG recording) the caller gets ``known = False``
and uses the tightest tolerance there; the manifest says where and why.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from emgpost import emg
from emgpost.errors import InputError, UsageError
from emgpost.types import Demonstration, EmgStream, FloatArray


@dataclass(frozen=True, slots=True, kw_only=True)
class StiffnessOptions:
    """How σ is made from raw sEMG (ignored when the input has a σ column)."""

    calibration: str = "robust"  # "robust" (percentile of the squeeze plateaus) | "max" (paper eq. 2)
    e_max: float | None = None  # a known e_max [mV, summed RMS envelope]; overrides any MVC recording
    mvc_window: tuple[float, float] | None = None  # s: the MVC squeezes are this part of the EMG recording
    mains_hz: float | None = 50.0  # powerline notch; 60 in the Americas; None: no notch
    causal: bool = False  # causal chain (what a live feedback loop sees) instead of zero-phase
    channels: int | None = 8  # expected channel count; None: any
    expected_squeezes: int = 3


@dataclass(frozen=True, eq=False, slots=True, kw_only=True)
class Stiffness:
    """σ at each pose sample and where it can be trusted."""

    sigma: FloatArray  # (n,) in [0, 1]
    known: np.ndarray  # (n,) bool
    report: dict[str, Any] = field(default_factory=dict)  # for the manifest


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
    return EmgStream(t=stream.t[keep], x=stream.x[keep], channels=stream.channels, source=f"{stream.source} [{t0}-{t1} s]")


def compute(demo: Demonstration, opts: StiffnessOptions) -> Stiffness:
    """σ for ``demo``: its σ column if it has one, else the sEMG chain (paper eqs. 1-2)."""
    if demo.sigma is not None:
        note = ["the input has both a sigma column and raw sEMG; the sigma column was used"] if demo.emg is not None else []
        return Stiffness(sigma=demo.sigma, known=np.ones(demo.n, bool), report={"source": "sigma column", "notes": note})
    if demo.emg is None:
        raise InputError(
            f"{demo.source}: no stiffness signal: give a sigma column (σ in [0, 1]) or raw sEMG "
            f"(emg0..emg7 columns, a <name>.emg.csv file, or an EMG topic)"
        )
    chain = emg.EmgChainOptions(mains_hz=opts.mains_hz, causal=opts.causal)
    if opts.calibration not in ("robust", "max"):
        raise UsageError(f"unknown calibration {opts.calibration!r}; valid: robust, max")
    source: str
    if opts.e_max is not None:
        if not (math.isfinite(opts.e_max) and opts.e_max > 0):
            raise UsageError(f"--e-max must be a positive number (mV of summed RMS envelope), got {opts.e_max}")
        cal = emg.calibrate(float(opts.e_max))
        source = "given e_max"
    else:
        mvc = demo.mvc
        if opts.mvc_window is not None:
            mvc = _window(demo.emg, opts.mvc_window)
        if mvc is None:
            raise InputError(
                f"{demo.source}: raw sEMG but no MVC calibration; give the calibration recording "
                f"(<name>.mvc.csv beside the input, --reader-option mvc=PATH), the part of this recording "
                f"that holds the squeezes (--mvc-window START:END), or a known --e-max"
            )
        try:
            cal = emg.calibrate(
                np.asarray(mvc.x), mvc.rate, method=opts.calibration, options=chain,  # type: ignore[arg-type]
                expected_squeezes=opts.expected_squeezes,
            )
        except InputError as exc:
            raise InputError(f"{mvc.source}: {exc}") from None
        source = f"MVC {mvc.source} ({opts.calibration})"
    stream = demo.emg
    try:
        res = emg.stiffness(np.asarray(stream.x), stream.t, demo.t, cal, options=chain, expected_channels=opts.channels)
    except InputError as exc:
        raise InputError(f"{stream.source}: {exc}") from None
    known = np.asarray(res.known, dtype=bool)
    report: dict[str, Any] = {
        "source": "sEMG chain",
        "emg": stream.source,
        "channels": list(stream.channels),
        "emg_rate_hz": res.fs_emg,
        "calibration": {
            "source": source,
            "method": cal.method,
            "e_max": cal.e_max,
            "plain_max": cal.envelope_max,
            "squeezes": [{"start_s": s.start, "end_s": s.end, "peak": s.peak, "plateau": s.plateau} for s in cal.squeezes],
            "notes": list(cal.notes),
        },
        "chain": {
            "mains_hz": chain.mains_hz, "highpass_hz": chain.highpass_hz, "rms_window_s": chain.rms_window_s,
            "causal": chain.causal, "latency_s": emg.causal_latency(res.fs_emg, chain) if chain.causal else 0.0,
        },
        "unknown_samples": int((~known).sum()),
        "channel_flags": [{"channel": f.channel, "kind": f.kind, "start_s": f.start, "end_s": f.end, "samples": f.samples} for f in res.channel_flags],
        "notes": list(res.notes),
        "sigma_median": float(np.median(res.sigma[known])) if known.any() else None,
    }
    return Stiffness(sigma=np.asarray(res.sigma), known=known, report=report)
