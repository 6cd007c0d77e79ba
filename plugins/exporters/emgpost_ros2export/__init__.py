"""ROS 2 exporters: ``ros2-mcap`` (rosbag2 directory, MCAP storage) and ``ros2-bag`` (sqlite3 storage).

The fitted trajectory as time series on the demonstration's own clock, sampled
at ``rate`` Hz (default: the demonstration's mean rate), so PlotJuggler,
Foxglove and ``ros2 bag play`` show it over time:

Cartesian demonstration (3-D, or 2-D with z = 0):

- ``/emgpost/pose``: ``geometry_msgs/msg/PoseStamped`` per sample, position in
  metres; orientation the fitted orientation where there is one, else the
  demonstration's quaternion at the nearest sample, else (position only)
  tool-down for 3-D and identity for 2-D (option ``orientation`` as in
  :mod:`emgpost.export.robot`).
- ``/emgpost/twist``: ``geometry_msgs/msg/TwistStamped``, linear velocity
  (m/s); angular velocity (rad/s, in the frame of the header) from the fitted
  orientation, **zero when no orientation was fitted**.
- ``/emgpost/accel``: ``geometry_msgs/msg/AccelStamped``, linear (m/s²) and
  angular (rad/s², zero likewise) acceleration.
- ``/emgpost/path``: ``nav_msgs/msg/Path`` once, at the first stamp: the
  poses of ``/emgpost/pose``, all of them.

Joint demonstration:

- ``/emgpost/joint_states``: ``sensor_msgs/msg/JointState`` per sample, names
  the demonstration's joint names, position (rad) and velocity (rad/s).
- ``/emgpost/joint_trajectory``: ``trajectory_msgs/msg/JointTrajectory`` once,
  at the first stamp, with positions, velocities, accelerations and
  ``time_from_start``, which a ``joint_trajectory_controller`` executes.

Both kinds: ``/emgpost/rho`` (``std_msgs/msg/Float64``, the position tolerance
ρ at each sample, m or rad) and ``/emgpost/sigma`` (``std_msgs/msg/Float64``,
the stiffness index σ in [0, 1] of the input's σ column / topic at the same
path parameter, NaN where σ is unknown; not written when σ came from raw sEMG:
the trajectory does not carry that σ).

Stamps: every message's header stamp and log time is the input's first pose
stamp (the reader's ``t0_ns``: header stamp or log time, as it read them) plus
(t − t0). An input without a clock (CSV) starts at 0. The option
``start_time`` (s) overrides both. At each sample time one message per topic
is written, topics interleaved in time order.

Frame: the option ``frame_id``; else the input's frame (a stamped pose's
``header.frame_id``, a TF's parent frame, or the reader option ``frame_id``);
else ``base``. Frame and joint names are input text and are written as message
data only. A 2-D demonstration lies in the frame's x-y plane (z = 0), which
the bag's ``metadata.yaml`` ``custom_data`` (``emgpost_plane``) states.

Written with rosbags' rosbag2 writer (Humble message definitions, embedded in
the bag); the time series are serialized column-wise with numpy
(:mod:`emgpost_ros2export.cdr`, checked byte for byte against rosbags'
serializer on the first sample) and written in bulk
(:mod:`emgpost_ros2export.bulk`). The directory is written under a temporary
name and renamed into place when complete.
"""

from __future__ import annotations

import contextlib
import functools
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from emgpost import atomic, hookimpl, lazy
from emgpost import options as face
from emgpost.errors import ExportError, UsageError
from emgpost.export import files
from emgpost.export import robot as common
from emgpost.types import ExporterCapabilities, ExportOption

if TYPE_CHECKING:  # annotations only: the trajectory machinery is imported by the job, not when exporters register
    import shutil
    from collections.abc import Callable

    import numpy as np

    from emgpost.contracts import Exporter
    from emgpost.trajectory import Trajectory
else:  # numpy, and what clears a failed bag folder: neither is needed to register the exporters
    np = lazy.module("numpy")
    shutil = lazy.module("shutil")

