"""Decompression bombs, written record by record.

A chunk that expands to gigabytes cannot go through mcap's or rosbags' writers (they hold a chunk in memory), so
the files are built here from the formats' own records: a normal pose topic (300 ``PoseStamped`` messages in
their own chunk) and one chunk on an unrelated topic whose payload is zeros, compressed in pieces. ``declared``
makes a chunk lie about its uncompressed size; ``indexed=False`` leaves the chunk's channels unknown.
"""

from __future__ import annotations

import bz2
import functools
import json
import struct
import zlib
from pathlib import Path
from typing import Any

import numpy as np

POSE_TOPIC = "/robot/pose"
JUNK_TOPIC = "/camera/raw"
START_NS = 1_700_000_000_000_000_000
PIECE = 1 << 24
MESSAGE = 1 << 28  # payload bytes of one junk message (the chunk holds as many as its size needs)
GB = 1_000_000_000


def _zeros_pieces(n: int):
    z = memoryview(bytes(PIECE))
    while n > 0:
        yield z[: min(n, PIECE)]
        n -= PIECE


@functools.cache
def compress_stream(compression: str, head_and_sizes: tuple[tuple[bytes, int], ...]) -> bytes:
    """``compression`` of the concatenation of (bytes, then that many zeros) parts, made in pieces."""
    if compression == "zstd":
        import zstandard

        c = zstandard.ZstdCompressor(level=1).compressobj()
        out = [b"".join(c.compress(p) for h, n in head_and_sizes for p in (h, *_zeros_pieces(n))), c.flush()]
    elif compression == "lz4":
        import lz4.frame

        f = lz4.frame.LZ4FrameCompressor()
        out = [f.begin(), *(f.compress(p) for h, n in head_and_sizes for p in (h, *_zeros_pieces(n))), f.flush()]
    elif compression == "bz2":
        b = bz2.BZ2Compressor(1)
        out = [b"".join(b.compress(p) for h, n in head_and_sizes for p in (h, *_zeros_pieces(n))), b.flush()]
    else:
        raise ValueError(compression)
    return b"".join(out)


def _pose_values(n: int) -> list[tuple[int, tuple[float, float, float]]]:
    t = np.arange(n) * 0.01
    return [(START_NS + int(round(k * 1e7)), (0.3 * np.sin(x), 0.2 * np.cos(x), 0.1 * x)) for k, x in enumerate(t)]


# --------------------------------------------------------------------------------------------------- MCAP


def _rec(op: int, body: bytes) -> bytes:
    return bytes([op]) + struct.pack("<Q", len(body)) + body


def _s(text: str | bytes) -> bytes:
    b = text.encode() if isinstance(text, str) else text
    return struct.pack("<I", len(b)) + b


def _map(d: dict[str, str]) -> bytes:
    body = b"".join(_s(k) + _s(v) for k, v in d.items())
    return struct.pack("<I", len(body)) + body


def _chunk(start: int, end: int, declared: int, crc: int, compression: str, data: bytes) -> bytes:
    return _rec(
        0x06, struct.pack("<QQQI", start, end, declared, crc) + _s(compression) + struct.pack("<Q", len(data)) + data
    )


