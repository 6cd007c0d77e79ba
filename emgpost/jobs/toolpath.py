"""The tool path of a joint demonstration on its robot: what the Cartesian programs write and are held to.

A JointState demonstration is fitted in joint space, held to ``--joint-tol``.
With ``--robot`` (or ``--robot-urdf``) the Cartesian program exporters (krl,
rapid, urscript, ``urscript-servoj`` with ``space=pose``, third-party ones on
:class:`emgpost.export.ProgramExporter`) take it too: they get the trajectory
made here, of kind "cartesian", whose path is FK of the fitted, certified
joint path (position and orientation), and whose demonstration is FK of the
demonstrated joint samples. What each such program holds, and its
certificate states (``tool_path`` in it, and a header line):

- **position**: the tool positions of its controller path, as printed, pass
  through every demonstrated sample's tolerance region around FK of that
  sample's demonstrated joints: the job's constraint set (``-c``, cylinder by
  default) with ρ from ``--rho-min``/``--rho-max``, mapped from the sample's σ
  by the job's mapper (ρ_min where σ is unknown), as on a Cartesian
  demonstration;
- **orientation** (unless ``--no-orientation``): the controller's orientation
  along the path, against FK of the demonstrated joints, a box of
  ``--orientation-tol-deg`` on the local roll-pitch-yaw, as on a Cartesian
  demonstration;
- **the robot**: IK of every sample's image on the path, from the fitted
  joints there, is checked for reach, joint limits, singularity and joint
  speed under the time law, as on a Cartesian demonstration;
- **the joint images** (that IK) are compared with the demonstrated joints and
  reported against ``--joint-tol`` (``joint_images``), not held: a Cartesian
  program leaves the joints to the controller's own IK (on a redundant arm
  such as the Panda the elbow is the controller's choice), so the joint
  tolerance is a bound of the joint-space programs (``krl.motion=ptp-axis``,
  ``rapid.motion=absj``, ``urscript-servoj``) only.

The joint fit does not promise the Cartesian tolerances: where FK of the
fitted joints already leaves one, no program can hold it, and the trajectory
is refused with the sample named (tighten ``--joint-tol``, or widen the
Cartesian tolerance).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any, NoReturn, cast

import numpy as np

from emgpost import orientation as ori
from emgpost.engine import kinematics
from emgpost.engine.kinematics import Chain
from emgpost.errors import InputError
from emgpost.export.margins import SampleConstraints
from emgpost.export.paths import local_rpy_near
from emgpost.job import JobOptions
from emgpost.jobs import fitting, robotprog
from emgpost.robots import JointPath
from emgpost.semg.stage import PoseSigma, SigmaReport
from emgpost.spline import BSpline
from emgpost.trajectory import Trajectory
from emgpost.types import ConeBlock, Demonstration, FloatArray, ToleranceProfile

AXES = ("x", "y", "z")


@dataclasses.dataclass(frozen=True, eq=False, slots=True, kw_only=True)
class ToolCurve(BSpline):
    """FK of a joint spline: the tool's position [m] (or local roll-pitch-yaw [rad]) at path parameters u.

    It is not a B-spline of its own: ``knots`` are the joint spline's and ``coef`` is zeros, there only for
    the shape (n_ctrl, 3) a Cartesian path has; the curve is :meth:`__call__`. What needs control points (its
    derivative spline, the design-matrix evaluation, the curvature cost) raises.
    """

    pose: Callable[[FloatArray, int], FloatArray]

    def __call__(self, u: FloatArray, nu: int = 0) -> FloatArray:
        return self.pose(np.clip(np.atleast_1d(np.asarray(u, dtype=np.float64)), 0.0, 1.0), nu)

    def derivative(self, order: int = 1) -> BSpline:
        self._none("a derivative spline")

    def evaluate(self, u: FloatArray, nu: int = 0) -> FloatArray:
        self._none("a design-matrix evaluation")

    def curvature_cost(self) -> float:
        self._none("a curvature cost")

    @staticmethod
    def _none(what: str) -> NoReturn:
        raise TypeError(f"the tool path of a joint demonstration is FK of its joint spline: it has no {what}")


def _sigma(traj: Trajectory) -> PoseSigma:
    """The job's σ at each sample (unknown where it was NaN: the tightest tolerance there)."""
    n = traj.demo.n
    raw = np.full(n, np.nan) if traj.sigma is None else np.asarray(traj.sigma, dtype=np.float64)
    known = np.isfinite(raw)
    report = SigmaReport(
        source="the job's σ",
        unknown_samples=int((~known).sum()),
        unknown_intervals=(),
        notes=(),
        sigma_median=float(np.median(raw[known])) if known.any() else None,
    )
    return PoseSigma(sigma=np.where(known, raw, 1.0), known=known, report=report)


