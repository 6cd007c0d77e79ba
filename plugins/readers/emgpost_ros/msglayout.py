"""Numpy fast path: decode a whole topic of fixed-layout messages at once.

Per-message deserialisation costs 10–50 µs in Python; a 60 s, 1 kHz pose +
8-channel EMG recording is 120 000 messages. When every message of a topic
has the same byte length and every string / sequence in it has the same
length in every message (true for PoseStamped with a fixed frame_id,
Float32MultiArray with an empty layout, stamped custom types, ...), each
field sits at the same offset in every message and a column is one strided
numpy view over the concatenated buffers.

:func:`fixed_columns` walks the message definition (rosbags' typestore
field definitions) with the wire rules of ROS 1 (packed little-endian) or CDR
(ROS 2: 4-byte encapsulation header, each primitive aligned to its size
relative to the end of that header) and returns ``{dotted.path: array}`` for
every leaf, or ``None`` when the topic is not fixed-layout. The caller checks
a few messages against the per-message deserialiser before trusting it
(``emgpost_ros.columns.Columns``), so a definition this walker misreads
costs speed, never correctness.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Literal

import numpy as np

_DTYPES = {
    "bool": "u1",
    "byte": "u1",
    "char": "u1",
    "octet": "u1",
    "int8": "i1",
    "uint8": "u1",
    "int16": "i2",
    "uint16": "u2",
    "int32": "i4",
    "uint32": "u4",
    "int64": "i8",
    "uint64": "u8",
    "float32": "f4",
    "float64": "f8",
}
_BASE, _NAME, _ARRAY, _SEQUENCE = 1, 2, 3, 4  # rosbags.typesys.base.Nodetype values


class _NotFixed(Exception):
    """The topic's messages do not share one layout."""


def fixed_columns(
    raws: Sequence[bytes], msgtype: str, typestore: Any, wire: Literal["ros1", "cdr"]
) -> dict[str, np.ndarray] | None:
    """Columns of every leaf field, or ``None`` if the messages are not fixed-layout.

    Numeric scalars give ``(n,)`` arrays, fixed arrays and uniform-length
    sequences ``(n, k)``; strings give ``(n,)`` ``bytes`` arrays (``dtype S``);
    empty sequences of messages or strings give no column.
    """
    n = len(raws)
    if n == 0:
        return None
    stacked = getattr(raws, "stacked", None)  # emgpost_ros.sources.PackedRaws: no per-message bytes
    if stacked is not None:
        buf = stacked()
        if buf is None:
            return None
        length = buf.shape[1]
    else:
        length = len(raws[0])
        if any(len(r) != length for r in raws):
            return None
        buf = np.frombuffer(b"".join(raws), dtype=np.uint8).reshape(n, length)
    if wire == "cdr":
        if length < 4 or buf[0, 0] != 0 or buf[0, 1] not in (0, 1) or np.any(buf[:, :2] != buf[0, :2]):
            return None
        endian, start = ("<" if buf[0, 1] == 1 else ">"), 4
    else:
        endian, start = "<", 0
    walker = _Walker(buf, endian, start, wire == "cdr", typestore)
    try:
        walker.walk(msgtype, "")
    except (_NotFixed, KeyError):
        return None
    slack = length - walker.pos
    if slack < 0 or (wire == "ros1" and slack != 0) or (wire == "cdr" and slack > 7):
        return None
    return walker.out


class _Walker:
    def __init__(self, buf: np.ndarray, endian: str, start: int, cdr: bool, typestore: Any) -> None:
        self.buf, self.endian, self.pos, self.origin, self.cdr = buf, endian, start, start, cdr
        self.ts = typestore
        self.out: dict[str, np.ndarray] = {}

    def _align(self, size: int) -> None:
        if self.cdr and size > 1:
            rel = self.pos - self.origin
            self.pos = self.origin + (rel + size - 1) // size * size

    def _take(self, nbytes: int) -> tuple[int, int]:
        a, b = self.pos, self.pos + nbytes
        if b > self.buf.shape[1]:
            raise _NotFixed
        self.pos = b
        return a, b

    def _column(self, a: int, code: str, k: int) -> np.ndarray:
        """(n, k) array of the ``code`` values at byte a of every row: one strided pass, not a byte-wise copy."""
        buf = self.buf
        if k == 0:
            return np.zeros((buf.shape[0], 0), dtype=self.endian + code)
        view = np.ndarray(
            (buf.shape[0], k), dtype=self.endian + code, buffer=buf, offset=a, strides=(buf.strides[0], int(code[1]))
        )
        return view.copy()

    def _uniform_u32(self) -> int:
        self._align(4)
        a, _b = self._take(4)
        v = self._column(a, "u4", 1)[:, 0]
        if np.any(v != v[0]):
            raise _NotFixed
        return int(v[0])

    def _prim(self, path: str, typ: str, count: int | None) -> None:
        code = _DTYPES.get(typ)
        if code is None:
            raise _NotFixed
        size = int(code[1])
        k = 1 if count is None else count
        if k:
            self._align(size)
        a, _b = self._take(size * k)
        col = self._column(a, code, k)
        self.out[path] = col[:, 0] if count is None else col

    def _string(self, path: str) -> None:
        k = self._uniform_u32()
        a, b = self._take(k)
        if self.cdr:  # length counts the terminating NUL
            if k == 0 or np.any(self.buf[:, b - 1] != 0):
                raise _NotFixed
            b -= 1
        self.out[path] = (
            np.ascontiguousarray(self.buf[:, a:b]).view(f"S{max(b - a, 1)}")[:, 0]
            if b > a
            else np.zeros(self.buf.shape[0], dtype="S1")
        )

    def walk(self, typename: str, prefix: str) -> None:
        _consts, fields = self.ts.fielddefs[typename]
        for fname, (nodetype, detail) in fields:
            path = prefix + fname
            if nodetype == _BASE:
                typ = detail[0]
                if typ == "string":
                    self._string(path)
                else:
                    self._prim(path, typ, None)
            elif nodetype == _NAME:
                self.walk(detail, path + ".")
            elif nodetype == _ARRAY:
                (subtype, subdetail), count = detail
                if subtype != _BASE or subdetail[0] == "string":
                    raise _NotFixed
                self._prim(path, subdetail[0], int(count))
            elif nodetype == _SEQUENCE:
                (subtype, subdetail), _bound = detail
                k = self._uniform_u32()
                if subtype == _BASE and subdetail[0] != "string":
                    self._prim(path, subdetail[0], k)
                elif k:
                    raise _NotFixed
            else:
                raise _NotFixed