def mcap_bomb(
    path: Path,
    *,
    size: int = int(3.1 * GB),
    declared: int | None = None,
    compression: str = "zstd",
    profile: str = "",
    poses: int = 300,
    indexed: bool = True,
    summary: bool = True,
    stamps_ns: list[int] | None = None,
) -> Path:
    """A plain (or ``profile="ros2"``) MCAP: ``poses`` JSON poses, then one chunk of ``size`` bytes on JUNK_TOPIC.

    ``stamps_ns`` replaces the pose times (log and header), in the order given."""
    magic = b"\x89MCAP0\r\n"
    out = bytearray(magic + _rec(0x01, _s(profile) + _s("tests.bombs")))
    cdr = profile == "ros2"
    pose_schema = (
        _s("geometry_msgs/msg/PoseStamped") + _s("ros2msg") + _s(_POSE_MSGDEF)
        if cdr
        else _s("geometry_msgs/msg/PoseStamped") + _s("jsonschema") + _s(b'{"type": "object"}')
    )
    junk_schema = _s("sensor_msgs/msg/Image" if cdr else "raw/Blob") + _s("ros2msg" if cdr else "jsonschema")
    junk_schema += _s(b"uint8[] data" if cdr else b'{"type": "object"}')
    schemas = [_rec(0x03, struct.pack("<H", 1) + pose_schema), _rec(0x03, struct.pack("<H", 2) + junk_schema)]
    enc = "cdr" if cdr else "json"
    meta = {"offered_qos_profiles": ""} if cdr else {}
    channels = [
        _rec(0x04, struct.pack("<HH", 1, 1) + _s(POSE_TOPIC) + _s(enc) + _map(meta)),
        _rec(0x04, struct.pack("<HH", 2, 2) + _s(JUNK_TOPIC) + _s(enc) + _map(meta)),
    ]
    for r in schemas + channels:
        out += r
    # the pose chunk (uncompressed: its size is what it is)
    body = bytearray()
    index = []
    values = _pose_values(poses)
    if stamps_ns is not None:
        values = [(ns, v) for ns, (_o, v) in zip(stamps_ns, values, strict=True)]
    for seq, (ns, (x, y, z)) in enumerate(values):
        index.append((ns, len(body)))
        data = _pose_cdr(ns, x, y, z) if cdr else _pose_json(ns, x, y, z)
        body += _rec(0x05, struct.pack("<HIQQ", 1, seq, ns, ns) + data)
    t0, t1 = min(v[0] for v in values), max(v[0] for v in values)
    chunk_indexes = []
    pos_chunk = len(out)
    out += _chunk(t0, t1, len(body), zlib.crc32(body), "", bytes(body))
    pos_mi = len(out)
    out += _rec(0x07, struct.pack("<HI", 1, 16 * len(index)) + b"".join(struct.pack("<QQ", *e) for e in index))
    chunk_indexes.append(
        (t0, t1, pos_chunk, pos_mi - pos_chunk, {1: pos_mi}, len(out) - pos_mi, "", len(body), len(body))
    )
    # the bomb chunk: messages of MESSAGE zero bytes each, on the junk channel
    parts, offs, at, left = [], [], 0, size
    while left > 22 + 31:
        payload = min(MESSAGE, left - 31)
        head = bytes([0x05]) + struct.pack("<QHIQQ", 22 + payload, 2, len(offs), t0, t0)
        offs.append((t0, at))
        parts.append((head, payload))
        at += 31 + payload
        left -= 31 + payload
    data = compress_stream(compression, tuple(parts))
    pos_chunk = len(out)
    out += _chunk(t0, t0, at if declared is None else declared, 0, compression, data)
    pos_mi = len(out)
    if indexed:
        out += _rec(0x07, struct.pack("<HI", 2, 16 * len(offs)) + b"".join(struct.pack("<QQ", *e) for e in offs))
    chunk_indexes.append(
        (t0, t0, pos_chunk, pos_mi - pos_chunk, {2: pos_mi} if indexed else {}, len(out) - pos_mi, compression,
         len(data), at if declared is None else declared)
    )  # fmt: skip
    out += _rec(0x0F, struct.pack("<I", 0))  # data end
    summary_start = len(out) if summary else 0
    if summary:
        for r in schemas + channels:
            out += r
        counts = {1: poses, 2: len(offs)}
        cmc = b"".join(struct.pack("<HQ", k, v) for k, v in counts.items())
        out += _rec(
            0x0B,
            struct.pack("<QHIIIIQQ", poses + len(offs), 2, 2, 0, 0, 2, t0, t1) + struct.pack("<I", len(cmc)) + cmc,
        )
        for t_a, t_b, pos, length, mio, mil, comp, csize, usize in chunk_indexes:
            m = b"".join(struct.pack("<HQ", k, v) for k, v in mio.items())
            out += _rec(
                0x08,
                struct.pack("<QQQQ", t_a, t_b, pos, length)
                + struct.pack("<I", len(m))
                + m
                + struct.pack("<Q", mil)
                + _s(comp)
                + struct.pack("<QQ", csize, usize),
            )
    out += _rec(0x02, struct.pack("<QQI", summary_start, 0, 0)) + magic
    path.write_bytes(bytes(out))
    return path


def _pose_json(ns: int, x: float, y: float, z: float) -> bytes:
    stamp = {"sec": ns // 10**9, "nanosec": ns % 10**9}
    msg = {
        "header": {"stamp": stamp, "frame_id": "base"},
        "pose": {"position": {"x": x, "y": y, "z": z}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}},
    }
    return json.dumps(msg).encode()


_POSE_MSGDEF = "\n".join(
    [
        "std_msgs/Header header",
        "geometry_msgs/Pose pose",
        "=" * 80,
        "MSG: std_msgs/Header",
        "builtin_interfaces/Time stamp",
        "string frame_id",
        "=" * 80,
        "MSG: builtin_interfaces/Time",
        "int32 sec",
        "uint32 nanosec",
        "=" * 80,
        "MSG: geometry_msgs/Pose",
        "Point position",
        "Quaternion orientation",
        "=" * 80,
        "MSG: geometry_msgs/Point",
        "float64 x",
        "float64 y",
        "float64 z",
        "=" * 80,
        "MSG: geometry_msgs/Quaternion",
        "float64 x",
        "float64 y",
        "float64 z",
        "float64 w",
    ]
)


