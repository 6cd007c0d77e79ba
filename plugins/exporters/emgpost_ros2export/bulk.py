"""Many messages into a rosbags rosbag2 Writer at once, in time order.

``Writer.write`` costs about 20 µs a message (a BytesIO record per message in
MCAP, one ``INSERT`` per message in sqlite3): a minute for 3 million messages.
Here the time series go in as rows: at every sample time one message per
topic, all with the same stamp, topics in a fixed order. For MCAP the chunk
records (message records and message indexes) are built with numpy, one chunk
of about 1 MiB at a time; for sqlite3 one ``INSERT … SELECT`` per chunk of
about 8 MiB cuts the messages out of one buffer (``substr`` of a blob, the
stamps from ``json_each``, the row ids given), so no Python object is made
per message (an sqlite without JSON gets one ``executemany`` of multi-row
``INSERT`` statements, in the same order). Both
feed the writer's own storage object, so the schemas, channels, summary,
statistics and ``metadata.yaml`` are rosbags' own. The
storage internals used are rosbags 0.11's (pinned in pyproject); when they
are not there, every message goes through ``Writer.write``.
"""

from __future__ import annotations

from collections.abc import Sequence
from io import BytesIO
from typing import Any

import numpy as np

CHUNK_BYTES = 1 << 20  # as rosbags: a chunk is closed after 1 MiB


def _mcap_ready(storage: Any) -> bool:
    chunk = getattr(storage, "chunk", None)
    return all(
        hasattr(storage, a)
        for a in (
            "close_chunk",
            "channel_stats",
            "message_start_time",
            "message_end_time",
            "chunks",
            "compressor",
            "compression",
            "bio",
        )
    ) and all(hasattr(chunk, a) for a in ("bio", "msgs", "message_start_time", "message_end_time"))


def _sqlite_ready(storage: Any) -> bool:
    return hasattr(storage, "cursor") and hasattr(storage, "conn")


def write_rows(writer: Any, conns: Sequence[Any], stamps: np.ndarray, payloads: Sequence[np.ndarray]) -> str:
    """Write message ``k`` of row ``i`` (``payloads[k][i]``) on ``conns[k]`` at ``stamps[i]`` ns, row by row.

    Returns how: "mcap-chunks", "sqlite-select", "sqlite-executemany" or "per-message".
    """
    stamps = np.asarray(stamps, dtype=np.int64)
    n = int(stamps.size)
    if n == 0:
        return "none"
    if n > 1 and np.any(np.diff(stamps) < 0):
        raise ValueError("stamps must not decrease")
    storage = getattr(writer, "storage", None)
    name = type(storage).__name__
    bookkeeping = all(hasattr(writer, a) for a in ("counts", "min_timestamp", "max_timestamp"))
    if bookkeeping and name == "McapWriter" and _mcap_ready(storage):
        _mcap(storage, conns, stamps, payloads)
        how = "mcap-chunks"
    elif (
        bookkeeping
        and name == "Sqlite3Writer"
        and _sqlite_ready(storage)
        and getattr(writer, "compression_mode", None) is not None
        and writer.compression_mode.name != "MESSAGE"
    ):
        how = "sqlite-select" if _sqlite_select(storage, conns, stamps, payloads) else "sqlite-executemany"
        if how == "sqlite-executemany":
            _sqlite(storage, conns, stamps, payloads)
    else:
        for i in range(n):
            for conn, p in zip(conns, payloads, strict=True):
                writer.write(conn, int(stamps[i]), p[i].tobytes())
        return "per-message"
    for conn in conns:
        writer.counts[conn.id] += n
    writer.min_timestamp = min(writer.min_timestamp, int(stamps[0]))
    writer.max_timestamp = max(writer.max_timestamp, int(stamps[-1]))
    return how


