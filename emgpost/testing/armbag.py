"""A recording shaped like a hand-guided Franka Panda, written as ROS 1, ROS 2 and MCAP files.

What a user's own arm recording looks like, not what emgpost's
synthetic demonstrations look like:

- ``/franka/ee_pose``: ``geometry_msgs/Pose`` **without header** at 25 Hz,
  so its only time is the recorder's log time; the recorder's receive
  jitter is 0.3 ± 0.2 ms.
- ``/joint_states``: ``sensor_msgs/JointState`` at 30 Hz with
  ``panda_joint1..7`` (revolute, rad) then ``panda_finger_joint1/2``
  (prismatic, m, 0.0-0.04), header-stamped on the robot's own clock,
  :data:`HEADER_OFFSET_S` = 203.6 s behind the log time.
- No σ topic, no EMG.

The rates and topic types are those of a real Panda demonstration bag
(larics/for_franka_ros ``recorded_data.bag``: ``/joint_states`` at 30 Hz, a
``geometry_msgs/Pose`` at 25 Hz; looked at, not copied: no licence), as
``../shared/notes/formats-and-fmu.md`` describes it.

The path is a pick-and-place a person guides by hand: six via points,
minimum-jerk moves of 2.6-4 s (peak 0.24 m/s) with rests between them, a
slow 2 mm hand drift on top; extents 0.25 / 0.45 / 0.27 m in x / y / z,
27 s in all. The tool points down and yaws by up to 35°, tilting by up to 8°.

Noise, per sample, independent: positions 0.05 mm rms per axis (the pose
measurement noise of a Panda, 0.05-0.1 mm; its repeatability is ±0.1 mm:
``../shared/notes/semg-and-robot-programs.md`` A.3) and an orientation
jitter of 0.03° rms (the angle of the rotation between the noisy and the
clean quaternion, 0.0173° per axis; a user reported 0.02-0.05° on a real
Panda bag). Joint positions carry 2e-5 rad (arm) and 1e-5 m (fingers) rms.

The module imports no pytest: the generator is for tests, benchmarks and
users alike (``python -m emgpost.testing.armbag OUT`` writes all formats).
"""

from __future__ import annotations

import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import numpy as np

__all__ = [
    "ARM_FORMATS",
    "ARM_JOINTS",
    "FINGER_JOINTS",
    "HEADER_OFFSET_S",
    "JOINT_TOPIC",
    "POSE_TOPIC",
    "SUFFIX",
    "ArmRecording",
    "arm_recording",
    "write_arm",
]

ARM_FORMATS = ("ros1", "ros2-sqlite3", "ros2-mcap", "mcap-ros2")
SUFFIX = {"ros1": ".bag", "ros2-sqlite3": "", "ros2-mcap": "", "mcap-ros2": ".mcap"}
POSE_TOPIC = "/franka/ee_pose"
JOINT_TOPIC = "/joint_states"
ARM_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))
FINGER_JOINTS = ("panda_finger_joint1", "panda_finger_joint2")
HEADER_OFFSET_S = 203.6  # the JointState header clock is this far behind the recorder's log time
START_NS = 1_712_000_000_000_000_000  # log time of the first pose message (2024-04-01)
POSITION_NOISE_M = 5e-5  # rms per axis
ORIENTATION_NOISE_DEG = 0.03  # rms rotation angle
JOINT_NOISE = (2e-5, 1e-5)  # rms: arm joints [rad], fingers [m]

# (x, y, z) [m] in the robot base frame, yaw [deg], tilt [deg], finger opening [m], move time [s], rest after [s]
_VIA = (
    (0.45, 0.00, 0.45, 0.0, 0.0, 0.040, 0.0, 2.0),
    (0.60, 0.20, 0.30, 30.0, 5.0, 0.040, 3.6, 1.0),
    (0.60, 0.20, 0.18, 35.0, 8.0, 0.012, 2.6, 2.0),  # down, close on the part
    (0.40, -0.25, 0.35, -20.0, 3.0, 0.012, 4.0, 1.0),
    (0.35, -0.25, 0.20, -20.0, 0.0, 0.040, 2.8, 2.0),  # down, release
    (0.45, 0.00, 0.45, 0.0, 0.0, 0.040, 3.6, 2.4),
)
_HOME = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])  # the Panda's ready pose [rad]


