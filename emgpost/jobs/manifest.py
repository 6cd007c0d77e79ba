"""manifest.json: what went in, what was chosen, what came out, and how it was checked.

The one place that turns a job's typed results (``emgpost.results``) into the manifest's JSON
(``document``, then ``finish`` once the exporters have run). The schema is
``schemas/manifest.schema.json`` (package data); tests validate every manifest they
produce against it.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import json
import math
import platform
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from emgpost.export import escape
from emgpost.job import DEFAULT_SMOOTHING, SMOOTHING_FORMULA, JobOptions
from emgpost.jobs import entrypoints
from emgpost.results import (
    Fit,
    InputSummary,
    Metrics,
    ProblemResult,
    Search,
    Smoothing,
    Timings,
    Verification,
)

if TYPE_CHECKING:
    from emgpost.bounds import ToleranceBound
    from emgpost.trajectory import TimeLaw
    from emgpost.types import ToleranceProfile

SCHEMA_ID = "https://emgpost.dev/schemas/manifest/1"
DEPENDENCIES = ("numpy", "scipy", "clarabel", "piqp", "proxsuite", "pluggy", "click")


def sha256_of(path: Path) -> str:
    """Hex sha256 of a file, or of every file of a directory in sorted order."""
    h = hashlib.sha256()
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    for f in files:
        if path.is_dir():
            h.update(str(f.relative_to(path)).encode() + b"\0")
        with f.open("rb") as fh:
            for chunk in iter(lambda: fh.read(1 << 20), b""):
                h.update(chunk)
    return h.hexdigest()


def version_of(dist: str) -> str | None:
    """Installed version of a distribution, or None."""
    try:
        # entrypoints reads the metadata folders without importing importlib.metadata (15-25 ms of every job)
        return entrypoints.version(dist)
    except ModuleNotFoundError:  # importlib.metadata.PackageNotFoundError, its subclass
        return None


def environment() -> dict[str, Any]:
    """emgpost, Python and dependency versions (the job adds ``search_fit_loop`` once it has searched)."""
    return {
        "emgpost": version_of("emgpost") or "unknown",
        "python": platform.python_version(),
        "platform": platform.platform(),
        "dependencies": {d: version_of(d) for d in DEPENDENCIES},
    }


def written_by_emgpost(folder: Path) -> bool:
    """A folder emgpost wrote holds its manifest (and only emgpost writes that schema id)."""
    import json

    try:
        doc = json.loads((Path(folder) / "manifest.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return isinstance(doc, dict) and doc.get("$schema") == SCHEMA_ID


def margin_text(value: float | None, kind: str | None) -> str:
    """A worst margin as people read it: mm for Cartesian demonstrations, mrad for joint ones (whose q are radians)."""
    if value is None:
        return "-"
    return f"{value * 1e3:.4f} mrad" if kind in ("joint", "orientation") else f"{value * 1e3:.4f} mm"


# --------------------------------------------------------------------------- from the typed results


def verification(v: Verification) -> dict[str, Any]:
    """The manifest's ``verification`` (the per-sample margins stay out: one float per sample and block)."""
    return {
        "method": v.method,
        "samples_checked": v.samples_checked,
        "passed": v.passed,
        "worst_margin": v.worst_margin,
        "worst_by_constraint": {
            label: {"margin": w.margin, "sample": w.sample, "t": w.t} for label, w in v.worst.items()
        },
        "endpoint_error": v.endpoint_error,
        "max_error_norm": v.max_error,
    }


def search(s: Search) -> dict[str, Any]:
    """The manifest's ``search``; a singular N's margin is written ``"singular"`` (JSON has no inf)."""
    return {
        "method": s.method,
        "N": s.N,
        "minimal": s.minimal,
        "control_points": s.N + 1,
        "n_start": s.n_start,
        "solves": s.solves,
        "coarse_solves": s.coarse_solves,
        "seconds": s.seconds,
        "tried": [[n, m if math.isfinite(m) else "singular"] for n, m in s.tried],
    }


def solver(f: Fit) -> dict[str, Any]:
    """The manifest's ``solver``."""
    return {
        "name": f.solver,
        "capabilities": {"cones": sorted(f.solver_cones), "warm_start": f.warm_start},
        "plugin": f.solver_plugin,
        "status": f.status,
        "status_text": f.status_text,
        "iterations": f.iterations,
        "solve_time_s": f.solve_time,
        "warm_started": f.warm_started,
        "constraint_rows": f.constraint_rows,
        "strategy": f.strategy,
        "rounds": [dict(r) for r in f.rounds],
        "approximation": list(f.approximations),
        "cones": f.cones,
        "cone_handling": f.cone_handling,
        "notes": list(f.notes),
    }


def cost(f: Fit) -> dict[str, Any]:
    """The manifest's ``cost``: J1, J2, J and λ of the constrained fit, and of the least-squares and smoothing fits."""
    return {"J1": f.J1, "J2": f.J2, "J": f.J, "lambda": f.lam, **f.baseline}


def summary(p: ProblemResult) -> dict[str, Any]:
    """A fitted problem in one mapping (the manifest's ``orientation``)."""
    return {
        "N": p.search.N,
        "search_solves": p.search.solves,
        "solver": p.fit.solver,
        "status": p.fit.status,
        "iterations": p.fit.iterations,
        "J1": p.fit.J1,
        "J2": p.fit.J2,
        "verification": verification(p.verification),
        "approximation": list(p.fit.approximations),
        "cone_handling": p.fit.cone_handling,
    }


