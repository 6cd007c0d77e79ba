"""ROS 2 bags as time series on the demonstration's clock: written from real bags, read back with
rosbags (both storages) and with Foxglove's mcap + mcap-ros2 (MCAP), checked against the spline."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

import emgpost_ros2export
from emgpost.errors import ExportError, UsageError
from emgpost.jobs import pipeline, plugins
from emgpost.testing import bagfixtures
from emgpost.testing.synth import experiment1_demo
from emgpost_ros2export import cdr

from ...conftest import EXAMPLE
from ...plugins.exporters.test_program_paths import joint_bag
from .programs import host_with, joint_trajectory, write_oriented_csv

mcap_reader = pytest.importorskip("mcap.reader")
mcap_ros2 = pytest.importorskip("mcap_ros2.decoder")

TURTLE = (
    Path(__file__).resolve().parents[4]
    / "shared"
    / "fixtures"
    / "third_party"
    / "ros-bags"
    / "rosbag.js"
    / "fixtures"
    / "example.bag"
)
SERIES_CART = ["/emgpost/pose", "/emgpost/twist", "/emgpost/accel", "/emgpost/sigma", "/emgpost/rho"]
TYPES = {
    "/emgpost/pose": "geometry_msgs/PoseStamped",
    "/emgpost/twist": "geometry_msgs/TwistStamped",
    "/emgpost/accel": "geometry_msgs/AccelStamped",
    "/emgpost/sigma": "std_msgs/Float64",
    "/emgpost/rho": "std_msgs/Float64",
    "/emgpost/path": "nav_msgs/Path",
    "/emgpost/joint_states": "sensor_msgs/JointState",
    "/emgpost/joint_trajectory": "trajectory_msgs/JointTrajectory",
}


@pytest.fixture(scope="module")
def rhost() -> plugins.Host:
    return host_with(emgpost_ros2export)


def run(
    host: plugins.Host,
    path: Path,
    out: Path,
    exporters: tuple[str, ...],
    reader_options: dict | None = None,
    **export_options: dict,
) -> pipeline.JobResult:
    opts = pipeline.JobOptions(exporters=exporters, export_options=export_options, reader_options=reader_options or {})
    return pipeline.run(pipeline.Job(input=path, out=out, options=opts), host, progress=lambda _m: None)


Messages = dict[str, list[tuple[int, object]]]  # topic -> [(log time ns, message)], in file order


def read_rosbags(bag: Path) -> tuple[Messages, list[tuple[str, int]]]:
    """Per topic (log time, message), and the (topic, log time) order of the whole file."""
    per: Messages = defaultdict(list)
    order = []
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as r:
        for c, t, raw in r.messages():
            assert TYPES[c.topic] == c.msgtype.replace("/msg/", "/")
            per[c.topic].append((t, r.deserialize(raw, c.msgtype)))
            order.append((c.topic, t))
    return dict(per), order


def read_mcap(file: Path) -> tuple[Messages, list[tuple[str, int]]]:
    per: Messages = defaultdict(list)
    order = []
    with file.open("rb") as fh:
        rd = mcap_reader.make_reader(fh, decoder_factories=[mcap_ros2.DecoderFactory()], validate_crcs=True)
        assert rd.get_header().profile == "ros2"
        for s, c, m, d in rd.iter_decoded_messages(log_time_order=False):
            assert TYPES[c.topic] == s.name.replace("/msg/", "/")
            assert m.publish_time == m.log_time
            per[c.topic].append((m.log_time, d))
            order.append((c.topic, m.log_time))
    return dict(per), order


def custom_data(bag: Path) -> dict[str, str]:
    """metadata.yaml's custom_data (ruamel.yaml: rosbags' own YAML library)."""
    from ruamel.yaml import YAML

    return dict(
        YAML(typ="safe").load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]["custom_data"]
    )


def ns(stamp: object) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def xyz(v: object) -> list[float]:
    return [v.x, v.y, v.z]


def path_arrays(msg: object) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(stamps ns, positions, quaternions x y z w) of a nav_msgs/Path from either reader."""
    st = np.array([ns(p.header.stamp) for p in msg.poses])
    pos = np.array([xyz(p.pose.position) for p in msg.poses])
    q = np.array(
        [[p.pose.orientation.x, p.pose.orientation.y, p.pose.orientation.z, p.pose.orientation.w] for p in msg.poses]
    )
    return st, pos, q


