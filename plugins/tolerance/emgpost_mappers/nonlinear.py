"""Nonlinear stiffness → tolerance maps (notes A.4), drop-in for the linear map.

Every mapper here computes, with σ̂ = clip(σ, 0, 1),

    ρ = ρ_max − (ρ_max − ρ_min)·g(σ̂),   g monotone increasing, g(0) = 0, g(1) = 1 exactly,

so σ = 1 gives ρ_min and σ = 0 gives ρ_max (DESIGN.md, direction of the
mapping) whatever the parameters. Parameters come from the ``options``
mapping passed to ``map``; the defaults are the frozen dataclass in each
mapper's ``defaults`` attribute. A bad value raises ``UsageError`` naming the
mapper, the option and the valid range; an unknown key raises too (the key
``"antichatter"`` is shared by all mappers, see ``antichatter.py``).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar, NamedTuple

from emgpost import lazy
from emgpost.errors import UsageError
from emgpost.types import FloatArray, MapperCapabilities

from .antichatter import ANTICHATTER_KEY, apply_checked, check_spec, hold_checked, to_float

if TYPE_CHECKING:
    import numpy as np
else:  # on first use: registration (`emgpost plugins`, `emgpost backends`) imports no numpy
    np = lazy.module("numpy")

# Below this |k| (exponential) or slope (logistic) the curve is the linear map to
# within |k|/8 resp. slope²/96 in g; the closed forms lose digits or divide 0 by 0 there.
LINEAR_LIMIT = 1e-9


def scale(g: FloatArray, rho_min: float, rho_max: float) -> FloatArray:
    """ρ_max − (ρ_max − ρ_min)·g, inside [ρ_min, ρ_max], exactly ρ_max at g = 0 and ρ_min at g = 1."""
    rho = np.clip(rho_max - (rho_max - rho_min) * g, rho_min, rho_max)
    rho = np.where(g >= 1.0, rho_min, rho)  # ρ_max − (ρ_max − ρ_min) may miss ρ_min by an ulp
    return np.where(g <= 0.0, rho_max, rho)


class CurveMapper:
    """Base of the built-in mappers: ``curve`` gives g on clipped σ, ``defaults`` the parameters."""

    name: str = ""
    capabilities: MapperCapabilities = MapperCapabilities()
    defaults: ClassVar[Any] = None  # frozen dataclass of parameters, or None for none

    def curve(self, s: FloatArray, params: Any) -> FloatArray:
        """g(s) for s in [0, 1]: increasing, g(0) = 0, g(1) = 1."""
        raise NotImplementedError

    def params(self, options: Mapping[str, Any] | None) -> Any:
        """The parameters from ``options`` over ``defaults``, validated (``UsageError`` if not)."""
        opts = dict(options or {})
        opts.pop(ANTICHATTER_KEY, None)
        fields = [f.name for f in dataclasses.fields(self.defaults)] if self.defaults is not None else []
        unknown = sorted(set(opts) - set(fields))
        if unknown:
            valid = ", ".join([*fields, ANTICHATTER_KEY])
            raise UsageError(f"mapper {self.name!r} has no option {unknown[0]!r}; valid options: {valid}")
        if self.defaults is None:
            return None
        values = {
            k: to_float(v, f"mapper {self.name!r}: option {k!r}", self.defaults.RANGES[k].valid)
            for k, v in opts.items()
        }
        p = dataclasses.replace(self.defaults, **values)
        p.validate(self.name)
        return p

    def map(
        self,
        sigma: FloatArray,
        rho_min: float,
        rho_max: float,
        options: Mapping[str, Any],
        *,
        t: FloatArray | None = None,
    ) -> FloatArray:
        """ρ for each σ (same shape): ρ_max − (ρ_max − ρ_min)·g(clip(σ, 0, 1)), then anti-chatter if asked.

        ``t`` are the sample times [s] (the host passes them); the anti-chatter rate limit needs them.
        """
        p = self.params(options)
        where = f"mapper {self.name!r}: option {ANTICHATTER_KEY!r}"
        spec = check_spec((options or {}).get(ANTICHATTER_KEY), where, t)
        if not (math.isfinite(rho_min) and math.isfinite(rho_max)) or rho_min > rho_max:
            raise UsageError(f"mapper {self.name!r}: need finite rho_min <= rho_max, got {rho_min!r} and {rho_max!r}")
        s = np.clip(np.asarray(sigma, dtype=np.float64), 0.0, 1.0)
        rho = scale(self._g(s, p), rho_min, rho_max)
        if spec is None:
            return rho
        mode, t = spec.pop("mode"), spec.pop("t", None)
        if rho.ndim != 1:
            raise UsageError(f"{where}: anti-chatter needs a 1-D σ time series, got shape {rho.shape}")
        if mode == "hysteresis":
            held = hold_checked(s, spec.pop("band", None), where)  # >= σ; a missing σ takes the tighter neighbour
            return np.fmin(rho, scale(self._g(held, p), rho_min, rho_max))
        return apply_checked(rho, t, mode, spec, where)

    def _g(self, s: FloatArray, p: Any) -> FloatArray:
        """g on clipped σ, pinned to exactly 0 and 1 at the ends (libm functions may miss by an ulp)."""
        with np.errstate(over="ignore", under="ignore"):
            g = np.clip(self.curve(s, p), 0.0, 1.0)
        return np.where(s >= 1.0, 1.0, np.where(s <= 0.0, 0.0, g))


def _show(value: float) -> str:
    """A value as the user most likely wrote it: 1000 rather than 1000.0."""
    if math.isfinite(value) and value.is_integer() and abs(value) < 1e15:
        return str(int(value))
    return repr(value)


class Range(NamedTuple):
    """The values an option takes: ``holds(value)``, and ``valid`` says which in the error."""

    holds: Callable[[float], bool]
    valid: str


class Params:
    """Base of the parameter dataclasses: ``RANGES`` declares each option's values, ``validate`` checks them."""

    __slots__ = ()
    RANGES: ClassVar[dict[str, Range]] = {}

    def validate(self, mapper: str) -> None:
        """``UsageError`` naming the mapper, the first option out of its range and the range."""
        for option, rule in self.RANGES.items():
            value = getattr(self, option)
            if not rule.holds(value):
                raise UsageError(
                    f"mapper {mapper!r}: option {option!r} = {_show(value)} is out of range; valid: {rule.valid}"
                )


