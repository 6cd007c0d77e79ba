"""A rosbag2 folder in MCAP storage (or one ROS 2 MCAP file) opened without ``rosbags.rosbag2``.

Importing ``rosbags.rosbag2`` costs 50-90 ms (ruamel.yaml, the sqlite3 storage
with apsw, the writer, importlib.metadata), most of a short job's read. The
bulk reader (:mod:`emgpost_ros.bulk`) needs only what rosbags' readers hold
after ``open()``: the connections of ``metadata.yaml`` and of each storage
file, and each MCAP file's chunk indexes. This module builds the same objects
(rosbags' own ``Connection`` tuples, from the light ``rosbags.interfaces``)
from ``metadata.yaml`` (:mod:`emgpost_ros.metayaml`) and the MCAP summary, as
rosbags' ``DirectoryReader`` and ``McapReader`` build them.

Only the common case is taken: metadata version 1-9, MCAP storage, no
compression, every storage file present with a summary that holds its
schemas, channels and chunk indexes. Anything else (sqlite3 storage, a
compressed bag, a file rosbags would scan, a YAML document, a metadata key or
a record this module does not read, any error at all) makes :func:`open_dir` /
:func:`open_file` return None, and the caller opens the bag with rosbags,
which reads it or reports what is wrong, as before. The light readers have no
message iterator: when the bulk read declines a file, the caller reopens it
with rosbags.
"""

from __future__ import annotations

import struct
from pathlib import Path, PurePath
from typing import Any, NamedTuple

from emgpost_ros import metayaml

MAGIC = b"\x89MCAP0\r\n"
MAX_VERSION = 9  # rosbags 0.11 reads metadata up to version 9; a newer one goes to rosbags, which says so
_FOOTER = b"\x02\x14\x00\x00\x00\x00\x00\x00\x00"
_U16 = struct.Struct("<H")
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")
_CHUNK_HEAD = struct.Struct("<QQQQ")
_STATS = struct.Struct("<QHIIIIQQ")
_FORMATS = {"ros2msg": "MSG", "ros2idl": "IDL", "omgidl": "IDL", "": "NONE"}
# The keys of metadata.yaml up to version 9 (rosbag2's writer, rosbags' writer); any other goes to rosbags.
BAG_KEYS = frozenset(
    {
        "version",
        "storage_identifier",
        "relative_file_paths",
        "duration",
        "starting_time",
        "message_count",
        "topics_with_message_count",
        "compression_format",
        "compression_mode",
        "files",
        "custom_data",
        "ros_distro",
    }
)
TOPIC_KEYS = frozenset({"name", "type", "serialization_format", "offered_qos_profiles", "type_description_hash"})


class Unsupported(Exception):
    """Not a bag this module opens: rosbags opens it."""


class ChunkInfo(NamedTuple):
    """One chunk index record, the fields of rosbags' ``storage_mcap.ChunkInfo``."""

    message_start_time: int
    message_end_time: int
    chunk_start_offset: int
    chunk_length: int
    message_index_offsets: dict[int, int]
    message_index_length: int
    compression: str
    compressed_size: int
    uncompressed_size: int
    channel_count: dict[int, int]


class Metadata(NamedTuple):
    """What the bulk reader asks of a reader's metadata."""

    compression_mode: str | None


class _Record:
    """Fields of one record's body, read in order; a short body is Unsupported."""

    def __init__(self, data: bytes) -> None:
        self.data, self.pos = data, 0

    def take(self, n: int) -> bytes:
        if self.pos + n > len(self.data):
            raise Unsupported
        out = self.data[self.pos : self.pos + n]
        self.pos += n
        return out

    def u16(self) -> int:
        return int(_U16.unpack(self.take(2))[0])

    def u32(self) -> int:
        return int(_U32.unpack(self.take(4))[0])

    def u64(self) -> int:
        return int(_U64.unpack(self.take(8))[0])

    def blob(self) -> bytes:
        return self.take(self.u32())

    def text(self) -> str:
        return self.blob().decode()


def _qos(profiles: Any) -> list[Any]:
    """rosbags' ``parse_qos``, the YAML text (if it is text) loaded by metayaml."""
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

    if not profiles:
        return []
    items = metayaml.load(profiles) if isinstance(profiles, str) else profiles
    if not isinstance(items, list):
        raise Unsupported

    def enum(kind: Any, value: Any) -> Any:
        try:
            return kind(value) if isinstance(value, int) else kind.__members__[value.upper()]
        except (KeyError, ValueError, AttributeError):
            return kind(kind.UNKNOWN)

    def time(d: Any) -> Any:
        return QosTime(d["sec"], d["nsec"])

    try:
        return [
            Qos(
                enum(QosHistory, x["history"]),
                x["depth"],
                enum(QosReliability, x["reliability"]),
                enum(QosDurability, x["durability"]),
                time(x["deadline"]),
                time(x["lifespan"]),
                enum(QosLiveliness, x["liveliness"]),
                time(x["liveliness_lease_duration"]),
                x["avoid_ros_namespace_conventions"],
            )
            for x in items
        ]
    except (KeyError, TypeError) as exc:
        raise Unsupported from exc


