"""From a verified trajectory to a program's points, and the certificate of the written program.

An exporter calls :func:`plan` for its points and blends, writes its file,
parses it back with its own reader into a :class:`~emgpost.export.paths.ProgramPath`
of the numbers as printed, and calls :func:`certify`: every demonstrated
sample is checked against its own exact constraint on that path; a
violation raises :class:`~emgpost.errors.ExportError` (the exporter then
removes what it wrote).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from emgpost import atomic
from emgpost.errors import ExportError
from emgpost.export import files, paths
from emgpost.export.margins import SampleConstraints
from emgpost.export.paths import Certificate, OrientationConstraints, ProgramPath
from emgpost.export.progress import PROGRESS
from emgpost.export.viapoints import ViaPoints, demands, reduce
from emgpost.trajectory import Trajectory
from emgpost.types import ConeBlock, FloatArray

LONG = 100_000  # samples: from here on an export reports its stages
_PLANS: dict[tuple[Any, ...], tuple[Trajectory, ViaPoints]] = {}
_CONSTRAINTS: dict[str, tuple[Trajectory, SampleConstraints | OrientationConstraints | None]] = {}
CERTIFICATE_SUFFIX = ".certificate.json"  # the pipeline reads these into manifest["programs"]["certificates"]
ORIENTATION_SAFETY_SHARE = 1e-3  # the fit shrinks orientation rows by safety x 1e-3 (rad per m)


def _ball_rows(traj: Trajectory) -> tuple[ConeBlock, ...]:
    """Fallback for a trajectory built without its job's rows: a ball of ρ_j (or the tightest box half-width)."""
    rho = np.asarray(traj.tolerance.rho, dtype=np.float64)
    if traj.tolerance.rho_axis is not None:
        rho = np.minimum(rho, np.asarray(traj.tolerance.rho_axis).min(axis=1))
    n, d = traj.demo.q.shape
    inner = np.arange(1, n - 1)
    g = np.zeros((d + 1, d))
    g[1:] = -np.eye(d)
    h = np.zeros((len(inner), d + 1))
    h[:, 0] = rho[inner]
    return (ConeBlock(kind="soc", label="ball", samples=inner, G=np.broadcast_to(g, (len(inner), d + 1, d)), h=h),)


def sample_constraints(traj: Trajectory) -> SampleConstraints:
    """The job's exact position rows against the demonstrated samples (a ball of ρ if the trajectory has none)."""
    hit = _CONSTRAINTS.get("position")
    if hit is not None and hit[0] is traj and isinstance(hit[1], SampleConstraints):
        return hit[1]
    blocks = tuple(getattr(traj, "constraints", ()) or ()) or _ball_rows(traj)
    cons = SampleConstraints.of(blocks, np.asarray(traj.demo.q, dtype=np.float64))
    _CONSTRAINTS["position"] = (traj, cons)  # one trajectory at a time: its exporters share it
    return cons


def orientation_constraints(traj: Trajectory) -> OrientationConstraints | None:
    """The fitted orientation's exact rows against the demonstration's local RPY, if there are any."""
    hit = _CONSTRAINTS.get("orientation")
    if hit is not None and hit[0] is traj and not isinstance(hit[1], SampleConstraints):
        return hit[1]
    blocks = tuple(getattr(traj, "orientation_constraints", ()) or ())
    target = getattr(traj, "orientation_target", None)
    ocons = None
    if blocks and target is not None and traj.q_ref is not None:
        ocons = OrientationConstraints(
            constraints=SampleConstraints.of(blocks, np.asarray(target)), q_ref=np.asarray(traj.q_ref)
        )
    _CONSTRAINTS["orientation"] = (traj, ocons)  # the plan and the certificate of one trajectory share them
    return ocons


def say(n: int, text: str) -> None:
    """Report a stage of a long export (``n`` samples) to whoever listens (``PROGRESS``)."""
    cb = PROGRESS.get()
    if cb is not None and n >= LONG:
        cb(text)


def safety(traj: Trajectory) -> float:
    """The fit's safety distance [units of q]."""
    return float(getattr(traj, "safety", 0.0) or 0.0)


def resolution_bound(step: float, dim: int) -> float:
    """Largest distance a point moves when each of ``dim`` coordinates is rounded to ``step``."""
    return 0.5 * step * math.sqrt(dim) + 1e-12


def plan(
    traj: Trajectory,
    *,
    model: str,
    chord_share: float,
    blend_cap: float | None,
    resolution: float,
    quat: FloatArray | None = None,
    orientation_resolution: float = 5e-6,
) -> ViaPoints:
    """Points and blends (or SPLINE blocks) for ``model`` ("blended-lines" or "interpolating").

    ``resolution`` is the position step the program prints [m]; ``quat`` the
    orientation printed at each sample (x y z w), checked against the fitted
    orientation's rows when the trajectory has them.
    """
    key = (
        model,
        chord_share,
        blend_cap,
        resolution,
        orientation_resolution,
        None if quat is None else hashlib.sha1(np.ascontiguousarray(quat, dtype=np.float64).tobytes()).hexdigest(),
    )
    hit = _PLANS.get(key)
    if hit is not None and hit[0] is traj:
        return hit[1]
    pos = np.asarray(traj.spline(traj.u), dtype=np.float64)
    cons = sample_constraints(traj)
    ocons = orientation_constraints(traj) if quat is not None else None
    dm = demands(
        pos,
        np.asarray(traj.u),
        cons,
        safety=safety(traj),
        resolution=resolution_bound(resolution, pos.shape[1]),
        chord_share=chord_share,
        quat=quat,
        ocons=ocons,
        orientation_safety=safety(traj) * ORIENTATION_SAFETY_SHARE,
        orientation_resolution=orientation_resolution,
        grid=resolution,
    )
    n = pos.shape[0]
    say(n, f"choosing {model} via points for {n} samples")
    vp = reduce(dm, model=model, blend_cap=blend_cap)
    say(n, f"{vp.kept} via points")
    if len(_PLANS) >= 8 or any(t is not traj for t, _ in _PLANS.values()):
        _PLANS.clear()  # one job's trajectory at a time: krl, rapid and urscript of one job share their plans
    _PLANS[key] = (traj, vp)
    return vp