# --------------------------------------------------------------------------- exponential


@dataclass(frozen=True, slots=True)
class ExponentialParams(Params):
    """g = (1 − e^{−kσ})/(1 − e^{−k}); k > 0 concave (tightens early), k < 0 convex, k = 0 linear."""

    k: float = 3.0
    RANGES: ClassVar[dict[str, Range]] = {
        "k": Range(math.isfinite, "any finite k (k > 0 tightens early, k < 0 late, k = 0 linear)")
    }


class ExponentialMapper(CurveMapper):
    """EMG-to-activation shape (Manal & Buchanan 2003); the notes' A is −k."""

    name = "exponential"
    capabilities = MapperCapabilities(
        description="g = (1 - exp(-k s))/(1 - exp(-k)); option k (default 3: concave, tightens early; k<0 convex; 0 linear)"
    )
    defaults = ExponentialParams()

    def curve(self, s: FloatArray, p: ExponentialParams) -> FloatArray:
        k = p.k
        if abs(k) < LINEAR_LIMIT:
            return s * (1.0 + 0.5 * k * (1.0 - s))  # first-order series, still increasing with exact ends
        if k > 0:
            return np.expm1(-k * s) / math.expm1(-k)
        a = -k  # (e^{aσ} − 1)/(e^{a} − 1) written without overflow for large a
        return np.exp(a * (s - 1.0)) * (np.expm1(-a * s) / math.expm1(-a))


# --------------------------------------------------------------------------- logistic