def check_clock(per: Messages, order: list[tuple[str, int]], series: list[str], stamps: np.ndarray) -> None:
    """Every series holds one message per sample at ``stamps`` (log time = header stamp), interleaved in time order."""
    for topic in series:
        logs = np.array([t for t, _ in per[topic]])
        np.testing.assert_array_equal(logs, stamps, err_msg=topic)
        if hasattr(per[topic][0][1], "header"):
            np.testing.assert_array_equal([ns(m.header.stamp) for _, m in per[topic]], stamps, err_msg=topic)
    times = [t for _, t in order]
    assert times == sorted(times)  # the whole file in time order: topics interleaved, not one after another
    assert [tp for tp, _ in order[: 1 + len(series) * 2]][1:] == series * 2


@pytest.fixture(scope="module")
def ros2_demo(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, object]:
    """A real rosbag2 (MCAP storage) of the synthetic demo: PoseStamped with orientation + a stamped σ topic, on a 2023 clock."""
    demo = experiment1_demo(duration=4.0, rate=100.0, seed=2)
    path = bagfixtures.write_demo(demo, tmp_path_factory.mktemp("bag") / "demo_ros2", "ros2-mcap")
    return path, demo


def at_100_hz(rhost: plugins.Host, src: Path, out: Path) -> pipeline.JobResult:
    """``src`` (a bag without σ: constant σ 0.5) to ros2-mcap at 100 Hz."""
    return run(
        rhost, src, out, ("ros2-mcap",), reader_options={"constant_sigma": 0.5}, **{"ros2-mcap": {"rate": 100.0}}
    )


