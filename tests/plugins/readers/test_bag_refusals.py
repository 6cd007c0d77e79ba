"""Bad input to the rosbag and mcap readers: an InputError naming the file (and topic or option), never a crash.

A seeded fuzz run (~200 mutations of generated and real files, each under a time limit in a subprocess) only ever
yields a Demonstration or an InputError."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from emgpost.contracts import Reader
from emgpost.errors import InputError
from emgpost.testing import bagfixtures as bf
from emgpost.testing.synth import SyntheticDemo, experiment1_demo
from emgpost.types import EmgStream

from .bags import CONFORMANCE, MCAP, ROSBAG, ROSBAGS, reader_for

# --------------------------------------------------------------------------- every registered reader


def test_reader_protocol_and_clean_refusals(reader: Any, tmp_path: Path) -> None:
    """Every registered reader (csv included) refuses a non-bag directory and random bytes with an InputError."""
    assert isinstance(reader, Reader)
    folder = tmp_path / "notabag"
    folder.mkdir()
    (folder / "readme.txt").write_text("hello")
    junk = tmp_path / ("junk" + (reader.capabilities.suffixes[0] if reader.capabilities.suffixes else ".bin"))
    junk.write_bytes(np.random.default_rng(1).bytes(3000))
    for path in (folder, junk, tmp_path / "missing.bag"):
        with pytest.raises(InputError, match=str(path.name)):
            reader.read(path, {})


# --------------------------------------------------------------------------- bad input


def _pose_bag(path: Path, topics: dict[str, np.ndarray], extra: dict[str, str] | None = None) -> Path:
    """A ROS 2 sqlite3 bag with PoseStamped topics at the given stamps (s) plus Float32 topics in ``extra``."""
    from rosbags.rosbag2 import Writer
    from rosbags.rosbag2.enums import StoragePlugin
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types["builtin_interfaces/msg/Time"]
    with Writer(path, version=9, storage_plugin=StoragePlugin.SQLITE3) as w:
        for topic, stamps in topics.items():
            c = w.add_connection(topic, "geometry_msgs/msg/PoseStamped", typestore=ts)
            for k, s in enumerate(stamps):
                ns = bf.START_NS + int(round(s * 1e9))
                msg = ts.types["geometry_msgs/msg/PoseStamped"](
                    header=ts.types["std_msgs/msg/Header"](stamp=T(sec=ns // 10**9, nanosec=ns % 10**9), frame_id="b"),
                    pose=ts.types["geometry_msgs/msg/Pose"](
                        position=ts.types["geometry_msgs/msg/Point"](x=0.1 * k, y=0.0, z=0.0),
                        orientation=ts.types["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
                    ),
                )
                w.write(c, bf.START_NS + k * 10_000_000, ts.serialize_cdr(msg, "geometry_msgs/msg/PoseStamped"))
        for topic, typ in (extra or {}).items():
            c = w.add_connection(topic, typ, typestore=ts)
            for k in range(3):
                w.write(c, bf.START_NS + k, ts.serialize_cdr(ts.types[typ](data=0.5), typ))
    return path


def test_missing_and_ambiguous_topics_list_what_exists(tmp_path: Path) -> None:
    nopose = _pose_bag(tmp_path / "nopose", {}, {"/grip/force": "std_msgs/msg/Float32"})
    with pytest.raises(
        InputError,
        match=r"nopose: no pose topic .*topics in the file: /grip/force \(std_msgs/msg/Float32, "
        r"3 msgs\); set the reader option pose_topic=TOPIC",
    ):
        ROSBAG.read(nopose, {})
    two = _pose_bag(tmp_path / "two", {"/a/pose": np.arange(5) * 0.1, "/b/pose": np.arange(5) * 0.1})
    with pytest.raises(
        InputError,
        match=r"two: 2 candidate pose topics: /a/pose \(geometry_msgs/msg/PoseStamped, 5 msgs\), "
        r"/b/pose .*--reader-option pose_topic=/a/pose",
    ):
        ROSBAG.read(two, {})
    assert ROSBAG.read(two, {"pose_topic": "/b/pose"}).n == 5
    with pytest.raises(InputError, match=r"pose_topic='/c/pose': no such topic; topics in the file: /a/pose"):
        ROSBAG.read(two, {"pose_topic": "/c/pose"})
    with pytest.raises(InputError, match=r"topic /grip/force has type std_msgs/msg/Float32, which is not a pose type"):
        ROSBAG.read(nopose, {"pose_topic": "/grip/force"})
    sig2 = _pose_bag(
        tmp_path / "sig2",
        {"/p": np.arange(5) * 0.1},
        {"/sigma/left": "std_msgs/msg/Float32", "/sigma/right": "std_msgs/msg/Float32"},
    )
    with pytest.raises(
        InputError, match=r"2 candidate topics for sigma: /sigma/left .*sigma_topic=TOPIC \(or sigma_topic=none\)"
    ):
        ROSBAG.read(sig2, {})


@pytest.mark.parametrize(
    ("stamps", "what"), [([0.0, 0.1, 0.1, 0.3, 0.4], "duplicated"), ([0.0, 0.2, 0.1, 0.3, 0.4], "decreasing")]
)
def test_non_monotonic_stamps_name_topic_and_time(tmp_path: Path, stamps: list[float], what: str) -> None:
    path = _pose_bag(tmp_path / "bad", {"/robot/pose": np.array(stamps)})
    with pytest.raises(
        InputError,
        match=rf"bad: topic /robot/pose: {what} header timestamp at message 3: "
        rf"t = 0\.1\d+ s after t = 0\.[12]\d+ s.*time_source=log",
    ):
        ROSBAG.read(path, {})
    assert ROSBAG.read(path, {"time_source": "log"}).n == 5  # the recorder's clock is fine


def test_streams_that_do_not_overlap_the_pose(tmp_path: Path, demo: SyntheticDemo, emg: EmgStream) -> None:
    late = EmgStream(t=emg.t + 1000.0, x=emg.x, channels=emg.channels)
    path = bf.write_demo(demo, tmp_path / "late.bag", "ros1", emg=late)
    with pytest.raises(InputError, match=r"late\.bag: EMG topic /emg/raw \(1000\.000\.\..*do not overlap in time"):
        ROSBAG.read(path, {})
    path2 = bf.write_demo(demo, tmp_path / "sig.bag", "ros1", sigma_type="none")
    _pose_only = ROSBAG.read(path2, {})
    assert _pose_only.sigma is None and "no sigma topic" in " ".join(_pose_only.meta["notes"])


def test_empty_truncated_and_corrupt_files(tmp_path: Path, files: dict[str, Path]) -> None:
    from rosbags.rosbag1 import Writer as Writer1

    empty = tmp_path / "empty.bag"
    with Writer1(empty):
        pass
    with pytest.raises(InputError, match=r"empty\.bag: the ROS 1 bag holds no messages"):
        ROSBAG.read(empty, {})
    for fmt in ("ros1", "mcap-json", "mcap-ros1"):
        data = files[fmt].read_bytes()
        cut = tmp_path / f"cut-{files[fmt].name}"
        cut.write_bytes(data[: len(data) // 2])
        with pytest.raises(InputError, match=rf"cut-{files[fmt].name}: "):
            reader_for(fmt).read(cut, {})
    db = next(files["ros2-sqlite3"].glob("*.db3"))
    broken = tmp_path / "broken"
    shutil.copytree(files["ros2-sqlite3"], broken)
    (broken / db.name).write_bytes(db.read_bytes()[:4096])
    with pytest.raises(InputError, match=r"broken"):
        ROSBAG.read(broken, {})
    garbage = tmp_path / "garbage.bag"
    garbage.write_bytes(b"#ROSBAG V2.0\n" + bytes(range(256)) * 4)
    with pytest.raises(InputError, match=r"garbage\.bag: cannot open the ROS 1 bag"):
        ROSBAG.read(garbage, {})
    plain = tmp_path / "plain.mcap"
    plain.write_bytes(b"not an mcap file at all")
    assert not MCAP.can_read(plain) and not ROSBAG.can_read(plain)
    with pytest.raises(InputError, match=r"plain\.mcap: not an MCAP file"):
        MCAP.read(plain, {})
    with pytest.raises(InputError, match=r"profile 'ros1', not a ROS 2 bag; read it with --reader mcap"):
        ROSBAG.read(files["mcap-ros1"], {})


def test_directory_that_is_not_a_bag(tmp_path: Path) -> None:
    (tmp_path / "notes.txt").write_text("x")
    assert not ROSBAG.can_read(tmp_path)
    with pytest.raises(InputError, match=r"directory is not a rosbag2 bag \(no metadata\.yaml"):
        ROSBAG.read(tmp_path, {})
    with pytest.raises(InputError, match=r"not a file"):
        MCAP.read(tmp_path, {})


def test_type_without_definition(tmp_path: Path, demo: SyntheticDemo) -> None:
    from mcap.writer import Writer

    path = tmp_path / "nodef.mcap"
    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start(profile="", library="test")
        sid = w.register_schema(name="acme_msgs/msg/ToolPose", encoding="ros2msg", data=b"")
        cid = w.register_channel(topic="/tool", message_encoding="cdr", schema_id=sid)
        for k in range(5):
            w.add_message(cid, log_time=k, publish_time=k, data=b"\x00\x01\x00\x00" + bytes(8))
        w.finish()
    with pytest.raises(InputError, match=r"nodef\.mcap: topic /tool: the schema of acme_msgs/msg/ToolPose is empty"):
        MCAP.read(path, {"pose_topic": "/tool"})


@pytest.mark.parametrize(
    ("opts", "pattern"),
    [
        (
            {"pose_topc": "/x"},
            r"unknown reader option\(s\) pose_topc \(did you mean 'pose_topic'\?\); valid: constant_sigma, emg_channels",
        ),
        ({"constant_sigma": 1.5}, r"constant_sigma=1\.5 must be in \[0\.0, 1\.0\]"),
        ({"constant_sigma": "high"}, r"constant_sigma='high' is not a number"),
        ({"time_source": "gps"}, r"time_source='gps'; valid: header, log"),
        ({"emg_channels": 3}, r"/emg/raw: 8 values per message is not a multiple of emg_channels=3"),
        ({"emg_field": "nope"}, r"topic /emg/raw \(std_msgs/msg/Float32MultiArray\): message 1 has no field 'nope'"),
    ],
)
def test_bad_options_name_the_option(opts: dict[str, Any], pattern: str, files: dict[str, Path]) -> None:
    with pytest.raises(InputError, match=pattern):
        ROSBAG.read(files["ros2-mcap"], opts)


# --------------------------------------------------------------------------- fuzzing

FUZZ_WORKER = textwrap.dedent(r"""
    import json, resource, shutil, signal, sys, tempfile, traceback
    from pathlib import Path
    import numpy as np
    resource.setrlimit(resource.RLIMIT_AS, (3 << 30, 3 << 30))
    from emgpost.errors import InputError
    from emgpost.types import Demonstration
    import emgpost_ros.mcap, emgpost_ros.rosbag
    READERS = {"rosbag": emgpost_ros.rosbag.RosbagReader(), "mcap": emgpost_ros.mcap.McapReader()}

    class Timeout(BaseException):
        pass

    def on_alarm(signum, frame):
        raise Timeout()

    signal.signal(signal.SIGALRM, on_alarm)
    cases = json.loads(sys.stdin.read())
    work = Path(tempfile.mkdtemp(prefix="emgpost-fuzz-"))
    message = ""
    for i, c in enumerate(cases):
        rng = np.random.default_rng(c["seed"])
        base = Path(c["path"])
        dst = work / f"{i}{base.suffix}" if base.is_file() else work / f"d{i}"
        if base.is_dir():
            shutil.copytree(base, dst)
            target = dst / c["member"]
        else:
            shutil.copyfile(base, dst)
            target = dst
        data = bytearray(target.read_bytes())
        kind = c["kind"]
        if kind == "truncate":
            data = data[: int(rng.integers(0, len(data)))]
        elif kind == "flip":
            for pos in rng.integers(0, len(data), int(rng.integers(1, 9))):
                data[pos] ^= 1 << int(rng.integers(0, 8))
        elif kind == "ones":
            pos = int(rng.integers(0, max(1, len(data) - 8)))
            data[pos:pos + 8] = b"\xff" * 8
        elif kind == "zeros":
            pos = int(rng.integers(0, max(1, len(data) - 64)))
            data[pos:pos + int(rng.integers(1, 64))] = bytes(64)[: int(rng.integers(1, 64))]
        target.write_bytes(bytes(data))
        signal.alarm(c["limit"])
        try:
            survey = emgpost_ros.mcap.survey if c["reader"] == "mcap" else emgpost_ros.rosbag.survey
            try:  # every message of every topic, read and decoded (decode errors are recorded in the survey)
                survey(dst)
            except InputError:
                pass
            d = READERS[c["reader"]].read(dst, c["options"])
            out = "ok" if isinstance(d, Demonstration) else f"bug: returned {type(d).__name__}"
        except InputError as exc:
            out = "input-error" if str(exc).startswith(str(dst)) else f"bug: InputError not naming the file: {exc}"
            message = str(exc)[len(str(dst)):][:160]
        except Timeout:
            out = "bug: timeout"
        except BaseException as exc:
            out = "bug: " + "".join(traceback.format_exception(exc))[-1500:]
        finally:
            signal.alarm(0)
        print(json.dumps({"case": c, "outcome": out, "message": message}), flush=True)
        message = ""
        shutil.rmtree(dst, ignore_errors=True) if dst.is_dir() else dst.unlink(missing_ok=True)
    shutil.rmtree(work, ignore_errors=True)