@dataclass(frozen=True, slots=True)
class LogisticParams(Params):
    """L = 1/(1 + e^{−slope(σ − centre)}), g = (L(σ) − L(0))/(L(1) − L(0))."""

    centre: float = 0.4
    slope: float = 8.0
    MAX_SLOPE: ClassVar[float] = 200.0
    RANGES: ClassVar[dict[str, Range]] = {
        "centre": Range(lambda v: 0.0 <= v <= 1.0, "0 <= centre <= 1"),
        "slope": Range(lambda v: 0.0 < v <= LogisticParams.MAX_SLOPE, "0 < slope <= 200"),
    }


class LogisticMapper(CurveMapper):
    """Sigmoid rescaled to hit 0 and 1: a soft dead-band at low σ and saturation near MVC."""

    name = "logistic"
    capabilities = MapperCapabilities(
        description="normalised sigmoid 1/(1+exp(-slope (s-centre))); options centre (0.4), slope (8)"
    )
    defaults = LogisticParams()

    def curve(self, s: FloatArray, p: LogisticParams) -> FloatArray:
        c, k = p.centre, p.slope
        if k < LINEAR_LIMIT:
            return s
        # L(x) = ½(1 + tanh(k(x − c)/2)), so g = (tanh(a(σ − c)) + tanh(ac)) / (tanh(a(1 − c)) + tanh(ac)),
        # a = k/2: every step is monotone in σ (so is the result, to the last bit), and no cancellation
        # for small k; the sinh/cosh closed form is neither.
        a = 0.5 * k
        off = math.tanh(a * c)
        return (np.tanh(a * (s - c)) + off) / (math.tanh(a * (1.0 - c)) + off)


# --------------------------------------------------------------------------- power


@dataclass(frozen=True, slots=True)
class PowerParams(Params):
    """g = σ^gamma; gamma < 1 sensitive to light grips, gamma > 1 ignores them."""

    gamma: float = 2.0
    RANGES: ClassVar[dict[str, Range]] = {"gamma": Range(lambda v: 0.0 < v < math.inf, "0 < gamma < inf")}


class PowerMapper(CurveMapper):
    """Power law g = σ^γ."""

    name = "power"
    capabilities = MapperCapabilities(description="g = s**gamma; option gamma > 0 (default 2: ignores light grips)")
    defaults = PowerParams()

    def curve(self, s: FloatArray, p: PowerParams) -> FloatArray:
        return np.power(s, p.gamma)


# --------------------------------------------------------------------------- deadband


@dataclass(frozen=True, slots=True)
class DeadbandParams(Params):
    """g = clip((σ − lower)/(upper − lower), 0, 1): rest noise → ρ_max, near-MVC → ρ_min."""

    lower: float = 0.08
    upper: float = 0.75
    RANGES: ClassVar[dict[str, Range]] = {
        "lower": Range(lambda v: 0.0 <= v <= 1.0, "0 <= lower < upper <= 1"),
        "upper": Range(lambda v: 0.0 <= v <= 1.0, "0 <= lower < upper <= 1"),
    }

    def validate(self, mapper: str) -> None:
        """Each option in [0, 1], and lower < upper."""
        Params.validate(self, mapper)  # zero-argument super() fails in a slots dataclass
        if self.lower >= self.upper:
            raise UsageError(
                f"mapper {mapper!r}: options 'lower' = {_show(self.lower)} and 'upper' = {_show(self.upper)}: "
                "need 0 <= lower < upper <= 1"
            )


class DeadbandMapper(CurveMapper):
    """Piecewise linear with a dead-band below ``lower`` and saturation above ``upper``."""

    name = "deadband"
    capabilities = MapperCapabilities(
        description="rho_max below lower (0.08), rho_min above upper (0.75), linear in between"
    )
    defaults = DeadbandParams()

    def curve(self, s: FloatArray, p: DeadbandParams) -> FloatArray:
        return (s - p.lower) / (p.upper - p.lower)


NONLINEAR_MAPPERS = (ExponentialMapper, LogisticMapper, PowerMapper, DeadbandMapper)
