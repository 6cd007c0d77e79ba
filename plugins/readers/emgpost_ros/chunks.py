"""What rosbags decompresses, bounded; and the order a ROS 1 bag recorded its messages in.

rosbags reads only the chunks that hold messages of the connections asked for (the ROS 1 index and the MCAP
chunk indexes say which), but it decompresses each with a one-shot call that grows until the stream ends, and
never compares the result with the size the chunk declares before it has it all. Here every chunk it will read
is checked first (:func:`emgpost.limits.check_inflate`: the declared size against the memory limit and the
ratio cap; rosbags holds one chunk at a time, and the messages kept are counted against the limit before the
read, :func:`emgpost.limits.check_samples`):

- ROS 1: each such chunk's decompressor is replaced by :func:`emgpost_ros.inflate.inflate` bounded by the
  ``size`` its header declares (the last few kept, since rosbags decompresses a chunk again each time the
  time-ordered messages come back to it);
- rosbag2 MCAP storage read by rosbags' iterator (the bulk reader, :mod:`emgpost_ros.bulk`, bounds its own):
  each chunk is decompressed once beforehand, in pieces, and refused if it grows past its declared size;
- rosbag2 compression modes: ``file`` (each ``*.zstd`` storage file is decompressed in pieces before rosbags
  copies it out; past the limit it is refused) and ``message`` (each message decompressed within what the
  messages before it left of the limit);
- an MCAP storage file rosbags scans whole when it opens it (no summary or chunk indexes): every chunk.

rosbags' ROS 1 reader yields messages by log time; :func:`ros1_order` finds the order the file holds them in
(chunk, then offset) so that the reader option ``sort`` sees a clock that steps back.
"""

from __future__ import annotations

import functools
import heapq
import itertools
from collections import OrderedDict
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from emgpost.limits import BYTES_PER_MESSAGE, MAX_RATIO, RATIO_FLOOR, check_inflate, memory_limit
from emgpost_ros.inflate import drain, drain_file, inflate, inflate_at_most
from emgpost_ros.sources import connection_map, recorded_order

KEEP_CHUNKS = 4  # decompressed ROS 1 chunks kept for rosbags' returns to a chunk ...
CACHE_MAX = 64 * 2**20  # ... of at most this size each (rosbag's default chunk is 768 KiB)


def _what(offset: int, topics: Sequence[str]) -> str:
    names = sorted(set(topics))
    listed = ", ".join(names[:5]) + (" ..." if len(names) > 5 else "")
    return f"the chunk at byte {offset} (topics {listed})" if names else f"the chunk at byte {offset}"


def bound_ros1(path: Path, reader: Any, conns: Sequence[Any]) -> None:
    """Check the chunks of a rosbags ROS 1 ``reader`` that hold ``conns`` and bound their decompression."""
    from rosbags.rosbag1.reader import Header, RecordType

    ids = {c.id for c in conns}
    topic_of = {c.id: c.topic for c in reader.connections}
    cache: OrderedDict[int, bytes] = OrderedDict()
    for info in reader.chunk_infos:
        if not any(info.connection_counts.get(i, 0) for i in ids) or info.pos not in reader.chunks:
            continue
        chunk = reader.chunks[info.pos]
        reader.bio.seek(info.pos)
        header = Header.read(reader.bio, RecordType.CHUNK)
        comp, size = header.get_string("compression"), header.get_uint32("size")
        what = _what(info.pos, [topic_of.get(i, "?") for i in info.connection_counts])
        check_inflate(path, what, chunk.datasize, size, 0, comp)  # rosbags holds one chunk at a time
        fn = functools.partial(inflate, compression=comp, declared=size, path=path, what=what)
        if size <= CACHE_MAX:
            fn = functools.partial(_cached, cache, info.pos, fn)
        reader.chunks[info.pos] = chunk._replace(decompressor=fn)


