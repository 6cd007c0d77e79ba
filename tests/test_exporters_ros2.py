"""ROS 2 bags (nav_msgs/Path, trajectory_msgs/JointTrajectory): read back with rosbags and with mcap."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from emgpost import pipeline, plugins
from emgpost.errors import ExportError, UsageError
from emgpost.synth import experiment1_demo

from .conftest import EXAMPLE

import emgpost_ros2export  # noqa: E402

from .test_exporters_robots import host_with, joint_trajectory, known_rotation  # noqa: E402

mcap_reader = pytest.importorskip("mcap.reader")
mcap_ros2 = pytest.importorskip("mcap_ros2.decoder")


@pytest.fixture(scope="module")
def rhost() -> plugins.Host:
    return host_with(emgpost_ros2export)


def run(host: plugins.Host, path: Path, out: Path, exporters: tuple[str, ...], **export_options: dict) -> pipeline.JobResult:
    opts = pipeline.JobOptions(exporters=exporters, export_options=export_options)
    return pipeline.run(pipeline.Job(input=path, out=out, options=opts), host, progress=lambda _m: None)


def read_rosbags(bag: Path) -> list[tuple[str, str, int, object]]:
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as r:
        return [(c.topic, c.msgtype, t, r.deserialize(raw, c.msgtype)) for c, t, raw in r.messages()]


def read_mcap(file: Path) -> list[tuple[str, str, int, object]]:
    with file.open("rb") as fh:
        rd = mcap_reader.make_reader(fh, decoder_factories=[mcap_ros2.DecoderFactory()], validate_crcs=True)
        assert rd.get_header().profile == "ros2"
        return [(c.topic, s.name, m.log_time, d) for s, c, m, d in rd.iter_decoded_messages()]


def path_arrays(msg: object) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(stamps ns, positions, quaternions x y z w) of a nav_msgs/Path from either reader."""
    st = np.array([p.header.stamp.sec * 1_000_000_000 + p.header.stamp.nanosec for p in msg.poses])
    pos = np.array([[p.pose.position.x, p.pose.position.y, p.pose.position.z] for p in msg.poses])
    q = np.array([[p.pose.orientation.x, p.pose.orientation.y, p.pose.orientation.z, p.pose.orientation.w] for p in msg.poses])
    return st, pos, q


def test_cartesian_path_in_both_bags_and_both_readers(rhost: plugins.Host, tmp_path: Path) -> None:
    out = tmp_path / "o"
    res = run(rhost, EXAMPLE, out, ("ros2-mcap", "ros2-bag"), **{"*": {"rate": 50.0}})
    traj = res.trajectory
    t = traj.times(50.0)
    mc = out / "demo_small_ros2_mcap"
    assert sorted(p.name for p in mc.iterdir()) == ["demo_small_ros2_mcap.mcap", "metadata.yaml"]
    assert sorted(p.name for p in (out / "demo_small_ros2_bag").iterdir()) == ["demo_small_ros2_bag.db3", "metadata.yaml"]
    a = read_rosbags(mc)
    b = read_mcap(mc / "demo_small_ros2_mcap.mcap")
    c = read_rosbags(out / "demo_small_ros2_bag")
    for msgs in (a, b, c):
        assert [(m[0], m[1].replace("/msg/", "/")) for m in msgs] == [("/emgpost/path", "nav_msgs/Path")]
        msg = msgs[0][3]
        assert msg.header.frame_id == "base"
        st, pos, q = path_arrays(msg)
        assert len(st) == len(t)
        np.testing.assert_array_equal(st, np.round((t - traj.t0) * 1e9).astype(np.int64))
        np.testing.assert_array_equal(pos, traj.position(t))  # float64 end to end
        assert np.all(q == [1, 0, 0, 0])  # position-only demo: tool-down
    assert a[0][2] == b[0][2] == c[0][2] == 0
    meta = (mc / "metadata.yaml").read_text()
    assert "emgpost_source: demo_small.csv" in meta and "emgpost_version" in meta
    doc = res.manifest
    assert {o["path"] for o in doc["outputs"]} == {
        "demo_small_ros2_mcap/demo_small_ros2_mcap.mcap", "demo_small_ros2_mcap/metadata.yaml",
        "demo_small_ros2_bag/demo_small_ros2_bag.db3", "demo_small_ros2_bag/metadata.yaml"}
    assert not list(out.glob(".*")) and not list(tmp_path.glob(".*"))