def _pose_cdr(ns: int, x: float, y: float, z: float) -> bytes:
    frame = b"base\0"
    head = b"\x00\x01\x00\x00" + struct.pack("<iI", ns // 10**9, ns % 10**9) + struct.pack("<I", len(frame)) + frame
    head += b"\0" * (-(len(head) - 4) % 8)
    return head + struct.pack("<7d", x, y, z, 0.0, 0.0, 0.0, 1.0)


# --------------------------------------------------------------------------------------------------- ROS 1


def _field(name: str, value: bytes) -> bytes:
    f = name.encode() + b"=" + value
    return struct.pack("<I", len(f)) + f


def _r1(fields: dict[str, bytes], data: bytes) -> bytes:
    h = b"".join(_field(k, v) for k, v in fields.items())
    return struct.pack("<I", len(h)) + h + struct.pack("<I", len(data)) + data


def _t1(ns: int) -> bytes:
    return struct.pack("<II", ns // 10**9, ns % 10**9)


def _conn1(cid: int, topic: str, msgtype: str, md5: str, msgdef: str) -> bytes:
    data = b"".join(
        _field(k, v.encode())
        for k, v in (("topic", topic), ("type", msgtype), ("md5sum", md5), ("message_definition", msgdef))
    )
    return _r1({"op": b"\x07", "conn": struct.pack("<I", cid), "topic": topic.encode()}, data)


def ros1_bomb(
    path: Path,
    *,
    size: int = int(3.1 * GB),
    declared: int | None = None,
    compression: str = "lz4",
    poses: int = 300,
    stamps_ns: list[int] | None = None,
) -> Path:
    """A ROS 1 bag: ``poses`` PoseStamped in one uncompressed chunk, then one ``compression`` chunk of ``size``
    bytes on JUNK_TOPIC (``size=0``: no junk chunk). ``stamps_ns`` replaces the pose times (log and header)."""
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    pose_t = "geometry_msgs/msg/PoseStamped"
    msgdef, md5 = ts.generate_msgdef(pose_t, ros_version=1)
    values = _pose_values(poses)
    if stamps_ns is not None:
        values = [(ns, v) for ns, (_o, v) in zip(stamps_ns, values, strict=True)]
    PoseStamped, Header, Time, Pose, Point, Quat = _pose_types(ts)
    conn0 = _conn1(0, POSE_TOPIC, "geometry_msgs/PoseStamped", md5, msgdef)
    conn1 = _conn1(1, JUNK_TOPIC, "std_msgs/String", "992ce8a1687cec8c8bd883ec73ca41d1", "string data\n")
    body = bytearray(conn0)
    index0 = []
    for seq, (ns, (x, y, z)) in enumerate(values):
        msg = PoseStamped(
            Header(seq, Time(ns // 10**9, ns % 10**9), "base"), Pose(Point(x, y, z), Quat(0.0, 0.0, 0.0, 1.0))
        )
        index0.append((ns, len(body)))
        body += _r1(
            {"op": b"\x02", "conn": struct.pack("<I", 0), "time": _t1(ns)}, bytes(ts.serialize_ros1(msg, pose_t))
        )
    out = bytearray(b"#ROSBAG V2.0\n")
    head_at = len(out)
    out += bytes(4096 + 4 + 4)  # the bag header, written last
    infos = []

    def add_chunk(comp: str, raw_size: int, data: bytes, index: dict[int, list[tuple[int, int]]]) -> None:
        pos = len(out)
        out.extend(_r1({"op": b"\x05", "compression": comp.encode(), "size": struct.pack("<I", raw_size)}, data))
        for cid, entries in index.items():
            out.extend(
                _r1(
                    {"op": b"\x04", "ver": struct.pack("<I", 1), "conn": struct.pack("<I", cid),
                     "count": struct.pack("<I", len(entries))},
                    b"".join(_t1(ns) + struct.pack("<I", off) for ns, off in entries),
                )
            )  # fmt: skip
        times = [ns for e in index.values() for ns, _o in e]
        infos.append((pos, min(times), max(times), {cid: len(e) for cid, e in index.items()}))

    add_chunk("none", len(body), bytes(body), {0: index0})
    if size:
        t0 = values[0][0]
        parts, entries, at, left = [(conn1, 0)], [], len(conn1), size - len(conn1)
        while left > 64:
            payload = min(MESSAGE, left - 64)
            rec_head = _r1({"op": b"\x02", "conn": struct.pack("<I", 1), "time": _t1(t0)}, b"")[:-4]
            head = rec_head + struct.pack("<I", payload + 4) + struct.pack("<I", payload)
            entries.append((t0, at))
            parts.append((head, payload))
            at += len(head) + payload
            left -= len(head) + payload
        data = compress_stream(compression, tuple(parts))
        add_chunk(compression, at if declared is None else declared, data, {1: entries})
    index_pos = len(out)
    out += conn0 + (conn1 if size else b"")
    for pos, a, b, counts in infos:
        out += _r1(
            {"op": b"\x06", "ver": struct.pack("<I", 1), "chunk_pos": struct.pack("<Q", pos), "start_time": _t1(a),
             "end_time": _t1(b), "count": struct.pack("<I", len(counts))},
            b"".join(struct.pack("<II", c, n) for c, n in counts.items()),
        )  # fmt: skip
    fields = b"".join(
        _field(k, v)
        for k, v in (
            ("op", b"\x03"),
            ("index_pos", struct.pack("<Q", index_pos)),
            ("conn_count", struct.pack("<I", 2 if size else 1)),
            ("chunk_count", struct.pack("<I", len(infos))),
        )
    )
    pad = 4096 - len(fields)
    out[head_at : head_at + 4096 + 8] = struct.pack("<I", len(fields)) + fields + struct.pack("<I", pad) + b" " * pad
    path.write_bytes(bytes(out))
    return path


# --------------------------------------------------------------------------------------------------- rosbag2


def ros2_compressed(path: Path, mode: str, *, bomb: int = 0) -> Path:
    """A rosbag2 folder (sqlite3) in ``mode`` ``file`` or ``message`` zstd compression: 300 poses, and with
    ``bomb`` one JUNK_TOPIC message (``message``) or trailing data in the storage file (``file``) of that many
    zero bytes once decompressed."""
    from rosbags.rosbag2 import Writer
    from rosbags.rosbag2 import writer as writer_module
    from rosbags.rosbag2.enums import CompressionFormat, CompressionMode, StoragePlugin
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    pose_t = "geometry_msgs/msg/PoseStamped"
    PoseStamped, Header, Time, Pose, Point, Quat = _pose_types(ts)
    marker = b"\x00\x01\x00\x00BOMB"
    real = writer_module.zstd

    class Bomb:  # the writer's zstd, except for the marked message: its bytes are the bomb's
        def __getattr__(self, name: str) -> object:
            return getattr(real, name)

        def compress(self, data: bytes) -> bytes:
            return compress_stream("zstd", ((b"", bomb),)) if bytes(data) == marker else real.compress(data)

    w = Writer(path, version=9, storage_plugin=StoragePlugin.SQLITE3)
    w.set_compression(CompressionMode.FILE if mode == "file" else CompressionMode.MESSAGE, CompressionFormat.ZSTD)
    writer_module.zstd = Bomb()  # type: ignore[assignment]
    try:
        with w:
            pose = w.add_connection(POSE_TOPIC, pose_t, typestore=ts)
            junk = w.add_connection(JUNK_TOPIC, "std_msgs/msg/String", typestore=ts)
            for ns, (x, y, z) in _pose_values(300):
                msg = PoseStamped(
                    Header(Time(ns // 10**9, ns % 10**9), "base"), Pose(Point(x, y, z), Quat(0.0, 0.0, 0.0, 1.0))
                )
                w.write(pose, ns, ts.serialize_cdr(msg, pose_t))
            if bomb and mode == "message":
                w.write(junk, START_NS, marker)
    finally:
        writer_module.zstd = real
    if bomb and mode == "file":
        (file,) = path.glob("*.zstd")
        import zstandard

        original = zstandard.ZstdDecompressor().decompressobj().decompress(file.read_bytes())
        file.write_bytes(compress_stream("zstd", ((original, bomb),)))
    return path


def _pose_types(ts: Any) -> tuple[Any, ...]:
    """PoseStamped, Header, Time, Pose, Point and Quaternion of a rosbags typestore."""
    names = ("geometry_msgs/msg/PoseStamped", "std_msgs/msg/Header", "builtin_interfaces/msg/Time")
    parts = ("Pose", "Point", "Quaternion")
    return (*(ts.types[n] for n in names), *(ts.types[f"geometry_msgs/msg/{k}"] for k in parts))
