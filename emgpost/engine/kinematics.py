"""A robot's arm chain from its URDF with Pinocchio, and FK / Jacobians evaluated over many samples at once.

Pinocchio parses the URDF and builds the model (``pin.buildModelFromUrdf``);
the joints that do not move the tool (a gripper's fingers, another arm) are
locked at their neutral value (``pin.buildReducedModel``), so the chain is
the tool frame's support only. FK and the Jacobian of thousands of samples
are then evaluated here in numpy from the reduced model's own joint
placements and axes: a Python loop over Pinocchio's per-configuration calls
costs about 20 µs a sample, the vectorised form about 1 µs; a test holds
the two to 1e-12. Pinocchio is imported only when a robot is loaded
(``import pinocchio`` takes 0.2 s).
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import numpy as np

from emgpost.errors import InputError
from emgpost.robots import MISSING_EXTRA, RobotDescription, did_you_mean
from emgpost.types import FloatArray

_AXES = {"X": (1.0, 0.0, 0.0), "Y": (0.0, 1.0, 0.0), "Z": (0.0, 0.0, 1.0)}


def pinocchio() -> Any:
    """The pinocchio module, or InputError (exit 2) with the one line that says how to install it."""
    try:
        import pinocchio as pin
    except ImportError:
        raise InputError(MISSING_EXTRA) from None
    return pin


@dataclass(frozen=True, slots=True, eq=False)
class Chain:
    """The serial chain from the base frame to the tool frame, limits included (SI: rad, m, s)."""

    name: str
    urdf: Path
    sha256: str
    tool_frame: str
    base_frame: str | None
    joints: tuple[str, ...]
    prismatic: FloatArray  # (k,) bool
    placement: FloatArray  # (k, 4, 4) each joint's placement in its parent joint's frame
    axis: FloatArray  # (k, 3) each joint's axis in its own frame
    tool: FloatArray  # (4, 4) the tool frame in the last joint's frame
    base: FloatArray  # (4, 4) the demonstration's frame in the chain's root frame (--robot-base and the base frame)
    lower: FloatArray
    upper: FloatArray
    vmax: FloatArray
    amax: FloatArray | None
    home: FloatArray
    model: Any  # the reduced pinocchio.Model
    frame_id: int  # the tool frame in ``model``

    @property
    def dof(self) -> int:
        return len(self.joints)

    @property
    def units(self) -> tuple[str, ...]:
        return tuple("m" if p else "rad" for p in self.prismatic)


def rpy_matrix(r: float, p: float, y: float) -> FloatArray:
    """URDF's fixed-axis roll-pitch-yaw: R = Rz(y) Ry(p) Rx(r)."""
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def placement_of(xyzrpy: tuple[float, ...] | None) -> FloatArray:
    """4x4 from x, y, z [m] and optional roll, pitch, yaw [rad]."""
    m = np.eye(4)
    if xyzrpy:
        v = [float(a) for a in xyzrpy] + [0.0] * (6 - len(xyzrpy))
        m[:3, :3] = rpy_matrix(v[3], v[4], v[5])
        m[:3, 3] = v[:3]
    return m


def _homogeneous(se3: Any) -> FloatArray:
    return np.asarray(se3.homogeneous, dtype=np.float64).copy()