@dataclasses.dataclass(frozen=True, eq=False)
class _Held:
    """The Cartesian tolerance a tool path is held to: tolerance, its rows and the record of what they mean."""

    tolerance: ToleranceProfile
    rows: tuple[ConeBlock, ...]
    record: dict[str, Any]


def _position(cart: Demonstration, u: FloatArray, sig: PoseSigma, opts: JobOptions, host: Any) -> _Held:
    """ρ from --rho-min/--rho-max by σ, in the job's constraint set built on FK of the demonstrated joints."""
    cname = opts.constraints or "cylinder"
    spec = dataclasses.replace(fitting.axes_spec(cart, opts, cname), axis_scale=None)  # --axis-scale is the joints'
    tol = fitting.tolerance_of(sig, spec, opts, host)
    bound = fitting.tolerance_bound(spec, tol, opts, host)
    rows = host.registry.get("constraint", cname).rows(cart, u, tol, spec.constraint_options)
    record = {
        "constraints": cname,
        "option": "--rho-min/--rho-max",
        "rho_min_m": opts.rho_min,
        "rho_max_m": opts.rho_max,
        "mapper": tol.mapper,
        "meaning": bound.description,
        "straight_line_bound_max_m": bound.bound_max,
        "largest_tolerance_used_m": bound.largest_max,
    }
    return _Held(tolerance=tol, rows=tuple(rows.blocks), record=record)


def _orientation(
    cart: Demonstration, rpy: FloatArray, u: FloatArray, sig: PoseSigma, opts: JobOptions, host: Any
) -> _Held:
    """A box of --orientation-tol-deg by σ on the local roll-pitch-yaw of FK of the demonstrated joints."""
    ospec = fitting.orientation_spec(cart, rpy, sig.sigma, opts)
    otol = fitting.tolerance_of(sig, ospec, opts, host)
    rows = host.registry.get("constraint", ospec.constraints).rows(ospec.demo, u, otol, ospec.constraint_options)
    record = {
        "constraints": "box on the local roll-pitch-yaw",
        "option": "--orientation-tol-deg",
        "rho_min_deg": math.degrees(opts.orientation_rho_min),
        "rho_max_deg": math.degrees(opts.orientation_rho_max),
    }
    return _Held(tolerance=otol, rows=tuple(rows.blocks), record=record)


def _refuse_outside(
    chain: Chain, traj: Trajectory, margin: FloatArray, held: _Held, what: str, unit: str
) -> float | None:
    """The smallest margin FK of the fitted joints keeps (None: no sample is constrained); InputError naming the
    first sample it leaves."""
    finite = margin[np.isfinite(margin)]
    if not finite.size or float(finite.min()) >= 0:
        return float(finite.min()) if finite.size else None
    j = int(np.flatnonzero(margin < 0)[0])
    scale, name = (1e3, "mm") if unit == "m" else (180 / math.pi, "°")
    rho = float(held.tolerance.rho[j]) * scale
    raise InputError(
        f"robot {chain.name}: the Cartesian programs write FK of the fitted joint path, and at sample {j} (t = "
        f"{traj.demo.t[j]:.3f} s) it is {-margin[j] * scale:.4g} {name} outside the {what} tolerance ({rho:.4g} {name}) "
        "of FK of the demonstrated joints, so no program can hold it: tighten --joint-tol, or widen "
        + ("--rho-min/--rho-max" if unit == "m" else "--orientation-tol-deg")
    )