def test_bag_demo_time_series_both_bags_both_readers(
    rhost: plugins.Host, ros2_demo: tuple[Path, object], tmp_path: Path
) -> None:
    src, demo = ros2_demo
    out = tmp_path / "o"
    res = run(rhost, src, out, ("ros2-mcap", "ros2-bag"), **{"*": {"rate": 50.0}})
    traj = res.trajectory
    assert traj.demo.meta["t0_ns"] == bagfixtures.START_NS + round(demo.t[0] * 1e9)
    assert traj.demo.meta["frame_id"] == "base" and "header.frame_id" in traj.demo.meta["frame_id_source"]
    t = traj.times(50.0)
    assert traj.duration == 3.99 and len(t) == 201  # floor(3.99 s × 50 Hz) + 1 samples, and t1 itself
    stamps = traj.demo.meta["t0_ns"] + np.round((t - traj.t0) * 1e9).astype(np.int64)
    assert stamps[0] == bagfixtures.START_NS and stamps[-1] - stamps[0] == round(
        traj.duration * 1e9
    )  # the demo's own clock and span
    mc, sq = out / "demo_ros2_ros2_mcap", out / "demo_ros2_ros2_bag"
    assert sorted(p.name for p in mc.iterdir()) == ["demo_ros2_ros2_mcap.mcap", "metadata.yaml"]
    assert sorted(p.name for p in sq.iterdir()) == ["demo_ros2_ros2_bag.db3", "metadata.yaml"]
    pos, vel, acc, rho = traj.position(t), traj.velocity(t), traj.acceleration(t), traj.tolerance_at(t)
    quat = traj.quaternion(t)
    assert quat is not None  # the bag's orientation was fitted
    u = traj.time_law(t - traj.t0)[0]
    sigma = np.interp(u, traj.u, traj.demo.sigma)
    for per, order in (read_rosbags(mc), read_mcap(mc / "demo_ros2_ros2_mcap.mcap"), read_rosbags(sq)):
        assert sorted(per) == sorted([*SERIES_CART, "/emgpost/path"])
        assert {k: len(v) for k, v in per.items()} == {**{k: 201 for k in SERIES_CART}, "/emgpost/path": 1}
        check_clock(per, order, SERIES_CART, stamps)
        assert order[0] == ("/emgpost/path", stamps[0])
        poses = [m for _, m in per["/emgpost/pose"]]
        assert {m.header.frame_id for m in poses} == {"base"}
        np.testing.assert_array_equal([xyz(m.pose.position) for m in poses], pos)  # float64 end to end
        q = np.array(
            [[m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z, m.pose.orientation.w] for m in poses]
        )
        assert np.all(np.abs(np.einsum("ij,ij->i", q, quat)) > 1 - 1e-12)
        tw = [m.twist for _, m in per["/emgpost/twist"]]
        np.testing.assert_array_equal([xyz(m.linear) for m in tw], vel)
        ac = [m.accel for _, m in per["/emgpost/accel"]]
        np.testing.assert_array_equal([xyz(m.linear) for m in ac], acc)
        np.testing.assert_array_equal([m.data for _, m in per["/emgpost/rho"]], rho)
        np.testing.assert_array_equal([m.data for _, m in per["/emgpost/sigma"]], sigma)
        # angular velocity and acceleration from the fitted orientation: the derivative of the written quaternions
        w = np.array([xyz(m.angular) for m in tw])
        al = np.array([xyz(m.angular) for m in ac])
        dq = np.gradient(q, t, axis=0)
        conj = q * [-1, -1, -1, 1]
        qx, qy, qz, qw = dq.T
        cx, cy, cz, cw = conj.T
        w_num = 2 * np.stack(
            [
                qw * cx + qx * cw + qy * cz - qz * cy,
                qw * cy - qx * cz + qy * cw + qz * cx,
                qw * cz + qx * cy - qy * cx + qz * cw,
            ],
            axis=1,
        )
        assert np.abs(w).max() > 0.05
        np.testing.assert_allclose(w[2:-2], w_num[2:-2], atol=2e-3 * np.abs(w).max())
        np.testing.assert_allclose(al[2:-2], np.gradient(w, t, axis=0)[2:-2], atol=2e-2 * np.abs(al).max())
        ((_, path),) = per["/emgpost/path"]
        st, ppos, pq = path_arrays(path)
        np.testing.assert_array_equal(st, stamps)
        np.testing.assert_array_equal(ppos, pos)
        np.testing.assert_array_equal(pq, q)
        assert path.header.frame_id == "base" and ns(path.header.stamp) == stamps[0]
    # σ and ρ are the manifest's
    doc = res.manifest
    assert (
        doc["tolerance"]["rho_used_min"] - 1e-15 <= rho.min() and rho.max() <= doc["tolerance"]["rho_used_max"] + 1e-15
    )
    assert abs(np.median(traj.demo.sigma) - doc["stiffness"]["sigma_median"]) < 1e-12
    meta = custom_data(mc)
    assert meta["emgpost_source"] == "demo_ros2" and "t0_ns = 1700000000000000000" in meta["emgpost_clock"]
    assert meta["emgpost_angular"].startswith("from the fitted orientation") and "emgpost_plane" not in meta
    assert {o["path"] for o in doc["outputs"]} == {
        "demo_ros2_ros2_mcap/demo_ros2_ros2_mcap.mcap",
        "demo_ros2_ros2_mcap/metadata.yaml",
        "demo_ros2_ros2_bag/demo_ros2_ros2_bag.db3",
        "demo_ros2_ros2_bag/metadata.yaml",
    }
    assert not list(out.glob(".*")) and not list(tmp_path.glob(".*"))


def test_ros1_bag_default_rate_and_frame_options(rhost: plugins.Host, tmp_path: Path) -> None:
    """A ROS 1 bag at its own rate; the reader option frame_id names the frame, the exporter option overrides it."""
    demo = experiment1_demo(duration=3.0, rate=100.0, seed=4)
    src = bagfixtures.write_demo(demo, tmp_path / "arm.bag", "ros1", start_ns=1_765_000_000_123_456_789)
    res = run(
        rhost,
        src,
        tmp_path / "o",
        ("ros2-mcap", "ros2-bag"),
        reader_options={"frame_id": "panda_link0"},
        **{"ros2-bag": {"frame_id": "world"}},
    )
    traj = res.trajectory
    t = traj.times((traj.demo.n - 1) / traj.duration)
    stamps = 1_765_000_000_123_456_789 + np.round((t - traj.t0) * 1e9).astype(np.int64)
    assert len(t) == traj.demo.n == 300
    for bag, frame in (("arm_ros2_mcap", "panda_link0"), ("arm_ros2_bag", "world")):
        per, order = read_rosbags(tmp_path / "o" / bag)
        check_clock(per, order, SERIES_CART, stamps)
        assert {m.header.frame_id for _, m in per["/emgpost/pose"]} == {frame}
        assert per["/emgpost/path"][0][1].header.frame_id == frame
        np.testing.assert_array_equal([xyz(m.pose.position) for _, m in per["/emgpost/pose"]], traj.position(t))