def certify(
    traj: Trajectory,
    path: ProgramPath,
    *,
    exporter: str,
    files: tuple[str, ...],
    assumptions: str,
    check_orientation: bool = True,
    extra: dict[str, Any] | None = None,
) -> Certificate:
    """Check every demonstrated sample on ``path`` (the numbers as printed); raise ExportError on a violation."""
    cons = sample_constraints(traj)
    ocons = orientation_constraints(traj) if check_orientation and path.quat is not None else None
    pos = np.asarray(traj.spline(traj.u), dtype=np.float64)
    say(cons.n, f"checking every demonstrated sample on the written program ({path.kept} points, {path.model})")
    chk = paths.check(path, cons, pos, np.asarray(traj.u), ocons)
    finite = np.isfinite(chk.position)
    worst_j = int(np.flatnonzero(finite)[np.argmin(chk.position[finite])]) if finite.any() else 0
    t = np.asarray(traj.demo.t)
    cert = Certificate(
        exporter=exporter,
        files=files,
        model=path.model,
        assumptions=assumptions,
        points_kept=path.kept,
        samples_checked=cons.n,
        worst_margin_m=chk.worst if finite.any() else 0.0,
        worst_sample=worst_j,
        worst_t=float(t[worst_j]),
        worst_orientation_margin_rad=chk.worst_orientation,
        passed=chk.passed,
        extra={"safety": safety(traj), **(extra or {}), **_tool_path(traj), **_robot_check(traj, path, pos, exporter)},
    )
    if not chk.passed:
        unit = "mm" if traj.kind == "cartesian" else "mrad"
        if chk.worst < 0:
            where = (
                f"sample {worst_j} (t = {t[worst_j]:.3f} s) lies {-chk.worst * 1e3:.4f} {unit} outside its tolerance"
            )
        else:
            o = chk.orientation
            assert o is not None
            k = int(np.nanargmin(np.where(np.isfinite(o), o, np.nan)))
            where = (
                f"the orientation at sample {k} (t = {t[k]:.3f} s) is {np.degrees(-o[k]):.4f} deg outside its tolerance"
            )
        fix = (
            "tighten --joint-tol (FK of the joint fit leaves the program what it keeps of the Cartesian tolerance)"
            if "tool_path" in traj.info
            else "give the program more of the tolerance (--program-share, e.g. 0.2)"
        )
        raise ExportError(
            f"{exporter}: the program as written leaves the demonstration's tolerance ({path.model} path model): {where}; "
            f"no file was kept. {fix[0].upper()}{fix[1:]} or use approximation=none"
        )
    return cert


def _tool_path(traj: Trajectory) -> dict[str, Any]:
    """On a joint demonstration's tool path (--robot): what the program's path was held to, as {"tool_path": ...}."""
    record = traj.info.get("tool_path")
    return {"tool_path": record} if isinstance(record, dict) else {}


def _robot_check(traj: Trajectory, path: ProgramPath, pos: FloatArray, exporter: str) -> dict[str, Any]:
    """With a robot (--robot): the IK of every sample's image on the program's path, as {"robot": figures}."""
    robot = getattr(traj, "robot", None)
    if robot is None or robot.check_points is None or traj.kind != "cartesian":
        return {}
    image, quat = paths.images(path, pos, np.asarray(traj.u))
    say(len(image), f"robot {robot.robot}: inverse kinematics of the program's {len(image)} sample images")
    return {"robot": robot.check_points(image, quat, exporter)}


def write_certified(
    traj: Trajectory,
    out_dir: Path,
    texts: Mapping[str, str],
    who: str,
    name: str,
    *,
    parse: Callable[[Mapping[str, str]], ProgramPath],
    assumptions: str,
    extra: Mapping[str, Any] | None = None,
    check_orientation: bool = True,
) -> list[Path]:
    """Write the program files, read them back, rebuild the path from the numbers as printed and check every sample.

    A violation removes the files and raises ExportError. The certificate is
    written beside the program as ``<name>.<exporter>.certificate.json``.
    """
    cert_name = f"{name}.{who}{CERTIFICATE_SUFFIX}"
    files.check_free(out_dir, list(texts), who)
    files.check_free(out_dir, [cert_name], who)
    written = files.write_all(out_dir, texts, who)
    try:
        back = {p.name: p.read_bytes().decode("utf-8") for p in written}
        path = parse(back)
        cert: Certificate = certify(
            traj,
            path,
            exporter=who,
            files=tuple(p.name for p in written),
            assumptions=assumptions,
            check_orientation=check_orientation,
            extra=dict(extra or {}),
        )
        doc = cert.as_dict()
        atomic.write_text(out_dir / cert_name, json.dumps(doc, indent=1) + "\n")
    except BaseException:
        for p in written:
            with contextlib.suppress(OSError):
                p.unlink()
        raise
    return [*written, out_dir / cert_name]
