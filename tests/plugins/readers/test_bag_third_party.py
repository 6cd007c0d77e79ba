"""Real third-party files (``../shared/fixtures/third_party/{ros-bags,mcap-conformance}``), each accounted for.

Its messages are read (counts as its README / JSON expect) and the reader returns a demonstration or an InputError
naming the file and the reason. Skipped when ``../shared`` is absent."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import emgpost_ros.mcap
import emgpost_ros.rosbag
from emgpost.errors import InputError

from .bags import CONFORMANCE, MCAP, ROSBAG, ROSBAGS, collected, needs_shared

# --------------------------------------------------------------------------- third-party files

# Expected per file: declared == read for every topic; topics whose messages do not decode; the outcome.
NO_POSE = r"no pose topic \(none of type"
ROS_BAGS: dict[str, dict[str, Any]] = {
    "robot_calibration/robot_calibration/scripts/calibration_poses.bag": {
        "total": 1,
        "undecodable": set(),
        "error": NO_POSE,
        "also": ({"pose_topic": "calibration_joint_states", "pose_field": "joint_states"}, r"1 sample\(s\)"),
    },
    "rosbag.js/fixtures/example.bag": {
        "total": 8647,
        "undecodable": set(),
        "error": r"2 candidate pose topics: /turtle1/pose",
    },
    "rosbag.js/fixtures/example-lz4.bag": {"total": 8647, "undecodable": set(), "error": r"2 candidate pose topics"},
    "rosbag.js/fixtures/example-bz2.bag": {"total": 8647, "undecodable": set(), "error": r"2 candidate pose topics"},
    "rosbag.js/fixtures/example-unsorted-chunks.bag": {"total": 3, "undecodable": set(), "error": NO_POSE},
    "rosbag.js/fixtures/no-messages.bag": {"total": 0, "undecodable": set(), "error": r"holds no messages"},
    "rosbag2/ros2bag/test/resources/empty_bag": {"total": 0, "undecodable": set(), "error": r"holds no messages"},
    "rosbag2/ros2bag/test/resources/empty_bag/empty_bag_0.db3": {
        "total": 0,
        "undecodable": set(),
        "error": r"holds no messages",
    },
    # metadata.yaml QoS differs from the storage's: rosbags yields nothing; the reader reopens the storage files.
    "rosbag2/rosbag2_py/test/resources/mcap/talker": {
        "total": 20,
        "undecodable": set(),
        "error": NO_POSE,
        "fallback": True,
    },
    "rosbag2/rosbag2_py/test/resources/mcap/talker/talker.mcap": {"total": 20, "undecodable": set(), "error": NO_POSE},
    "rosbag2/rosbag2_py/test/resources/sqlite3/talker": {
        "total": 20,
        "undecodable": {"/rosout"},
        "error": NO_POSE,
        "fallback": True,
    },
    "rosbag2/rosbag2_py/test/resources/sqlite3/talker/talker.db3": {
        "total": 20,
        "undecodable": {"/rosout"},
        "error": NO_POSE,
    },
    "rosbag2/rosbag2_py/test/resources/mcap/wbag": {"total": 6074, "undecodable": set(), "error": NO_POSE},
    "rosbag2/rosbag2_py/test/resources/sqlite3/wbag": {"total": 6074, "undecodable": set(), "error": NO_POSE},
    **{
        f"rosbag2/rosbag2_py/test/resources/{s}/wbag/wbag_{i}.{e}": {
            "total": None,
            "undecodable": set(),
            "error": NO_POSE,
        }
        for s, e in (("mcap", "mcap"), ("sqlite3", "db3"))
        for i in range(5)
    },
    "rosbag2/rosbag2_tests/resources/mcap/cdr_test": {"total": 7, "undecodable": set(), "error": NO_POSE},
    "rosbag2/rosbag2_tests/resources/mcap/cdr_test/cdr_test_0.mcap": {
        "total": 7,
        "undecodable": set(),
        "error": NO_POSE,
    },
    "rosbag2/rosbag2_tests/resources/sqlite3/cdr_test": {"total": 7, "undecodable": set(), "error": NO_POSE},
    "rosbag2/rosbag2_tests/resources/sqlite3/cdr_test/cdr_test_0.db3": {
        "total": 7,
        "undecodable": set(),
        "error": NO_POSE,
    },
    **{
        f"rosbag2/rosbag2_tests/resources/{s}/bag_with_topics_and_service_events{f}": {
            "total": 10,
            "undecodable": {"/test_service1/_service_event", "/test_service2/_service_event"},
            "error": NO_POSE,
            "also": (
                {"pose_topic": "/test_service1/_service_event"},
                r"cannot parse the definition|has no definition in the file",
            ),
        }
        for s, f in (
            ("mcap", ""),
            ("mcap", "/bag_with_topics_and_service_events.mcap"),
            ("sqlite3", ""),
            ("sqlite3", "/bag_with_topics_and_service_events.db3"),
        )
    },
    "rosbag2/rosbag2_transport/test/resources/mcap/test_bag_for_seek": {
        "total": 5,
        "undecodable": set(),
        "error": NO_POSE,
    },
    "rosbag2/rosbag2_transport/test/resources/mcap/test_bag_for_seek/test_bag_for_seek_0.mcap": {
        "total": 5,
        "undecodable": set(),
        "error": NO_POSE,
    },
    "rosbag2/rosbag2_cpp/test/rosbag2_cpp/bags/only_topics.mcap": {"total": 7, "undecodable": set(), "error": NO_POSE},
}


def _bag_inputs() -> set[str]:
    """Every readable unit under ros-bags: .bag/.db3/.mcap files and rosbag2 directories."""
    units = {p for p in ROSBAGS.rglob("*") if p.is_file() and p.suffix in (".bag", ".db3", ".mcap")}
    units |= {p.parent for p in ROSBAGS.rglob("metadata.yaml")}
    return {str(p.relative_to(ROSBAGS)) for p in units}


@needs_shared
def test_every_real_bag_is_accounted_for() -> None:
    assert _bag_inputs() == set(ROS_BAGS), "a file in ros-bags/ has no expectation here (or one vanished)"
    data_files = {str(p.relative_to(ROSBAGS)) for p in ROSBAGS.rglob("*") if p.is_file() and p.name != "README.md"}
    covered = {f for f in data_files if any(f == u or f.startswith(u + "/") for u in ROS_BAGS)}
    assert covered == data_files  # side files (-shm, -wal, metadata.yaml) belong to a listed bag


@needs_shared
@pytest.mark.parametrize("name", sorted(ROS_BAGS))
def test_real_bag(name: str) -> None:
    want, path = ROS_BAGS[name], ROSBAGS / name
    assert ROSBAG.can_read(path) and not MCAP.can_read(path)
    survey = emgpost_ros.rosbag.survey(path)
    for topic, s in survey.items():
        assert s.read == s.declared, f"{topic}: read {s.read} of {s.declared}"
        assert (s.decoded == s.read) == (topic not in want["undecodable"]), (topic, s)
    if want["total"] is not None:
        assert sum(s.read for s in survey.values()) == want["total"]
    with pytest.raises(InputError, match=want["error"]) as err:
        ROSBAG.read(path, {})
    assert str(err.value).startswith(str(path))
    if "also" in want:
        opts, pattern = want["also"]
        with pytest.raises(InputError, match=pattern):
            ROSBAG.read(path, opts)


@needs_shared
@pytest.mark.parametrize("name", sorted(n for n in ROS_BAGS if "mcap" in n))
def test_bulk_mcap_read_of_real_bags(name: str, monkeypatch: pytest.MonkeyPatch) -> None:
    path = ROSBAGS / name
    assert collected(path, True, monkeypatch) == collected(path, False, monkeypatch)


@needs_shared
def test_talker_fallback_to_the_storage_files_is_noted() -> None:
    source = emgpost_ros.rosbag.RosbagSource(ROSBAGS / "rosbag2/rosbag2_py/test/resources/mcap/talker")
    with source:
        got = source.collect(["/topic"])["/topic"]
    assert len(got.raws) == 10 and "read the storage files" in " ".join(source.notes)


@needs_shared
@pytest.mark.parametrize("name", ["example.bag", "example-lz4.bag", "example-bz2.bag"])
def test_turtlesim_reads_as_a_planar_demo(name: str) -> None:
    path = ROSBAGS / "rosbag.js/fixtures" / name
    d = ROSBAG.read(path, {"pose_topic": "/turtle1/pose", "constant_sigma": 0.5})
    assert d.n == 1344 and d.axes == ("x", "y") and d.kind == "cartesian" and 20 < d.duration < 23
    assert np.all(d.sigma == 0.5) and np.allclose(np.linalg.norm(d.quat, axis=1), 1.0)
    assert any("planar" in n for n in d.meta["notes"])
    assert ROSBAG.read(path, {"pose_topic": "/turtle1/pose"}).sigma is None  # the host says sigma is missing
    with pytest.raises(InputError, match=r"/turtle1/pose .*has no header stamp; use time_source=log"):
        ROSBAG.read(path, {"pose_topic": "/turtle1/pose", "time_source": "header"})
    with pytest.raises(InputError, match=r"TF topic /tf: 2 transforms match; .*world -> turtle1.*tf_child_frame"):
        ROSBAG.read(path, {"pose_topic": "/tf"})
    tf = ROSBAG.read(path, {"pose_topic": "/tf", "tf_child_frame": "turtle1", "constant_sigma": 0.5})
    # /tf carries turtle1's pose as a transform from world: the same trajectory as /turtle1/pose
    assert tf.n == 1344 and np.allclose(tf.q[:, :2], d.q, atol=1e-6)


def _conformance_files() -> list[Path]:
    return sorted(CONFORMANCE.rglob("*.mcap")) if CONFORMANCE.is_dir() else []


def _expected_records(path: Path) -> dict[str, Any]:
    recs = json.loads(path.with_suffix(".json").read_text())["records"]

    def fields(r: dict[str, Any]) -> dict[str, Any]:
        return dict(r["fields"])

    msgs = [fields(r) for r in recs if r["type"] == "Message"]
    return {
        "messages": sorted(
            (
                int(m["log_time"]),
                int(m["channel_id"]),
                int(m["sequence"]),
                int(m["publish_time"]),
                bytes(int(b) for b in m["data"]),
            )
            for m in msgs
        ),
        "channels": {
            int(f["id"]): (f["topic"], f["message_encoding"], int(f["schema_id"]), f["metadata"])
            for f in map(fields, (r for r in recs if r["type"] == "Channel"))
        },
        "schemas": {
            int(f["id"]): (f["name"], f["encoding"], bytes(int(b) for b in f["data"]))
            for f in map(fields, (r for r in recs if r["type"] == "Schema"))
        },
        "attachments": sum(r["type"] == "Attachment" for r in recs),
        "metadata": sum(r["type"] == "Metadata" for r in recs),
    }


@needs_shared
def test_every_conformance_file_is_accounted_for() -> None:
    files = {str(p.relative_to(CONFORMANCE)) for p in CONFORMANCE.rglob("*") if p.is_file() and p.name != "README.md"}
    jsons = {f for f in files if f.endswith(".json")}
    mcaps = {f for f in files if f.endswith(".mcap")}
    assert files == jsons | mcaps
    assert {f[:-5] for f in jsons} == {f[:-5] for f in mcaps if f.startswith("conformance/")}
    assert {f for f in mcaps if not f.startswith("conformance/")} == {
        "rust-crate-testdata/compressed.mcap",
        "rust-crate-testdata/chunk_not_closed.mcap",
    }


@needs_shared
@pytest.mark.parametrize(
    "path", [p for p in _conformance_files() if p.with_suffix(".json").exists()], ids=lambda p: p.stem
)
def test_conformance_records(path: Path) -> None:
    want = _expected_records(path)
    assert MCAP.can_read(path) and not ROSBAG.can_read(path)
    got = emgpost_ros.mcap.scan(path)
    assert (
        sorted((m.log_time, m.channel_id, m.sequence, m.publish_time, bytes(m.data)) for m in got.messages)
        == want["messages"]
    )
    if got.method == "indexed":  # an indexed reader's order: by log time
        assert [m.log_time for m in got.messages] == sorted(m.log_time for m in got.messages)
    used = {m[1] for m in want["messages"]}
    assert {
        cid: (c.topic, c.message_encoding, c.schema_id, dict(c.metadata))
        for cid, c in got.channels.items()
        if cid in used
    } == {k: v for k, v in want["channels"].items() if k in used}
    assert {sid: (s.name, s.encoding, bytes(s.data)) for sid, s in got.schemas.items()} == want["schemas"]
    if got.method == "stream":
        assert (got.attachments, got.metadata) == (want["attachments"], want["metadata"])
    # Payloads are 01 02 03 in encoding "a"/"text": there is no demonstration to read, and the reader says why.
    pattern = r"holds no messages" if not want["messages"] else NO_POSE
    with pytest.raises(InputError, match=pattern) as err:
        MCAP.read(path, {})
    assert str(err.value).startswith(str(path))
    if want["messages"]:
        with pytest.raises(InputError, match=r"message encoding '(a|text)' is not one emgpost decodes"):
            MCAP.read(path, {"pose_topic": "example"})


@needs_shared
def test_seeking_reader_failure_falls_back_to_streaming() -> None:
    path = CONFORMANCE / "conformance/OneMessage/OneMessage-ch-chx-mx-st-sum.mcap"
    from mcap.reader import make_reader

    with open(path, "rb") as fh, pytest.raises(KeyError):  # the upstream bug the fallback is for
        list(make_reader(fh).iter_messages())
    got = emgpost_ros.mcap.scan(path)
    assert got.method == "stream" and len(got.messages) == 1


@needs_shared
def test_real_ros1_mcap_with_zstd_chunks() -> None:
    path = CONFORMANCE / "rust-crate-testdata/compressed.mcap"
    survey = emgpost_ros.mcap.survey(path)
    assert {t: (s.read, s.decoded) for t, s in survey.items()} == {"/diagnostics": (52, 52), "/tf": (774, 774)}
    d = MCAP.read(path, {"constant_sigma": 0.5})
    assert d.n == 774 and d.axes == ("x", "y", "z") and d.quat is not None
    assert any("base_link -> radar" in n for n in d.meta["notes"])


@needs_shared
def test_truncated_real_mcap_is_refused() -> None:
    path = CONFORMANCE / "rust-crate-testdata/chunk_not_closed.mcap"
    for call in (lambda: emgpost_ros.mcap.scan(path), lambda: MCAP.read(path, {})):
        with pytest.raises(InputError, match=r"chunk_not_closed\.mcap: .*(RecordLengthLimitExceeded|length)"):
            call()


@needs_shared
def test_the_summary_walk_says_indexed_only_where_the_mcap_library_does(tmp_path: Path) -> None:
    """The check of what rosbags scans when it opens an MCAP file walks the summary's record heads without the mcap
    library; it may only skip the scan check where the library's summary has chunk indexes and (schemas or no
    statistics). On every third-party MCAP file, and on them cut short or with a damaged summary start."""
    from mcap.reader import SeekingReader

    from emgpost_ros.chunks import _indexed

    def library(path: Path) -> bool:
        with open(path, "rb") as fh:
            try:
                s = SeekingReader(fh, record_size_limit=path.stat().st_size).get_summary()
            except Exception:
                return False
        return bool(s is not None and s.chunk_indexes and (s.schemas or s.statistics is None))

    def walk(path: Path) -> bool:
        with open(path, "rb") as fh:
            return _indexed(fh, path.stat().st_size)

    files = sorted([*ROSBAGS.rglob("*.mcap"), *CONFORMANCE.rglob("*.mcap")])
    damaged = []
    for i, f in enumerate(files):
        data = f.read_bytes()
        cut = tmp_path / f"cut{i}.mcap"
        cut.write_bytes(data[: len(data) - 60] + data[-37:])  # the footer kept, the summary's last record cut
        bad = tmp_path / f"bad{i}.mcap"
        bad.write_bytes(data[:-28] + (len(data) - 40).to_bytes(8, "little") + data[-20:])  # summary start moved
        damaged += [cut, bad]
    verdicts = [(walk(f), library(f), f.name) for f in [*files, *damaged]]
    assert not [name for fast, lib, name in verdicts if fast and not lib]
    assert sum(fast for fast, _lib, _name in verdicts[: len(files)]) >= 10  # the indexed files are recognised