def test_cli_run_bag_to_both_bags(tmp_path: Path) -> None:
    """``emgpost run BAG -e ros2-mcap,ros2-bag --reader-option frame_id=...`` as a user types it."""
    from emgpost.app import cli

    demo = experiment1_demo(duration=2.0, rate=200.0, seed=1)
    src = bagfixtures.write_demo(demo, tmp_path / "demo.bag", "ros1")
    out = tmp_path / "out"
    assert (
        cli.main(
            [
                "run",
                str(src),
                "--out",
                str(out),
                "-e",
                "ros2-mcap,ros2-bag",
                "--reader-option",
                "frame_id=panda_link0",
                "-q",
            ]
        )
        == 0
    )
    stamps = bagfixtures.START_NS + np.round(demo.t * 1e9).astype(
        np.int64
    )  # at the demo's own rate: its own sample times
    for per, order in (read_mcap(out / "demo_ros2_mcap" / "demo_ros2_mcap.mcap"), read_rosbags(out / "demo_ros2_bag")):
        check_clock(per, order, SERIES_CART, stamps)
        assert {m.header.frame_id for _, m in per["/emgpost/twist"]} == {"panda_link0"}
        assert len(per["/emgpost/path"][0][1].poses) == demo.t.size == 400


def test_csv_has_no_clock_and_start_time(rhost: plugins.Host, tmp_path: Path) -> None:
    out = tmp_path / "o"
    run(rhost, EXAMPLE, out, ("ros2-mcap",), **{"*": {"rate": 50.0}})
    per, order = read_mcap(out / "demo_small_ros2_mcap" / "demo_small_ros2_mcap.mcap")
    assert order[0] == ("/emgpost/path", 0)  # no clock in a CSV: t0 at 0
    assert per["/emgpost/pose"][0][0] == 0 and per["/emgpost/pose"][0][1].header.frame_id == "base"
    q = per["/emgpost/pose"][5][1].pose.orientation
    assert [q.x, q.y, q.z, q.w] == [1, 0, 0, 0]  # position-only 3-D demo: tool-down
    assert {xyz(m.twist.angular) == [0, 0, 0] for _, m in per["/emgpost/twist"]} == {True}
    assert custom_data(out / "demo_small_ros2_mcap")["emgpost_angular"].startswith("zero: no fitted orientation")


def test_taught_orientation_and_options(rhost: plugins.Host, tmp_path: Path) -> None:
    csv = write_oriented_csv(experiment1_demo(duration=4.0, rate=100.0, seed=2), tmp_path / "ori.csv")
    res = run(
        rhost,
        csv,
        tmp_path / "o",
        ("ros2-mcap",),
        **{"ros2-mcap": {"frame_id": "panda_link0", "start_time": 5.0, "name": "b"}},
    )
    per, _ = read_mcap(tmp_path / "o" / "b_ros2_mcap" / "b_ros2_mcap.mcap")
    ((log, msg),) = per["/emgpost/path"]
    assert msg.header.frame_id == "panda_link0"
    st, pos, q = path_arrays(msg)
    assert st[0] == log == per["/emgpost/pose"][0][0] == 5_000_000_000
    traj = res.trajectory
    fitted = traj.quaternion(traj.times(None))
    expect = fitted if fitted is not None else traj.demo.quat
    dots = np.abs(np.einsum("ij,ij->i", q, expect))
    assert np.all(dots > 1 - 1e-12)


