"""ROS 2 exporters: ``ros2-mcap`` (rosbag2 directory, MCAP storage) and ``ros2-bag`` (sqlite3 storage).

One message holds the whole fitted trajectory, sampled at ``rate`` Hz
(default: the demonstration's mean rate):

- Cartesian demonstration: ``nav_msgs/msg/Path`` on ``/emgpost/path``
  (frame ``frame_id``, default ``base``), one ``PoseStamped`` per sample
  stamped with its time, position in metres, orientation the
  demonstration's quaternion at the nearest sample (or the ``orientation``
  option of :mod:`emgpost_robots.common`: tool-down when not taught).
- Joint demonstration: ``trajectory_msgs/msg/JointTrajectory`` on
  ``/emgpost/joint_trajectory`` with positions, velocities and accelerations
  (rad, rad/s, rad/s²) and ``time_from_start``, which a
  ``joint_trajectory_controller`` executes.

Stamps are ``start_time`` (s, default 0) + (t − t0). Written with rosbags'
rosbag2 writer (Humble message definitions, embedded in the bag), into a
temporary directory that is renamed into place when complete.
"""

from __future__ import annotations

import contextlib
import math
import os
import shutil
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from emgpost import atomic
from emgpost.errors import ExportError, UsageError
from emgpost.hookspecs import hookimpl
from emgpost.types import ExporterCapabilities
from emgpost_robots import common, files

if TYPE_CHECKING:  # annotations only: the trajectory machinery is imported by the job, not when exporters register
    from emgpost.trajectory import Trajectory

PATH_TOPIC = "/emgpost/path"
JOINT_TOPIC = "/emgpost/joint_trajectory"
MAX_RATE = 100_000.0  # Hz: beyond any controller; guards against a typo making a gigabyte message


