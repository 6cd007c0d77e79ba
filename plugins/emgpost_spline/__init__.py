"""Exporters of the fitted spline itself: ``spline-json`` and ``samples-csv``."""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from emgpost import atomic
from emgpost.errors import UsageError
from emgpost.export import escape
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
            "time_law": _law(trajectory),
            "orientation": _orientation(trajectory),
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
        rho = trajectory.tolerance_at(t)
        u = trajectory.units
        names = escape.axis_names(trajectory.axes)  # input text: column names are identifiers, the rest comments
        ax = names.names
        cols = ["t", *ax, *(f"v{a}" for a in ax), *(f"a{a}" for a in ax), "rho"]
        quat = trajectory.quaternion(t)
        if quat is not None:
            cols += ["qx", "qy", "qz", "qw"]
        preamble = [
            f"emgpost {trajectory.info.get('emgpost_version', '')} samples of {trajectory.info.get('source', '')}",
            f"units: t s; position {u}; velocity {u}/s; acceleration {u}/s^2; rho {u}; rate {float(rate):g} Hz; "
            f"time law {trajectory.time_law.name}" + ("; orientation quaternion x y z w" if quat is not None else ""),
            *_tolerance_line(trajectory), *names.notes("column"),
        ]
        head = "".join(escape.csv_comment(line) + "\n" for line in preamble) + ",".join(map(escape.csv_cell, cols)) + "\n"
        table = np.column_stack([t, pos, vel, acc, rho] + ([quat] if quat is not None else []))
        from emgpost_spline.gformat import format_table  # its tables cost a few ms: not at plugin load

        # %.9g of every value, the bytes Python's % operator writes, formatted in numpy (see gformat)
        path = out_dir / "samples.csv"
        atomic.write_bytes(path, head.encode("utf-8") + format_table(table, 9))
        return [path]


def _tolerance_line(trajectory: Trajectory) -> list[str]:
    """``tolerance: …``: the straight-line meaning of ρ and the largest tolerance used (older trajectories: none)."""
    info = trajectory.info
    meaning = info.get("tolerance_meaning")
    if not meaning:
        return []
    u = trajectory.units
    parts = [str(meaning).replace("\n", " ")]
    bound = info.get("straight_line_bound_max_m")
    if isinstance(bound, int | float):
        parts.append(f"largest straight-line bound {bound:.6g} {u}")
    top = info.get("largest_tolerance_used_m")
    if isinstance(top, int | float):
        parts.append(f"largest tolerance used after any scale {top:.6g} {u}")
    return ["tolerance: " + "; ".join(parts)]


def _law(trajectory: Trajectory) -> dict[str, Any]:
    law = trajectory.time_law
    if law.name == "demo":
        return {"name": "demo", "u_of_t": "(t - t0) / (t1 - t0)"}
    return {
        "name": law.name,
        "u_of_t": "piecewise quadratic: on [t[i], t[i+1]], u = u[i] + ud[i] (t - t0 - t[i]) + udd[i] (t - t0 - t[i])^2 / 2",
        "t": law.t.tolist(), "u": law.u.tolist(), "ud": law.ud.tolist(), "udd": law.udd.tolist(),
        "info": {k: v for k, v in law.info.items() if isinstance(v, int | float | str | list)},
    }


def _orientation(trajectory: Trajectory) -> dict[str, Any] | None:
    if trajectory.orientation is None or trajectory.q_ref is None:
        return None
    from emgpost.orientation import CONVENTION

    o = trajectory.orientation
    return {
        "degree": o.degree, "knots": o.knots.tolist(), "control_points": o.coef.tolist(), "axes": ["roll", "pitch", "yaw"],
        "units": "rad", "convention": CONVENTION, "reference_quaternion_xyzw": trajectory.q_ref.tolist(),
    }


@hookimpl
def register_exporters(register: Any) -> None:
    """Register spline-json and samples-csv."""
    register(SplineJson())
    register(SamplesCsv())
