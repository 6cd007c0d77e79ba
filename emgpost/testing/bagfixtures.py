"""Write the synthetic demonstration into ROS 1 / ROS 2 bags and MCAP files.

The same content goes into every format, so a test can read each file back
and compare it with the arrays it came from:

- ``/robot/pose``: ``geometry_msgs/PoseStamped`` at the pose rate, position =
  ``demo.q`` (metres), orientation = :func:`demo_quaternion` of ``demo.t``,
  frame ``base``.
- ``/emg/sigma``: the stiffness index on the pose clock, either the small
  custom stamped type ``emgpost_msgs/Stiffness`` (``std_msgs/Header header``,
  ``float32 sigma``; its definition travels in the file) or
  ``std_msgs/Float32`` (no stamp: bag/log time is the sample time).
- ``/emg/raw`` (optional): raw sEMG as ``std_msgs/Float32MultiArray``, one or
  ``emg_batch`` samples x channels per message (sample-major), log time = time
  of the first sample in the message.
- ``/emg/mvc`` (optional): an MVC calibration recording, same type.

Header stamps are ``start_ns + round(t * 1e9)``; log times of stamped messages
lag by :data:`LOG_LATENCY_NS` like a real recorder. Values a format stores as
float32 (sigma, EMG) are rounded to float32 everywhere, JSON included.

Formats (:data:`FORMATS`): ``ros1`` (``.bag`` file), ``ros2-sqlite3`` and
``ros2-mcap`` (rosbag2 directories, rosbags' writer), ``mcap-json`` (plain MCAP,
JSON-encoded channels, no ROS profile) and ``mcap-ros1`` (plain MCAP with the
ROS 1 profile, as the Go/C++ ``mcap`` tools write when converting ROS 1 bags)
and ``mcap-protobuf`` (protobuf channels as Foxglove's SDKs write them: the
pose as ``foxglove.PoseInFrame``, sigma as ``emgpost.Stiffness`` {timestamp,
float sigma} (or ``emgpost.Float32``), EMG as ``emgpost.EmgSamples`` {repeated float data}; the
schemas are FileDescriptorSets built at run time, no protoc needed).
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any, Literal, cast

import numpy as np

from emgpost.testing.synth import SyntheticDemo
from emgpost.types import EmgStream

__all__ = [
    "EMG_TOPIC",
    "FORMATS",
    "LOG_LATENCY_NS",
    "MVC_TOPIC",
    "POSE_TOPIC",
    "SUFFIX",
    "SIGMA_TOPIC",
    "START_NS",
    "STIFFNESS_MSGDEF",
    "STIFFNESS_TYPE",
    "demo_quaternion",
    "synthetic_emg",
    "write_demo",
]

FORMATS = ("ros1", "ros2-sqlite3", "ros2-mcap", "mcap-json", "mcap-ros1", "mcap-protobuf")
# the path suffix a written demo of each format takes (rosbag2 formats are folders)
SUFFIX = {
    "ros1": ".bag",
    "ros2-sqlite3": "",
    "ros2-mcap": "",
    "mcap-json": ".mcap",
    "mcap-ros1": ".mcap",
    "mcap-protobuf": ".mcap",
}
POSE_TOPIC = "/robot/pose"
SIGMA_TOPIC = "/emg/sigma"
EMG_TOPIC = "/emg/raw"
MVC_TOPIC = "/emg/mvc"
START_NS = 1_700_000_000_000_000_000  # 2023-11-14T22:13:20Z, a plausible recording epoch
LOG_LATENCY_NS = 200_000  # recorder lag of stamped messages, 0.2 ms
FRAME_ID = "base"
STIFFNESS_TYPE = "emgpost_msgs/msg/Stiffness"
STIFFNESS_MSGDEF = "std_msgs/Header header\nfloat32 sigma\n"
_POSE = "geometry_msgs/msg/PoseStamped"
_F32 = "std_msgs/msg/Float32"
_F32MA = "std_msgs/msg/Float32MultiArray"


def demo_quaternion(t: np.ndarray) -> np.ndarray:
    """A smooth unit quaternion (x, y, z, w) per time: a slow wobble of the tool about a tilted axis."""
    t = np.asarray(t, dtype=np.float64)
    axis = np.array([0.3, -0.2, 0.93])
    axis /= np.linalg.norm(axis)
    half = 0.5 * (0.4 * np.sin(0.7 * t) + 0.1 * t / max(float(t[-1]) if t.size else 1.0, 1.0))
    s = np.sin(half)
    return np.column_stack([axis[0] * s, axis[1] * s, axis[2] * s, np.cos(half)])


def synthetic_emg(demo: SyntheticDemo, *, rate: float = 1000.0, channels: int = 8, seed: int = 0) -> EmgStream:
    """Raw-looking sEMG (mV, float32-representable) whose envelope follows ``demo.sigma``.

    Not a physiological model (that belongs to the sEMG chain): band-limited
    noise per channel scaled by a per-channel gain times the co-contraction,
    enough to test that a reader moves the numbers through unchanged.
    """
    rng = np.random.default_rng(seed)
    m = int(round(demo.t[-1] * rate)) + 1
    t = np.arange(m) / rate
    level = np.interp(t, demo.t, demo.sigma)
    gain = rng.uniform(0.2, 1.0, channels)
    x = rng.standard_normal((m, channels)) * (0.01 + level[:, None] * gain[None, :])
    x = x.astype(np.float32).astype(np.float64)
    return EmgStream(t=t, x=x, channels=tuple(f"emg{i}" for i in range(channels)), source="synthetic")


def write_demo(
    demo: SyntheticDemo,
    path: str | os.PathLike[str],
    fmt: str,
    *,
    emg: EmgStream | None = None,
    mvc: EmgStream | None = None,
    sigma_type: Literal["stamped", "float32", "none"] = "stamped",
    emg_batch: int = 1,
    compression: str | None = None,
    start_ns: int = START_NS,
    sigma_t: np.ndarray | None = None,
    sigma_values: np.ndarray | None = None,
) -> Path:
    """Write ``demo`` (and optional raw ``emg`` / ``mvc``) to ``path`` in format ``fmt``.

    ``path`` must not exist. ``ros1`` writes a file (conventionally ``*.bag``),
    ``ros2-*`` a rosbag2 directory, ``mcap-*`` a file (``*.mcap``).
    ``compression``: ``ros1`` ``"lz4"``/``"bz2"``; ``ros2-mcap`` ``"zstd"``
    (storage chunks); ``mcap-*`` ``"zstd"``/``"lz4"``; ``None`` for none.
    ``sigma_t`` / ``sigma_values`` put the σ topic on its own clock (seconds
    from the first pose; gaps, an early end) with its own values (NaN and
    out-of-range allowed; NaN is not valid JSON, so not for ``mcap-json``).
    Returns the path written.
    """
    if fmt not in FORMATS:
        raise ValueError(f"unknown bag format {fmt!r}; valid: {', '.join(FORMATS)}")
    if emg_batch < 1:
        raise ValueError(f"emg_batch must be >= 1, got {emg_batch}")
    path = Path(path)
    if path.exists():
        raise FileExistsError(f"{path} exists; write_demo never overwrites")
    streams = _streams(demo, emg, mvc, sigma_type, emg_batch, start_ns, sigma_t, sigma_values)
    if fmt == "ros1":
        _write_ros1(path, streams, compression)
    elif fmt in ("ros2-sqlite3", "ros2-mcap"):
        _write_ros2(path, streams, fmt, compression)
    elif fmt == "mcap-json":
        _write_mcap_json(path, streams, compression)
    elif fmt == "mcap-protobuf":
        _write_mcap_protobuf(path, streams, compression)
    else:
        _write_mcap_ros1(path, streams, compression)
    return path


# --------------------------------------------------------------------------- content


def _streams(
    demo: SyntheticDemo,
    emg: EmgStream | None,
    mvc: EmgStream | None,
    sigma_type: str,
    emg_batch: int,
    start_ns: int,
    sigma_t: np.ndarray | None = None,
    sigma_values: np.ndarray | None = None,
) -> dict[str, dict[str, Any]]:
    """Per topic: type and arrays (stamps in ns, values), independent of the format."""
    stamp = start_ns + np.round(demo.t * 1e9).astype(np.int64)
    out: dict[str, dict[str, Any]] = {
        POSE_TOPIC: {
            "type": _POSE,
            "stamp": stamp,
            "log": stamp + LOG_LATENCY_NS,
            "q": np.asarray(demo.q, dtype=np.float64),
            "quat": demo_quaternion(demo.t),
        },
    }
    sigma = np.asarray(demo.sigma if sigma_values is None else sigma_values, dtype=np.float32)
    if sigma_t is not None:
        stamp = start_ns + np.round(np.asarray(sigma_t, dtype=np.float64) * 1e9).astype(np.int64)
    if sigma.shape != stamp.shape:
        raise ValueError(f"{sigma.shape[0]} sigma values for {stamp.shape[0]} sigma times")
    if sigma_type == "stamped":
        out[SIGMA_TOPIC] = {"type": STIFFNESS_TYPE, "stamp": stamp, "log": stamp + LOG_LATENCY_NS, "value": sigma}
    elif sigma_type == "float32":
        out[SIGMA_TOPIC] = {"type": _F32, "stamp": None, "log": stamp, "value": sigma}
    elif sigma_type != "none":
        raise ValueError(f"sigma_type must be stamped, float32 or none, got {sigma_type!r}")
    for topic, stream in ((EMG_TOPIC, emg), (MVC_TOPIC, mvc)):
        if stream is None:
            continue
        k = stream.x.shape[0] // emg_batch * emg_batch
        if k == 0:
            raise ValueError(f"{topic}: fewer samples ({stream.x.shape[0]}) than emg_batch={emg_batch}")
        x = np.asarray(stream.x[:k], dtype=np.float32).reshape(k // emg_batch, emg_batch * stream.x.shape[1])
        t_ns = start_ns + np.round(stream.t[:k:emg_batch] * 1e9).astype(np.int64)
        out[topic] = {"type": _F32MA, "stamp": None, "log": t_ns, "data": x}
    return out


def _typestore(ros: int) -> Any:
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC if ros == 1 else Stores.ROS2_HUMBLE)
    ts.register(get_types_from_msg(STIFFNESS_MSGDEF, STIFFNESS_TYPE))
    return ts


def _messages(streams: dict[str, dict[str, Any]], ts: Any, ros: int) -> Iterator[tuple[str, int, Any]]:
    """(topic, log_ns, message object) in log-time order."""
    Header, Time = ts.types["std_msgs/msg/Header"], ts.types["builtin_interfaces/msg/Time"]
    per_topic: list[tuple[str, np.ndarray, Iterator[Any]]] = []

    def header(i: int, ns: int) -> Any:
        st = Time(sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))
        return Header(seq=i, stamp=st, frame_id=FRAME_ID) if ros == 1 else Header(stamp=st, frame_id=FRAME_ID)

    for topic, s in streams.items():
        if s["type"] == _POSE:
            P, Pose, Point, Quat = (
                ts.types[n]
                for n in (_POSE, "geometry_msgs/msg/Pose", "geometry_msgs/msg/Point", "geometry_msgs/msg/Quaternion")
            )
            gen = (
                P(
                    header=header(i, int(ns)),
                    pose=Pose(
                        position=Point(x=float(p[0]), y=float(p[1]), z=float(p[2])),
                        orientation=Quat(x=float(o[0]), y=float(o[1]), z=float(o[2]), w=float(o[3])),
                    ),
                )
                for i, (ns, p, o) in enumerate(zip(s["stamp"], s["q"], s["quat"], strict=True))
            )
        elif s["type"] == STIFFNESS_TYPE:
            S = ts.types[STIFFNESS_TYPE]
            gen = (
                S(header=header(i, int(ns)), sigma=float(v))
                for i, (ns, v) in enumerate(zip(s["stamp"], s["value"], strict=True))
            )
        elif s["type"] == _F32:
            F = ts.types[_F32]
            gen = (F(data=float(v)) for v in s["value"])
        else:
            MA, Layout = ts.types[_F32MA], ts.types["std_msgs/msg/MultiArrayLayout"]
            gen = (MA(layout=Layout(dim=[], data_offset=0), data=row) for row in s["data"])
        per_topic.append((topic, s["log"], gen))
    yield from _merge(per_topic)


def _merge(per_topic: list[tuple[str, np.ndarray, Iterator[Any]]]) -> Iterator[tuple[str, int, Any]]:
    topics = np.concatenate([np.full(len(log), i) for i, (_, log, _) in enumerate(per_topic)])
    logs = np.concatenate([log for _, log, _ in per_topic])
    order = np.lexsort((topics, logs))
    for k in order:
        i = int(topics[k])
        yield per_topic[i][0], int(logs[k]), next(per_topic[i][2])


def _write_ros1(path: Path, streams: dict[str, dict[str, Any]], compression: str | None) -> None:
    from rosbags.rosbag1 import Writer

    ts = _typestore(1)
    w = Writer(path)
    if compression:
        w.set_compression({"lz4": Writer.CompressionFormat.LZ4, "bz2": Writer.CompressionFormat.BZ2}[compression])
    with w:
        conns = {t: w.add_connection(t, s["type"], typestore=ts) for t, s in streams.items()}
        for topic, log, msg in _messages(streams, ts, 1):
            w.write(conns[topic], log, ts.serialize_ros1(msg, streams[topic]["type"]))


def _write_ros2(path: Path, streams: dict[str, dict[str, Any]], fmt: str, compression: str | None) -> None:
    from rosbags.rosbag2 import Writer
    from rosbags.rosbag2.enums import CompressionFormat, CompressionMode, StoragePlugin

    ts = _typestore(2)
    plugin = StoragePlugin.SQLITE3 if fmt == "ros2-sqlite3" else StoragePlugin.MCAP
    w = Writer(path, version=9, storage_plugin=plugin)
    if compression:
        if compression != "zstd":
            raise ValueError(f"rosbag2 compression must be zstd, got {compression!r}")
        mode = CompressionMode.STORAGE if plugin == StoragePlugin.MCAP else CompressionMode.MESSAGE
        w.set_compression(mode, CompressionFormat.ZSTD)
    with w:
        conns = {t: w.add_connection(t, s["type"], typestore=ts) for t, s in streams.items()}
        for topic, log, msg in _messages(streams, ts, 2):
            w.write(conns[topic], log, ts.serialize_cdr(msg, streams[topic]["type"]))


def _mcap_writer(fh: Any, compression: str | None, profile: str) -> Any:
    from mcap.writer import CompressionType, Writer

    comp = {None: CompressionType.NONE, "zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4}[compression]
    w = Writer(fh, chunk_size=1 << 18, compression=comp)
    w.start(profile=profile, library="emgpost.testing.bagfixtures")
    return w


def _write_mcap_ros1(path: Path, streams: dict[str, dict[str, Any]], compression: str | None) -> None:
    ts = _typestore(1)
    with open(path, "xb") as fh:
        w = _mcap_writer(fh, compression, "ros1")
        chans = {}
        for topic, s in streams.items():
            text = ts.generate_msgdef(s["type"], ros_version=1)[0]
            sid = w.register_schema(name=s["type"].replace("/msg/", "/"), encoding="ros1msg", data=text.encode())
            chans[topic] = w.register_channel(topic=topic, message_encoding="ros1", schema_id=sid)
        for seq, (topic, log, msg) in enumerate(_messages(streams, ts, 1)):
            w.add_message(
                chans[topic],
                log_time=log,
                publish_time=log,
                sequence=seq,
                data=bytes(ts.serialize_ros1(msg, streams[topic]["type"])),
            )
        w.finish()


_JSON_SCHEMAS = {
    _POSE: {"type": "object", "properties": {"header": {"type": "object"}, "pose": {"type": "object"}}},
    STIFFNESS_TYPE: {"type": "object", "properties": {"header": {"type": "object"}, "sigma": {"type": "number"}}},
    _F32: {"type": "object", "properties": {"data": {"type": "number"}}},
    _F32MA: {"type": "object", "properties": {"layout": {"type": "object"}, "data": {"type": "array"}}},
}


def _json_records(streams: dict[str, dict[str, Any]]) -> Iterator[tuple[str, int, bytes]]:
    def stamp(ns: int) -> dict[str, int]:
        return {"sec": int(ns // 1_000_000_000), "nanosec": int(ns % 1_000_000_000)}

    per_topic: list[tuple[str, np.ndarray, Iterator[Any]]] = []
    for topic, s in streams.items():
        if s["type"] == _POSE:
            gen = (
                {
                    "header": {"stamp": stamp(int(ns)), "frame_id": FRAME_ID},
                    "pose": {
                        "position": dict(zip("xyz", map(float, p), strict=True)),
                        "orientation": dict(zip("xyzw", map(float, o), strict=True)),
                    },
                }
                for ns, p, o in zip(s["stamp"], s["q"], s["quat"], strict=True)
            )
        elif s["type"] == STIFFNESS_TYPE:
            gen = (
                {"header": {"stamp": stamp(int(ns)), "frame_id": FRAME_ID}, "sigma": float(v)}
                for ns, v in zip(s["stamp"], s["value"], strict=True)
            )
        elif s["type"] == _F32:
            gen = ({"data": float(v)} for v in s["value"])
        else:
            gen = ({"layout": {"dim": [], "data_offset": 0}, "data": [float(v) for v in row]} for row in s["data"])
        per_topic.append((topic, s["log"], gen))
    for topic, log, obj in _merge(per_topic):
        yield topic, log, json.dumps(obj, separators=(",", ":")).encode()


def _write_mcap_json(path: Path, streams: dict[str, dict[str, Any]], compression: str | None) -> None:
    with open(path, "xb") as fh:
        w = _mcap_writer(fh, compression, "")
        chans = {}
        for topic, s in streams.items():
            sid = w.register_schema(
                name=s["type"], encoding="jsonschema", data=json.dumps(_JSON_SCHEMAS[s["type"]]).encode()
            )
            chans[topic] = w.register_channel(topic=topic, message_encoding="json", schema_id=sid)
        for seq, (topic, log, data) in enumerate(_json_records(streams)):
            w.add_message(chans[topic], log_time=log, publish_time=log, sequence=seq, data=data)
        w.finish()


def _protobuf_classes() -> dict[str, Any]:
    """Message classes for the protobuf fixture, built from FileDescriptorProtos (no generated code).

    The pose types mirror Foxglove's published schemas (package ``foxglove``);
    the stiffness and EMG types are this project's (package ``emgpost``).
    """
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory, timestamp_pb2

    F = descriptor_pb2.FieldDescriptorProto
    one, many = F.LABEL_OPTIONAL, F.LABEL_REPEATED
    ts_file = "google/protobuf/timestamp.proto"
    fox = descriptor_pb2.FileDescriptorProto(
        name="foxglove/PoseInFrame.proto", package="foxglove", syntax="proto3", dependency=[ts_file]
    )
    own = descriptor_pb2.FileDescriptorProto(
        name="emgpost/demo.proto", package="emgpost", syntax="proto3", dependency=[ts_file]
    )

    def message(fdp: Any, name: str, *fields: tuple[str, int, str | None, int]) -> None:
        m = fdp.message_type.add(name=name)
        for number, (fname, ftype, tname, label) in enumerate(fields, start=1):
            f = m.field.add(name=fname, number=number, type=ftype, label=label)
            if tname:
                f.type_name = tname

    message(fox, "Vector3", *((c, F.TYPE_DOUBLE, None, one) for c in "xyz"))
    message(fox, "Quaternion", *((c, F.TYPE_DOUBLE, None, one) for c in "xyzw"))
    message(
        fox,
        "Pose",
        ("position", F.TYPE_MESSAGE, ".foxglove.Vector3", one),
        ("orientation", F.TYPE_MESSAGE, ".foxglove.Quaternion", one),
    )
    stamp = ("timestamp", F.TYPE_MESSAGE, ".google.protobuf.Timestamp", one)
    message(
        fox,
        "PoseInFrame",
        stamp,
        ("frame_id", F.TYPE_STRING, None, one),
        ("pose", F.TYPE_MESSAGE, ".foxglove.Pose", one),
    )
    message(own, "Stiffness", stamp, ("sigma", F.TYPE_FLOAT, None, one))
    message(own, "Float32", ("data", F.TYPE_FLOAT, None, one))
    message(own, "EmgSamples", ("data", F.TYPE_FLOAT, None, many))
    pool = descriptor_pool.DescriptorPool()
    pool.Add(descriptor_pb2.FileDescriptorProto.FromString(timestamp_pb2.DESCRIPTOR.serialized_pb))
    pool.Add(fox)
    pool.Add(own)
    names = {
        "PoseInFrame": "foxglove.PoseInFrame",
        "Stiffness": "emgpost.Stiffness",
        "Float32": "emgpost.Float32",
        "EmgSamples": "emgpost.EmgSamples",
    }
    return {k: message_factory.GetMessageClass(pool.FindMessageTypeByName(v)) for k, v in names.items()}


def _write_mcap_protobuf(path: Path, streams: dict[str, dict[str, Any]], compression: str | None) -> None:
    from mcap.writer import CompressionType
    from mcap_protobuf.writer import Writer

    cls = _protobuf_classes()

    def stamp(msg: Any, ns: int) -> None:
        msg.timestamp.seconds, msg.timestamp.nanos = int(ns // 1_000_000_000), int(ns % 1_000_000_000)

    per_topic: list[tuple[str, np.ndarray, Iterator[Any]]] = []
    for topic, s in streams.items():

        def gen(s: dict[str, Any] = s) -> Iterator[Any]:
            if s["type"] == _POSE:
                for ns, p, o in zip(s["stamp"], s["q"], s["quat"], strict=True):
                    m = cls["PoseInFrame"](frame_id=FRAME_ID)
                    stamp(m, int(ns))
                    m.pose.position.x, m.pose.position.y, m.pose.position.z = map(float, p)
                    m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z, m.pose.orientation.w = map(
                        float, o
                    )
                    yield m
            elif s["type"] == STIFFNESS_TYPE:
                for ns, v in zip(s["stamp"], s["value"], strict=True):
                    m = cls["Stiffness"](sigma=float(v))
                    stamp(m, int(ns))
                    yield m
            elif s["type"] == _F32:
                for v in s["value"]:
                    yield cls["Float32"](data=float(v))
            else:
                for row in s["data"]:
                    yield cls["EmgSamples"](data=[float(v) for v in row])

        per_topic.append((topic, s["log"], gen()))
    comp = {None: CompressionType.NONE, "zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4}[compression]
    with open(path, "xb") as fh:
        w = Writer(fh, compression=comp)
        for topic, log, msg in _merge(per_topic):
            w.write_message(topic, msg, log_time=log, publish_time=log)
        cast(Any, w).finish()  # mcap's Writer.finish has no annotations