def test_taught_orientation_and_options(rhost: plugins.Host, tmp_path: Path) -> None:
    demo = experiment1_demo(duration=4.0, rate=100.0, seed=2)
    csv = tmp_path / "ori.csv"
    with csv.open("w") as fh:
        fh.write("t,x,y,z,qx,qy,qz,qw,sigma\n")
        np.savetxt(fh, np.column_stack([demo.t, demo.q, known_rotation(demo.q).as_quat(), demo.sigma]), fmt="%.12f", delimiter=",")
    res = run(rhost, csv, tmp_path / "o", ("ros2-mcap",), **{"ros2-mcap": {"frame_id": "panda_link0", "start_time": 5.0, "name": "b"}})
    (msg,) = [m[3] for m in read_mcap(tmp_path / "o" / "b_ros2_mcap" / "b_ros2_mcap.mcap")]
    assert msg.header.frame_id == "panda_link0"
    st, pos, q = path_arrays(msg)
    assert st[0] == 5_000_000_000
    # the fitted orientation where there is one; else the demonstration's (the sample times are its own)
    traj = res.trajectory
    fitted = traj.quaternion(traj.times(None)) if hasattr(traj, "quaternion") else None
    expect = fitted if fitted is not None else traj.demo.quat
    dots = np.abs(np.einsum("ij,ij->i", q, expect))
    assert np.all(dots > 1 - 1e-12)


def test_joint_trajectory(tmp_path: Path) -> None:
    traj = joint_trajectory()
    paths = emgpost_ros2export.Ros2Mcap().export(traj, tmp_path, {"rate": 100.0})
    bag = tmp_path / "joints_ros2_mcap"
    assert {p.parent for p in paths} == {bag}
    t = traj.times(100.0)
    for msgs in (read_rosbags(bag), read_mcap(bag / "joints_ros2_mcap.mcap")):
        ((topic, mtype, _, msg),) = msgs
        assert topic == "/emgpost/joint_trajectory" and mtype.replace("/msg/", "/") == "trajectory_msgs/JointTrajectory"
        assert list(msg.joint_names) == [f"joint{k}" for k in range(1, 7)]
        pos = np.array([p.positions for p in msg.points])
        vel = np.array([p.velocities for p in msg.points])
        acc = np.array([p.accelerations for p in msg.points])
        tfs = np.array([p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec for p in msg.points])
        np.testing.assert_array_equal(pos, traj.position(t))
        np.testing.assert_array_equal(vel, traj.velocity(t))
        np.testing.assert_array_equal(acc, traj.acceleration(t))
        np.testing.assert_allclose(tfs, t - t[0], atol=1e-9)
        assert np.all(np.diff(tfs) > 0)


@pytest.mark.parametrize("rate", [0, -5, float("nan"), "fast"])
def test_bad_rate(rhost: plugins.Host, tmp_path: Path, rate: object) -> None:
    with pytest.raises(UsageError, match="rate must be a positive number of Hz"):
        run(rhost, EXAMPLE, tmp_path / "o", ("ros2-mcap",), **{"ros2-mcap": {"rate": rate}})
    assert not (tmp_path / "o").exists() and not list(tmp_path.glob(".*"))


def test_missing_output_and_clash(tmp_path: Path) -> None:
    traj = joint_trajectory()
    with pytest.raises(ExportError, match="does not exist"):
        emgpost_ros2export.Ros2Bag().export(traj, tmp_path / "nope", {})
    emgpost_ros2export.Ros2Bag().export(traj, tmp_path, {})
    before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
    with pytest.raises(ExportError, match="joints_ros2_bag already exists"):
        emgpost_ros2export.Ros2Bag().export(traj, tmp_path, {})
    assert sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*")) == before