PATH_TOPIC = "/emgpost/path"
JOINT_TOPIC = "/emgpost/joint_trajectory"
POSE_TOPIC = "/emgpost/pose"
TWIST_TOPIC = "/emgpost/twist"
ACCEL_TOPIC = "/emgpost/accel"
JOINT_STATES_TOPIC = "/emgpost/joint_states"
SIGMA_TOPIC = "/emgpost/sigma"
RHO_TOPIC = "/emgpost/rho"
MAX_RATE = common.MAX_RATE  # Hz: beyond any controller; guards against a typo making a gigabyte message
MAX_FRAME = 256  # characters of a frame id
DEFAULT_FRAME = "base"
IDENTITY = (0.0, 0.0, 0.0, 1.0)  # x, y, z, w


@dataclass
class Series:
    """What goes into the bag: the once-messages and the time-series rows."""

    stamps: np.ndarray  # (n,) int64 ns
    once: list[tuple[str, str, bytes]]  # (topic, type, message) at stamps[0]
    topics: list[tuple[str, str]]  # (topic, type) of the time series, in row order
    payloads: list[np.ndarray]  # (n, L_k) uint8 serialized messages
    notes: dict[str, str] = field(default_factory=dict)  # custom_data of metadata.yaml


@functools.cache
def typestore() -> Any:
    """rosbags' Humble types, made once: a typestore generates each type's serializer on first use (a fresh one per
    bag spent about 30 ms of a 60 s bag's export on that); only read here."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_HUMBLE)


def _rate(traj: Trajectory, options: Mapping[str, Any], who: str) -> float:
    rate = options.get("rate")
    if rate is None:
        return (traj.demo.n - 1) / traj.duration
    return common.sample_rate(rate, who)


def _good_frame(value: object) -> bool:
    return isinstance(value, str) and 0 < len(value) <= MAX_FRAME and value.isprintable()


def frame_of(traj: Trajectory, options: Mapping[str, Any], who: str) -> tuple[str, str]:
    """(frame id, where it came from): the option, the input's frame, or ``base``."""
    frame = options.get("frame_id")
    if frame is not None:
        if not _good_frame(frame):
            raise UsageError(
                f"{who}: frame_id must be a non-empty printable string of at most {MAX_FRAME} characters, got {frame!r}"
            )
        return str(frame), "exporter option frame_id"
    meta = traj.demo.meta if isinstance(traj.demo.meta, dict) else {}
    given = meta.get("frame_id")
    if isinstance(given, str):
        given = given.lstrip("/")  # tf2 in ROS 2 refuses frame ids with a leading slash (ROS 1 style)
        if _good_frame(given):
            return given, str(meta.get("frame_id_source") or "the input")
        return DEFAULT_FRAME, (
            f"default: the input's frame id is not a printable string of 1 to {MAX_FRAME} "
            "characters; set the option frame_id"
        )
    return DEFAULT_FRAME, "default (the input names no frame)"


def start_ns(traj: Trajectory, options: Mapping[str, Any], who: str) -> tuple[int, str]:
    """Stamp of t0 in ns and where it came from."""
    start = options.get("start_time")
    if start is not None:
        if (
            isinstance(start, bool)
            or not isinstance(start, int | float)
            or not math.isfinite(start)
            or not 0 <= start < MAX_START
        ):
            raise UsageError(f"{who}: start_time must be a time >= 0 in seconds (before 2038), got {start!r}")
        return int(round(float(start) * 1e9)), f"start_time option ({float(start):.9f} s)"
    meta = traj.demo.meta if isinstance(traj.demo.meta, dict) else {}
    t0 = meta.get("t0_ns")
    if isinstance(t0, int | np.integer) and not isinstance(t0, bool) and 0 <= int(t0) < (2**31 - 100_000) * 10**9:
        src = (meta.get("topics") or {}).get("pose", {}) if isinstance(meta.get("topics"), dict) else {}
        how = src.get("time_source", "") if isinstance(src, dict) else ""
        return int(t0), f"the input's first pose stamp ({how or 'reader'} time, t0_ns = {int(t0)})"
    return 0, "0 (the input has no clock; option start_time sets one)"