def _channel_qos(metadata: bytes) -> list[Any]:
    """The ``offered_qos_profiles`` entry of an MCAP channel's metadata map."""
    rec = _Record(metadata)
    while rec.pos < len(metadata):
        key, value = rec.text(), rec.text()
        if key == "offered_qos_profiles":
            return _qos(value)
    return []


class McapStorage:
    """One ROS 2 MCAP file's summary: schemas, channels as connections, chunk indexes, statistics."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.connections: list[Any] = []
        self.chunks: list[ChunkInfo] = []
        self.metadata = Metadata(None)
        self.bio: Any = path.open("rb")
        try:
            self._read()
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        bio, self.bio = self.bio, None
        if bio is not None:
            bio.close()

    def _read(self) -> None:
        bio = self.bio
        if bio.read(8) != MAGIC or bio.read(1) != b"\x01":
            raise Unsupported
        if _Record(bio.read(_U64.unpack(bio.read(8))[0])).text() != "ros2":
            raise Unsupported
        data_start = bio.tell()
        footer_start = bio.seek(-37, 2)
        tail = bio.read()
        if len(tail) != 37 or tail[-8:] != MAGIC or tail[:9] != _FOOTER:
            raise Unsupported
        summary = _U64.unpack(tail[9:17])[0]
        if not summary or not data_start <= summary <= footer_start:
            raise Unsupported  # no summary: rosbags scans the whole file
        bio.seek(summary)
        stats = self._summary(bio)
        if stats is None or not self.chunks:
            raise Unsupported  # rosbags would scan, or derive the statistics: its path
        self.connections = [c._replace(msgcount=stats.get(c.id, 0)) for c in self.connections]

    def _summary(self, bio: Any) -> dict[int, int] | None:
        """Read the summary section up to the footer; the statistics' message count per channel (None: none)."""
        schemas: dict[int, tuple[str, str, str]] = {}
        stats: dict[int, int] | None = None
        while True:
            op = bio.read(1)
            if op in (b"\x02", b"\x0e"):
                return stats if schemas else None
            if not op:
                raise Unsupported
            size = _U64.unpack(bio.read(8))[0]
            rec = _Record(bio.read(size))
            if len(rec.data) != size:
                raise Unsupported
            if op == b"\x03":
                key = rec.u16()
                schemas[key] = (rec.text(), rec.text(), rec.text())
            elif op == b"\x04":
                self._channel(rec, schemas)
            elif op == b"\x08":
                self.chunks.append(_chunk(rec))
            elif op == b"\x0b":
                rec.take(_STATS.size)
                n = rec.u32() // 10
                stats = dict(struct.unpack_from("<HQ", rec.take(10)) for _ in range(n))

    def _channel(self, rec: _Record, schemas: dict[int, tuple[str, str, str]]) -> None:
        from rosbags.interfaces import Connection, ConnectionExtRosbag2, MessageDefinition, MessageDefinitionFormat

        key, schema_id = rec.u16(), rec.u16()
        topic, encoding, meta = rec.text(), rec.text(), rec.blob()
        if any(c.id == key for c in self.connections):
            return
        schema = schemas.get(schema_id)
        name = schema[0] if schema else "__schemaless__"
        if schema is None:
            msgdef = MessageDefinition(MessageDefinitionFormat.NONE, "")
        elif schema[1] in _FORMATS:
            msgdef = MessageDefinition(MessageDefinitionFormat[_FORMATS[schema[1]]], schema[2])
        else:
            raise Unsupported  # rosbags fails on it: let it say so
        ext = ConnectionExtRosbag2(encoding, _channel_qos(meta))
        self.connections.append(Connection(key, topic, name, msgdef, "", 0, ext, self))


