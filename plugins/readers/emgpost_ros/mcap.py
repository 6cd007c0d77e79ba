"""mcap reader: plain MCAP files that are not ROS 2 bags.

Channels in ROS 1 (``ros1msg`` schemas, as the ``mcap`` tools write when
converting ROS 1 bags), CDR (``ros2msg`` / ``ros2idl``), JSON and protobuf
encodings. ROS messages are decoded with rosbags' typestore from the schema
in the file (one typestore per channel, only for the channels needed), JSON
with the standard library, protobuf with ``mcap-protobuf-support`` from the
FileDescriptorSet in the file.

The seeking (indexed) reader is tried first; it fails on some legal files
(chunk indexes without channels repeated in the summary: ``KeyError``; chunk
indexes without message indexes: no messages), so when it raises, or yields
fewer messages than the file's statistics promise, the file is read again
sequentially with the streaming reader. Record lengths are bounded by the
file size so a corrupt length cannot make it allocate or wait for gigabytes.

Topic/field selection and the options are those of the rosbag reader
(:mod:`emgpost_ros.options`).
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from emgpost import hookimpl, lazy
from emgpost.errors import InputError
from emgpost.limits import BYTES_PER_MESSAGE, check_inflate
from emgpost.types import Demonstration, ReaderCapabilities
from emgpost_ros import lazydefs, sources
from emgpost_ros.inflate import inflate
from emgpost_ros.sources import (
    MessageSet,
    TopicInfo,
    canonical_type,
    failing_decoder,
    library_errors,
    log_times,
    mcap_profile,
    recorded_order,
)

if TYPE_CHECKING:
    from collections.abc import Callable

    import numpy as np

    from emgpost import events
    from emgpost.contracts import Reader
else:  # numpy and the progress reports, used by a read: registering the reader needs no more than the class
    np = lazy.module("numpy")
    events = lazy.module("emgpost.events")

ENCODINGS = ("ros1", "cdr", "json", "protobuf")


@dataclass
class McapContents:
    """Records of an MCAP file as a reader sees them (for tests and inventories)."""

    profile: str
    library: str
    schemas: dict[int, Any]  # id -> mcap.records.Schema
    channels: dict[int, Any]  # id -> mcap.records.Channel
    messages: list[Any]  # mcap.records.Message, log-time order (stable)
    counts: dict[int, int] | None  # channel id -> message count from the Statistics record
    method: str  # "indexed" or "stream"
    attachments: int = 0
    metadata: int = 0
    notes: list[str] = field(default_factory=list)


@dataclass
class _Tally:
    """What a sequential read keeps of each record, checking that a message's channel and a channel's schema
    were defined before it."""

    path: Path
    kinds: tuple[Any, ...]  # mcap.records' Message, Channel, Schema, Header, Statistics, Attachment, Metadata
    schemas: dict[int, Any] = field(default_factory=dict)
    channels: dict[int, Any] = field(default_factory=dict)
    messages: list[Any] = field(default_factory=list)
    counts: dict[int, int] | None = None
    header: Any = None
    attachments: int = 0
    metadata: int = 0

    def take(self, rec: Any) -> None:
        message, channel, schema, header, statistics, attachment, metadata = self.kinds
        if isinstance(rec, message):
            if rec.channel_id not in self.channels:
                raise InputError(
                    f"{self.path}: a message at log time {rec.log_time} ns is on channel id "
                    f"{rec.channel_id}, which no Channel record defines before it"
                )
            self.messages.append(rec)
        elif isinstance(rec, channel):
            if rec.schema_id != 0 and rec.schema_id not in self.schemas:
                raise InputError(
                    f"{self.path}: channel {rec.topic!r} refers to schema id {rec.schema_id}, "
                    f"which no Schema record defines before it"
                )
            self.channels[rec.id] = rec
        elif isinstance(rec, schema):
            self.schemas[rec.id] = rec
        elif isinstance(rec, header):
            self.header = rec
        elif isinstance(rec, statistics):
            self.counts = dict(rec.channel_message_counts)
        elif isinstance(rec, attachment):
            self.attachments += 1
        elif isinstance(rec, metadata):
            self.metadata += 1


class McapSource:
    """One plain MCAP file."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.notes: list[str] = []
        if not path.exists():
            raise InputError(f"{path}: no such file")
        if not path.is_file():
            raise InputError(f"{path}: not a file (an MCAP recording is one .mcap file)")
        profile = mcap_profile(path)
        if profile is None:
            raise InputError(f"{path}: not an MCAP file (the MCAP magic bytes are missing)")
        self.profile = profile
        self.label = f"MCAP file (profile {profile!r})" if profile else "MCAP file"
        self.size = path.stat().st_size
        self._stream: McapContents | None = None
        self._index: tuple[Any, dict[int, Any], dict[int, Any], dict[int, int] | None] | None = None
        with library_errors(path, "cannot read the MCAP summary"):
            self._index = self._read_index()

    def close(self) -> None:
        """Nothing to release: every pass opens the file for itself."""

    # -- the two ways in ---------------------------------------------------------

    def _read_index(self) -> tuple[Any, dict[int, Any], dict[int, Any], dict[int, int] | None] | None:
        """(summary, schemas, channels, counts) from the summary section, None when it lacks channels."""
        from mcap.reader import SeekingReader

        try:
            with open(self.path, "rb") as fh:
                summary = SeekingReader(fh, record_size_limit=self.size).get_summary()
        except Exception as exc:
            self.notes.append(f"summary unreadable ({type(exc).__name__}: {exc}); read the file sequentially")
            return None
        if summary is None or not summary.channels:
            return None
        counts = dict(summary.statistics.channel_message_counts) if summary.statistics else None
        return summary, dict(summary.schemas), dict(summary.channels), counts

    def stream(self) -> McapContents:
        """Every record, read sequentially (the non-seeking path); messages in the order the file holds them."""
        if self._stream is not None:
            return self._stream
        from mcap.records import Attachment, Channel, Chunk, Header, Message, Metadata, Schema, Statistics
        from mcap.stream_reader import StreamReader

        tally = _Tally(self.path, (Message, Channel, Schema, Header, Statistics, Attachment, Metadata))
        held = 0  # bytes of decompressed chunks: every message of the file is kept
        with library_errors(self.path, "cannot read the MCAP file (streaming reader)"), open(self.path, "rb") as fh:
            reader = StreamReader(fh, record_size_limit=self.size, emit_chunks=True)
            for top in reader.records:
                if isinstance(top, Chunk):
                    at = fh.tell() - 9 - 40 - len(top.compression.encode()) - len(top.data)  # where the record began
                    what = f"the chunk at byte {at} (log times {top.message_start_time}..{top.message_end_time} ns)"
                    records = self._unchunk(top, what, held)
                    held += top.uncompressed_size
                else:
                    records = [top]
                for rec in records:
                    tally.take(rec)
        header = tally.header
        self._stream = McapContents(
            profile=header.profile if header else self.profile,
            library=header.library if header else "",
            schemas=tally.schemas,
            channels=tally.channels,
            messages=tally.messages,
            counts=tally.counts,
            method="stream",
            attachments=tally.attachments,
            metadata=tally.metadata,
        )
        return self._stream

    def _unchunk(self, chunk: Any, what: str, held: int) -> list[Any]:
        """The records of ``chunk``, decompressed within the memory limit (``held``: bytes already held)."""
        from mcap.records import Chunk
        from mcap.stream_reader import breakup_chunk

        comp = chunk.compression or "uncompressed"
        check_inflate(self.path, what, len(chunk.data), chunk.uncompressed_size, held, comp)
        raw = inflate(chunk.data, chunk.compression, chunk.uncompressed_size, self.path, what)
        plain = Chunk(
            compression="",
            data=raw,
            message_start_time=chunk.message_start_time,
            message_end_time=chunk.message_end_time,
            uncompressed_crc=0,
            uncompressed_size=len(raw),
        )
        return list(breakup_chunk(plain))

    def _indexed_messages(self, topics: Sequence[str] | None) -> list[Any]:
        """Messages of ``topics`` in file order, from the chunks the index says hold them (or may: not indexed)."""
        from mcap.records import Message

        assert self._index is not None
        summary, _schemas, channels, _counts = self._index
        if not summary.chunk_indexes:
            raise LookupError("the summary lists no chunk indexes")
        want = None if topics is None else {cid for cid, ch in channels.items() if ch.topic in topics}
        msgs: list[Any] = []
        held = 0
        with open(self.path, "rb") as fh:
            size = self.path.stat().st_size
            for ci in summary.chunk_indexes:
                listed = ci.message_index_offsets
                if want is not None and listed and not any(cid in want for cid in listed):
                    continue  # the index says it holds no wanted channel: never decompressed
                names = sorted({channels[c].topic for c in listed if c in channels})
                what = f"the chunk at byte {ci.chunk_start_offset} (" + (
                    f"topics {', '.join(names[:5])}{' ...' if len(names) > 5 else ''})"
                    if names
                    else "channels not indexed)"
                )
                comp = ci.compression or "uncompressed"
                check_inflate(self.path, what, ci.compressed_size, ci.uncompressed_size, held, comp)
                chunk = self._chunk_at(fh, ci.chunk_start_offset, what)
                for rec in self._unchunk(chunk, what, held):
                    if isinstance(rec, Message):
                        if rec.channel_id not in channels:
                            raise LookupError(f"channel id {rec.channel_id} is not in the summary")
                        if want is None or rec.channel_id in want:
                            msgs.append(rec)
                            held += len(rec.data) + BYTES_PER_MESSAGE  # what is kept; the chunk is dropped
                events.report(fh.tell(), size, "bytes")  # how far into the file
        events.report(size, size, "bytes")  # the rest is the summary, read already
        return msgs

    def _chunk_at(self, fh: Any, offset: int, what: str) -> Any:
        """The Chunk record at ``offset``, its compressed data read only when the file holds that much."""
        import struct

        from mcap.records import Chunk

        fh.seek(offset)
        head = fh.read(1 + 8 + 8 + 8 + 8 + 4 + 4)
        if len(head) != 41 or head[0] != 0x06:
            raise LookupError(f"no chunk record at byte {offset}")
        start, end, usize, crc, n = struct.unpack_from("<QQQII", head, 9)
        name = fh.read(n)
        csize = struct.unpack("<Q", fh.read(8))[0]
        if len(name) != n or csize > self.size:
            raise InputError(f"{self.path}: {what}: its record is cut or declares more data than the file holds")
        data = fh.read(csize)
        if len(data) != csize:
            raise InputError(f"{self.path}: {what}: the file ends inside it (truncated)")
        return Chunk(
            compression=name.decode("utf-8", "replace"),
            data=data,
            message_start_time=start,
            message_end_time=end,
            uncompressed_crc=crc,
            uncompressed_size=usize,
        )

    def contents(self, topics: Sequence[str] | None = None, ordered: bool = True) -> McapContents:
        """Messages of ``topics`` (all when None): indexed reader first, streaming reader as the fallback.

        ``ordered``: by log time (stable); else in the order the file holds them."""
        got = self._contents(topics)
        if ordered:
            order = np.argsort(np.array([m.log_time for m in got.messages], dtype=np.uint64), kind="stable")
            got.messages = [got.messages[k] for k in order]
        return got

    def _contents(self, topics: Sequence[str] | None) -> McapContents:
        if self._index is not None:
            summary, schemas, channels, counts = self._index
            ids = {cid for cid, ch in channels.items() if topics is None or ch.topic in topics}
            reason = None
            try:
                msgs = self._indexed_messages(topics)
            except InputError:
                raise  # a bomb or a damaged chunk: the streaming reader would meet it too
            except Exception as exc:
                reason = f"the indexed reader failed ({type(exc).__name__}: {exc})"
            else:
                got = {cid: 0 for cid in ids}
                for m in msgs:
                    got[m.channel_id] = got.get(m.channel_id, 0) + 1
                if counts is not None:
                    short = [cid for cid in ids if got.get(cid, 0) < counts.get(cid, 0)]
                    if short:
                        reason = (
                            f"the indexed reader yielded fewer messages than the statistics list "
                            f"({', '.join(f'{channels[c].topic}: {got.get(c, 0)} of {counts[c]}' for c in short)})"
                        )
                elif ids and not any(got.values()):
                    reason = "the indexed reader yielded no messages"
                if reason is None:
                    att = len(summary.attachment_indexes)
                    meta = len(summary.metadata_indexes)
                    return McapContents(
                        profile=self.profile,
                        library="",
                        schemas=schemas,
                        channels=channels,
                        messages=msgs,
                        counts=counts,
                        method="indexed",
                        attachments=att,
                        metadata=meta,
                    )
            self.notes.append(f"{reason}; read the file sequentially")
        full = self.stream()
        if topics is None:
            return dataclasses.replace(full, messages=list(full.messages))
        ids = {cid for cid, ch in full.channels.items() if ch.topic in topics}
        return McapContents(
            profile=full.profile,
            library=full.library,
            schemas=full.schemas,
            channels=full.channels,
            messages=[m for m in full.messages if m.channel_id in ids],
            counts=full.counts,
            method="stream",
            attachments=full.attachments,
            metadata=full.metadata,
        )

    # -- Source protocol -----------------------------------------------------------

    def _catalogue(self) -> tuple[dict[int, Any], dict[int, Any], dict[int, int] | None]:
        if self._index is not None:
            _summary, schemas, channels, counts = self._index
            return schemas, channels, counts
        full = self.stream()
        counted: dict[int, int] = {}
        for m in full.messages:
            counted[m.channel_id] = counted.get(m.channel_id, 0) + 1
        return full.schemas, full.channels, counted

    def topics(self) -> dict[str, TopicInfo]:
        schemas, channels, counts = self._catalogue()
        out: dict[str, TopicInfo] = {}
        for cid, ch in sorted(channels.items()):
            schema = schemas.get(ch.schema_id)
            n = None if counts is None else int(counts.get(cid, 0))
            if ch.topic in out:
                prev = out[ch.topic]
                prev.count = None if prev.count is None or n is None else prev.count + n
            else:
                out[ch.topic] = TopicInfo(
                    ch.topic, canonical_type(schema.name) if schema else "", n, ch.message_encoding
                )
        return out

    def collect(self, topics: Sequence[str], sort: str = "check") -> dict[str, MessageSet]:
        got = self.contents(topics, ordered=False)
        by_topic: dict[str, list[Any]] = {t: [] for t in topics}
        for m in got.messages:
            by_topic[got.channels[m.channel_id].topic].append(m)
        out = {}
        for topic, msgs in by_topic.items():
            log = log_times(self.path, topic, [m.log_time for m in msgs])
            order = recorded_order(self.path, topic, log, sort, self.notes)
            if order is not None:
                msgs, log = [msgs[k] for k in order], log[order]
            chans = [ch for ch in got.channels.values() if ch.topic == topic]
            kinds = {(ch.message_encoding, ch.schema_id) for ch in chans}
            if len(kinds) > 1:
                schemas = {got.schemas[s].name if s in got.schemas else "none" for _e, s in kinds}
                raise InputError(
                    f"{self.path}: topic {topic} is on {len(chans)} channels with different encodings or "
                    f"schemas ({', '.join(sorted(schemas))}); emgpost reads one type per topic"
                )
            ch = chans[0]
            schema = got.schemas.get(ch.schema_id)
            mt = canonical_type(schema.name) if schema else ""
            raws = [bytes(m.data) for m in msgs]
            if not msgs:
                out[topic] = MessageSet(topic, mt, log, raws, lambda raw: None)
                continue
            try:
                decode, wire, ts, typename = self._decoder(topic, ch, schema)
            except InputError as exc:  # the messages are there; decoding them fails when (if) they are needed
                decode, wire, ts, typename = failing_decoder(exc), None, None, ""
            batch = _json_batch if ch.message_encoding == "json" else None
            out[topic] = MessageSet(topic, mt, log, raws, decode, wire, ts, typename, batch)
        return out

    def _decoder(self, topic: str, ch: Any, schema: Any) -> tuple[Any, Any, Any, str]:
        enc = ch.message_encoding
        if enc in ("ros1", "cdr"):
            if schema is None:
                raise InputError(
                    f"{self.path}: topic {topic}: {enc} channel without a schema; the type has no definition"
                )
            senc = schema.encoding
            want = ("ros1msg",) if enc == "ros1" else ("ros2msg", "ros2idl")
            if senc not in want:
                raise InputError(
                    f"{self.path}: topic {topic}: {enc} messages need a {' or '.join(want)} schema, "
                    f"the file has {senc!r}"
                )
            from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore

            typename = canonical_type(schema.name)
            with library_errors(self.path, f"topic {topic}: cannot parse the {senc} schema of {schema.name}"):
                text = bytes(schema.data).decode("utf-8")
                if not text.strip():
                    raise InputError(
                        f"{self.path}: topic {topic}: the schema of {schema.name} is empty (no type definition)"
                    )
                types = get_types_from_idl(text) if senc == "ros2idl" else get_types_from_msg(text, typename)
                ts = get_typestore(Stores.EMPTY)
                ts.register(types)
                lazydefs.install(ts)  # only the deserialiser compiled, not all thirteen functions a type
            if typename not in ts.fielddefs:
                raise InputError(f"{self.path}: topic {topic}: the schema does not define {typename}")
            deser = ts.deserialize_ros1 if enc == "ros1" else ts.deserialize_cdr
            return (lambda raw: deser(raw, typename)), enc, ts, typename
        if enc == "json":

            def decode_json(raw: bytes) -> Any:
                obj = json.loads(raw)
                if not isinstance(obj, dict):
                    raise ValueError(f"a JSON {type(obj).__name__}, not an object")
                return obj

            return decode_json, None, None, ""
        if enc == "protobuf":
            if schema is None:
                raise InputError(f"{self.path}: topic {topic}: protobuf channel without a schema")
            with library_errors(self.path, f"topic {topic}: cannot load the protobuf schema {schema.name}"):
                from mcap_protobuf.decoder import DecoderFactory

                fn = DecoderFactory().decoder_for("protobuf", schema)
            if fn is None:
                raise InputError(
                    f"{self.path}: topic {topic}: no protobuf decoder for schema encoding {schema.encoding!r}"
                )
            return fn, None, None, ""
        raise InputError(
            f"{self.path}: topic {topic}: message encoding {enc!r} is not one emgpost decodes ({', '.join(ENCODINGS)})"
        )