def tool_trajectory(
    chain: Chain,
    traj: Trajectory,
    cols: list[int],
    opts: JobOptions,
    host: Any,
    path: JointPath,
    t_law: FloatArray,
) -> Trajectory:
    """The tool-path trajectory of the joint trajectory ``traj`` (its arm joints at columns ``cols``)."""
    demo, u = traj.demo, np.asarray(traj.u)
    q_demo = np.asarray(demo.q)[:, cols]
    q_fit = np.asarray(traj.spline(u))[:, cols]
    p_demo, r_demo, _ = kinematics.fk(chain, q_demo, jacobian=False)
    from scipy.spatial.transform import Rotation  # a robot job's only: not at the import of every job

    quat_demo, _ = ori.make_continuous(Rotation.from_matrix(r_demo).as_quat())
    cart = Demonstration(
        t=demo.t, q=p_demo, axes=AXES, kind="cartesian", quat=quat_demo, sigma=demo.sigma, source=demo.source
    )
    sig = _sigma(traj)
    pos = _position(cart, u, sig, opts, host)
    p_fit = kinematics.fk(chain, q_fit, jacobian=False)[0]
    kept = _refuse_outside(chain, traj, SampleConstraints.of(pos.rows, p_demo).all_margins(p_fit), pos, "position", "m")

    zeros = np.zeros((traj.spline.n_ctrl, 3))
    record: dict[str, Any] = {"position": {**pos.record, "fitted_margin_min_m": kept}, "orientation": None}
    fields: dict[str, Any] = {}
    if opts.orientation:
        fields, record["orientation"] = _orientation_fields(chain, traj, cols, cart, sig, opts, host)
    joint_tol = np.asarray(traj.tolerance.per_axis(demo.dim))[:, cols]
    check = robotprog.program_check(
        chain,
        opts,
        np.asarray(demo.t),
        q_fit,
        bool(opts.orientation),
        t_law,
        robotprog.JointReference(q=q_demo, tolerance=joint_tol),
    )
    record.update(
        {
            "from": f"FK on {chain.name} of the fitted joint path ({', '.join(chain.joints)})",
            "held_against": "FK of the demonstrated joint samples",
            "joint_images": "IK of each image from the fitted joints, reported against --joint-tol, not held: a "
            "Cartesian program leaves the joints to the controller's IK",
        }
    )
    return Trajectory(
        spline=ToolCurve(
            knots=traj.spline.knots, coef=zeros, degree=traj.spline.degree, pose=_positions(chain, traj, cols)
        ),
        t0=traj.t0,
        t1=traj.t1,
        axes=AXES,
        units="m",
        kind="cartesian",
        demo=cart,
        tolerance=pos.tolerance,
        u=u,
        info={
            **traj.info,
            "tolerance_meaning": pos.record["meaning"],
            "straight_line_bound_max_m": pos.record["straight_line_bound_max_m"],
            "largest_tolerance_used_m": pos.record["largest_tolerance_used_m"],
            "tool_path": record,
        },
        law=traj.law,
        constraints=pos.rows,
        safety=opts.safety,
        program_share=traj.program_share,
        sigma=traj.sigma,
        job=traj.job,
        robot=dataclasses.replace(path, check_points=check, cartesian=None),
        **fields,
    )


def _positions(chain: Chain, traj: Trajectory, cols: list[int]) -> Callable[[FloatArray, int], FloatArray]:
    """u -> the tool position FK of the joint spline gives (nu = 0), or its derivative J q'(u) (nu = 1)."""

    def position(uu: FloatArray, nu: int) -> FloatArray:
        q = np.asarray(traj.spline(uu))[:, cols]
        p, _, jac = kinematics.fk(chain, q, jacobian=nu == 1)
        if nu == 0:
            return p
        if nu == 1 and jac is not None:
            return cast(FloatArray, np.einsum("nik,nk->ni", jac[:, :3, :], np.asarray(traj.spline(uu, 1))[:, cols]))
        raise TypeError(f"the tool path of a joint demonstration has no derivative of order {nu} here")

    return position


def _orientation_fields(
    chain: Chain, traj: Trajectory, cols: list[int], cart: Demonstration, sig: PoseSigma, opts: JobOptions, host: Any
) -> tuple[dict[str, Any], dict[str, Any]]:
    """The tool path's orientation (the Trajectory's fields) and its record: the local roll-pitch-yaw of FK of the
    fitted joints, held to --orientation-tol-deg around that of FK of the demonstrated joints."""
    assert cart.quat is not None
    u = np.asarray(traj.u)
    rpy, q_ref, _ = ori.local_rpy(cart.quat, np.asarray(cart.t), str(cart.source or "the input"))
    held = _orientation(cart, rpy, u, sig, opts, host)

    def local(uu: FloatArray, nu: int) -> FloatArray:
        if nu:
            raise TypeError("the tool orientation of a joint demonstration has no derivative here")
        r = kinematics.fk(chain, np.asarray(traj.spline(uu))[:, cols], jacobian=False)[1]
        near = np.column_stack([np.interp(uu, u, rpy[:, i]) for i in range(3)])
        from scipy.spatial.transform import Rotation

        return local_rpy_near(q_ref, Rotation.from_matrix(r).as_quat(), near)

    margin = SampleConstraints.of(held.rows, rpy).all_margins(local(u, 0))
    kept = _refuse_outside(chain, traj, margin, held, "orientation", "rad")
    curve = ToolCurve(
        knots=traj.spline.knots, coef=np.zeros((traj.spline.n_ctrl, 3)), degree=traj.spline.degree, pose=local
    )
    fields = {
        "orientation": curve,
        "q_ref": q_ref,
        "orientation_tolerance": held.tolerance.rho,
        "orientation_target": rpy,
        "orientation_constraints": held.rows,
    }
    return fields, {**held.record, "fitted_margin_min_rad": kept}