def _cached(cache: OrderedDict[int, bytes], key: int, fn: Callable[..., bytes], data: bytes) -> bytes:
    if key in cache:
        cache.move_to_end(key)
        return cache[key]
    out = fn(data)
    cache[key] = out
    while len(cache) > KEEP_CHUNKS:
        cache.popitem(last=False)
    return out


def ros1_order(path: Path, reader: Any, conns: Sequence[Any], sort: str, notes: list[str]) -> np.ndarray | None:
    """Before a message is read, from the index: the permutation that puts one topic's messages, as rosbags
    yields them (by log time), in the order the file holds them, when ``sort=keep`` needs it (else None).
    ``sort=check`` refuses a step back here, before rosbags decompresses anything."""
    if sort == "time":
        return None
    # rosbags merges the connections' time-sorted index entries; the same merge gives each message's place.
    lists = [reader.indexes[c.id] for c in conns]
    merged = lists[0] if len(lists) == 1 else list(heapq.merge(*lists))
    if not merged:
        return None
    # (time, chunk position, offset) per message; fromiter is 8x faster than np.array on a list of tuples
    ent = np.fromiter(itertools.chain.from_iterable(merged), dtype=np.int64, count=3 * len(merged)).reshape(-1, 3)
    rank = np.lexsort((ent[:, 2], ent[:, 1]))  # file order: chunk position, then offset in the chunk
    recorded_order(path, conns[0].topic, ent[rank, 0], sort, notes)  # sort=check: refuses a step back
    return rank if sort == "keep" and np.any(np.diff(ent[rank, 0]) < 0) else None


def check_mcap2(path: Path, reader: Any, conns: Sequence[Any]) -> None:
    """Before rosbags' iterator reads a rosbag2 MCAP storage file: every chunk it will decompress is checked."""
    from rosbags.rosbag2.reader import DirectoryReader
    from rosbags.rosbag2.storage_mcap import McapReader

    storage = reader.storage
    storages = storage.storages if isinstance(storage, DirectoryReader) else [storage]
    topics = {c.topic for c in conns}
    for st in storages:
        if not isinstance(st, McapReader) or st.bio is None:
            continue
        ids = {x.id for x in st.connections if x.topic in topics}
        topic_of = {x.id: x.topic for x in st.connections}
        for chunk in st.chunks:  # rosbags decompresses them one by one, keeping the wanted messages
            if not any(chunk.channel_count.get(i, 0) for i in ids):
                continue
            what = _what(chunk.chunk_start_offset, [topic_of.get(i, "?") for i in chunk.channel_count])
            comp = chunk.compression or "uncompressed"
            check_inflate(path, what, chunk.compressed_size, chunk.uncompressed_size, 0, comp)
            if chunk.compression:
                st.bio.seek(chunk.chunk_start_offset + 9 + 40 + len(chunk.compression))
                drain(st.bio.read(chunk.compressed_size), chunk.compression, chunk.uncompressed_size, path, what)


def check_compressed_files(path: Path) -> None:
    """A rosbag2 folder in file-compression mode: rosbags copies each ``*.zstd`` storage file out, decompressed,
    when it opens the bag; before that each is decompressed here in pieces and refused past the memory limit."""
    limit = int(memory_limit())
    for file in sorted(path.glob("*.zstd")):
        if file.is_file():
            drain_file(file, "zstd", limit, path, f"the storage file {file.name}")


def compressed_messages(path: Path, reader: Any, conns: Sequence[Any]) -> Iterator[tuple[Any, int, bytes]]:
    """rosbags' messages of a rosbag2 bag in message-compression mode, each decompressed within the limit.

    The messages declare no size, so each may take what the ones before it left of the memory limit, and at
    most MAX_RATIO times its compressed size (RATIO_FLOOR at least)."""
    left = int(memory_limit())
    for storage in reader.storage.storages:
        connmap = connection_map(storage.connections, conns)
        mine = [x for x in storage.connections if x.id in connmap]
        if not mine:
            continue
        for sc, stamp, data in storage.messages(mine):
            bound = min(left, max(RATIO_FLOOR, MAX_RATIO * len(data)))  # the ratio cap of chunks, too
            raw = inflate_at_most(data, "zstd", bound, path, f"a message of {sc.topic} at log time {stamp} ns")
            left -= len(raw) + BYTES_PER_MESSAGE
            yield connmap[sc.id], stamp, raw