def load(
    desc: RobotDescription,
    *,
    base: tuple[float, ...] | None = None,
    vmax: tuple[float, ...] | None = None,
    amax: tuple[float, ...] | None = None,
) -> Chain:
    """The chain of ``desc``: InputError naming the file for a URDF that does not parse, a missing frame, no limits.

    ``vmax`` / ``amax`` (one value, or one per joint) can only lower the URDF's and the maker's limits.
    """
    pin = pinocchio()
    path = Path(desc.urdf)
    raw, full = _parse(pin, path)
    model = _tool_chain(pin, full, desc, path)
    fid = model.getFrameId(desc.tool_frame)
    root = _root(model, desc, path, [f.name for f in full.frames])
    names, pris, axes, places = _serial_joints(model, path)
    lo, hi, vel = _position_and_speed_limits(model, names, path)
    k = len(names)
    acc = None if desc.amax is None else np.asarray(desc.amax, dtype=np.float64)
    if acc is not None and acc.shape != (k,):
        raise InputError(f"robot {desc.name!r}: {len(acc)} acceleration limits for {k} joints")
    vel = _lowered(vel, vmax, "--joint-vmax", names)
    if amax is not None:
        acc = _lowered(acc if acc is not None else np.full(k, np.inf), amax, "--joint-amax", names)
    home = np.zeros(k) if desc.home is None else np.asarray(desc.home, dtype=np.float64)
    if home.shape != (k,):
        raise InputError(f"robot {desc.name!r}: a home of {len(home)} values for {k} joints")
    home = np.clip(home, lo, hi)
    frame = model.frames[fid]
    if int(frame.parentJoint) != k:
        raise InputError(f"{path}: the tool frame {desc.tool_frame!r} is not at the end of its chain")
    return Chain(
        name=desc.name,
        urdf=path,
        sha256=hashlib.sha256(raw).hexdigest(),
        tool_frame=desc.tool_frame,
        base_frame=desc.base_frame,
        joints=tuple(names),
        prismatic=np.asarray(pris, dtype=bool),
        placement=np.asarray(places),
        axis=np.asarray(axes, dtype=np.float64),
        tool=_homogeneous(frame.placement),
        base=root @ placement_of(base),
        lower=lo,
        upper=hi,
        vmax=vel,
        amax=acc,
        home=home,
        model=model,
        frame_id=int(fid),
    )