def metrics(m: Metrics) -> dict[str, Any]:
    """The manifest's ``metrics``."""
    return {
        "units": m.units,
        "sampled_at_hz": m.rate,
        "before": dict(m.before),
        "after": dict(m.after),
        "change": dict(m.change),
    }


def _input_section(inp: InputSummary, reader_notes: Mapping[str, Any]) -> dict[str, Any]:
    return {
        "path": str(inp.path),
        "name": inp.name,
        "sha256": inp.sha256,
        "reader": inp.reader,
        "samples": inp.samples,
        "duration_s": inp.duration,
        "axes": list(inp.axes),
        "kind": inp.kind,
        "reader_notes": jsonable(reader_notes),
        **({"clock": jsonable(reader_notes["clock"])} if isinstance(reader_notes.get("clock"), Mapping) else {}),
    }


def _smoothing_section(smoothing: Smoothing) -> dict[str, Any]:
    return {
        "lambda": smoothing.lam,
        "mu_s4": smoothing.mu,
        "source": smoothing.source,
        "default_mu_s4": DEFAULT_SMOOTHING,
        "conversion": SMOOTHING_FORMULA,
        "weight_sum": smoothing.weight_sum,
        "duration_s": smoothing.duration,
    }


def _tolerance_section(
    tolerance: ToleranceProfile, tolerance_units: Mapping[str, Any], bound: ToleranceBound, options: JobOptions
) -> dict[str, Any]:
    return {
        "notes": list(tolerance.notes),
        "mapper": tolerance.mapper,
        **tolerance_units,  # ρ_min / ρ_max as used, in their unit (m, or rad for joints)
        "rho_used_min": float(tolerance.rho.min()),
        "rho_used_max": float(tolerance.rho.max()),
        "rho_median": float(np.median(tolerance.rho)),
        **bound.as_dict(),
        "allow_loosen": options.allow_loosen,
    }


def document(
    *,
    inp: InputSummary,
    reader_notes: Mapping[str, Any],
    options: JobOptions,
    smoothing: Smoothing,
    stiffness: Mapping[str, Any],
    tolerance: ToleranceProfile,
    tolerance_units: Mapping[str, Any],
    bound: ToleranceBound,
    position: ProblemResult,
    orientation: ProblemResult | None,
    orientation_info: Mapping[str, Any],
    program_share: float,
    time_law: TimeLaw,
    duration: float,
    results: Metrics,
    timings: Timings,
    env: Mapping[str, Any],
) -> dict[str, Any]:
    """The manifest of a job whose outputs are still to be written (``finish`` adds them)."""
    c = position.constraints
    ori: dict[str, Any] = dict(orientation_info)
    if orientation is not None:
        ori = {"fitted": True, **orientation_info, **summary(orientation)}
    return {
        "$schema": SCHEMA_ID,
        "emgpost_version": version_of("emgpost") or "unknown",
        "created_unix": time.time(),
        "input": _input_section(inp, reader_notes),
        # report is batch's and watch's, recorded beside their outputs
        "options": jsonable({k: v for k, v in dataclasses.asdict(options).items() if k != "report"}),
        "smoothing": _smoothing_section(smoothing),
        "stiffness": stiffness,
        "tolerance": _tolerance_section(tolerance, tolerance_units, bound, options),
        "constraints": {
            "set": c.name,
            "cones": sorted(c.cones),
            "rows_per_block": dict(c.rows_per_block),
            "notes": list(c.notes),
            "meta": jsonable(c.meta),
            "safety_shrink": c.safety,
        },
        "search": search(position.search),
        "solver": solver(position.fit),
        "cost": cost(position.fit),
        "verification": verification(position.verification),
        "programs": {
            "program_share": program_share,
            "fit_tolerance_scale": 1.0 - program_share,
            "rule": "every program's controller path, re-read from the written file, keeps every demonstrated sample "
            "inside its own constraint; the fit was held to (1 - program_share) of each tolerance",
            "certificates": {},
        },
        "orientation": ori,
        "time_law": {"name": time_law.name, "duration_s": duration, **jsonable(time_law.info)},
        "metrics": metrics(results),
        "timing_s": dict(timings.stages),
        "environment": env,
        "outputs": [],
    }


def with_certificates(doc: Mapping[str, Any], certificates: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    """A copy of ``doc`` with the program certificates so far (what an exporter reading the job sees)."""
    out = copy.deepcopy(dict(doc))
    out["programs"]["certificates"] = copy.deepcopy(dict(certificates))
    return out


def finish(
    doc: dict[str, Any],
    certificates: Mapping[str, Mapping[str, Any]],
    outputs: Sequence[Mapping[str, Any]],
    export_seconds: float,
) -> dict[str, Any]:
    """Add what the exporters did to ``doc`` (in place) and return it: certificates, outputs, the export timing and the total."""
    doc["programs"]["certificates"] = dict(certificates)
    doc["outputs"] = [dict(o) for o in outputs]
    doc["timing_s"]["export"] = export_seconds
    doc["timing_s"]["total"] = sum(doc["timing_s"].values())
    return doc


def dumps(doc: Mapping[str, Any]) -> str:
    """manifest.json's text."""
    return json.dumps(escape.cut_strings(doc), indent=1, default=_default) + "\n"  # no 100 MB frame id


def _default(obj: Any) -> Any:
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating):
        return float(obj)
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    return str(obj)  # paths, and anything else a reader put in its notes


def jsonable(obj: Any) -> Any:
    """``obj`` as plain JSON values (numpy numbers and arrays, paths converted)."""
    return json.loads(json.dumps(obj, default=_default))