def _sigma(traj: Trajectory, u: np.ndarray) -> np.ndarray | None:
    """σ at path parameters u (NaN where unknown), or None when the trajectory carries no σ."""
    sig = getattr(traj, "sigma", None)
    if sig is None:
        sig = traj.demo.sigma
    if sig is None:
        return None
    sig = np.asarray(sig, dtype=np.float64)
    sig = np.where((sig >= 0) & (sig <= 1), sig, np.nan)  # outside [0, 1] is unknown, as in the fit
    at_u: np.ndarray = np.interp(u, np.asarray(traj.u), sig)
    return at_u


def angular(traj: Trajectory, t: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """Angular velocity (rad/s) and acceleration (rad/s²) in the base frame from the fitted orientation, or None.

    The orientation is R_ref · Rz(yaw) Ry(pitch) Rx(roll) of the fitted local
    roll-pitch-yaw (emgpost.orientation); ω = R_ref (ẏ e_z + ṗ Rz e_y + ṙ Rz Ry e_x).
    """
    spline, ref = getattr(traj, "orientation", None), getattr(traj, "q_ref", None)
    if spline is None or ref is None:
        return None
    u, ud, udd = traj.time_law(np.asarray(t, dtype=np.float64) - traj.t0)
    rpy, d1, d2 = spline(u), spline(u, 1), spline(u, 2)
    rate = d1 * ud[:, None]
    acc = d2 * (ud * ud)[:, None] + d1 * udd[:, None]
    r, p, y = rpy.T
    rd, pd, yd = rate.T
    rdd, pdd, ydd = acc.T
    cp, sp, cy, sy = np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    zero = np.zeros_like(y)
    a = np.stack([-sy, cy, zero], axis=1)  # Rz e_y
    b = np.stack([cy * cp, sy * cp, -sp], axis=1)  # Rz Ry e_x
    ez = np.stack([zero, zero, zero + 1.0], axis=1)
    a_dot = yd[:, None] * np.stack([-cy, -sy, zero], axis=1)
    b_dot = np.stack([-sy * cp * yd - cy * sp * pd, cy * cp * yd - sy * sp * pd, -cp * pd], axis=1)
    w = yd[:, None] * ez + pd[:, None] * a + rd[:, None] * b
    al = ydd[:, None] * ez + pdd[:, None] * a + pd[:, None] * a_dot + rdd[:, None] * b + rd[:, None] * b_dot
    x, yq, z, wq = (float(v) for v in np.asarray(ref) / np.linalg.norm(ref))
    rot = np.array(
        [
            [1 - 2 * (yq * yq + z * z), 2 * (x * yq - z * wq), 2 * (x * z + yq * wq)],
            [2 * (x * yq + z * wq), 1 - 2 * (x * x + z * z), 2 * (yq * z - x * wq)],
            [2 * (x * z - yq * wq), 2 * (yq * z + x * wq), 1 - 2 * (x * x + yq * yq)],
        ]
    )
    return _times(w, rot.T), _times(al, rot.T)


def _times(a: np.ndarray, m: np.ndarray, rows: int = 8192) -> np.ndarray:
    """``a @ m`` for a tall a, by blocks of rows: OpenBLAS runs a product of more than 2^18 multiply-adds on all its
    threads, whose wake-up spins ~10 ms of CPU on a busy machine, and one of these blocks on one; the same numbers."""
    return np.concatenate([a[i : i + rows] @ m for i in range(0, max(len(a), 1), rows)])


def _header(frame: str) -> list[tuple[Any, ...]]:
    return [("i4", "sec"), ("u4", "nanosec"), ("str", frame)]


def _xyz(key: str) -> list[tuple[Any, ...]]:
    return [("f8", f"{key}.{c}") for c in "xyz"]


def _cols(prefix: str, values: np.ndarray, names: str = "xyz") -> dict[str, np.ndarray]:
    return {f"{prefix}.{c}": values[:, i] for i, c in enumerate(names)}


@dataclass
class _Messages:
    """What :func:`series` builds, topic by topic: the rows, the once-messages, the notes, and the self-checks
    (each message type's sample 0 as rosbags serializes it, against the column-wise bytes)."""

    ts: Any  # the rosbags typestore
    frame: str
    sec: np.ndarray
    nsec: np.ndarray
    notes: dict[str, str]
    once: list[tuple[str, str, bytes]] = field(default_factory=list)
    topics: list[tuple[str, str]] = field(default_factory=list)
    payloads: list[np.ndarray] = field(default_factory=list)
    checks: list[tuple[str, Any, bytes]] = field(default_factory=list)

    @property
    def n(self) -> int:
        return len(self.sec)

    @property
    def stamps(self) -> dict[str, np.ndarray]:
        return {"sec": self.sec, "nanosec": self.nsec}

    def header(self, i: int = 0) -> Any:
        """The rosbags Header of sample ``i``."""
        T = self.ts.types
        stamp = T["builtin_interfaces/msg/Time"](sec=int(self.sec[i]), nanosec=int(self.nsec[i]))
        return T["std_msgs/msg/Header"](stamp=stamp, frame_id=self.frame)

    def series(self, topic: str, msgtype: str, rows: np.ndarray) -> None:
        self.topics.append((topic, msgtype))
        self.payloads.append(rows)

    def verify(self, who: str) -> None:
        for msgtype, msg, raw in self.checks:
            if bytes(self.ts.serialize_cdr(msg, msgtype)) != raw:
                raise ExportError(
                    f"{who}: internal error: the column-wise {msgtype} differs from rosbags' serialization"
                )


def series(traj: Trajectory, options: Mapping[str, Any], who: str) -> Series:
    """The messages of the trajectory, serialized."""
    rate = _rate(traj, options, who)
    t0_ns, clock = start_ns(traj, options, who)
    frame, frame_src = frame_of(traj, options, who)
    t = traj.times(rate)
    n = int(t.size)
    stamps = t0_ns + np.round((t - traj.t0) * 1e9).astype(np.int64)
    if int(stamps[-1]) // 1_000_000_000 >= 2**31:
        raise UsageError(f"{who}: the stamps run past 2038 (ROS 2 Time has a 32-bit sec); set start_time")
    u = np.asarray(traj.time_law(t - traj.t0)[0])
    rho = np.asarray(traj.tolerance_at(t), dtype=np.float64)
    sigma = _sigma(traj, u)
    notes = {
        "emgpost_version": str(traj.info.get("emgpost_version", "unknown")),
        "emgpost_source": str(traj.info.get("source", "")),
        "emgpost_clock": f"header stamps and log times = {clock} + (t - t0); {n} samples at {rate:.9g} Hz over {traj.duration:.9g} s",
        "emgpost_frame_id": f"{frame} ({frame_src})",
    }
    m = _Messages(typestore(), frame, stamps // 1_000_000_000, stamps % 1_000_000_000, notes)
    try:
        if traj.kind == "joint":
            _joint_messages(m, traj, t, stamps)
        else:
            _pose_messages(m, traj, t, options, who)
        _scalar_messages(m, sigma, rho)
    except ValueError as exc:  # a NUL in a joint name
        raise ExportError(f"{who}: {exc}") from None
    m.verify(who)
    notes["emgpost_topics"] = (
        ", ".join(f"{tp} ({ty}, {n} messages)" for tp, ty in m.topics)
        + "; "
        + ", ".join(f"{tp} ({ty}, once at the first stamp)" for tp, ty, _ in m.once)
    )
    if sigma is None:
        notes["emgpost_sigma"] = "not written: sigma came from raw sEMG, which the trajectory does not carry"
    return Series(stamps=stamps, once=m.once, topics=m.topics, payloads=m.payloads, notes=notes)


def _joint_messages(m: _Messages, traj: Trajectory, t: np.ndarray, stamps: np.ndarray) -> None:
    """JointState per sample and the whole JointTrajectory once."""
    from emgpost_ros2export import cdr

    T, n, frame = m.ts.types, m.n, m.frame
    names = [str(a) for a in traj.axes]
    pos, vel, acc = traj.position(t), traj.velocity(t), traj.acceleration(t)
    d = pos.shape[1]
    js = cdr.flat(
        [*_header(frame), ("strs", names), ("f8s", "p", d), ("f8s", "v", d), ("u4c", 0)],
        {**m.stamps, "p": pos, "v": vel},
        n,
    )
    m.series(JOINT_STATES_TOPIC, "sensor_msgs/msg/JointState", js)
    m.checks.append(
        (
            "sensor_msgs/msg/JointState",
            T["sensor_msgs/msg/JointState"](
                header=m.header(), name=names, position=pos[0].copy(), velocity=vel[0].copy(), effort=np.zeros(0)
            ),
            js[0].tobytes(),
        )
    )
    tfs = stamps - stamps[0]
    point = [("f8s", "p", d), ("f8s", "v", d), ("f8s", "a", d), ("u4c", 0), ("i4", "ds"), ("u4", "dn")]
    jt_cols = {"p": pos, "v": vel, "a": acc, "ds": tfs // 1_000_000_000, "dn": tfs % 1_000_000_000}
    head = [*_header(frame), ("strs", names)]
    hv = {"sec": m.sec[:1], "nanosec": m.nsec[:1]}
    m.once.append((JOINT_TOPIC, "trajectory_msgs/msg/JointTrajectory", cdr.with_sequence(head, hv, point, jt_cols, n)))
    k = min(n, 3)
    Point, Duration = T["trajectory_msgs/msg/JointTrajectoryPoint"], T["builtin_interfaces/msg/Duration"]
    points = [
        Point(
            positions=pos[i].copy(),
            velocities=vel[i].copy(),
            accelerations=acc[i].copy(),
            effort=np.zeros(0),
            time_from_start=Duration(sec=int(tfs[i] // 10**9), nanosec=int(tfs[i] % 10**9)),
        )
        for i in range(k)
    ]
    m.checks.append(
        (
            "trajectory_msgs/msg/JointTrajectory",
            T["trajectory_msgs/msg/JointTrajectory"](header=m.header(), joint_names=names, points=points),
            cdr.with_sequence(head, hv, point, {key: v[:k] for key, v in jt_cols.items()}, k),
        )
    )
    m.notes["emgpost_units"] = f"{traj.units}, {traj.units}/s, {traj.units}/s^2, s"


def _motion(
    m: _Messages, traj: Trajectory, t: np.ndarray, options: Mapping[str, Any], who: str
) -> tuple[np.ndarray, ...]:
    """Position, velocity, acceleration (3-D: a planar path in z = 0), orientation, angular rates, noted."""
    n = m.n
    planar = tuple(traj.axes) == ("x", "y")
    if not planar:
        common.require_cartesian(traj, who, "a joint demonstration is written as JointState / JointTrajectory")
    opts = common.program_options(traj, options, who, max_name=64)
    pos = traj.position(t)
    vel, acc = traj.velocity(t), traj.acceleration(t)
    if planar:
        pos, vel, acc = (np.column_stack([a, np.zeros(n)]) for a in (pos, vel, acc))
        m.notes["emgpost_plane"] = (
            f"2-D demonstration (axes x, y): the path lies in the x-y plane of frame {m.frame}, "
            "z = 0 in every pose, twist and acceleration"
        )
    if (
        planar
        and traj.demo.quat is None
        and getattr(traj, "orientation", None) is None
        and options.get("orientation") in (None, "auto")
    ):
        quat = np.repeat(np.array([IDENTITY]), n, axis=0)
        ori_note = "orientation: NOT TAUGHT (2-D position-only demonstration); identity"
    else:
        quat, ori_note = common.orientations_at_times(traj, t, opts)
    ang = angular(traj, t)
    if ang is None:
        w = al = np.zeros((n, 3))
        m.notes["emgpost_angular"] = "zero: no fitted orientation (twist.angular and accel.angular are 0)"
    else:
        w, al = ang
        m.notes["emgpost_angular"] = "from the fitted orientation, rad/s and rad/s^2 in the frame of the header"
    m.notes["emgpost_orientation"] = ori_note
    return pos, vel, acc, quat, w, al


def _pose_messages(m: _Messages, traj: Trajectory, t: np.ndarray, options: Mapping[str, Any], who: str) -> None:
    """PoseStamped, TwistStamped and AccelStamped per sample, and the whole Path once."""
    from emgpost_ros2export import cdr

    pos, vel, acc, quat, w, al = _motion(m, traj, t, options, who)
    T, n, frame = m.ts.types, m.n, m.frame
    pose_f = [*_header(frame), *_xyz("p"), *[("f8", f"q.{c}") for c in "xyzw"]]
    pose_cols = {**m.stamps, **_cols("p", pos), **_cols("q", quat, "xyzw")}
    pose = cdr.flat(pose_f, pose_cols, n)
    vec_f = [*_header(frame), *_xyz("l"), *_xyz("w")]
    twist = cdr.flat(vec_f, {**m.stamps, **_cols("l", vel), **_cols("w", w)}, n)
    accel = cdr.flat(vec_f, {**m.stamps, **_cols("l", acc), **_cols("w", al)}, n)
    m.series(POSE_TOPIC, "geometry_msgs/msg/PoseStamped", pose)
    m.series(TWIST_TOPIC, "geometry_msgs/msg/TwistStamped", twist)
    m.series(ACCEL_TOPIC, "geometry_msgs/msg/AccelStamped", accel)
    P, Q, V = T["geometry_msgs/msg/Point"], T["geometry_msgs/msg/Quaternion"], T["geometry_msgs/msg/Vector3"]

    def ps(i: int) -> Any:
        return T["geometry_msgs/msg/PoseStamped"](
            header=m.header(i),
            pose=T["geometry_msgs/msg/Pose"](
                position=P(x=pos[i, 0], y=pos[i, 1], z=pos[i, 2]),
                orientation=Q(x=quat[i, 0], y=quat[i, 1], z=quat[i, 2], w=quat[i, 3]),
            ),
        )

    def v3(a: np.ndarray) -> Any:
        return V(x=float(a[0]), y=float(a[1]), z=float(a[2]))

    h0 = m.header()
    m.checks += [
        ("geometry_msgs/msg/PoseStamped", ps(0), pose[0].tobytes()),
        (
            "geometry_msgs/msg/TwistStamped",
            T["geometry_msgs/msg/TwistStamped"](
                header=h0, twist=T["geometry_msgs/msg/Twist"](linear=v3(vel[0]), angular=v3(w[0]))
            ),
            twist[0].tobytes(),
        ),
        (
            "geometry_msgs/msg/AccelStamped",
            T["geometry_msgs/msg/AccelStamped"](
                header=h0, accel=T["geometry_msgs/msg/Accel"](linear=v3(acc[0]), angular=v3(al[0]))
            ),
            accel[0].tobytes(),
        ),
    ]
    elem = [("i4", "sec"), ("u4", "nanosec"), ("str", frame), *_xyz("p"), *[("f8", f"q.{c}") for c in "xyzw"]]
    hv = {"sec": m.sec[:1], "nanosec": m.nsec[:1]}
    m.once.append((PATH_TOPIC, "nav_msgs/msg/Path", cdr.with_sequence(_header(frame), hv, elem, pose_cols, n)))
    k = min(n, 3)
    m.checks.append(
        (
            "nav_msgs/msg/Path",
            T["nav_msgs/msg/Path"](header=h0, poses=[ps(i) for i in range(k)]),
            cdr.with_sequence(_header(frame), hv, elem, {key: v[:k] for key, v in pose_cols.items()}, k),
        )
    )
    m.notes["emgpost_units"] = "m, m/s, m/s^2, rad/s, rad/s^2, s; quaternion x y z w"


def _scalar_messages(m: _Messages, sigma: np.ndarray | None, rho: np.ndarray) -> None:
    """σ (when the trajectory carries it) and ρ per sample, as Float64."""
    from emgpost_ros2export import cdr

    if sigma is not None:
        m.series(SIGMA_TOPIC, "std_msgs/msg/Float64", cdr.flat([("f8", "d")], {"d": sigma}, m.n))
    m.series(RHO_TOPIC, "std_msgs/msg/Float64", cdr.flat([("f8", "d")], {"d": rho}, m.n))
    m.checks.append(
        ("std_msgs/msg/Float64", m.ts.types["std_msgs/msg/Float64"](data=float(rho[0])), m.payloads[-1][0].tobytes())
    )


class _Bag:
    name = ""
    storage = "mcap"
    capabilities = ExporterCapabilities(outputs=(), description="")

    def export(self, trajectory: Trajectory, out_dir: Path, options: Mapping[str, Any]) -> list[Path]:
        """Write the rosbag2 directory; return the files in it."""
        from rosbags.rosbag2 import Writer
        from rosbags.rosbag2.enums import StoragePlugin

        from emgpost_ros2export import bulk

        who = self.name
        files.check_out_dir(out_dir, who)
        stem = files.identifier(
            options.get("name"), what=who, max_len=64, default=str(trajectory.info.get("job", "emgpost"))
        )
        storage = options.get("storage", self.storage)
        if storage not in ("mcap", "sqlite3"):
            raise UsageError(f"{who}: storage must be mcap or sqlite3, got {storage!r}")
        dirname = f"{stem}_{self.name.replace('-', '_')}"
        files.check_free(out_dir, [dirname], who)
        s = series(trajectory, options, who)
        ts = typestore()
        tmp = Path(
            atomic.mkdtemp(prefix=f".{dirname}.", suffix=".part", dir=out_dir)
        )  # the bag folder honours the umask
        try:
            # rosbags names the storage file after the directory, so the final name is used inside the temp dir
            bag = tmp / dirname
            plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
            with Writer(bag, version=8, storage_plugin=plugin) as w:
                bulk.tune(w)
                # where it came from, in metadata.yaml (custom_data): the bag has no other header
                for key, value in s.notes.items():
                    w.set_custom_data(key, value)
                first = int(s.stamps[0])
                for topic, msgtype, raw in s.once:
                    w.write(w.add_connection(topic, msgtype, typestore=ts), first, raw)
                conns = [w.add_connection(topic, msgtype, typestore=ts) for topic, msgtype in s.topics]
                bulk.write_rows(w, conns, s.stamps, s.payloads)
            written = sorted(p.relative_to(bag) for p in bag.rglob("*") if p.is_file())
            for rel in written:
                with open(bag / rel, "rb") as fh:
                    os.fsync(fh.fileno())
            os.replace(bag, out_dir / dirname)
        except OSError as exc:
            raise ExportError(f"{who}: could not write {out_dir / dirname}: {exc.strerror or exc}") from exc
        finally:
            with contextlib.suppress(OSError):
                shutil.rmtree(tmp)
        return [out_dir / dirname / rel for rel in written]


MAX_START = 2**31 - 1e5  # s: start_time before 2038 (a signed 32-bit stamp's seconds, with room for the demo)
OPTIONS = (
    *common.program_declarations(64),
    ExportOption("rate", face.number(0.0, MAX_RATE, lo_open=True), "sample rate [Hz] (default: the demonstration's)"),
    ExportOption("frame_id", face.text(MAX_FRAME, min_length=1), "header.frame_id (default: the input's, else base)"),
    ExportOption("start_time", face.number(0.0, MAX_START, hi_open=True), "stamp of t0 [s] (default: the input's)"),
    ExportOption("storage", face.choice("mcap", "sqlite3"), "rosbag2 storage (default: the exporter's own)"),
)

_WHAT = (
    "PoseStamped, TwistStamped, AccelStamped, sigma/rho Float64 series and one nav_msgs/Path (cartesian, 3-D or 2-D); "
    "JointState series and one JointTrajectory (joint); stamped on the input's clock"
)


def _capabilities(name: str, storage: str, suffix: str) -> ExporterCapabilities:
    """What the bag exporter ``name`` declares: the folder ``export`` names after it, and its ``storage``."""
    folder = f"<name>_{name.replace('-', '_')}"
    return ExporterCapabilities(
        outputs=(f"{folder}/metadata.yaml", f"{folder}/{folder}.{suffix}"),
        description=f"ROS 2 bag, {storage} storage: {_WHAT}",
        options=OPTIONS,
    )


class Ros2Mcap(_Bag):
    """rosbag2 directory with MCAP storage (rosbags, the mcap reader, Foxglove and PlotJuggler open it)."""

    name = "ros2-mcap"
    storage = "mcap"
    capabilities = _capabilities("ros2-mcap", "MCAP", "mcap")


class Ros2Bag(_Bag):
    """rosbag2 directory with sqlite3 storage (the ``ros2 bag`` default before Iron)."""

    name = "ros2-bag"
    storage = "sqlite3"
    capabilities = _capabilities("ros2-bag", "sqlite3", "db3")


@hookimpl
def register_exporters(register: Callable[[Exporter], None]) -> None:
    """Register ros2-mcap and ros2-bag."""
    register(Ros2Mcap())
    register(Ros2Bag())
