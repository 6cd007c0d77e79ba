"""Bulk read of rosbag2 MCAP storage: the messages of the wanted channels in a few numpy passes.

rosbags' ``McapReader`` takes every record through ``BytesIO`` and ``struct``
and merges the chunks with a heap: about 7 µs a message, half a second for a
60 s recording of pose + EMG at 1 kHz. Here the same chunks are read, with the
same selection, decompression and CRC check as rosbags' ``decompress``,
into one buffer; record boundaries come from the chunks' message indexes, and
the chain of record lengths is checked to tile each chunk, so a record the
index does not list is never missed (gaps are walked record by record, as
rosbags walks the whole chunk; a chunk whose index does not fit is walked
whole). Messages come out in the order rosbags yields them: log time, ties by
chunk offset, then by position in the chunk; storage files one after another.

Each chunk is checked before the buffer is allocated (its declared size
against the memory limit and the ratio cap, the total against the limit:
:func:`emgpost.limits.check_inflate`) and decompressed by
:func:`emgpost_ros.inflate.inflate`, which stops one byte past the declared
size; those refusals are InputErrors. Anything else (message-level
compression, sqlite3 storage, files without chunk indexes, a record too short
or truncated, log times beyond int64, any other read or decompression error)
returns None: the caller then takes rosbags'
iterator, which gives the same messages or raises the error it always did.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from emgpost import events
from emgpost.errors import InputError
from emgpost.limits import check_inflate, memory_limit
from emgpost_ros import bag2
from emgpost_ros.inflate import inflate
from emgpost_ros.sources import PackedRaws, connection_map, recorded_order

_U64 = struct.Struct("<Q")
_U32 = struct.Struct("<I")
_INDEX_HEAD = struct.Struct("<BQHI")  # op, record length, channel id, byte length of the entries
_MSG_HEAD = 31  # op (1) + length (8) + channel (2) + sequence (4) + log time (8) + publish time (8)
_HEAD = np.dtype(
    {
        "names": ["op", "len", "channel", "log"],
        "formats": ["u1", "<u8", "<u2", "<u8"],
        "offsets": [0, 1, 9, 15],
        "itemsize": _MSG_HEAD,
    }
)


class _Unfit(Exception):
    """The file is not one this module reads exactly like rosbags; use rosbags."""


def _plans(readers: Sequence[Any], topics: Sequence[str]) -> list[tuple[Any, dict[int, Any]]]:
    """(MCAP storage, {storage channel id: connection the caller sees}) in the order rosbags reads them."""
    plans = []
    for r in readers:
        conns = [c for c in r.connections if c.topic in topics]
        if not conns:
            continue
        for storage, connmap in _storages(r.storage, conns):
            if not isinstance(storage, bag2.McapStorage) and not _rosbags_mcap(storage):
                raise _Unfit
            if not storage.chunks or storage.bio is None:
                raise _Unfit
            plans.append((storage, connmap))
    return plans


def _storages(st: Any, conns: list[Any]) -> list[tuple[Any, dict[int, Any]]]:
    """The storage files of one reader, each with its connection map; rosbags' classes imported only if in use."""
    if isinstance(st, bag2.BagDirectory):  # uncompressed: emgpost_ros.bag2 opens no other
        return [(s, m) for s in st.storages if (m := connection_map(s.connections, conns))]
    if isinstance(st, bag2.McapStorage):
        return [(st, {c.id: c for c in conns})]
    from rosbags.rosbag2.reader import DirectoryReader

    if isinstance(st, DirectoryReader):
        if st.metadata.compression_mode == "message":
            raise _Unfit
        return [(s, m) for s in st.storages if (m := connection_map(s.connections, conns))]
    if _rosbags_mcap(st):
        return [(st, {c.id: c for c in conns})]
    raise _Unfit


def _rosbags_mcap(storage: Any) -> bool:
    from rosbags.rosbag2.storage_mcap import McapReader

    return isinstance(storage, McapReader)


