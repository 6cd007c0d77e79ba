"""The rosbag and mcap readers read back what emgpost.testing.bagfixtures wrote, in every format.

Every format reads back to the arrays it was written from (t and q exactly, sigma and EMG to float32), with the
numpy fast path and with per-message decoding giving identical arrays; every format fits the same trajectory."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

import emgpost_ros.columns as columns
import emgpost_ros.mcap
import emgpost_ros.recording as extract
import emgpost_ros.rosbag
from emgpost.errors import InputError
from emgpost.testing import bagfixtures as bf
from emgpost.testing.bagfixtures import write_demo
from emgpost.testing.synth import SyntheticDemo, experiment1_demo
from emgpost.types import EmgStream

from ...conftest import cli_run
from .bags import MCAP, ROSBAG, ROSBAGS, assert_same_demo, collected, needs_shared, reader_for


@pytest.mark.parametrize("fmt", bf.FORMATS)
def test_every_format_reads_back_the_synthetic_demo(
    fmt: str, files: dict[str, Path], demo: SyntheticDemo, emg: EmgStream
) -> None:
    path = files[fmt]
    chosen = [r for r in (MCAP, ROSBAG) if r.can_read(path)]
    assert chosen == [reader_for(fmt)], f"{fmt}: exactly one reader must claim {path.name}"
    d = reader_for(fmt).read(path, {})
    assert_same_demo(d, demo, emg)
    assert d.mvc is not None and d.mvc.x.shape[1] == 8 and abs(d.mvc.rate - 500.0) < 1e-6
    topics = d.meta["topics"]
    assert topics["pose"]["topic"] == bf.POSE_TOPIC and topics["sigma"]["topic"] == bf.SIGMA_TOPIC
    assert topics["emg"]["topic"] == bf.EMG_TOPIC and topics["mvc"]["topic"] == bf.MVC_TOPIC
    assert topics["pose"]["time_source"] == "header" and topics["sigma"]["resampled"] is False
    if fmt not in ("mcap-json", "mcap-protobuf"):  # ROS wire formats take the numpy path
        assert {v["decoder"] for v in topics.values()} == {"numpy"}, topics


@pytest.mark.parametrize("fmt", ["ros1", "ros2-sqlite3", "ros2-mcap", "mcap-ros1", "mcap-json"])
def test_fast_path_gives_the_arrays_per_message_decoding_gives(
    fmt: str, files: dict[str, Path], monkeypatch: pytest.MonkeyPatch
) -> None:
    fast = reader_for(fmt).read(files[fmt], {})
    monkeypatch.setattr(columns, "FAST_PATH", False)
    slow = reader_for(fmt).read(files[fmt], {})
    assert all(v["decoder"] != "numpy" for v in slow.meta["topics"].values())
    for name in ("t", "q", "quat", "sigma"):
        np.testing.assert_array_equal(getattr(fast, name), getattr(slow, name))
    for name in ("emg", "mvc"):
        np.testing.assert_array_equal(getattr(fast, name).x, getattr(slow, name).x)
        np.testing.assert_array_equal(getattr(fast, name).t, getattr(slow, name).t)


@pytest.mark.parametrize("compression", [None, "zstd"])
def test_bulk_mcap_read_gives_what_rosbags_iterator_gives(
    compression: str | None, tmp_path: Path, demo: SyntheticDemo, emg: EmgStream, monkeypatch: pytest.MonkeyPatch
) -> None:
    mvc = bf.synthetic_emg(demo, rate=500.0, channels=8, seed=12)
    path = bf.write_demo(demo, tmp_path / "b", "ros2-mcap", emg=emg, mvc=mvc, compression=compression)
    fast, slow = collected(path, True, monkeypatch), collected(path, False, monkeypatch)
    assert isinstance(fast, dict) and fast == slow
    storage = next(path.glob("*.mcap"))
    assert collected(storage, True, monkeypatch) == collected(storage, False, monkeypatch)
    monkeypatch.setattr(emgpost_ros.rosbag, "FAST_READ", True)
    with emgpost_ros.rosbag.RosbagSource(path) as source:
        assert isinstance(source.collect([bf.POSE_TOPIC])[bf.POSE_TOPIC].raws, extract.PackedRaws)


@pytest.mark.parametrize(
    ("fmt", "compression"),
    [("ros1", "lz4"), ("ros1", "bz2"), ("ros2-mcap", "zstd"), ("mcap-json", "zstd"), ("mcap-ros1", "lz4")],
)
def test_compressed_files_read_the_same(
    fmt: str, compression: str, tmp_path: Path, demo: SyntheticDemo, emg: EmgStream
) -> None:
    path = bf.write_demo(demo, tmp_path / f"c{bf.SUFFIX[fmt]}", fmt, emg=emg, compression=compression)
    assert_same_demo(reader_for(fmt).read(path, {}), demo, emg)


@pytest.mark.parametrize("fmt", ["ros1", "ros2-sqlite3", "mcap-json"])
def test_unstamped_sigma_and_batched_emg(fmt: str, tmp_path: Path, demo: SyntheticDemo, emg: EmgStream) -> None:
    path = bf.write_demo(demo, tmp_path / f"b{bf.SUFFIX[fmt]}", fmt, emg=emg, sigma_type="float32", emg_batch=10)
    opts = {"emg_channels": 8, "emg_rate": 1000.0}
    d = reader_for(fmt).read(path, opts)
    assert d.meta["topics"]["sigma"]["time_source"] == "log"
    assert d.meta["topics"]["emg"]["samples_per_message"] == 10
    k = emg.t.size // 10 * 10  # the writer drops an incomplete last batch
    whole = EmgStream(t=emg.t[:k], x=emg.x[:k], channels=emg.channels)
    assert_same_demo(d, demo, whole)
    inferred = reader_for(fmt).read(path, {"emg_samples_per_message": 10})  # rate from the message spacing
    np.testing.assert_allclose(inferred.emg.t, whole.t, rtol=0, atol=1e-9)


def test_explicit_selection_log_time_and_constant_sigma(files: dict[str, Path], demo: SyntheticDemo) -> None:
    h = ROSBAG.read(files["ros1"], {"time_source": "header"})  # EMG (Float32MultiArray) has no stamp: log time
    assert h.meta["topics"]["emg"]["time_source"] == "log" and any("no header stamp" in n for n in h.meta["notes"])
    with pytest.raises(
        InputError,
        match=r"topic /emg/raw \(std_msgs/msg/Float32MultiArray\) has no header stamp; "
        r"use emg_time_source=log",
    ):
        ROSBAG.read(files["ros1"], {"emg_time_source": "header"})
    opts = {
        "pose_topic": bf.POSE_TOPIC,
        "sigma_topic": "none",
        "emg_topic": "none",
        "mvc_topic": "none",
        "time_source": "log",
    }
    d = ROSBAG.read(files["ros2-sqlite3"], opts)
    assert d.sigma is None and d.emg is None and d.mvc is None
    assert d.meta["topics"]["pose"]["time_source"] == "log"
    np.testing.assert_allclose(d.t, demo.t, atol=1e-12)  # the recorder's constant lag cancels
    c = MCAP.read(files["mcap-json"], {"constant_sigma": 0.25, "emg_topic": "none"})
    assert np.all(c.sigma == 0.25) and "constant_sigma" in " ".join(c.meta["notes"])


def test_sigma_on_its_own_clock_is_resampled_onto_the_pose(tmp_path: Path, demo: SyntheticDemo) -> None:
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    path = tmp_path / "resample"
    pose_ns = bf.START_NS + np.round(demo.t * 1e9).astype(np.int64)
    t_sig = np.arange(0.0, demo.t[-1] + 0.01, 0.004)  # 250 Hz
    sig = 0.5 + 0.4 * np.sin(t_sig)
    with Writer(path, version=9) as w:
        cp = w.add_connection("/pose", "geometry_msgs/msg/PoseStamped", typestore=ts)
        cs = w.add_connection("/stiffness", "std_msgs/msg/Float64", typestore=ts)
        P, H, T = (
            ts.types["geometry_msgs/msg/PoseStamped"],
            ts.types["std_msgs/msg/Header"],
            ts.types["builtin_interfaces/msg/Time"],
        )
        Pose, Pt, Q = (
            ts.types["geometry_msgs/msg/Pose"],
            ts.types["geometry_msgs/msg/Point"],
            ts.types["geometry_msgs/msg/Quaternion"],
        )
        events = [(int(ns), 0, i) for i, ns in enumerate(pose_ns)] + [
            (bf.START_NS + int(round(t * 1e9)), 1, i) for i, t in enumerate(t_sig)
        ]
        for ns, kind, i in sorted(events):
            if kind == 0:
                p = demo.q[i]
                msg = P(
                    header=H(stamp=T(sec=ns // 10**9, nanosec=ns % 10**9), frame_id="w"),
                    pose=Pose(position=Pt(x=p[0], y=p[1], z=p[2]), orientation=Q(x=0.0, y=0.0, z=0.0, w=1.0)),
                )
                w.write(cp, ns, ts.serialize_cdr(msg, "geometry_msgs/msg/PoseStamped"))
            else:
                w.write(cs, ns, ts.serialize_cdr(ts.types["std_msgs/msg/Float64"](data=sig[i]), "std_msgs/msg/Float64"))
    d = ROSBAG.read(path, {})
    assert d.meta["topics"]["sigma"]["resampled"] is True
    np.testing.assert_allclose(d.sigma, np.interp(demo.t, t_sig, sig), atol=1e-12)


def test_joint_states_and_custom_emg_types(tmp_path: Path) -> None:
    """JointState with varying name order; ros_myo/EmgArray (int16[8], no stamp); a batched stamped custom type."""
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    ts.register(get_types_from_msg("int16[8] data\nint16 moving\n", "ros_myo/msg/EmgArray"))
    ts.register(get_types_from_msg("std_msgs/Header header\nfloat32[16] emg\n", "demo_emg_msgs/msg/EmgStamped"))
    T, H = ts.types["builtin_interfaces/msg/Time"], ts.types["std_msgs/msg/Header"]
    rng = np.random.default_rng(3)
    n, names = 50, ["j1", "j2", "j3"]
    q = rng.normal(size=(n, 3))
    myo = rng.integers(-128, 128, size=(4 * n, 8)).astype(np.int16)
    trig = rng.normal(size=(n, 2, 8)).astype(np.float32)  # 2 samples x 8 channels per message, 200 Hz
    path = tmp_path / "robot.bag"
    with Writer(path) as w:
        cj = w.add_connection("/joint_states", "sensor_msgs/msg/JointState", typestore=ts)
        cm = w.add_connection("/myo/emg", "ros_myo/msg/EmgArray", typestore=ts)
        ct = w.add_connection("/trigno/emg", "demo_emg_msgs/msg/EmgStamped", typestore=ts)
        events = (
            [(k * 10_000_000, 0, k) for k in range(n)]
            + [(k * 2_500_000 + 1, 1, k) for k in range(4 * n)]
            + [(k * 10_000_000 + 2, 2, k) for k in range(n)]
        )
        for ns, kind, k in sorted(events):
            t = bf.START_NS + ns
            hdr = H(seq=k, stamp=T(sec=t // 10**9, nanosec=t % 10**9), frame_id="")
            if kind == 0:
                order = rng.permutation(3) if k else np.arange(3)  # the first message's order names the axes
                msg = ts.types["sensor_msgs/msg/JointState"](
                    header=hdr,
                    name=[names[i] for i in order],
                    position=q[k, order],
                    velocity=np.zeros(0),
                    effort=np.zeros(0),
                )
                w.write(cj, t, ts.serialize_ros1(msg, "sensor_msgs/msg/JointState"))
            elif kind == 1:
                w.write(
                    cm,
                    t,
                    ts.serialize_ros1(ts.types["ros_myo/msg/EmgArray"](data=myo[k], moving=0), "ros_myo/msg/EmgArray"),
                )
            else:
                msg = ts.types["demo_emg_msgs/msg/EmgStamped"](header=hdr, emg=trig[k].reshape(-1))
                w.write(ct, t, ts.serialize_ros1(msg, "demo_emg_msgs/msg/EmgStamped"))
    with pytest.raises(InputError, match=r"2 candidate topics for emg: /myo/emg \(ros_myo/msg/EmgArray, 200 msgs\)"):
        ROSBAG.read(path, {})
    d = ROSBAG.read(path, {"emg_topic": "/myo/emg", "constant_sigma": 0.5})
    assert d.kind == "joint" and d.axes == ("j1", "j2", "j3") and d.quat is None
    np.testing.assert_array_equal(d.q, q)
    np.testing.assert_array_equal(d.emg.x, myo.astype(np.float64))
    assert d.meta["topics"]["emg"]["decoder"] == "numpy" and d.meta["topics"]["emg"]["time_source"] == "log"
    sub = ROSBAG.read(path, {"joints": "j3,j1", "emg_topic": "/trigno/emg", "emg_channels": 8, "emg_rate": 200.0})
    np.testing.assert_array_equal(sub.q, q[:, [2, 0]])
    np.testing.assert_array_equal(sub.emg.x, trig.reshape(-1, 8).astype(np.float64))
    np.testing.assert_allclose(sub.emg.t[:4], [0.0, 0.005, 0.01, 0.015], atol=1e-8)  # stamps written 2 ns late
    assert sub.meta["topics"]["emg"]["field"] == "emg" and sub.meta["topics"]["emg"]["time_source"] == "header"
    with pytest.raises(InputError, match=r"lacks position\(s\) for joint\(s\) j9"):
        ROSBAG.read(path, {"joints": "j9", "emg_topic": "none"})


def test_mvc_from_a_separate_file(tmp_path: Path, files: dict[str, Path], demo: SyntheticDemo) -> None:
    mvc = bf.synthetic_emg(demo, rate=250.0, channels=8, seed=99)
    bf.write_demo(demo, tmp_path / "calib.bag", "ros1", mvc=mvc, sigma_type="none")
    bag = tmp_path / "demo.mcap"
    shutil.copyfile(files["mcap-json"], bag)
    d = MCAP.read(bag, {"mvc": "calib.bag"})  # relative to the recording's folder
    np.testing.assert_array_equal(d.mvc.x, mvc.x)
    np.testing.assert_allclose(d.mvc.t, mvc.t - mvc.t[0], atol=1e-9)
    assert any("ignored" in n for n in d.meta["notes"])  # the file's own /emg/mvc topic gave way
    csv = tmp_path / "calib.mvc.csv"
    csv.write_text("t,emg0,emg1\n" + "".join(f"{i / 100},{0.1 * i},{-0.1 * i}\n" for i in range(50)))
    c = MCAP.read(bag, {"mvc": str(csv)})
    assert c.mvc.x.shape == (50, 2)
    with pytest.raises(InputError, match=r"the MVC file .*nope\.bag given with --reader-option mvc= does not exist"):
        ROSBAG.read(files["ros1"], {"mvc": "nope.bag"})


def test_every_format_fits_the_same_trajectory(files: dict[str, Path], tmp_path: Path) -> None:
    from emgpost.app import cli

    fitted = {}
    for fmt, path in files.items():
        out = tmp_path / f"out-{fmt}"
        assert cli.main(["run", str(path), "-o", str(out), "-q", "-c", "box", "-s", "piqp"]) == 0
        traj = json.loads((out / "trajectory.json").read_text())
        fitted[fmt] = (traj["knots"], traj["control_points"])
        manifest = json.loads((out / "manifest.json").read_text())
        assert manifest["input"]["reader"] == reader_for(fmt).name
    assert all(v == fitted["ros1"] for v in fitted.values())


@needs_shared
def test_cli_runs_the_turtlesim_recording(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from emgpost.app import cli

    bag = ROSBAGS / "rosbag.js/fixtures/example.bag"
    args = ["run", str(bag), "-q", "-c", "box", "-s", "piqp", "--reader-option", "pose_topic=/turtle1/pose"]
    assert cli.main([*args, "-o", str(tmp_path / "a"), "--reader-option", "constant_sigma=0.5"]) == 0
    assert json.loads((tmp_path / "a" / "manifest.json").read_text())["input"]["axes"] == ["x", "y"]
    capsys.readouterr()
    # no σ topic, no EMG, no constant_sigma: σ unknown everywhere, ρ_min; -q hides the note.
    # The turtle's sharp turns need ρ_min >= 11 mm (turtle units) and no fit of its heading.
    assert (
        cli.main([*args, "-o", str(tmp_path / "b"), "--rho-min", "0.015", "--rho-max", "0.05", "--no-orientation"]) == 0
    )
    assert capsys.readouterr().err == ""
    m = json.loads((tmp_path / "b" / "manifest.json").read_text())
    assert m["stiffness"]["source"] == "none" and m["stiffness"]["unknown_samples"] == m["input"]["samples"]
    assert m["tolerance"]["rho_used_max"] == m["tolerance"]["rho_min_m"]
    assert cli.main(["run", str(bag), "-q", "-o", str(tmp_path / "c")]) == 2
    assert "2 candidate pose topics" in capsys.readouterr().err


@pytest.mark.parametrize("fmt,name", [("ros1", "d.bag"), ("ros2-mcap", "d2"), ("mcap-json", "d.mcap")])
def test_a_relative_topic_name_resolves_in_the_root_namespace(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], fmt: str, name: str
) -> None:
    bag = write_demo(experiment1_demo(duration=3.0, rate=50.0, seed=2), tmp_path / name, fmt)
    rc, out, err = cli_run(
        capsys,
        [
            "run",
            str(bag),
            "--out",
            str(tmp_path / "o"),
            "--reader-option",
            "pose_topic=robot/pose",
            "--reader-option",
            "sigma_topic=emg/sigma",
        ],
    )
    assert rc == 0 and "(verified)" in out, err
    rc, out, err = cli_run(
        capsys, ["run", str(bag), "--out", str(tmp_path / "o2"), "--reader-option", "pose_topic=robot/nothing"]
    )
    assert rc == 2 and "no such topic" in err and "/robot/pose" in err