@dataclass(frozen=True, eq=False)
class ArmRecording:
    """What goes into the files: times in s from the first pose message (log clock), SI units."""

    t: np.ndarray  # (n,) pose sample times (true, without the recorder's jitter)
    log_ns: np.ndarray  # (n,) int64 pose log times
    position: np.ndarray  # (n, 3) m, with noise
    quat: np.ndarray  # (n, 4) x, y, z, w, unit, with noise
    clean_position: np.ndarray  # (n, 3) m, without noise
    clean_quat: np.ndarray  # (n, 4)
    joint_t: np.ndarray  # (m,) joint sample times on the log clock
    joint_log_ns: np.ndarray  # (m,) int64
    joint_header_ns: np.ndarray  # (m,) int64, HEADER_OFFSET_S behind the log clock
    joints: np.ndarray  # (m, 9) rad (7 arm joints), m (2 fingers)
    names: tuple[str, ...] = ARM_JOINTS + FINGER_JOINTS


def _minjerk(s: np.ndarray) -> np.ndarray:
    s = np.clip(s, 0.0, 1.0)
    return cast(np.ndarray, s**3 * (10 - 15 * s + 6 * s**2))


def _profile(t: np.ndarray) -> np.ndarray:
    """(len(t), 6): x, y, z, yaw [rad], tilt [rad], finger opening [m] along the via points."""
    via = np.array(_VIA)
    out = np.repeat(via[:1, :6], len(t), axis=0)
    start = via[0, 7]
    for k in range(1, len(via)):
        s = _minjerk((t - start) / via[k, 6])
        out = out + s[:, None] * (via[k, :6] - via[k - 1, :6])[None, :]
        start += via[k, 6] + via[k, 7]
    out[:, 3:5] = np.radians(out[:, 3:5])
    return out


def _qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """emgpost.orientation.quat_mul, written again: this generator runs without emgpost (a standalone script)."""
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=-1,
    )


