"""Exporters of the fitted spline itself: ``spline-json`` and ``samples-csv``."""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from emgpost import atomic, hookimpl, lazy
from emgpost.errors import UsageError
from emgpost.export import escape
from emgpost.types import ExporterCapabilities, ExportOption

if TYPE_CHECKING:  # annotations only: the trajectory machinery is imported by the job, not when exporters register
    from collections.abc import Callable

    import numpy as np

    from emgpost import events
    from emgpost.contracts import Exporter
    from emgpost.trajectory import Trajectory
else:  # numpy and the progress reports, used by an export: not by registration
    np = lazy.module("numpy")
    events = lazy.module("emgpost.events")

# 2: ``time_mapping`` is the one time -> u mapping of every law (kind linear or piecewise-quadratic, with its
# tables); ``time_law`` keeps the law's name and record only. Format and fields: docs/outputs.md, the schema:
# schemas/trajectory.schema.json.
FORMAT = "emgpost-spline/2"

_LINEAR = {
    "u_of_t": "u = clip((t - t0) / (t1 - t0), 0, 1)",
    "du_dt": "1 / (t1 - t0)",
    "d2u_dt2": "0",
}
_QUADRATIC = {
    "u_of_t": (
        "tau = clip(t - t0, 0, t[-1]); i = the largest index with t[i] <= tau, at most len(t) - 2; "
        "d = tau - t[i]; u = clip(u[i] + ud[i] * d + udd[i] * d**2 / 2, 0, 1)"
    ),
    "du_dt": "ud[i] + udd[i] * d",
    "d2u_dt2": "udd[i]",
    "continuity": "u and du/dt are continuous: each interval ends at the next row's u and ud",
}


class SplineJson:
    """``trajectory.json``: degree, knots, control points and the time mapping (docs/outputs.md).

    Rebuild with ``scipy.interpolate.BSpline(knots, control_points, degree)``
    and evaluate at the u that ``time_mapping`` gives for t; positions are in ``units``.
    """

    name = "spline-json"
    capabilities = ExporterCapabilities(
        outputs=("trajectory.json",), options=(), description="B-spline knots, control points, time mapping (JSON)"
    )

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
            "time_mapping": _time_mapping(trajectory),
            "evaluate_with": "scipy.interpolate.BSpline(knots, control_points, degree)(u), u from time_mapping",
            "time_law": _law(trajectory),
            "orientation": _orientation(trajectory),
            **{k: v for k, v in trajectory.info.items() if k in ("source", "emgpost_version", "job")},
        }
        path = out_dir / "trajectory.json"
        atomic.write_text(path, json.dumps(doc, indent=1) + "\n")
        return [path]


_BLOCK = 65_536  # samples.csv rows computed and formatted at a time
DIGITS = 12  # significant digits of samples.csv