def _time(ts: Any, ns: int) -> Any:
    return ts.types["builtin_interfaces/msg/Time"](sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def _duration(ts: Any, ns: int) -> Any:
    return ts.types["builtin_interfaces/msg/Duration"](sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def _rate(traj: Trajectory, options: Mapping[str, Any], who: str) -> float:
    rate = options.get("rate")
    if rate is None:
        return (traj.demo.n - 1) / traj.duration
    if isinstance(rate, bool) or not isinstance(rate, int | float) or not math.isfinite(rate) or not 0 < rate <= MAX_RATE:
        raise UsageError(f"{who}: rate must be a positive number of Hz (at most {MAX_RATE:g}), got {rate!r}")
    return float(rate)


def messages(traj: Trajectory, options: Mapping[str, Any], who: str) -> tuple[str, str, Any, int]:
    """(topic, type, message, log time ns) of the trajectory."""
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    rate = _rate(traj, options, who)
    start = options.get("start_time", 0.0)
    if isinstance(start, bool) or not isinstance(start, int | float) or not math.isfinite(start) or start < 0:
        raise UsageError(f"{who}: start_time must be a time >= 0 in seconds, got {start!r}")
    frame = options.get("frame_id", "base")
    if not isinstance(frame, str) or not frame:
        raise UsageError(f"{who}: frame_id must be a non-empty string, got {frame!r}")
    t = traj.times(rate)
    stamps = [int(round((float(start) + (ti - traj.t0)) * 1e9)) for ti in t]
    header = ts.types["std_msgs/msg/Header"]
    if traj.kind == "joint":
        pos, vel, acc = traj.position(t), traj.velocity(t), traj.acceleration(t)
        point = ts.types["trajectory_msgs/msg/JointTrajectoryPoint"]
        pts = [
            point(positions=pos[i], velocities=vel[i], accelerations=acc[i], effort=np.zeros(0),
                  time_from_start=_duration(ts, stamps[i] - stamps[0]))
            for i in range(len(t))
        ]
        msg = ts.types["trajectory_msgs/msg/JointTrajectory"](
            header=header(stamp=_time(ts, stamps[0]), frame_id=frame), joint_names=list(traj.axes), points=pts)
        return JOINT_TOPIC, "trajectory_msgs/msg/JointTrajectory", msg, stamps[0]
    common.require_cartesian(traj, who, "a joint demonstration is written as a JointTrajectory")
    opts = common.program_options(traj, options, who, max_name=64)
    pos = traj.position(t)
    quat, _ = common.orientations_at_times(traj, t, opts)
    pose_t, point_t, quat_t = ts.types["geometry_msgs/msg/Pose"], ts.types["geometry_msgs/msg/Point"], ts.types["geometry_msgs/msg/Quaternion"]
    stamped = ts.types["geometry_msgs/msg/PoseStamped"]
    poses = [
        stamped(header=header(stamp=_time(ts, stamps[i]), frame_id=frame),
                pose=pose_t(position=point_t(x=float(pos[i, 0]), y=float(pos[i, 1]), z=float(pos[i, 2])),
                            orientation=quat_t(x=float(quat[i, 0]), y=float(quat[i, 1]), z=float(quat[i, 2]), w=float(quat[i, 3]))))
        for i in range(len(t))
    ]
    msg = ts.types["nav_msgs/msg/Path"](header=header(stamp=_time(ts, stamps[0]), frame_id=frame), poses=poses)
    return PATH_TOPIC, "nav_msgs/msg/Path", msg, stamps[0]


class _Bag:
    name = ""
    storage = "mcap"
    capabilities = ExporterCapabilities(outputs=(), description="")

    def export(self, trajectory: Trajectory, out_dir: Path, options: Mapping[str, Any]) -> list[Path]:
        """Write the rosbag2 directory; return the files in it."""
        from rosbags.rosbag2 import Writer
        from rosbags.rosbag2.enums import StoragePlugin
        from rosbags.typesys import Stores, get_typestore

        who = self.name
        files.check_out_dir(out_dir, who)
        stem = files.identifier(options.get("name"), what=who, max_len=64, default=str(trajectory.info.get("job", "emgpost")))
        storage = options.get("storage", self.storage)
        if storage not in ("mcap", "sqlite3"):
            raise UsageError(f"{who}: storage must be mcap or sqlite3, got {storage!r}")
        dirname = f"{stem}_{self.name.replace('-', '_')}"
        files.check_free(out_dir, [dirname], who)
        topic, msgtype, msg, log_ns = messages(trajectory, options, who)
        ts = get_typestore(Stores.ROS2_HUMBLE)
        tmp = Path(atomic.mkdtemp(prefix=f".{dirname}.", suffix=".part", dir=out_dir))  # the bag folder honours the umask
        try:
            # rosbags names the storage file after the directory, so the final name is used inside the temp dir
            bag = tmp / dirname
            plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
            with Writer(bag, version=8, storage_plugin=plugin) as w:
                # where it came from, in metadata.yaml (custom_data): the bag has no other header
                for key, value in (("emgpost_version", str(trajectory.info.get("emgpost_version", "unknown"))),
                                   ("emgpost_source", str(trajectory.info.get("source", ""))),
                                   ("emgpost_units", f"{trajectory.units}, s; quaternion x y z w" if trajectory.kind == "cartesian"
                                    else f"{trajectory.units}, {trajectory.units}/s, {trajectory.units}/s^2, s")):
                    w.set_custom_data(key, value)
                conn = w.add_connection(topic, msgtype, typestore=ts)
                w.write(conn, log_ns, ts.serialize_cdr(msg, msgtype))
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


class Ros2Mcap(_Bag):
    """rosbag2 directory with MCAP storage (rosbags, the mcap reader, Foxglove and PlotJuggler open it)."""

    name = "ros2-mcap"
    storage = "mcap"
    capabilities = ExporterCapabilities(
        outputs=("<name>_ros2_mcap/metadata.yaml", "<name>_ros2_mcap/<name>_ros2_mcap.mcap"),
        description="ROS 2 bag, MCAP storage: nav_msgs/Path (cartesian) or trajectory_msgs/JointTrajectory (joint)",
    )


class Ros2Bag(_Bag):
    """rosbag2 directory with sqlite3 storage (the ``ros2 bag`` default before Iron)."""

    name = "ros2-bag"
    storage = "sqlite3"
    capabilities = ExporterCapabilities(
        outputs=("<name>_ros2_bag/metadata.yaml", "<name>_ros2_bag/<name>_ros2_bag.db3"),
        description="ROS 2 bag, sqlite3 storage: nav_msgs/Path (cartesian) or trajectory_msgs/JointTrajectory (joint)",
    )


@hookimpl
def register_exporters(register: Any) -> None:
    """Register ros2-mcap and ros2-bag."""
    register(Ros2Mcap())
    register(Ros2Bag())