def _read_chunk(bio: Any, chunk: Any, out: np.ndarray, path: Path, what: str) -> None:
    """Decompressed records of ``chunk`` into ``out``, as rosbags' msgsrc reads them, but bounded (inflate)."""
    bio.seek(chunk.chunk_start_offset + 9 + 24)
    crc_b = bio.read(4)
    if len(crc_b) != 4:
        raise _Unfit
    crc = _U32.unpack(crc_b)[0]
    bio.seek(chunk.chunk_start_offset + 9 + 40 + len(chunk.compression))
    if chunk.compression == "" and chunk.compressed_size == out.size:
        if bio.readinto(out.data) != out.size or (crc and zlib.crc32(out.data) != crc):
            raise _Unfit  # short, or rosbags' read says "Chunk checksum mismatch"
        return
    data = bio.read(chunk.compressed_size)
    if len(data) != chunk.compressed_size:
        raise _Unfit
    raw = inflate(data, chunk.compression, chunk.uncompressed_size, path, what)
    if crc and zlib.crc32(raw) != crc:
        raise _Unfit  # rosbags' read says "Chunk checksum mismatch"
    out[:] = np.frombuffer(raw, dtype=np.uint8)


def _walk(buf: np.ndarray, a: int, b: int) -> list[int]:
    """Offsets of the message records in buf[a:b], following record lengths as rosbags does."""
    mv = buf.data
    found = []
    pos = a
    while pos < b:
        if pos + 9 > b:
            raise _Unfit
        nxt = pos + 9 + _U64.unpack_from(mv, pos + 1)[0]
        if nxt > b:
            raise _Unfit
        if mv[pos] == 0x05:
            found.append(pos)
        pos = nxt
    return found


def _index_offsets(bio: Any, chunk: Any) -> np.ndarray | None:
    """Record offsets (in the decompressed chunk) that its message indexes list, sorted; None if unreadable."""
    parts = []
    for _cid, off in sorted(chunk.message_index_offsets.items(), key=lambda kv: kv[1]):
        bio.seek(off)
        head = bio.read(_INDEX_HEAD.size)
        if len(head) != _INDEX_HEAD.size:
            return None
        op, length, _ch, nbytes = _INDEX_HEAD.unpack(head)
        if op != 0x07 or nbytes % 16 or length != 2 + 4 + nbytes:
            return None
        body = bio.read(nbytes)
        if len(body) != nbytes:
            return None
        parts.append(np.frombuffer(body, dtype="<u8").reshape(-1, 2)[:, 1])
    if not parts:
        return np.zeros(0, dtype=np.int64)
    offs = np.sort(np.concatenate(parts)) if len(parts) > 1 else parts[0]
    if offs.size and (offs[-1] >= np.uint64(2**62) or np.any(offs[1:] <= offs[:-1])):
        return None  # unsorted or listed twice: walk the chunk
    return offs.astype(np.int64)


def _heads(buf: np.ndarray, off: np.ndarray) -> np.ndarray:
    """The fixed part of the message records at ``off`` (each must have 31 bytes in ``buf``), as a structured array."""
    if not off.size:
        return np.zeros(0, dtype=_HEAD)
    heads: np.ndarray = np.lib.stride_tricks.sliding_window_view(buf, _MSG_HEAD)[off].view(_HEAD)[:, 0]
    return heads