""")


def test_fuzzed_files_give_a_demonstration_or_an_input_error(tmp_path: Path, demo: SyntheticDemo) -> None:
    small = experiment1_demo(duration=1.5, rate=40.0, seed=5)
    semg = bf.synthetic_emg(small, rate=200.0, channels=4, seed=5)
    bases: list[tuple[Path, str, str, dict[str, Any]]] = []  # path, member of a directory, reader, options
    for fmt, comp in (
        ("ros1", None),
        ("ros1", "lz4"),
        ("ros2-sqlite3", None),
        ("ros2-mcap", None),
        ("mcap-json", None),
        ("mcap-ros1", "zstd"),
        ("mcap-protobuf", "lz4"),
    ):
        p = bf.write_demo(small, tmp_path / f"f-{fmt}-{comp}{bf.SUFFIX[fmt]}", fmt, emg=semg, compression=comp)
        member = next(x.name for x in p.iterdir() if x.suffix in (".db3", ".mcap")) if p.is_dir() else ""
        bases.append((p, member, "mcap" if fmt.startswith("mcap") else "rosbag", {}))
    if ROSBAGS.is_dir():
        bases += [
            (ROSBAGS / "rosbag.js/fixtures/example-unsorted-chunks.bag", "", "rosbag", {"pose_topic": "foo"}),
            (
                ROSBAGS / "robot_calibration/robot_calibration/scripts/calibration_poses.bag",
                "",
                "rosbag",
                {"pose_topic": "calibration_joint_states", "pose_field": "joint_states"},
            ),
            (
                ROSBAGS / "rosbag2/rosbag2_py/test/resources/mcap/talker",
                "talker.mcap",
                "rosbag",
                {"pose_topic": "/topic"},
            ),
            (ROSBAGS / "rosbag2/rosbag2_tests/resources/sqlite3/cdr_test/cdr_test_0.db3", "", "rosbag", {}),
            (CONFORMANCE / "conformance/TenMessages/TenMessages-ch-chx-mx-st-sum.mcap", "", "mcap", {}),
            (CONFORMANCE / "rust-crate-testdata/compressed.mcap", "", "mcap", {"constant_sigma": 0.5}),
        ]
    rng = np.random.default_rng(20261213)
    per_base = 200 // len(bases)
    cases = [
        {
            "path": str(p),
            "member": m,
            "reader": r,
            "options": o,
            "kind": k,
            "seed": int(rng.integers(2**31)),
            "limit": 10,
        }
        for p, m, r, o in bases
        for k in np.resize(["truncate", "flip", "ones", "zeros"], per_base)
    ]
    proc = subprocess.run(
        [sys.executable, "-c", FUZZ_WORKER], input=json.dumps(cases), capture_output=True, text=True, timeout=120
    )
    results = [json.loads(line) for line in proc.stdout.splitlines() if line.startswith("{")]
    assert len(results) == len(cases), f"worker died after {len(results)} of {len(cases)} cases:\n{proc.stderr[-3000:]}"
    bugs = [r for r in results if r["outcome"].startswith("bug")]
    assert not bugs, "\n\n".join(f"{b['case']}\n{b['outcome']}" for b in bugs[:5])
    outcomes = {r["outcome"] for r in results}
    assert outcomes == {"ok", "input-error"}  # some mutations leave a readable file, most do not