def test_joint_bag_joint_states_and_trajectory(rhost: plugins.Host, tmp_path: Path) -> None:
    """A real rosbag2 JointState bag gives a JointTrajectory plus a JointState series on its own clock."""
    src = joint_bag(tmp_path)
    res = at_100_hz(rhost, src, tmp_path / "o")
    traj = res.trajectory
    t = traj.times(100.0)
    assert len(t) == 800
    stamps = 1_700_000_000_000_000_000 + np.round((t - traj.t0) * 1e9).astype(np.int64)
    bag = tmp_path / "o" / "arm_bag_ros2_mcap"
    names = [f"joint_{k + 1}" for k in range(6)]
    series = ["/emgpost/joint_states", "/emgpost/sigma", "/emgpost/rho"]
    for per, order in (read_rosbags(bag), read_mcap(bag / "arm_bag_ros2_mcap.mcap")):
        assert sorted(per) == sorted([*series, "/emgpost/joint_trajectory"])
        check_clock(per, order, series, stamps)
        js = [m for _, m in per["/emgpost/joint_states"]]
        assert {tuple(m.name) for m in js} == {tuple(names)}
        np.testing.assert_array_equal([m.position for m in js], traj.position(t))
        np.testing.assert_array_equal([m.velocity for m in js], traj.velocity(t))
        assert all(len(m.effort) == 0 for m in js)
        np.testing.assert_array_equal([m.data for _, m in per["/emgpost/sigma"]], np.full(800, 0.5))
        np.testing.assert_array_equal([m.data for _, m in per["/emgpost/rho"]], traj.tolerance_at(t))
        ((log, jt),) = per["/emgpost/joint_trajectory"]
        assert log == stamps[0] == ns(jt.header.stamp) and list(jt.joint_names) == names
        np.testing.assert_array_equal([p.positions for p in jt.points], traj.position(t))
        np.testing.assert_array_equal([p.accelerations for p in jt.points], traj.acceleration(t))
        tfs = np.array([p.time_from_start.sec * 1_000_000_000 + p.time_from_start.nanosec for p in jt.points])
        np.testing.assert_array_equal(tfs, stamps - stamps[0])