def _parse(pin: Any, path: Path) -> tuple[bytes, Any]:
    """The URDF's bytes (for its hash) and Pinocchio's full model of it."""
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise InputError(f"{path}: cannot read the URDF: {exc.strerror or exc}; give an existing file") from None
    try:
        return raw, pin.buildModelFromUrdf(str(path))
    except (ValueError, RuntimeError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise InputError(f"{path}: not a URDF Pinocchio can parse ({first}); give a valid URDF file") from None


def _tool_chain(pin: Any, full: Any, desc: RobotDescription, path: Path) -> Any:
    """The model reduced to the joints that move the tool frame (the others locked at neutral)."""
    if not full.existFrame(desc.tool_frame):
        raise InputError(
            f"{path}: no frame {desc.tool_frame!r} in the URDF"
            f"{did_you_mean(desc.tool_frame, [f.name for f in full.frames])}; name one of its links with --tool-frame"
        )
    parent = int(full.frames[full.getFrameId(desc.tool_frame)].parentJoint)
    support = [int(j) for j in full.supports[parent] if int(j) != 0]
    if not support:
        raise InputError(f"{path}: the tool frame {desc.tool_frame!r} is fixed to the root: no joint moves it")
    locked = [j for j in range(1, full.njoints) if j not in support]
    return pin.buildReducedModel(full, locked, pin.neutral(full)) if locked else full


def _root(model: Any, desc: RobotDescription, path: Path, frames: list[str]) -> FloatArray:
    """The base frame's placement in the chain's root frame (identity without --base-frame)."""
    if not desc.base_frame:
        return np.eye(4)
    if not model.existFrame(desc.base_frame):
        raise InputError(
            f"{path}: no frame {desc.base_frame!r} in the URDF{did_you_mean(desc.base_frame, frames)}; "
            "name one of its links with --base-frame"
        )
    bf = model.frames[model.getFrameId(desc.base_frame)]
    if int(bf.parentJoint) != 0:
        raise InputError(
            f"{path}: the base frame {desc.base_frame!r} moves with joint {model.names[int(bf.parentJoint)]!r}; "
            "name a fixed link with --base-frame"
        )
    return _homogeneous(bf.placement)


def _serial_joints(model: Any, path: Path) -> tuple[list[str], list[bool], list[tuple[float, ...]], list[FloatArray]]:
    """Each joint's name, whether it is prismatic, its axis and placement; InputError for anything not serial 1-DOF."""
    names, pris, axes, places = [], [], [], []
    for j in range(1, model.njoints):
        jm = model.joints[j]
        short = jm.shortname()
        name = str(model.names[j])
        if int(model.parents[j]) != j - 1:
            raise InputError(f"{path}: joint {name!r} does not follow the one before it; emgpost takes serial arms")
        if jm.nq != 1 or jm.nv != 1:
            raise InputError(
                f"{path}: joint {name!r} has no limits ({short}: a continuous or multi-axis joint); a robot "
                'certificate needs revolute or prismatic joints with <limit lower="..." upper="..." velocity="..."/>'
            )
        kind = short.removeprefix("JointModel")
        axis: tuple[float, ...]
        if kind in ("RX", "RY", "RZ", "PX", "PY", "PZ"):
            axis = _AXES[kind[1]]
        elif kind in ("RevoluteUnaligned", "PrismaticUnaligned"):
            axis = tuple(float(a) for a in np.asarray(jm.axis).ravel())
        else:
            raise InputError(f"{path}: joint {name!r} is a {short}; emgpost takes revolute and prismatic joints")
        names.append(name)
        pris.append(kind.startswith("P"))
        axes.append(axis)
        places.append(_homogeneous(model.jointPlacements[j]))
    return names, pris, axes, places


def _position_and_speed_limits(model: Any, names: list[str], path: Path) -> tuple[FloatArray, FloatArray, FloatArray]:
    """lower, upper, velocity limit of every joint: InputError naming a joint without all three."""
    lo = np.asarray(model.lowerPositionLimit, dtype=np.float64)
    hi = np.asarray(model.upperPositionLimit, dtype=np.float64)
    vel = np.asarray(model.velocityLimit, dtype=np.float64)
    for i, name in enumerate(names):
        if not (np.isfinite(lo[i]) and np.isfinite(hi[i]) and lo[i] < hi[i] and np.isfinite(vel[i]) and vel[i] > 0):
            raise InputError(
                f"{path}: joint {name!r} has no limits (lower {lo[i]:g}, upper {hi[i]:g}, velocity {vel[i]:g}); "
                'a robot certificate needs them: add <limit lower="..." upper="..." velocity="..."/> to the joint'
            )
    return lo, hi, vel


def _lowered(limit: FloatArray, given: tuple[float, ...] | None, flag: str, names: list[str]) -> FloatArray:
    """The smaller of the model's limit and the user's, which may never raise it."""
    if not given:
        return limit
    g = np.asarray(given, dtype=np.float64)
    if g.size == 1:
        g = np.full(len(names), float(g[0]))
    if g.shape != limit.shape:
        raise InputError(
            f"{flag}: give one value or {len(names)} (one per joint: {', '.join(names)}), got {len(given)}"
        )
    return np.minimum(limit, g)


def _rot(axis: FloatArray, angle: FloatArray) -> FloatArray:
    """(n, 3, 3) rotations about one unit ``axis`` by ``angle`` (Rodrigues)."""
    x, y, z = axis
    k = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    s, c = np.sin(angle)[:, None, None], np.cos(angle)[:, None, None]
    return cast(FloatArray, np.eye(3) + s * k + (1.0 - c) * (k @ k))


Cols = list[FloatArray]  # a batch of rotations as its three columns, each (n, 3) and contiguous

ZERO = 1e-15  # a placement entry this small is cos(π/2) rounding: its product is left out (it moves nothing by 1e-15)


def _mix(cols: Cols, w: FloatArray) -> FloatArray:
    """cols @ w for a fixed 3-vector ``w``: each point's rotation times w, (n, 3)."""
    out: FloatArray | None = None
    for c, x in zip(cols, w, strict=True):
        if abs(x) > ZERO:
            out = c * x if out is None else out + c * x
    return np.zeros_like(cols[0]) if out is None else out


def _turn(cols: Cols, axis: FloatArray, angle: FloatArray) -> Cols:
    """The columns of ``R @ Rot(axis, angle)``: two columns mixed for a coordinate axis, else Rodrigues."""
    hot = np.flatnonzero(np.abs(axis) > ZERO)
    c = np.cos(angle)[:, None]
    if hot.size == 1:
        k = int(hot[0])
        a, b = (k + 1) % 3, (k + 2) % 3  # R_k(θ) turns column a towards b
        s = np.sin(angle)[:, None] * np.sign(axis[k])
        out = list(cols)
        out[a] = c * cols[a] + s * cols[b]
        out[b] = c * cols[b] - s * cols[a]
        return out
    rot = _rot(axis, angle)  # (n, 3, 3)
    return [sum(cols[i] * rot[:, i, j : j + 1] for i in range(3)) for j in range(3)]  # type: ignore[misc]


def fk(chain: Chain, q: FloatArray, *, jacobian: bool = True) -> tuple[FloatArray, FloatArray, FloatArray | None]:
    """Tool position (n, 3), rotation (n, 3, 3) and Jacobian (n, 6, k) in the demonstration's frame.

    The Jacobian is Pinocchio's LOCAL_WORLD_ALIGNED one (linear velocity of the tool point, then angular
    velocity, both in the demonstration's frame), so that tool velocity = J q̇. The rotations are carried
    as three (n, 3) columns: every product is then a contiguous multiply-add over the points, about 4x
    faster than numpy's batched 3x3 matmul.
    """
    q = np.atleast_2d(np.asarray(q, dtype=np.float64))
    n = q.shape[0]
    inv = np.linalg.inv(chain.base)
    cols: Cols = [np.broadcast_to(inv[:3, j], (n, 3)) for j in range(3)]
    p = np.broadcast_to(inv[:3, 3], (n, 3))
    zs, ps = [], []
    for i in range(chain.dof):
        m = chain.placement[i]
        p = p + _mix(cols, m[:3, 3])
        cols = [_mix(cols, m[:3, j]) for j in range(3)]
        a = chain.axis[i]
        z = _mix(cols, a)
        zs.append(z)
        if chain.prismatic[i]:
            p = p + z * q[:, i : i + 1]
        else:
            cols = _turn(cols, a, q[:, i])
        ps.append(p)
    tool_p = p + _mix(cols, chain.tool[:3, 3])
    tool_r = np.stack([_mix(cols, chain.tool[:3, j]) for j in range(3)], axis=2)
    if not jacobian:
        return tool_p, tool_r, None
    jac = np.zeros((n, 6, chain.dof))
    for i in range(chain.dof):
        if chain.prismatic[i]:
            jac[:, :3, i] = zs[i]
        else:
            jac[:, :3, i] = np.cross(zs[i], tool_p - ps[i])
            jac[:, 3:, i] = zs[i]
    return tool_p, tool_r, jac


def fk_pinocchio(chain: Chain, q: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The same figures from Pinocchio's own calls, one configuration at a time (the reference of the tests)."""
    pin = pinocchio()
    data = chain.model.createData()
    inv = np.linalg.inv(chain.base)
    out_p, out_r, out_j = [], [], []
    for qi in np.atleast_2d(q):
        jac = pin.computeFrameJacobian(chain.model, data, qi, chain.frame_id, pin.LOCAL_WORLD_ALIGNED)
        pin.updateFramePlacement(chain.model, data, chain.frame_id)
        m = _homogeneous(data.oMf[chain.frame_id])
        out_p.append(inv[:3, :3] @ m[:3, 3] + inv[:3, 3])
        out_r.append(inv[:3, :3] @ m[:3, :3])
        j = np.asarray(jac, dtype=np.float64)
        out_j.append(np.vstack([inv[:3, :3] @ j[:3], inv[:3, :3] @ j[3:]]))
    return np.asarray(out_p), np.asarray(out_r), np.asarray(out_j)


def rotvec(r: FloatArray) -> FloatArray:
    """(n, 3) rotation vectors of (n, 3, 3) rotations (the log map), accurate near 0 and π."""
    tr = np.clip((np.trace(r, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    ang = np.arccos(tr)
    w = np.stack([r[:, 2, 1] - r[:, 1, 2], r[:, 0, 2] - r[:, 2, 0], r[:, 1, 0] - r[:, 0, 1]], axis=1)
    s = np.sin(ang)
    small = s < 1e-6
    scale = np.where(small, 0.5 + ang * ang / 12.0, ang / (2.0 * np.where(small, 1.0, s)))
    out = w * scale[:, None]
    near_pi = small & (ang > 1.0)
    if near_pi.any():  # sin θ ≈ 0 at θ ≈ π: the axis from the symmetric part
        for i in np.flatnonzero(near_pi):
            b = (r[i] + np.eye(3)) / 2.0
            axis = b[:, int(np.argmax(np.diag(b)))]
            axis = axis / np.linalg.norm(axis)
            out[i] = axis * ang[i]
    return cast(FloatArray, out)


def quat_matrix(quat: FloatArray) -> FloatArray:
    """(n, 3, 3) rotations of (n, 4) unit quaternions (x, y, z, w)."""
    x, y, z, w = (quat[:, i] for i in range(4))
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], axis=1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], axis=1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], axis=1),
        ],
        axis=1,
    )