def _axis_angle(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    half = 0.5 * np.asarray(angle)
    return np.concatenate([np.sin(half)[..., None] * axis, np.cos(half)[..., None]], axis=-1)


def _rotvec(r: np.ndarray) -> np.ndarray:
    angle = np.linalg.norm(r, axis=-1)
    axis = r / np.where(angle > 0, angle, 1.0)[..., None]
    return _axis_angle(axis, angle)


def duration_of() -> float:
    """Length of the guided motion [s]: the via points' moves and rests."""
    via = np.array(_VIA)
    return float(via[0, 7] + via[1:, 6].sum() + via[1:, 7].sum())


def arm_recording(
    *,
    rate: float = 25.0,
    joint_rate: float = 30.0,
    seed: int = 0,
    position_noise: float = POSITION_NOISE_M,
    orientation_noise_deg: float = ORIENTATION_NOISE_DEG,
    start_ns: int = START_NS,
) -> ArmRecording:
    """The recording (see the module docstring); ``seed`` fixes the noise and the recorder's jitter."""
    rng = np.random.default_rng(seed)
    T = duration_of()
    t = np.arange(0.0, T, 1.0 / rate)
    prof = _profile(t)
    tremor = 0.002 * np.column_stack(
        [np.sin(2 * np.pi * 0.31 * t), np.sin(2 * np.pi * 0.23 * t + 1.0), 0.5 * np.sin(2 * np.pi * 0.41 * t + 2.0)]
    )
    clean_p = prof[:, :3] + tremor
    down = np.array([1.0, 0.0, 0.0, 0.0])  # tool z axis along -z of the base: π about x
    yaw = _axis_angle(np.array([0.0, 0.0, 1.0]), prof[:, 3])
    tilt = _axis_angle(np.array([0.0, 1.0, 0.0]), prof[:, 4])
    clean_q = _qmul(_qmul(yaw, np.broadcast_to(down, yaw.shape)), tilt)
    p = clean_p + rng.normal(0.0, position_noise, clean_p.shape)
    jitter = rng.normal(0.0, np.radians(orientation_noise_deg) / np.sqrt(3.0), (len(t), 3))
    q = _qmul(clean_q, _rotvec(jitter))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    log_ns = start_ns + np.round(t * 1e9).astype(np.int64) + rng.normal(3e5, 6e4, len(t)).clip(5e4).astype(np.int64)

    tj = np.arange(0.0, T, 1.0 / joint_rate) + 0.0123  # its own phase: another publisher
    pj = _profile(tj)
    arm = np.empty((len(tj), 7))
    arm[:] = _HOME
    arm[:, 0] = np.arctan2(pj[:, 1], pj[:, 0])
    reach = np.hypot(pj[:, 0], pj[:, 1]) - 0.45
    arm[:, 1] += 1.2 * reach - 0.8 * (pj[:, 2] - 0.45)
    arm[:, 3] += 0.9 * reach + 1.1 * (pj[:, 2] - 0.45)
    arm[:, 5] += 0.3 * reach - 0.4 * (pj[:, 2] - 0.45) + pj[:, 4]
    arm[:, 6] += pj[:, 3] - arm[:, 0]
    arm[:, 2] += 0.05 * np.sin(2 * np.pi * 0.1 * tj)
    arm += rng.normal(0.0, JOINT_NOISE[0], arm.shape)
    fingers = np.repeat(pj[:, 5:6], 2, axis=1) + rng.normal(0.0, JOINT_NOISE[1], (len(tj), 2))
    joint_log = (
        start_ns + np.round(tj * 1e9).astype(np.int64) + rng.normal(4e5, 1e5, len(tj)).clip(5e4).astype(np.int64)
    )
    header = start_ns + np.round(tj * 1e9).astype(np.int64) - round(HEADER_OFFSET_S * 1e9)
    return ArmRecording(
        t=t,
        log_ns=log_ns,
        position=p,
        quat=q,
        clean_position=clean_p,
        clean_quat=clean_q,
        joint_t=tj,
        joint_log_ns=joint_log,
        joint_header_ns=header,
        joints=np.column_stack([arm, fingers.clip(0.0, 0.04)]),
    )


# --------------------------------------------------------------------------- files


def _typestore(ros: int) -> Any:
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS1_NOETIC if ros == 1 else Stores.ROS2_HUMBLE)


def _messages(rec: ArmRecording, ts: Any, ros: int) -> Iterator[tuple[str, str, int, Any]]:
    """(topic, type, log_ns, message) in log-time order."""
    T = ts.types
    Pose, Point, Quat = (T[f"geometry_msgs/msg/{n}"] for n in ("Pose", "Point", "Quaternion"))
    JS, Header, Time = T["sensor_msgs/msg/JointState"], T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"]
    items: list[tuple[int, int, int]] = [(int(ns), 0, i) for i, ns in enumerate(rec.log_ns)]
    items += [(int(ns), 1, i) for i, ns in enumerate(rec.joint_log_ns)]
    zeros = np.zeros(len(rec.names))
    for log, kind, i in sorted(items):
        if kind == 0:
            p, o = rec.position[i], rec.quat[i]
            msg = Pose(
                position=Point(x=float(p[0]), y=float(p[1]), z=float(p[2])),
                orientation=Quat(x=float(o[0]), y=float(o[1]), z=float(o[2]), w=float(o[3])),
            )
            yield POSE_TOPIC, "geometry_msgs/msg/Pose", log, msg
        else:
            ns = int(rec.joint_header_ns[i])
            st = Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
            head = Header(seq=i, stamp=st, frame_id="") if ros == 1 else Header(stamp=st, frame_id="")
            msg = JS(header=head, name=list(rec.names), position=rec.joints[i].copy(), velocity=zeros, effort=zeros)
            yield JOINT_TOPIC, "sensor_msgs/msg/JointState", log, msg