def _chunk(rec: _Record) -> ChunkInfo:
    """A chunk index record, and its message count per channel from the sizes of its message indexes."""
    t0, t1, start, length = _CHUNK_HEAD.unpack(rec.take(_CHUNK_HEAD.size))
    offsets = dict(struct.iter_unpack("<HQ", rec.blob()))
    index_length = rec.u64()
    compression = rec.text()
    compressed, uncompressed = rec.u64(), rec.u64()
    chunk = ChunkInfo(t0, t1, start, length, offsets, index_length, compression, compressed, uncompressed, {})
    order = sorted((v, k) for k, v in offsets.items())
    ends = [*(v for v, _k in order), chunk.chunk_start_offset + chunk.chunk_length + index_length]
    for (start, cid), end in zip(order, ends[1:], strict=False):
        if count := end - start - 15:
            chunk.channel_count[cid] = count // 16
    return chunk


class BagDirectory:
    """rosbags' ``DirectoryReader`` after ``open()``, for an uncompressed MCAP bag: connections and storages."""

    def __init__(self, path: Path, meta: dict[str, Any]) -> None:
        from rosbags.interfaces import Connection, ConnectionExtRosbag2, MessageDefinition, MessageDefinitionFormat

        self.path = path
        self.metadata = Metadata(None)
        self.storages: list[McapStorage] = []
        paths = [path / PurePath(x).name for x in meta["relative_file_paths"]]
        if not paths or not all(p.is_file() for p in paths):
            raise Unsupported
        none = MessageDefinition(MessageDefinitionFormat.NONE, "")
        self.connections = []
        for idx, x in enumerate(meta["topics_with_message_count"]):
            tm = x["topic_metadata"]
            if not set(tm) <= TOPIC_KEYS or set(x) != {"topic_metadata", "message_count"}:
                raise Unsupported  # a key this module does not know: rosbags reads the bag
            if tm["serialization_format"] != "cdr":
                raise Unsupported
            ext = ConnectionExtRosbag2(tm["serialization_format"], _qos(tm.get("offered_qos_profiles", [])))
            digest = tm.get("type_description_hash", "")
            self.connections.append(
                Connection(idx + 1, tm["name"], tm["type"], none, digest, x["message_count"], ext, self)
            )
        try:
            for p in paths:
                self.storages.append(McapStorage(p))
        except BaseException:
            self.close()
            raise
        for idx, conn in enumerate(self.connections):  # the first stored definition of its type, as rosbags takes
            stored = (y.msgdef for s in self.storages for y in s.connections if y.msgtype == conn.msgtype)
            if (msgdef := next((d for d in stored if d.format != MessageDefinitionFormat.NONE), None)) is not None:
                self.connections[idx] = conn._replace(msgdef=msgdef)

    def close(self) -> None:
        for s in self.storages:
            s.close()
        self.storages = []


class LightReader:
    """What RosbagSource and the bulk reader use of a rosbags ``Reader``: ``storage``, ``connections``, ``close``."""

    def __init__(self, storage: BagDirectory | McapStorage) -> None:
        self.storage = storage
        self.path = storage.path  # what rosbags' Reader would open, if the bulk read declines the bag
        self.connections = storage.connections

    def close(self) -> None:
        self.storage.close()


def _metadata(path: Path) -> dict[str, Any]:
    doc = metayaml.load((path / "metadata.yaml").read_text())
    meta = doc.get("rosbag2_bagfile_information") if isinstance(doc, dict) else None
    if not isinstance(meta, dict):
        raise Unsupported
    if not set(meta) <= BAG_KEYS:
        raise Unsupported  # a key this module does not know: rosbags reads the bag
    version = meta["version"]
    if not isinstance(version, int) or not 1 <= version <= MAX_VERSION or meta["storage_identifier"] != "mcap":
        raise Unsupported
    mode = meta.get("compression_mode", "")
    if not isinstance(mode, str) or mode.lower() not in ("", "none"):
        raise Unsupported
    # what rosbags computes from the rest, so that metadata it refuses (a missing key, a value of the wrong kind)
    # is refused by rosbags, with its message, and not read here
    duration, start = meta["duration"]["nanoseconds"], meta["starting_time"]["nanoseconds_since_epoch"]
    if meta["message_count"]:
        _ = (duration + 1, start + duration + 1)
    _ = meta.get("files", [])[:]
    return meta


def open_dir(path: Path) -> LightReader | None:
    """The rosbag2 folder ``path`` opened light, or None: open it with rosbags."""
    try:
        return LightReader(BagDirectory(path, _metadata(path)))
    except Exception:  # whatever it is, rosbags reads the folder as before and reports its own error
        return None


def open_file(path: Path) -> LightReader | None:
    """The ROS 2 MCAP file ``path`` opened light, or None: open it with rosbags."""
    try:
        return LightReader(McapStorage(path))
    except Exception:  # as open_dir
        return None