def _records(buf: np.ndarray, base: int, size: int, offs: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """Offsets (into ``buf``) and heads of every message record of the chunk at buf[base:base + size]."""
    end = base + size
    if offs is not None and offs.size:
        g = offs + base
        if g[-1] + _MSG_HEAD > end:
            offs = None
        else:
            head = _heads(buf, g)
            ends = g + 9 + head["len"].astype(np.int64)
            if (
                np.any(head["op"] != 0x05)
                or np.any(head["len"] > np.uint64(size))
                or np.any(ends > end)
                or np.any(ends[:-1] > g[1:])
            ):
                offs = None
    if offs is None or not offs.size:
        g = np.asarray(_walk(buf, base, end), dtype=np.int64)
        return g, _heads(buf, _short_checked(buf, g, end))
    # The indexed records tile the chunk except where a gap is: walk the gaps.
    starts = np.concatenate([[base], ends])
    stops = np.concatenate([g, [end]])
    gaps = np.flatnonzero(starts != stops)
    if not gaps.size:
        return g, head
    extra: list[int] = []
    for k in gaps.tolist():
        extra += _walk(buf, int(starts[k]), int(stops[k]))
    xo = np.asarray(extra, dtype=np.int64)
    allo = np.concatenate([g, xo])
    order = np.argsort(allo, kind="stable")
    return allo[order], np.concatenate([head, _heads(buf, _short_checked(buf, xo, end))])[order]


def _short_checked(buf: np.ndarray, off: np.ndarray, end: int) -> np.ndarray:
    """``off`` unchanged if every record there is long enough for a message head, else _Unfit."""
    if off.size and int(off.max()) + _MSG_HEAD > end:
        raise _Unfit
    return off


def collect(
    readers: Sequence[Any],
    topics: Sequence[str],
    path: Path = Path("?"),
    sort: str = "time",
    notes: list[str] | None = None,
) -> dict[str, tuple[np.ndarray, PackedRaws, np.ndarray, list[Any]]] | None:
    """Per topic: (log times int64, payloads, index into conns per message, conns), or None (use rosbags).

    Every topic of ``topics`` is in the result (empty arrays when it has no messages). A chunk past the memory
    limit, one that grows past its declared size, and (``sort=check``) log times that step back are InputErrors.
    """
    try:
        return _collect(readers, topics, path, sort, notes)
    except InputError:
        raise
    except _Unfit:
        return None
    except Exception:
        return None


def _collect(
    readers: Sequence[Any], topics: Sequence[str], path: Path, sort: str, notes: list[str] | None
) -> dict[str, tuple[np.ndarray, PackedRaws, np.ndarray, list[Any]]]:
    plans = _plans(readers, topics)
    picked, whats = _pick(plans, path)
    buf, off, head, ck = _read_all(plans, picked, whats, path)
    length = head["len"]
    if np.any(length < 22):
        raise _Unfit  # rosbags fails to unpack such a record
    log = head["log"]
    # msgsrc keeps a chunk's messages within its index's time range, on the wanted channels.
    t_lo = np.array([c.message_start_time for _si, c in picked], dtype=np.uint64)
    t_hi = np.array([c.message_end_time for _si, c in picked], dtype=np.uint64)
    storage_of = np.array([si for si, _c in picked], dtype=np.int64)[ck]
    keep = (log >= t_lo[ck]) & (log <= t_hi[ck])
    conns, conn_of = _connections(plans, storage_of, head["channel"].astype(np.int64))
    keep &= conn_of >= 0
    if np.any(log[keep] >= np.uint64(2**63)):
        raise _Unfit  # rosbags' path reports the damaged log time
    topic_index = {t: i for i, t in enumerate(topics)}
    topic_of_conn = np.array([topic_index[c.topic] for c in conns], dtype=np.int64)
    order = _order(len(plans), keep, storage_of, log, conns, conn_of, topic_of_conn, topics, path, sort, notes)
    topic_of = topic_of_conn[conn_of[order]] if conns else np.zeros(order.size, dtype=np.int64)
    out = {}
    for ti, topic in enumerate(topics):
        sel = order[topic_of == ti]
        out[topic] = (
            log[sel].astype(np.int64),
            PackedRaws(buf, off[sel] + _MSG_HEAD, length[sel].astype(np.int64) - 22),
            conn_of[sel],
            conns,
        )
    return out


def _pick(plans: list[Any], path: Path) -> tuple[list[tuple[int, Any]], list[str]]:
    """The chunks holding wanted channels, (storage index, chunk) in reading order, each checked before it is read."""
    picked = []
    for si, (storage, connmap) in enumerate(plans):
        chunks = [x for x in storage.chunks if any(x.channel_count.get(cid, 0) for cid in connmap)]
        offsets = [x.chunk_start_offset for x in chunks]
        if len(set(offsets)) != len(offsets):
            raise _Unfit  # the heap merge would compare connections and payloads: not worth mimicking
        picked += [(si, x) for x in sorted(chunks, key=lambda x: x.chunk_start_offset)]
    whats = []
    for si, x in picked:  # before the buffer is allocated: the sizes are the file's word
        names = sorted({c.topic for cid, c in plans[si][1].items() if x.channel_count.get(cid, 0)})
        whats.append(f"the chunk at byte {x.chunk_start_offset} (topics {', '.join(names[:5])})")
        size = int(x.uncompressed_size)
        check_inflate(path, whats[-1], int(x.compressed_size), size, 0, x.compression or "uncompressed")
    if sum(int(x.uncompressed_size) for _si, x in picked) > memory_limit():
        raise _Unfit  # one buffer for every chunk would not fit: rosbags reads them one at a time (checked)
    return picked, whats


def _read_all(
    plans: list[Any], picked: list[tuple[int, Any]], whats: list[str], path: Path
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Every picked chunk inflated into one buffer; its message records' offsets, heads and chunk numbers."""
    sizes = [int(x.uncompressed_size) for _si, x in picked]
    buf = np.empty(sum(sizes), dtype=np.uint8)
    bases = np.concatenate([[0], np.cumsum(sizes, dtype=np.int64)]).tolist()
    recs, heads, rec_chunk = [], [], []
    done, total = 0, sum(int(x.compressed_size) for _si, x in picked)
    for k, (si, chunk) in enumerate(picked):
        bio = plans[si][0].bio
        a, b = bases[k], bases[k + 1]
        _read_chunk(bio, chunk, buf[a:b], path, whats[k])
        done += int(chunk.compressed_size)
        events.report(done, total, "bytes")  # of the chunks that hold the wanted topics
        r, h = _records(buf, a, b - a, _index_offsets(bio, chunk))
        recs.append(r)
        heads.append(h)
        rec_chunk.append(np.full(r.size, k, dtype=np.int64))
    off = np.concatenate(recs) if recs else np.zeros(0, dtype=np.int64)
    head = np.concatenate(heads) if heads else np.zeros(0, dtype=_HEAD)
    ck = np.concatenate(rec_chunk) if rec_chunk else np.zeros(0, dtype=np.int64)
    return buf, off, head, ck


def _connections(plans: list[Any], storage_of: np.ndarray, channel: np.ndarray) -> tuple[list[Any], np.ndarray]:
    """The wanted connections, in order of first use, and each record's (-1: not wanted)."""
    conns: list[Any] = []
    conn_of = np.full(channel.size, -1, dtype=np.int64)
    for si, (_storage, connmap) in enumerate(plans):
        mine = storage_of == si
        for cid, conn in connmap.items():
            sel = mine & (channel == cid)
            if sel.any():
                if not any(c is conn for c in conns):
                    conns.append(conn)
                conn_of[sel] = next(i for i, c in enumerate(conns) if c is conn)
    return conns, conn_of


def _order(
    storages: int,
    keep: np.ndarray,
    storage_of: np.ndarray,
    log: np.ndarray,
    conns: list[Any],
    conn_of: np.ndarray,
    topic_of_conn: np.ndarray,
    topics: Sequence[str],
    path: Path,
    sort: str,
    notes: list[str] | None,
) -> np.ndarray:
    """Each storage yields its messages by log time (stable: chunk order, then position); storages in turn."""
    order_parts = []
    for si in range(storages):
        idx = np.flatnonzero(keep & (storage_of == si))  # the order the file holds them in
        if sort != "time" and conns:
            of = topic_of_conn[conn_of[idx]]
            for ti, topic in enumerate(topics):
                recorded_order(
                    path, topic, log[idx[of == ti]].astype(np.int64), sort, notes
                )  # check: refuses big steps
        order_parts.append(idx if sort == "keep" else idx[np.argsort(log[idx], kind="stable")])
    return np.concatenate(order_parts) if order_parts else np.zeros(0, dtype=np.int64)