class SamplesCsv:
    """``samples.csv``: t, position, velocity, acceleration and ρ at a chosen rate, and ``samples.meta.json``.

    The CSV is one header row and numbers only, so ``pandas.read_csv(path)`` and
    ``np.genfromtxt(path, delimiter=",", names=True)`` take it as it is. Units,
    provenance, the time law and the tolerance's meaning are in ``samples.meta.json``.
    """

    name = "samples-csv"
    capabilities = ExporterCapabilities(
        outputs=("samples.csv", "samples.meta.json", "joints.csv"),  # joints.csv with a robot (--robot) only
        reports=("rows",),
        options=(ExportOption("rate", {"type": "number", "exclusiveMinimum": 0, "maximum": 100_000}, "rate [Hz]"),),
        description="sampled position/velocity/acceleration (CSV, SI; units in samples.meta.json)",
    )

    def export(self, trajectory: Trajectory, out_dir: Path, options: Mapping[str, Any]) -> list[Path]:
        """Write samples.csv at ``options['rate']`` Hz (default: the demonstration's mean rate), and its meta file."""
        rate = options.get("rate")
        if rate is None:  # the demonstration's own mean rate, whatever the time law's duration
            # 12 significant digits: 1999 samples over 19.99 s is 100 Hz, not 100.00000000000001
            rate = float(f"{(trajectory.demo.n - 1) / trajectory.demo.duration:.12g}")
        if not (isinstance(rate, int | float) and rate > 0):
            raise UsageError(f"samples-csv: rate must be a positive number of Hz, got {rate!r}")
        t = trajectory.times(float(rate))
        u = trajectory.units
        names = escape.axis_names(trajectory.axes)  # input text: column names are identifiers
        ax, renamed = names.names, dict(names.renamed)
        derived = {"t", "rho", "qx", "qy", "qz", "qw"} | {f"{k}{a}" for a in ax for k in "va"}
        if derived & set(ax):  # an axis called "t", "vx", "rho"…: every column would not be unique
            ax = tuple(f"axis{i}" for i in range(len(ax)))
            renamed = {str(a): n for a, n in zip(trajectory.axes, ax, strict=True)}
        columns = [("t", "s", "robot time on the demonstration's clock: t0_s + k / rate_hz, the last row t1_s")]
        columns += [(a, u, f"position {a}") for a in ax]
        columns += [(f"v{a}", f"{u}/s", f"velocity d{a}/dt") for a in ax]
        columns += [(f"a{a}", f"{u}/s^2", f"acceleration d2{a}/dt2") for a in ax]
        columns += [("rho", u, "tolerance rho at t")]
        if trajectory.quaternion(t[:1]) is not None:
            columns += [
                (c, "1", f"orientation quaternion {c[1]} (x y z w, unit norm)") for c in ("qx", "qy", "qz", "qw")
            ]
        head = ",".join(escape.csv_cell(c[0]) for c in columns) + "\n"
        from emgpost.export.gformat import format_chunks  # its tables cost a few ms: not at plugin load

        # %.12g of every value, the bytes Python's % operator writes, formatted in numpy (see gformat); 12 digits
        # so that trajectory.json, evaluated as it says, is the CSV to 1e-9 m up to 100 m (docs/outputs.md);
        # in blocks of rows, so a long trajectory never holds its whole table and text at once
        path = out_dir / "samples.csv"
        with atomic.atomic_open(path, "wb") as fh:
            fh.write(head.encode("ascii"))
            for i in range(0, t.size, _BLOCK):
                tb = t[i : i + _BLOCK]
                position, velocity, acceleration, rho, quat = trajectory.sampled(tb)
                cells = [tb, position, velocity, acceleration, rho]
                for chunk in format_chunks(np.column_stack(cells + ([quat] if quat is not None else [])), DIGITS):
                    fh.write(chunk)
                events.report(min(i + _BLOCK, t.size), t.size, "rows")
        meta = out_dir / "samples.meta.json"
        atomic.write_text(
            meta, json.dumps(_samples_meta(trajectory, float(rate), columns, renamed, t.size), indent=1) + "\n"
        )  # ASCII escapes: any input text, lone surrogates included, stays valid JSON
        if trajectory.robot is None:
            return [path, meta]
        return [path, meta, _joints_csv(trajectory, t, out_dir)]


def _joints_csv(trajectory: Trajectory, t: Any, out_dir: Path) -> Path:
    """``joints.csv``: t, then each joint of the certified joint path [rad, or m for a prismatic joint]."""
    from emgpost.export.gformat import format_table

    robot = trajectory.robot
    assert robot is not None
    path = out_dir / "joints.csv"
    head = ",".join(escape.csv_cell(c) for c in ("t", *robot.joints)) + "\n"
    with atomic.atomic_open(path, "wb") as fh:
        fh.write(head.encode("utf-8"))
        for i in range(0, t.size, _BLOCK):
            tb = t[i : i + _BLOCK]
            fh.write(
                format_table(np.column_stack([tb, robot.at(tb)]), DIGITS)
            )  # the same digits as samples.csv: its t column equal
    return path


