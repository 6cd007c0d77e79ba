"""Pose recordings shaped like a hand-guided cobot's, with the orientation noise of a real sensor.

The motion is the paper's experiment 2 in outline (sec. V-B): the tool, pointing down, is moved out and
back twice over 60 s and tilted by up to 20° each way on the way, with a slower roll and yaw. On top of it
each sample gets white rotation noise of ``noise_deg`` rms about each axis (applied in the tool frame) and
white position noise of ``pos_noise`` rms, the size of a cobot's ±0.1 mm repeatability. Used by
tests/engine/test_infeasible.py and bench/orientation_noise.py (the table in docs/math.md).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from emgpost import orientation


def recording(
    rate: float, noise_deg: float, *, duration: float = 60.0, seed: int = 0, pos_noise: float = 1e-4
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t, xyz [m], quaternion xyzw) sampled at ``rate`` Hz."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, duration, 1.0 / rate)
    phase = 2 * np.pi * t / (duration / 2)  # out and back twice
    xyz = np.column_stack(
        [
            0.45 + 0.15 * np.sin(phase),
            0.20 * np.sin(phase / 2),
            0.35 - 0.08 * (1 - np.cos(phase)) / 2,
        ]
    )
    xyz += rng.normal(0.0, pos_noise, xyz.shape)
    rpy = np.column_stack(
        [
            math.pi + math.radians(8) * np.sin(phase / 2 + 0.3),  # pointing down, rolling slowly
            math.radians(20) * np.sin(phase / 2) * (1 - np.cos(phase)) / 2,  # tilted one way out, the other way next
            math.radians(5) * np.sin(1.5 * phase),
        ]
    )
    quat = orientation.rpy_to_quat(rpy)
    noise = rng.normal(0.0, math.radians(noise_deg), (len(t), 3)) if noise_deg > 0 else np.zeros((len(t), 3))
    angle = np.linalg.norm(noise, axis=1)
    axis = noise / np.maximum(angle, 1e-300)[:, None]
    dq = np.column_stack([axis * np.sin(angle / 2)[:, None], np.cos(angle / 2)])
    quat = orientation.quat_mul(quat, dq)
    return t, xyz, quat / np.linalg.norm(quat, axis=1, keepdims=True)


def write_csv(path: Path, rate: float, noise_deg: float, *, sigma: float | None = 1.0, **kw: float) -> Path:
    """A CSV reader input (t, x y z, qx qy qz qw, and a constant sigma unless None)."""
    t, xyz, quat = recording(rate, noise_deg, **kw)
    cols = [t, *xyz.T, *quat.T]
    names = ["t", "x", "y", "z", "qx", "qy", "qz", "qw"]
    if sigma is not None:
        cols.append(np.full(len(t), sigma))
        names.append("sigma")
    np.savetxt(path, np.column_stack(cols), delimiter=",", header=",".join(names), comments="", fmt="%.9g")
    return path


def write_bag(path: Path, rate: float, noise_deg: float, *, topic: str = "/franka/ee_pose", **kw: float) -> Path:
    """A ROS 1 bag with one ``geometry_msgs/Pose`` topic (no header: the bag's log time is the clock)."""
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    pose, point, quaternion = (ts.types[f"geometry_msgs/msg/{n}"] for n in ("Pose", "Point", "Quaternion"))
    t, xyz, quat = recording(rate, noise_deg, **kw)
    path.unlink(missing_ok=True)
    t0 = 1_600_000_000_000_000_000
    with Writer(path) as w:
        conn = w.add_connection(topic, "geometry_msgs/msg/Pose", typestore=ts)
        for k in range(len(t)):
            msg = pose(
                position=point(x=xyz[k, 0], y=xyz[k, 1], z=xyz[k, 2]),
                orientation=quaternion(x=quat[k, 0], y=quat[k, 1], z=quat[k, 2], w=quat[k, 3]),
            )
            w.write(conn, t0 + round(t[k] * 1e9), ts.serialize_ros1(msg, "geometry_msgs/msg/Pose"))
    return path


def write_joint_bag(
    path: Path, rate: float, noise_rad: float, *, duration: float = 20.0, seed: int = 0, topic: str = "/joint_states"
) -> Path:
    """A ROS 1 bag with one ``sensor_msgs/JointState`` topic: 7 arm joints swinging slowly, white noise [rad]."""
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    state, header, stamp = (
        ts.types[n] for n in ("sensor_msgs/msg/JointState", "std_msgs/msg/Header", "builtin_interfaces/msg/Time")
    )
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, duration, 1.0 / rate)
    q = 0.3 * np.sin(2 * np.pi * t[:, None] / duration + np.arange(7)[None, :]) + rng.normal(
        0.0, noise_rad, (len(t), 7)
    )
    path.unlink(missing_ok=True)
    t0 = 1_600_000_000_000_000_000
    with Writer(path) as w:
        conn = w.add_connection(topic, "sensor_msgs/msg/JointState", typestore=ts)
        for k in range(len(t)):
            ns = t0 + round(t[k] * 1e9)
            msg = state(
                header=header(seq=k, stamp=stamp(sec=ns // 10**9, nanosec=ns % 10**9), frame_id=""),
                name=[f"panda_joint{i}" for i in range(1, 8)],
                position=q[k],
                velocity=np.zeros(7),
                effort=np.zeros(7),
            )
            w.write(conn, ns, ts.serialize_ros1(msg, "sensor_msgs/msg/JointState"))
    return path