def tune(writer: Any) -> None:
    """Set up a new sqlite3 bag for one large transaction, before anything is written to it: pages of 64 KiB (a
    fifth less work a row than 4 KiB), a 64 MiB cache, no syncs and the rollback journal in memory. The exporter
    writes the bag under a temporary name, syncs its files and renames it into place: durable all the same."""
    storage = getattr(writer, "storage", None)
    conn = getattr(storage, "conn", None)
    if type(storage).__name__ != "Sqlite3Writer" or conn is None:
        return
    if not conn.in_transaction:  # the page size of a database that holds only its schema: VACUUM is instant
        conn.execute("PRAGMA page_size = 65536")
        conn.execute("VACUUM")
    for pragma in ("cache_size = -65536", "synchronous = OFF", "journal_mode = MEMORY"):
        conn.execute(f"PRAGMA {pragma}")


SQLITE_ROWS = 64  # rows per INSERT statement: about 1.5 times faster than one row per statement
SQLITE_CHUNK = 8 << 20  # bytes of messages per INSERT … SELECT


def _sqlite_select(storage: Any, conns: Sequence[Any], stamps: np.ndarray, payloads: Sequence[np.ndarray]) -> bool:
    """Insert the rows chunk by chunk, each statement cutting its messages out of one blob, sample-major and
    topic-minor, so the table (and the order of equal stamps, which is the ids') is that of one ``INSERT`` per
    message. sqlite numbers the rows as they come (a fifth faster than given ids), and the loops of a ``CROSS JOIN``
    nest in the order written; the first and last sample of each chunk are read back to show it, and a chunk that
    came out in another order is written again with the ids given. False, with nothing written, when this sqlite
    has no ``json_each``."""
    import sqlite3

    try:
        storage.cursor.execute("SELECT 1 FROM json_each('[]')")
    except sqlite3.OperationalError:
        return False
    sizes = [int(p.shape[1]) for p in payloads]
    row, k = sum(sizes), len(sizes)
    starts = np.cumsum([0, *sizes[:-1]])
    topics = " UNION ALL ".join(
        f"SELECT {i} AS k, {int(c.id)} AS cid, {int(o) + 1} AS pos, {size} AS size"
        for i, (c, o, size) in enumerate(zip(conns, starts, sizes, strict=True))
    )
    source = f"FROM json_each(?2) AS j CROSS JOIN ({topics}) AS t"
    numbered = (
        f"INSERT INTO messages (topic_id, timestamp, data) SELECT t.cid, j.value, {_CUT.format(row=row)} {source}"
    )
    given = (
        "INSERT INTO messages (id, topic_id, timestamp, data) "
        f"SELECT ?3 + j.key * {k} + t.k, t.cid, j.value, {_CUT.format(row=row)} {source}"
    )
    first = int(storage.cursor.execute("SELECT COALESCE(MAX(id), 0) + 1 FROM messages").fetchone()[0])
    ids = [int(c.id) for c in conns]
    per = max(1, SQLITE_CHUNK // max(row, 1))
    cur, with_ids = storage.cursor, False
    for b0 in range(0, int(stamps.size), per):
        b1 = min(int(stamps.size), b0 + per)
        block = np.concatenate([p[b0:b1] for p in payloads], axis=1)
        data, start = (block.tobytes(), _json_ints(stamps[b0:b1])), first + b0 * k
        if with_ids:
            cur.execute(given, (*data, start))
            continue
        cur.execute(numbered, data)
        if not _in_order(cur, start, ids, (int(stamps[b0]), int(stamps[b1 - 1])), b1 - b0):
            cur.execute("DELETE FROM messages WHERE id >= ?", (start,))
            cur.execute(given, (*data, start))
            with_ids = True  # and so on, in this bag
    return True


_DIGITS4 = np.array([f"{i:04d}" for i in range(10_000)], dtype="S4").view(np.uint32)  # "0000".."9999" as words


def _json_ints(values: np.ndarray) -> str:
    """``json.dumps(values.tolist())`` of non-negative integers, each right-aligned in the width of the longest
    (JSON allows the spaces): the digits of all at once, a fifth of json.dumps' time when all have as many."""
    if not values.size or int(values.min()) < 0:
        import json

        return json.dumps(values.tolist())
    width = len(str(int(values.max())))
    rest = values.astype(np.int64)
    words = np.empty((values.size, 5), dtype=np.uint32)  # 20 digit characters, zeros in front
    for g in range(4, -1, -1):
        q = rest // 10_000
        words[:, g] = _DIGITS4[rest - q * 10_000]
        rest = q
    text = np.empty((values.size, width + 1), dtype=np.uint8)
    text[:, :width] = words.view(np.uint8)[:, 20 - width :]
    text[:, width] = ord(",")
    short = np.flatnonzero(values < 10 ** (width - 1))  # fewer digits than the longest: spaces for their zeros
    for col in range(width - 1):
        lead = short[values[short] < 10 ** (width - 1 - col)]
        text[lead, col] = ord(" ")
        short = lead
    return "[" + text.tobytes()[:-1].decode("ascii") + "]"


_CUT = "substr(?1, j.key * {row} + t.pos, t.size)"  # message k of sample j out of the chunk's blob


def _in_order(cursor: Any, start: int, ids: list[int], stamps: tuple[int, int], n: int) -> bool:
    """Whether the n samples just inserted from row id ``start`` end where they should and begin and end as one
    INSERT per message would have them."""
    k = len(ids)
    last = start + n * k - k
    if cursor.lastrowid != last + k - 1:
        return False
    got = cursor.execute(
        "SELECT topic_id, timestamp FROM messages WHERE id BETWEEN ?1 AND ?1 + ?3 - 1 OR id BETWEEN ?2 AND ?2 + ?3 - 1 "
        "ORDER BY id",
        (start, last, k),
    ).fetchall()
    want = [(c, stamps[0]) for c in ids] + ([(c, stamps[1]) for c in ids] if n > 1 else [])
    return [tuple(r) for r in got] == want


def _sqlite(storage: Any, conns: Sequence[Any], stamps: np.ndarray, payloads: Sequence[np.ndarray]) -> None:
    ids = [c.id for c in conns]
    ts = stamps.tolist()
    k = len(ids)

    def params(i0: int, i1: int) -> list[Any]:
        out: list[Any] = []
        for i in range(i0, i1):
            t = ts[i]
            for cid, p in zip(ids, payloads, strict=True):
                out += (cid, t, p[i].tobytes())
        return out

    per = max(1, SQLITE_ROWS // k)  # sample rows per statement (k messages each)
    full = (len(ts) // per) * per
    many = "INSERT INTO messages (topic_id, timestamp, data) VALUES" + ",".join(["(?, ?, ?)"] * (per * k))
    storage.cursor.executemany(many, (params(i, i + per) for i in range(0, full, per)))
    if full < len(ts):
        one = "INSERT INTO messages (topic_id, timestamp, data) VALUES" + ",".join(
            ["(?, ?, ?)"] * ((len(ts) - full) * k)
        )
        storage.cursor.execute(one, params(full, len(ts)))


def _u64(x: int) -> bytes:
    return int(x).to_bytes(8, "little")


def _mcap(st: Any, conns: Sequence[Any], stamps: np.ndarray, payloads: Sequence[np.ndarray]) -> None:
    n = stamps.size
    # one row = one Message record (opcode 0x05) per topic: u8 op, u64 len, u16 channel, u32 sequence,
    # u64 log time, u64 publish time, payload
    sizes = [31 + p.shape[1] for p in payloads]
    row = sum(sizes)
    offs = np.cumsum([0, *sizes[:-1]])
    tpl = np.zeros(row, dtype=np.uint8)
    for conn, p, off in zip(conns, payloads, offs, strict=True):
        tpl[off] = 0x05
        tpl[off + 1 : off + 9] = np.frombuffer(_u64(22 + p.shape[1]), dtype=np.uint8)
        tpl[off + 9 : off + 11] = np.frombuffer(int(conn.id).to_bytes(2, "little"), dtype=np.uint8)
    per_chunk = max(1, CHUNK_BYTES // row)
    for b0 in range(0, n, per_chunk):
        b1 = min(n, b0 + per_chunk)
        m = b1 - b0
        arr = np.empty((m, row), dtype=np.uint8)
        arr[:] = tpl
        t8 = np.ascontiguousarray(stamps[b0:b1], dtype="<u8").view(np.uint8).reshape(m, 8)
        for p, off in zip(payloads, offs, strict=True):
            arr[:, off + 15 : off + 23] = t8
            arr[:, off + 23 : off + 31] = t8
            arr[:, off + 31 : off + 31 + p.shape[1]] = p[b0:b1]
        ch = st.chunk
        base = ch.bio.tell()
        ch.bio.write(arr.data)
        ch.message_start_time = min(ch.message_start_time, int(stamps[b0]))
        ch.message_end_time = max(ch.message_end_time, int(stamps[b1 - 1]))
        st.message_start_time = min(st.message_start_time, int(stamps[b0]))
        st.message_end_time = max(st.message_end_time, int(stamps[b1 - 1]))
        rel = base + np.arange(m, dtype=np.int64) * row
        for conn, off in zip(conns, offs, strict=True):
            st.channel_stats[conn.id] += m
            # the message index of the chunk: (log time, offset) pairs, kept as one array per channel
            idx = np.empty((m, 2), dtype="<u8")
            idx[:, 0] = stamps[b0:b1]
            idx[:, 1] = rel + off
            ch.msgs[conn.id].append(_Index(idx))
        _close_chunk(st)


class _Index:
    """A block of (log time, offset) pairs of one channel in the pending chunk."""

    __slots__ = ("pairs",)

    def __init__(self, pairs: np.ndarray) -> None:
        self.pairs = pairs


def _close_chunk(st: Any) -> None:
    """rosbags' ``McapWriter.close_chunk`` with the message index written from arrays (same records)."""
    from rosbags.rosbag2.storage_mcap import (
        PendingChunk,
        write_record,
        write_string,
        write_uint16,
        write_uint32,
        write_uint64,
    )

    ch = st.chunk
    rec = BytesIO()
    write_uint64(rec, ch.message_start_time)
    write_uint64(rec, ch.message_end_time)
    write_uint64(rec, ch.bio.tell())
    write_uint32(rec, 0)
    compressed = st.compressor(ch.bio.getvalue())
    write_string(rec, st.compression)
    write_uint64(rec, len(compressed))
    rec.write(compressed)
    chunk_start = st.bio.tell()
    write_record(st.bio, 0x06, rec)
    chunk_end = st.bio.tell()

    offsets: list[tuple[int, int]] = []
    for cid, entries in ch.msgs.items():
        offsets.append((cid, st.bio.tell()))
        blocks = [e.pairs if isinstance(e, _Index) else np.array([e], dtype="<u8") for e in entries]
        pairs = np.concatenate(blocks) if blocks else np.zeros((0, 2), dtype="<u8")
        rec = BytesIO()
        write_uint16(rec, cid)
        write_uint32(rec, pairs.shape[0] * 16)
        rec.write(np.ascontiguousarray(pairs, dtype="<u8").tobytes())
        write_record(st.bio, 0x07, rec)

    rec = BytesIO()
    write_uint64(rec, ch.message_start_time)
    write_uint64(rec, ch.message_end_time)
    write_uint64(rec, chunk_start)
    write_uint64(rec, chunk_end - chunk_start)
    write_uint32(rec, len(offsets) * 10)
    for cid, offset in offsets:
        write_uint16(rec, cid)
        write_uint64(rec, offset)
    write_uint64(rec, st.bio.tell() - chunk_end)
    write_string(rec, st.compression)
    write_uint64(rec, len(compressed))
    write_uint64(rec, ch.bio.tell())
    st.chunks.append(rec)
    st.chunk = PendingChunk(2**63 - 1, 0, BytesIO(), type(ch.msgs)(list))