def _samples_meta(
    trajectory: Trajectory, rate: float, columns: list[tuple[str, str, str]], renamed: Mapping[str, str], rows: int
) -> dict[str, Any]:
    """What the header row cannot say: units, provenance, time law, tolerance meaning (JSON: input text is data)."""
    info = trajectory.info
    tol: dict[str, Any] = {}
    if info.get("tolerance_meaning"):
        tol = {"meaning": str(info["tolerance_meaning"]), "unit": trajectory.units}
        for key in ("straight_line_bound_max", "largest_tolerance_used"):  # stored in the trajectory's units
            if isinstance(info.get(f"{key}_m"), int | float):
                tol[key] = info[f"{key}_m"]
    return {
        "format": "emgpost-samples/1",
        "file": "samples.csv",
        "emgpost_version": info.get("emgpost_version", ""),
        "source": info.get("source", ""),
        "rate_hz": rate,
        "t0_s": trajectory.t0,
        "t1_s": trajectory.t1,
        "rows": rows,
        "sample_times": (
            "t0_s + k / rate_hz for k = 0 .. max(1, floor((t1_s - t0_s) * rate_hz + 1e-9)), "
            "then t1_s if the last of those is more than 1e-12 s before it"
        ),
        "time_law": trajectory.time_law.name,
        "time_mapping": "every row is s(u), u from trajectory.json's time_mapping at that row's t (docs/outputs.md)",
        "units": trajectory.units,
        "columns": [{"name": n, "unit": unit, "meaning": m} for n, unit, m in columns],
        "axis_names": {"renamed": dict(renamed)} if renamed else {},
        "tolerance": tol,
        "number_format": f"%.{DIGITS}g",
    }


def _time_mapping(trajectory: Trajectory) -> dict[str, Any]:
    """The one mapping from robot time t [s] to u, as exact as the law the job used (one kind per law)."""
    law = trajectory.time_law
    head = {"law": law.name, "t0": trajectory.t0, "t1": trajectory.t1, "time_units": "s"}
    common = {
        "velocity": "ds/du(u) * du_dt",
        "acceleration": "d2s/du2(u) * du_dt**2 + ds/du(u) * d2u_dt2",
    }
    if len(law.t) == 2 and law.u.tolist() == [0.0, 1.0] and law.udd[0] == 0:  # the demo law, u̇ = 1/T
        return {"kind": "linear", **head, **_LINEAR, **common}
    tables = {"t": law.t.tolist(), "u": law.u.tolist(), "ud": law.ud.tolist(), "udd": law.udd.tolist()}
    return {"kind": "piecewise-quadratic", **head, **_QUADRATIC, **common, **tables}


def _law(trajectory: Trajectory) -> dict[str, Any]:
    """The law's name and what it planned and checked; how to run it is ``time_mapping`` alone."""
    law = trajectory.time_law
    return {"name": law.name, "info": {k: v for k, v in law.info.items() if isinstance(v, int | float | str | list)}}


def _orientation(trajectory: Trajectory) -> dict[str, Any] | None:
    if trajectory.orientation is None or trajectory.q_ref is None:
        return None
    from emgpost.orientation import CONVENTION

    o = trajectory.orientation
    return {
        "degree": o.degree,
        "knots": o.knots.tolist(),
        "control_points": o.coef.tolist(),
        "axes": ["roll", "pitch", "yaw"],
        "units": "rad",
        "convention": CONVENTION,
        "reference_quaternion_xyzw": trajectory.q_ref.tolist(),
        "evaluate_with": "scipy.interpolate.BSpline(knots, control_points, degree)(u), u from time_mapping",
    }


@hookimpl
def register_exporters(register: Callable[[Exporter], None]) -> None:
    """Register spline-json and samples-csv."""
    register(SplineJson())
    register(SamplesCsv())