_TYPES = {POSE_TOPIC: "geometry_msgs/msg/Pose", JOINT_TOPIC: "sensor_msgs/msg/JointState"}


def write_arm(rec: ArmRecording, path: str | Path, fmt: str) -> Path:
    """Write ``rec`` to ``path`` (must not exist) as ``fmt`` (:data:`ARM_FORMATS`); returns the path.

    ``ros1``: a ``.bag`` file (rosbags); ``ros2-sqlite3`` / ``ros2-mcap``: rosbag2 folders (rosbags);
    ``mcap-ros2``: a plain MCAP file with the ROS 2 profile, ``ros2msg`` schemas and CDR messages (mcap).
    """
    if fmt not in ARM_FORMATS:
        raise ValueError(f"unknown format {fmt!r}; valid: {', '.join(ARM_FORMATS)}")
    path = Path(path)
    if path.exists():
        raise FileExistsError(f"{path} exists; write_arm never overwrites")
    if fmt == "ros1":
        from rosbags.rosbag1 import Writer as Bag1

        ts = _typestore(1)
        with Bag1(path) as w1:
            c1 = {t: w1.add_connection(t, ty, typestore=ts) for t, ty in _TYPES.items()}
            for topic, ty, log, msg in _messages(rec, ts, 1):
                w1.write(c1[topic], log, ts.serialize_ros1(msg, ty))
    elif fmt.startswith("ros2-"):
        from rosbags.rosbag2 import Writer as Bag2
        from rosbags.rosbag2.enums import StoragePlugin

        ts = _typestore(2)
        plugin = StoragePlugin.SQLITE3 if fmt == "ros2-sqlite3" else StoragePlugin.MCAP
        with Bag2(path, version=9, storage_plugin=plugin) as w2:
            c2 = {t: w2.add_connection(t, ty, typestore=ts) for t, ty in _TYPES.items()}
            for topic, ty, log, msg in _messages(rec, ts, 2):
                w2.write(c2[topic], log, ts.serialize_cdr(msg, ty))
    else:
        from mcap.writer import Writer as McapWriter

        ts = _typestore(2)
        with open(path, "xb") as fh:
            w = McapWriter(fh)
            w.start(profile="ros2", library="emgpost.testing.armbag")
            chans = {}
            for topic, ty in _TYPES.items():
                text = ts.generate_msgdef(ty, ros_version=2)[0]
                sid = w.register_schema(name=ty, encoding="ros2msg", data=text.encode())
                chans[topic] = w.register_channel(topic=topic, message_encoding="cdr", schema_id=sid)
            for seq, (topic, ty, log, msg) in enumerate(_messages(rec, ts, 2)):
                data = bytes(ts.serialize_cdr(msg, ty))
                w.add_message(chans[topic], log_time=log, publish_time=log, sequence=seq, data=data)
            cast(Any, w).finish()  # mcap's Writer.finish has no annotations
    return path


def main(argv: list[str] | None = None) -> int:
    """``python -m emgpost.testing.armbag OUT_DIR``: every format into OUT_DIR (panda.bag, panda_ros2_sqlite3, ...)."""
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        print("usage: python -m emgpost.testing.armbag OUT_DIR", file=sys.stderr)
        return 2
    out = Path(args[0])
    out.mkdir(parents=True, exist_ok=True)
    rec = arm_recording()
    for fmt in ARM_FORMATS:
        name = "panda" + ("" if fmt == "ros1" else "_" + fmt.replace("-", "_")) + SUFFIX[fmt]
        print(write_arm(rec, out / name, fmt))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