def planar_bag(path: Path, start_ns: int) -> Path:
    """A rosbag2 (sqlite3) of geometry_msgs/Pose2D (no header: the log time is the sample time), x-y only."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    ts = get_typestore(Stores.ROS2_HUMBLE)
    pose2d = ts.types["geometry_msgs/msg/Pose2D"]
    t = np.arange(300) / 100.0
    with Writer(path, version=9, storage_plugin=StoragePlugin.SQLITE3) as w:
        c = w.add_connection("/robot/pose2d", "geometry_msgs/msg/Pose2D", typestore=ts)
        for ti in t:
            msg = pose2d(x=0.3 * np.cos(ti), y=0.2 * np.sin(1.3 * ti), theta=0.0)
            w.write(c, start_ns + int(round(ti * 1e9)), ts.serialize_cdr(msg, "geometry_msgs/msg/Pose2D"))
    return path


def check_planar(per: Messages, traj: object, t: np.ndarray) -> None:
    pos = np.array([xyz(m.pose.position) for _, m in per["/emgpost/pose"]])
    np.testing.assert_array_equal(pos[:, :2], traj.position(t))
    assert np.all(pos[:, 2] == 0)
    for topic, part in (("/emgpost/twist", "twist"), ("/emgpost/accel", "accel")):
        lin = np.array([xyz(getattr(m, part).linear) for _, m in per[topic]])
        assert np.all(lin[:, 2] == 0)
    np.testing.assert_array_equal(
        np.array([xyz(m.twist.linear) for _, m in per["/emgpost/twist"]])[:, :2], traj.velocity(t)
    )
    assert np.all(path_arrays(per["/emgpost/path"][0][1])[1][:, 2] == 0)


def test_planar_demo_exports_with_z_zero(rhost: plugins.Host, tmp_path: Path) -> None:
    src = planar_bag(tmp_path / "planar", 1_700_000_100_000_000_000)
    res = at_100_hz(rhost, src, tmp_path / "o")
    traj = res.trajectory
    assert traj.axes == ("x", "y")
    t = traj.times(100.0)
    stamps = 1_700_000_100_000_000_000 + np.round((t - traj.t0) * 1e9).astype(np.int64)
    bag = tmp_path / "o" / "planar_ros2_mcap"
    for per, order in (read_rosbags(bag), read_mcap(bag / "planar_ros2_mcap.mcap")):
        check_clock(per, order, SERIES_CART, stamps)
        check_planar(per, traj, t)
    assert "x-y plane of frame base, z = 0" in custom_data(bag)["emgpost_plane"]


@pytest.mark.skipif(not TURTLE.is_file(), reason="../shared/fixtures/third_party (the real turtlesim bag) is not here")
def test_real_turtlesim_bag(rhost: plugins.Host, tmp_path: Path) -> None:
    """The real turtlesim recording (rosbag.js fixtures, read in place): 2-D, its own 2014 clock, theta fitted."""
    res = run(
        rhost,
        TURTLE,
        tmp_path / "o",
        ("ros2-mcap", "ros2-bag"),
        reader_options={"pose_topic": "/turtle1/pose", "constant_sigma": 0.5},
    )
    traj = res.trajectory
    t = traj.times((traj.demo.n - 1) / traj.duration)
    stamps = traj.demo.meta["t0_ns"] + np.round((t - traj.t0) * 1e9).astype(np.int64)
    with AnyReader([TURTLE]) as r:  # turtlesim/Pose has no header: the log time is the sample time
        first = min(t for c, t, _ in r.messages(connections=[c for c in r.connections if c.topic == "/turtle1/pose"]))
    assert stamps[0] == first == 1_396_293_888_056_045_055  # 2014-03-31
    for per, order in (
        read_rosbags(tmp_path / "o" / "example_ros2_mcap"),
        read_rosbags(tmp_path / "o" / "example_ros2_bag"),
    ):
        check_clock(per, order, SERIES_CART, stamps)
        check_planar(per, traj, t)


@pytest.mark.parametrize("d", [1, 2, 3, 6])
@pytest.mark.parametrize("frame", ["", "b", "base", "odom_0", "ünï"])
def test_cdr_matches_rosbags(d: int, frame: str) -> None:
    """The column-wise serializer gives rosbags' bytes for sequences whose elements alternate alignment."""
    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types
    rng = np.random.default_rng(d)
    for n in range(1, 6):
        p, v, a = (rng.normal(size=(n, d)) for _ in range(3))
        ds, dn = np.arange(n) * 3, rng.integers(0, 10**9, n)
        names = [f"j{k}" * (k + 1) for k in range(d)]
        head = [("i4", "sec"), ("u4", "nanosec"), ("str", frame), ("strs", names)]
        elem = [("f8s", "p", d), ("f8s", "v", d), ("f8s", "a", d), ("u4c", 0), ("i4", "ds"), ("u4", "dn")]
        raw = cdr.with_sequence(
            head,
            {"sec": np.array([7]), "nanosec": np.array([9])},
            elem,
            {"p": p, "v": v, "a": a, "ds": ds, "dn": dn},
            n,
        )
        msg = T["trajectory_msgs/msg/JointTrajectory"](
            header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=7, nanosec=9), frame_id=frame),
            joint_names=names,
            points=[
                T["trajectory_msgs/msg/JointTrajectoryPoint"](
                    positions=p[i],
                    velocities=v[i],
                    accelerations=a[i],
                    effort=np.zeros(0),
                    time_from_start=T["builtin_interfaces/msg/Duration"](sec=int(ds[i]), nanosec=int(dn[i])),
                )
                for i in range(n)
            ],
        )
        assert raw == bytes(ts.serialize_cdr(msg, "trajectory_msgs/msg/JointTrajectory"))


