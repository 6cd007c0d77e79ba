"""The verified trajectory handed to exporters: a spline plus its time mapping."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from emgpost.spline import BSpline
from emgpost.types import Demonstration, FloatArray, ToleranceProfile, freeze


@dataclass(frozen=True, eq=False, slots=True, kw_only=True)
class Trajectory:
    """s(u) on u in [0, 1] with u = (t - t0)/(t1 - t0) (the demonstration's own timing).

    ``position``, ``velocity`` and ``acceleration`` are in SI per second of
    robot time: d/dt = (1/T) d/du with T = t1 - t0.
    """

    spline: BSpline
    t0: float  # s, time of the first sample
    t1: float  # s, time of the last sample
    axes: tuple[str, ...]
    units: str  # "m" for cartesian, "rad" for joint
    kind: str  # "cartesian" | "joint"
    demo: Demonstration
    tolerance: ToleranceProfile
    u: FloatArray  # (n,) sample parameters u*_j
    info: dict[str, Any] = field(default_factory=dict)  # job id, input name, emgpost version

    def __post_init__(self) -> None:
        freeze(self, "u")

    @property
    def duration(self) -> float:
        """T = t1 - t0 in seconds."""
        return self.t1 - self.t0

    def _u(self, t: FloatArray) -> FloatArray:
        return np.clip((np.asarray(t, dtype=np.float64) - self.t0) / self.duration, 0.0, 1.0)

    def position(self, t: FloatArray) -> FloatArray:
        """s(u(t)), (len(t), d) in ``units``."""
        return self.spline(self._u(t))

    def velocity(self, t: FloatArray) -> FloatArray:
        """ds/dt, (len(t), d) in ``units``/s."""
        return self.spline(self._u(t), 1) / self.duration

    def acceleration(self, t: FloatArray) -> FloatArray:
        """d²s/dt², (len(t), d) in ``units``/s²."""
        return self.spline(self._u(t), 2) / self.duration**2

    def times(self, rate: float | None) -> FloatArray:
        """Sample times at ``rate`` Hz from t0 to t1 inclusive, or the demo's own times."""
        if rate is None:
            return np.asarray(self.demo.t)
        n = max(2, int(np.floor(self.duration * rate + 1e-9)) + 1)
        t = self.t0 + np.arange(n) / rate
        if t[-1] < self.t1 - 1e-12:
            t = np.append(t, self.t1)
        return t
