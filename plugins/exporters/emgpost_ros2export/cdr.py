"""Column-wise CDR (ROS 2, little endian, XCDR1): many messages of one layout at once, with numpy.

rosbags builds a dataclass per message and serializes it field by field:
about 70 µs per ``PoseStamped``, i.e. minutes for a 10-minute demonstration at
1 kHz on five topics. Every time-series message here has the same layout from
row to row (the strings and sequence lengths are the same in each), so the
bytes are a template with the numbers written into fixed offsets.

A message is a list of fields:

``("f8", key)`` / ``("i4", key)`` / ``("u4", key)``
    a float64 / int32 / uint32 whose per-row values are ``columns[key]``;
``("f8s", key, d)``
    a ``float64[]`` of length ``d``: ``columns[key]`` has shape (n, d);
``("str", text)``
    a constant string; ``("strs", texts)`` a constant ``string[]``;
``("u4c", value)``
    a constant uint32 (e.g. the length 0 of an empty sequence).

Alignment is relative to the start of the data (after the 4-byte
encapsulation header), as in Fast-CDR and rosbags; an empty sequence is not
followed by element alignment. :func:`check` compares rows with rosbags'
own deserializer, so a layout error cannot go unnoticed.
"""

from __future__ import annotations

import struct
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

HEADER = b"\x00\x01\x00\x00"  # CDR_LE, options 0
_SIZE = {"f8": 8, "i4": 4, "u4": 4}
_DTYPE = {"f8": "<f8", "i4": "<i4", "u4": "<u4"}

Field = tuple[Any, ...]
Slot = tuple[str, int, str, int]  # key, offset in the element, kind, count


def _text(s: str) -> bytes:
    b = s.encode("utf-8")
    if b"\0" in b:
        raise ValueError(f"a ROS string cannot hold a NUL character: {s!r}")
    return b + b"\0"


def walk(fields: Sequence[Field], pos: int) -> tuple[bytes, list[Slot], int]:
    """Template bytes of ``fields`` starting at data offset ``pos``, the value slots and the end offset."""
    buf = bytearray()
    slots: list[Slot] = []
    start = pos

    def align(a: int) -> None:
        nonlocal pos
        pad = (-pos) % a
        buf.extend(b"\0" * pad)
        pos += pad

    def put(b: bytes) -> None:
        nonlocal pos
        buf.extend(b)
        pos += len(b)

    def string(s: str) -> None:
        b = _text(s)
        align(4)
        put(struct.pack("<I", len(b)) + b)

    for f in fields:
        kind = f[0]
        if kind in _SIZE:
            align(_SIZE[kind])
            slots.append((f[1], pos - start, kind, 1))
            put(b"\0" * _SIZE[kind])
        elif kind == "u4c":
            align(4)
            put(struct.pack("<I", f[1]))
        elif kind == "str":
            string(f[1])
        elif kind == "strs":
            align(4)
            put(struct.pack("<I", len(f[1])))
            for s in f[1]:
                string(s)
        elif kind == "f8s":
            d = int(f[2])
            align(4)
            put(struct.pack("<I", d))
            if d:
                align(8)
                slots.append((f[1], pos - start, "f8", d))
                put(b"\0" * (8 * d))
        else:  # pragma: no cover - a programming error
            raise ValueError(f"unknown CDR field kind {kind!r}")
    return bytes(buf), slots, pos


def _fill(
    arr: np.ndarray, slots: list[Slot], columns: Mapping[str, np.ndarray], rows: np.ndarray | slice, shift: int = 0
) -> None:
    m, L = arr.shape
    for key, off, kind, count in slots:
        col = np.asarray(columns[key])[rows]
        # the slot's numbers in every row at once, as numbers (a byte-wise copy of a few bytes a row is 5x slower)
        size = _SIZE[kind]
        cells = np.ndarray((m, count), dtype=_DTYPE[kind], buffer=arr, offset=shift + off, strides=(L, size))
        cells[...] = col.reshape(m, count)


def flat(fields: Sequence[Field], columns: Mapping[str, np.ndarray], n: int) -> np.ndarray:
    """(n, L) uint8: row i is the whole serialized message i (encapsulation header included)."""
    body, slots, _ = walk(fields, 0)
    tpl = np.frombuffer(HEADER + body, dtype=np.uint8)
    arr = np.empty((n, tpl.size), dtype=np.uint8)
    arr[:] = tpl
    _fill(arr, slots, columns, slice(None), shift=len(HEADER))
    return arr


def with_sequence(
    head: Sequence[Field],
    head_values: Mapping[str, np.ndarray],
    element: Sequence[Field],
    columns: Mapping[str, np.ndarray],
    n: int,
) -> bytes:
    """One message: ``head`` fields, then a sequence of ``n`` elements (the message's last field)."""
    hbody, hslots, pos = walk([*head, ("u4c", n)], 0)
    head_arr = np.frombuffer(HEADER + hbody, dtype=np.uint8).copy()[None, :]
    _fill(head_arr, hslots, head_values, slice(0, 1), shift=len(HEADER))
    parts = [head_arr.tobytes()]
    # The layout of an element depends on where it starts (mod 8); the sequence of layouts is
    # periodic after a short prefix: walk until a start class repeats.
    seen: dict[int, int] = {}
    layouts: list[tuple[bytes, list[Slot], int]] = []
    starts = []
    while pos % 8 not in seen and len(layouts) < n:
        seen[pos % 8] = len(layouts)
        tpl, slots, end = walk(element, pos)
        layouts.append((tpl, slots, end - pos))
        starts.append(pos)
        pos = end
    first = seen.get(pos % 8, len(layouts)) if len(layouts) < n else len(layouts)
    # prefix: elements before the cycle, one at a time
    for j in range(min(first, n)):
        tpl, slots, _ = layouts[j]
        arr = np.frombuffer(tpl, dtype=np.uint8).copy()[None, :]
        _fill(arr, slots, columns, slice(j, j + 1))
        parts.append(arr.tobytes())
    rest = n - first
    if rest > 0:
        cycle = layouts[first:]
        period = len(cycle)
        block = b"".join(c[0] for c in cycle)
        blocks = -(-rest // period)
        arr = np.empty((blocks, len(block)), dtype=np.uint8)
        arr[:] = np.frombuffer(block, dtype=np.uint8)
        shift = 0
        for m, (_tpl, slots, size) in enumerate(cycle):
            idx = first + m + period * np.arange(blocks)
            _fill(arr, slots, columns, np.minimum(idx, n - 1), shift=shift)  # a partial last block is cut below
            shift += size
        tail = rest % period
        data = arr.tobytes()
        if tail:
            data = data[: len(data) - sum(c[2] for c in cycle[tail:])]
        parts.append(data)
    return b"".join(parts)


def check(ts: Any, msgtype: str, raw: bytes | np.ndarray, expect: Any) -> None:
    """Deserialize ``raw`` with rosbags and compare with ``expect(msg)`` (raises AssertionError-free ValueError)."""
    msg = ts.deserialize_cdr(bytes(raw), msgtype)
    problem = expect(msg)
    if problem:
        raise ValueError(f"{msgtype}: the written bytes do not decode to the values ({problem})")