_FOOTER = b"\x02\x14" + bytes(7)  # op 0x02, record length 20
_SUMMARY_WALK_MAX = 1 << 26  # bytes of a summary section walked here; a bigger one is left to the mcap library


def _indexed(fh: Any, size: int) -> bool:
    """True when the walk rosbags' ``McapReader.read_index`` makes of the summary section (from the footer's
    summary start to the footer or the summary offsets) finds chunk indexes and schemas, or chunk indexes and no
    statistics: rosbags then reads the chunks asked for and scans nothing. False when unsure (the mcap library
    decides). Record heads only: no ``import mcap`` and no parse of the records."""
    if size < 8 + 37:
        return False
    fh.seek(size - 37)
    tail = fh.read(37)
    if len(tail) != 37 or tail[:9] != _FOOTER or tail[-8:] != b"\x89MCAP0\r\n":
        return False
    start, end = int.from_bytes(tail[9:17], "little"), size - 37
    if not 8 < start <= end or end - start > _SUMMARY_WALK_MAX:
        return False
    fh.seek(start)
    data = fh.read(end - start)  # the summary section and its offsets
    if len(data) != end - start:
        return False
    # rosbags counts up to the first summary offset (0x0E); the walk goes on to the footer, whose place the record
    # lengths must reach exactly (else the summary is damaged: unsure)
    pos, seen, offsets = 0, {0x03: 0, 0x08: 0, 0x0B: 0}, False  # schemas, chunk indexes, statistics
    while pos < end - start:
        op = data[pos]
        offsets |= op == 0x0E
        if op == 0x02 or pos + 9 > end - start:
            return False
        if op in seen and not offsets:
            seen[op] += 1
        pos += 9 + int.from_bytes(data[pos + 1 : pos + 9], "little")
    return pos == end - start and seen[0x08] > 0 and (seen[0x03] > 0 or seen[0x0B] == 0)


def check_mcap_scan(path: Path, file: Path) -> None:
    """A rosbag2 MCAP storage file that rosbags will scan whole when it opens it (no summary, no chunk indexes,
    statistics without schemas: ``McapReader.meta_scan``, ``messages_scan``): every chunk is checked first."""
    import struct

    size = file.stat().st_size
    with open(file, "rb") as fh:
        if _indexed(fh, size):
            return
        from mcap.reader import SeekingReader

        fh.seek(0)  # the reader takes the stream from where it is
        try:
            summary = SeekingReader(fh, record_size_limit=size).get_summary()
        except Exception:
            summary = None
        if summary is not None and summary.chunk_indexes and (summary.schemas or summary.statistics is None):
            return  # rosbags reads the chunks of the topics asked for: checked then (check_mcap2, bulk)
        pos = 8
        while pos + 9 <= size:
            fh.seek(pos)
            head = fh.read(9)
            op, length = head[0], struct.unpack_from("<Q", head, 1)[0]
            if op == 0x02:  # footer
                return
            if op == 0x06 and length >= 40:
                start, _end, usize, _crc, n = struct.unpack("<QQQII", fh.read(32))
                comp = fh.read(n).decode("utf-8", "replace")
                csize = struct.unpack("<Q", fh.read(8))[0]
                what = f"the chunk at byte {pos} of {file.name} (log times from {start} ns; the file is scanned whole)"
                check_inflate(path, what, csize, usize, 0, comp or "uncompressed")  # one at a time
                if comp and csize <= size:
                    drain(fh.read(csize), comp, usize, path, what)
            pos += 9 + length
