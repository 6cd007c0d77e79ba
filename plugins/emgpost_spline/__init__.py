"""Exporters of the fitted spline itself: ``spline-json`` and ``samples-csv``."""

from __future__ import annotations

import io
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from emgpost import atomic
from emgpost.errors import UsageError
from emgpost.hookspecs import hookimpl
from emgpost.trajectory import Trajectory
from emgpost.types import ExporterCapabilities

FORMAT = "emgpost-spline/1"


class SplineJson:
    """``trajectory.json``: degree, knots, control points and the time mapping.

    Rebuild with ``scipy.interpolate.BSpline(knots, control_points, degree)``
    and evaluate at u = (t - t0)/(t1 - t0); positions are in ``units``.
    """

    name = "spline-json"
    capabilities = ExporterCapabilities(outputs=("trajectory.json",), description="B-spline knots, control points, time mapping (JSON)")

    def export(self, trajectory: Trajectory, out_dir: Path, options: Mapping[str, Any]) -> list[Path]:
        """Write trajectory.json."""
        s = trajectory.spline
        doc = {
            "format": FORMAT,
            "degree": s.degree,
            "knots": s.knots.tolist(),
            "control_points": s.coef.tolist(),
            "axes": list(trajectory.axes),
            "units": trajectory.units,
            "kind": trajectory.kind,
            "time_mapping": {
                "t0": trajectory.t0,
                "t1": trajectory.t1,
                "u_of_t": "(t - t0) / (t1 - t0)",
                "velocity": "ds/du / (t1 - t0)",
                "acceleration": "d2s/du2 / (t1 - t0)**2",
                "time_units": "s",
            },
            "evaluate_with": "scipy.interpolate.BSpline(knots, control_points, degree)(u)",
            **{k: v for k, v in trajectory.info.items() if k in ("source", "emgpost_version", "job")},
        }
        path = out_dir / "trajectory.json"
        atomic.write_text(path, json.dumps(doc, indent=1) + "\n")
        return [path]


class SamplesCsv:
    """``samples.csv``: t, position, velocity, acceleration and ρ at a chosen rate."""

    name = "samples-csv"
    capabilities = ExporterCapabilities(outputs=("samples.csv",), description="sampled position/velocity/acceleration (CSV, SI)")

    def export(self, trajectory: Trajectory, out_dir: Path, options: Mapping[str, Any]) -> list[Path]:
        """Write samples.csv at ``options['rate']`` Hz (default: the demonstration's mean rate)."""
        rate = options.get("rate")
        if rate is None:
            rate = (trajectory.demo.n - 1) / trajectory.duration
        if not (isinstance(rate, int | float) and rate > 0):
            raise UsageError(f"samples-csv: rate must be a positive number of Hz, got {rate!r}")
        t = trajectory.times(float(rate))
        pos, vel, acc = trajectory.position(t), trajectory.velocity(t), trajectory.acceleration(t)
        rho = np.interp(t, trajectory.demo.t, trajectory.tolerance.rho)
        u = trajectory.units
        ax = trajectory.axes
        cols = ["t", *ax, *(f"v{a}" for a in ax), *(f"a{a}" for a in ax), "rho"]
        buf = io.StringIO()
        buf.write(f"# emgpost {trajectory.info.get('emgpost_version', '')} samples of {trajectory.info.get('source', '')}\n")
        buf.write(f"# units: t s; position {u}; velocity {u}/s; acceleration {u}/s^2; rho {u}; rate {float(rate):g} Hz\n")
        buf.write(",".join(cols) + "\n")
        np.savetxt(buf, np.column_stack([t, pos, vel, acc, rho]), delimiter=",", fmt="%.9g")
        path = out_dir / "samples.csv"
        atomic.write_text(path, buf.getvalue())
        return [path]


@hookimpl
def register_exporters(register: Any) -> None:
    """Register spline-json and samples-csv."""
    register(SplineJson())
    register(SamplesCsv())