def _json_batch(raws: Sequence[bytes]) -> list[Any]:
    """Decode many JSON messages in one parser call (the per-message path finds the culprit on failure)."""
    out: list[Any] = json.loads(b"[" + b",".join(raws) + b"]")
    if len(out) != len(raws) or not all(isinstance(o, dict) for o in out):
        raise ValueError("not one JSON object per message")
    return out


def scan(path: Path) -> McapContents:
    """All records of ``path`` as the reader sees them (indexed reader, streaming fallback); InputError if unreadable."""
    return McapSource(Path(path)).contents(None)


class McapReader:
    """Reads plain MCAP files: ROS 1, CDR, JSON and protobuf channels."""

    name = "mcap"
    capabilities = ReaderCapabilities(
        suffixes=(".mcap",),
        reports=("bytes",),
        description="MCAP files that are not ROS 2 bags (profile ros1 or none): ros1, cdr, json, protobuf channels; "
        "same topic options as the rosbag reader",
    )

    def can_read(self, path: Path) -> bool:
        """True for MCAP files whose profile is not ``ros2`` (those go to the rosbag reader)."""
        try:
            return path.is_file() and mcap_profile(path) not in (None, "ros2")
        except OSError:
            return False

    def read(self, path: Path, options: Mapping[str, Any]) -> Demonstration:
        """Read the demonstration; every failure is an InputError naming the file and the reason."""
        from emgpost_ros.recording import build  # the message semantics: with the read, not at plugin load

        return build(McapSource(Path(path)), options, self.name, sources.open_source)


def _plain(path: Path) -> bool:
    """A plain MCAP file (not a ROS 2 bag): the mcap reader's Source opens it."""
    return path.is_file() and path.suffix == ".mcap" and mcap_profile(path) not in (None, "ros2")


sources.add_opener(McapSource, _plain)


@hookimpl
def register_readers(register: Callable[[Reader], None]) -> None:
    """Register the mcap reader."""
    register(McapReader())


def survey(path: Path) -> dict[str, Any]:
    """Per topic: declared / read / decoded message counts and the first error (see ``emgpost_ros.recording.survey``)."""
    from emgpost_ros.recording import survey as _survey

    return _survey(McapSource(Path(path)))
