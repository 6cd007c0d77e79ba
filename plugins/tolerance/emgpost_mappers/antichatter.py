"""Anti-chatter post-processing of a tolerance time series, for any mapper.

A noisy σ makes ρ chatter: the tolerance tube breathes at the EMG noise
frequency, which the solver then has to follow. Every mode here is
*safety-biased*: the output is never looser than the raw mapping at any
sample, ``rho_out <= rho_raw`` holds exactly, so smoothing, holding or missing
data can only ever tighten a tolerance.

Modes (``apply_antichatter(rho, t, mode=..., **params)``):

``"rate"`` -- asymmetric rate limit (attack/release).
    ``loosen_per_s`` (ρ units per second, default ``DEFAULT_LOOSEN_PER_S`` =
    0.02, i.e. 20 mm/s when ρ is in metres; ``0`` never loosens, ``inf`` no
    limit) bounds how fast ρ may *grow*; ``tighten_per_s`` (default ``inf``)
    bounds how fast it may *shrink*. Tightening is never late: with the
    default ``inf`` the output drops to the raw value at the very sample where
    the raw value drops below it; with a finite ``tighten_per_s`` the output
    starts tightening *earlier* (the series is processed offline), so it is
    already at the raw value when the raw value arrives. The result is the
    loosest series that is ``<= rho`` everywhere and obeys both slope limits:
    ``out_k = min_j (rho_j + loosen*(t_k - t_j) if j <= k else rho_j + tighten*(t_j - t_k))``.

``"hysteresis"`` -- one-sided play (backlash) operator.
    On σ: pass ``sigma`` (the series ``rho`` was mapped from), ``band`` in σ
    units (default ``DEFAULT_BAND`` = 0.05) and ``remap`` (σ array → ρ array,
    normally ``lambda s: mapper.map(s, rho_min, rho_max, {})``). The held
    stiffness ``y_k = clip(y_{k-1}, σ_k, σ_k + band)`` follows every rise of σ
    at once and ignores falls until σ has dropped ``band`` below the held
    value, so σ oscillating inside the band gives a constant (tight) ρ.
    Result: ``min(rho, remap(y))``.
    On ρ directly: pass ``rho_band`` (ρ units) instead; then
    ``z_k = clip(z_{k-1}, ρ_k - rho_band, ρ_k)``.

``"none"`` -- a copy of ``rho`` (missing samples still filled, see below).

Missing data: a non-finite ρ (or σ) sample is replaced by the *tighter* of
its nearest valid neighbours (smaller ρ, larger σ) before processing, so a
gap never loosens the tolerance beyond what either side of it allows. A
series with no valid sample is a ``UsageError``.

Mappers accept the same thing as ``options["antichatter"]``, a mapping with
``"mode"`` plus that mode's parameters; ``"hysteresis"`` there is always on σ
with ``"band"`` in σ units. ``"rate"`` needs the sample times: the host passes
them to ``map`` as the keyword ``t`` (the pose clock, same length as σ); a
caller of its own may instead put them in the mapping as ``"t"``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from numbers import Real
from typing import TYPE_CHECKING, Any

from emgpost import lazy
from emgpost.errors import UsageError
from emgpost.types import FloatArray

if TYPE_CHECKING:
    import numpy as np
else:  # on first use: registration (`emgpost plugins`, `emgpost backends`) imports no numpy
    np = lazy.module("numpy")

ANTICHATTER_KEY = "antichatter"
MODES = ("rate", "hysteresis", "none")
DEFAULT_LOOSEN_PER_S = 0.02  # ρ units per second (20 mm/s with ρ in metres)
DEFAULT_TIGHTEN_PER_S = math.inf  # tighten at once
DEFAULT_BAND = 0.05  # σ units (notes A.4: h ≈ 0.03-0.05)

_PARAMS = {
    "rate": ("tighten_per_s", "loosen_per_s"),
    "hysteresis": ("band", "rho_band", "sigma", "remap"),
    "none": (),
}


def apply_antichatter(rho: Any, t: Any = None, mode: str = "rate", **params: Any) -> FloatArray:
    """Post-process the tolerance series ``rho`` (1-D) sampled at times ``t`` (seconds).

    See the module docstring for the modes and their parameters. Always
    ``result <= rho`` at every sample where ``rho`` is finite; same shape.
    Raises ``UsageError`` naming the parameter and its valid range.
    """
    return apply_checked(rho, t, mode, params, where="antichatter")


def hold_sigma(sigma: Any, band: float = DEFAULT_BAND) -> FloatArray:
    """One-sided play on σ: rises pass at once, falls smaller than ``band`` are held (result >= σ)."""
    return hold_checked(sigma, band, "antichatter")


def hold_checked(sigma: Any, band: Any, where: str) -> FloatArray:
    """``hold_sigma`` with ``band`` checked (None: the default), errors naming ``where`` (the nonlinear mapper's too)."""
    b = _number(
        DEFAULT_BAND if band is None else band, f"{where}: 'band'", lo=0.0, hi=1.0, valid="0 <= band <= 1 (σ units)"
    )
    s = _fill(_series(sigma, f"{where}: 'sigma'"), tighter=np.fmax, what=f"{where}: 'sigma'")
    return _play_up(np.clip(s, 0.0, 1.0), b)


# --------------------------------------------------------------------------- options


def check_spec(spec: Any, where: str, t: Any = None) -> dict[str, Any] | None:
    """Validate ``options["antichatter"]`` as a mapper sees it; ``None`` when absent or mode "none".

    ``t`` is the sample times ``map`` was given; they stand for a ``"t"`` in the mapping (which wins when both are given).
    """
    if spec is None:
        return None
    if not isinstance(spec, Mapping):
        raise UsageError(f"{where} must be a mapping with a 'mode' ({', '.join(MODES)}), got {type(spec).__name__}")
    checked: dict[str, Any] = dict(spec)
    spec = checked
    mode = spec.pop("mode", "rate")
    if mode not in MODES:
        raise UsageError(f"{where}: unknown mode {mode!r}; valid modes: {', '.join(MODES)}")
    allowed = {"rate": ("tighten_per_s", "loosen_per_s", "t"), "hysteresis": ("band", "t"), "none": ("t",)}[mode]
    unknown = sorted(set(spec) - set(allowed))
    if unknown:
        raise UsageError(f"{where}: mode {mode!r} has no parameter {unknown[0]!r}; valid: mode, {', '.join(allowed)}")
    if mode == "none":
        return None
    if spec.get("t") is None and t is not None:
        spec["t"] = t
    if mode == "rate" and spec.get("t") is None:
        raise UsageError(
            f"{where}: mode 'rate' needs 't', the sample times in seconds (same length as σ): "
            "map(..., t=times), as the host calls it"
        )
    checked["mode"] = mode
    return checked


# --------------------------------------------------------------------------- implementation


def _per_second(params: Mapping[str, Any], key: str, default: float, where: str, inf: str) -> float:
    """A rate limit [ρ units per second], >= 0 (``inf``: what an infinite one means)."""
    return _number(
        params.get(key, default),
        f"{where}: {key!r}",
        lo=0.0,
        hi=math.inf,
        valid=f"{key} >= 0 (ρ units per second; {inf})",
    )


def apply_checked(rho: Any, t: Any, mode: Any, params: Mapping[str, Any], where: str) -> FloatArray:
    """``apply_antichatter`` with errors naming ``where`` (the nonlinear mapper applies the same post-processing)."""
    if mode not in MODES:
        raise UsageError(f"{where}: unknown mode {mode!r}; valid modes: {', '.join(MODES)}")
    unknown = sorted(set(params) - set(_PARAMS[mode]))
    if unknown:
        valid = ", ".join(_PARAMS[mode]) or "none"
        raise UsageError(f"{where}: mode {mode!r} has no parameter {unknown[0]!r}; valid: {valid}")
    r = _series(rho, f"{where}: 'rho'")
    if t is not None or mode == "rate":
        dt = _steps(t, r.shape[0], where)
    r = _fill(r, tighter=np.fmin, what=f"{where}: 'rho'")
    if mode == "none" or r.shape[0] == 0:
        return r
    if mode == "rate":
        loosen = _per_second(params, "loosen_per_s", DEFAULT_LOOSEN_PER_S, where, "inf = no limit")
        tighten = _per_second(params, "tighten_per_s", DEFAULT_TIGHTEN_PER_S, where, "inf = at once")
        return _rate_limit(r, dt, loosen, tighten)
    # hysteresis
    if params.get("rho_band") is not None:
        if any(params.get(k) is not None for k in ("band", "sigma", "remap")):
            raise UsageError(
                f"{where}: hysteresis takes either 'rho_band' (on ρ) or 'band' with 'sigma' and 'remap' (on σ), not both"
            )
        b = _number(params["rho_band"], f"{where}: 'rho_band'", lo=0.0, hi=math.inf, valid="rho_band >= 0 (ρ units)")
        return np.minimum(r, _play_down(r, b))
    sigma, remap = params.get("sigma"), params.get("remap")
    if sigma is None or not callable(remap):
        raise UsageError(
            f"{where}: hysteresis on σ needs 'sigma' (the σ series) and 'remap' (a callable σ -> ρ); "
            "or pass 'rho_band' for hysteresis on ρ"
        )
    s = _series(sigma, f"{where}: 'sigma'")
    if s.shape != r.shape:
        raise UsageError(f"{where}: 'sigma' has shape {s.shape}, 'rho' has {r.shape}; they must match")
    held = hold_checked(s, params.get("band"), where)
    out = np.asarray(remap(held), dtype=np.float64)
    if out.shape != r.shape:
        raise UsageError(f"{where}: 'remap' returned shape {out.shape}, expected {r.shape}")
    return np.minimum(r, out)


def _series(x: Any, what: str) -> FloatArray:
    try:
        a = np.array(x, dtype=np.float64, copy=True)
    except (TypeError, ValueError) as exc:
        raise UsageError(f"{what} must be a 1-D array of numbers ({exc})") from None
    if a.ndim != 1:
        raise UsageError(f"{what} must be 1-D (a time series), got shape {a.shape}")
    return a


def _steps(t: Any, n: int, where: str) -> FloatArray:
    if t is None:
        raise UsageError(f"{where}: 't' (sample times in seconds) is required for this mode")
    tt = _series(t, f"{where}: 't'")
    if tt.shape[0] != n:
        raise UsageError(f"{where}: 't' has {tt.shape[0]} samples, 'rho' has {n}; they must match")
    if not np.all(np.isfinite(tt)):
        raise UsageError(f"{where}: 't' must be finite (seconds)")
    dt = np.diff(tt)
    if np.any(dt <= 0):
        k = int(np.argmax(dt <= 0)) + 1
        raise UsageError(f"{where}: 't' must be strictly increasing (sample {k}: {tt[k]!r} after {tt[k - 1]!r})")
    return dt


def _fill(a: FloatArray, tighter: Callable[[Any, Any], Any], what: str) -> FloatArray:
    """Replace non-finite samples by the tighter of the nearest valid neighbours."""
    ok = np.isfinite(a)
    if ok.all():
        return a
    if not ok.any():
        raise UsageError(f"{what} has no finite sample; cannot choose a safe tolerance")
    idx = np.arange(a.shape[0])
    prev_i = np.maximum.accumulate(np.where(ok, idx, -1))
    next_i = np.minimum.accumulate(np.where(ok, idx, a.shape[0])[::-1])[::-1]
    prev_v = np.where(prev_i >= 0, a[np.clip(prev_i, 0, None)], np.nan)
    next_v = np.where(next_i < a.shape[0], a[np.clip(next_i, None, a.shape[0] - 1)], np.nan)
    out = a.copy()
    out[~ok] = tighter(prev_v, next_v)[~ok]
    return out


def _rate_limit(r: FloatArray, dt: FloatArray, loosen: float, tighten: float) -> FloatArray:
    """Loosest series <= r rising at most ``loosen`` and falling at most ``tighten`` per second."""
    raw = r.tolist()
    steps = dt.tolist()
    out = raw[:]
    if loosen != math.inf:
        prev = raw[0]
        for k in range(1, len(raw)):  # forward: limit loosening
            prev = min(raw[k], prev + loosen * steps[k - 1])
            out[k] = prev
    if tighten != math.inf:
        nxt = out[-1]
        for k in range(len(raw) - 2, -1, -1):  # backward: tighten early rather than fast
            nxt = min(out[k], nxt + tighten * steps[k])
            out[k] = nxt
    return np.minimum(np.array(out, dtype=np.float64), r)


def _play_up(s: FloatArray, band: float) -> FloatArray:
    """y_k = clip(y_{k-1}, s_k, s_k + band): follows rises, holds small falls (y >= s)."""
    vals = s.tolist()
    out = vals[:]
    for k in range(1, len(vals)):
        out[k] = min(max(out[k - 1], vals[k]), vals[k] + band)
    return np.array(out, dtype=np.float64).reshape(s.shape)


def _play_down(r: FloatArray, band: float) -> FloatArray:
    """z_k = clip(z_{k-1}, r_k - band, r_k): follows drops, holds small rises (z <= r)."""
    vals = r.tolist()
    out = vals[:]
    for k in range(1, len(vals)):
        out[k] = max(min(out[k - 1], vals[k]), vals[k] - band)
    return np.array(out, dtype=np.float64).reshape(r.shape)


def _number(value: Any, what: str, *, lo: float, hi: float, valid: str, lo_open: bool = False) -> float:
    """A real number in [lo, hi] (or (lo, hi] with ``lo_open``), else ``UsageError`` with the valid range."""
    x = to_float(value, what, valid)
    if math.isnan(x) or x < lo or x > hi or (lo_open and x == lo):
        raise UsageError(f"{what} = {value!r} is out of range; valid: {valid}")
    return x


def to_float(value: Any, what: str, valid: str) -> float:
    """``value`` as a float (numbers and numeric strings; not bools)."""
    if isinstance(value, bool | np.bool_):
        raise UsageError(f"{what} must be a number, got {value!r}; valid: {valid}")
    if isinstance(value, Real | np.floating | np.integer):
        return float(value)
    if isinstance(value, str):
        try:
            return float(value.strip())
        except ValueError:
            pass
    raise UsageError(f"{what} must be a number, got {value!r}; valid: {valid}")