def test_joint_trajectory_object(tmp_path: Path) -> None:
    traj = joint_trajectory()
    paths = emgpost_ros2export.Ros2Mcap().export(traj, tmp_path, {"rate": 100.0})
    bag = tmp_path / "joints_ros2_mcap"
    assert {p.parent for p in paths} == {bag}
    t = traj.times(100.0)
    for per, _ in (read_rosbags(bag), read_mcap(bag / "joints_ros2_mcap.mcap")):
        assert "/emgpost/sigma" not in per  # this trajectory carries no σ
        ((_, msg),) = per["/emgpost/joint_trajectory"]
        assert list(msg.joint_names) == [f"joint{k}" for k in range(1, 7)]
        np.testing.assert_array_equal([p.positions for p in msg.points], traj.position(t))
        np.testing.assert_array_equal([p.velocities for p in msg.points], traj.velocity(t))
        np.testing.assert_array_equal([p.accelerations for p in msg.points], traj.acceleration(t))
        tfs = np.array([p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec for p in msg.points])
        np.testing.assert_allclose(tfs, t - t[0], atol=1e-9)
        assert per["/emgpost/joint_states"][0][0] == 0  # no clock: starts at 0


@pytest.mark.parametrize("rate", [0, -5, float("nan"), "fast"])
def test_bad_rate(rhost: plugins.Host, tmp_path: Path, rate: object) -> None:
    with pytest.raises(UsageError, match="rate must be a positive number of Hz"):
        run(rhost, EXAMPLE, tmp_path / "o", ("ros2-mcap",), **{"ros2-mcap": {"rate": rate}})
    assert not (tmp_path / "o").exists() and not list(tmp_path.glob(".*"))


@pytest.mark.parametrize("frame", ["", "a\x00b", "line\nbreak", 5])
def test_bad_frame_id(rhost: plugins.Host, tmp_path: Path, frame: object) -> None:
    # "" and 5: refused before the read by the declaration; the unprintable ones by the exporter
    with pytest.raises(UsageError, match=r"frame_id(=.*:)? must be"):
        run(rhost, EXAMPLE, tmp_path / "o", ("ros2-mcap",), **{"ros2-mcap": {"frame_id": frame}})


@pytest.mark.parametrize(
    ("given", "frame"), [("/odom", "odom"), ("tool0 ", "tool0 "), ("a\nb", "base"), ("x" * 300, "base"), (7, "base")]
)
def test_frame_from_the_input(given: object, frame: str) -> None:
    """The input's frame id is data: a ROS 1 leading slash goes, an unprintable or overlong one falls back to base."""
    import dataclasses

    traj = joint_trajectory()
    traj = dataclasses.replace(
        traj, demo=dataclasses.replace(traj.demo, meta={"frame_id": given, "frame_id_source": "test"})
    )
    got, why = emgpost_ros2export.frame_of(traj, {}, "ros2-mcap")
    assert got == frame
    assert (why == "test") == (frame != "base") and (frame != "base" or "frame" in why)


def test_missing_output_and_clash(tmp_path: Path) -> None:
    traj = joint_trajectory()
    with pytest.raises(ExportError, match="does not exist"):
        emgpost_ros2export.Ros2Bag().export(traj, tmp_path / "nope", {})
    emgpost_ros2export.Ros2Bag().export(traj, tmp_path, {})
    before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
    with pytest.raises(ExportError, match="joints_ros2_bag already exists"):
        emgpost_ros2export.Ros2Bag().export(traj, tmp_path, {})
    assert sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*")) == before


def test_sigma_from_raw_emg_is_a_time_series(rhost: plugins.Host, tmp_path: Path) -> None:
    """σ computed by the sEMG chain (no σ column) is written on /emgpost/sigma, equal to the job's σ at each sample."""
    from emgpost.testing.synth_emg import write_demo_with_emg

    (tmp_path / "d").mkdir()
    files = write_demo_with_emg(tmp_path / "d", duration=8.0)
    out = tmp_path / "o"
    res = run(rhost, files["pose"], out, ("ros2-mcap",), **{"*": {"rate": 50.0}})
    traj = res.trajectory
    assert traj.demo.sigma is None and traj.sigma is not None  # the chain's σ, not the input's
    per, _order = read_mcap(out / "demo_emg_ros2_mcap" / "demo_emg_ros2_mcap.mcap")
    got = np.array([m.data for _, m in per["/emgpost/sigma"]])
    t = traj.times(50.0)
    want = np.interp(traj._u(t)[0], traj.u, traj.sigma)
    assert len(got) == len(t) and np.nanmax(np.abs(got - want)) < 1e-12 and np.nanmax(got) > 0.5
    assert res.manifest["stiffness"]["source"] == "sEMG chain"
