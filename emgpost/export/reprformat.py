"""``repr`` of every float64 of an array, and ``json.dumps`` of its nested list, in numpy, byte for byte.

``json.dumps`` writes a float as ``float.__repr__``: the shortest decimal that reads back as the same float64, the
nearest one to it among those of that length (David Gay's ``dtoa``, mode 0). Python spends about 500 ns a value on
``tolist`` and ``dumps``; a 60 s poses-json at 1 kHz has 900 000 (here about 70 ns each). For
``1e-28 <= |x| < 1e17``:

1. ``s = |x|·10^k`` with ``k = 16 - floor(log10|x|)``, so ``10^16 <= s < 10^17``, as ``hi + lo`` (Dekker's two-
   product: exact for ``k <= 22``, where ``10^k`` is a float64; within 1e-14 of a unit for ``22 < k <= 44``, two
   products). ``hi > 2^53`` is an integer.
2. The float64's rounding interval in the same units is ``s ± h``, ``h = ulp(x)/2·10^k``, ``0.55 < h <= 11.1``
   (``s`` over twice the 53-bit significand); below a power of two only ``h/2``.
3. The nearest decimals of 15, 16 and 17 digits are the multiples of 100, 10 and 1 nearest to ``s``, at a distance
   ``d`` known from ``(hi mod 100) + lo`` and so on. A decimal reads back as ``x`` iff ``d < h``.
   15 digits: multiples of 100 are further apart than the interval is wide, so at most one reads back, the nearest;
   it is repr's digits with its trailing zeros dropped (a shorter decimal that read back would be this one, zeros
   dropped). 16 digits: where the interval is symmetric (not a power of two) the nearest reads back if any does,
   and repr takes the nearest. 17 digits always read back (``0.5 < h``).
4. The text as repr lays it out: fixed notation for exponents -4 to 15 (``0.001``, ``2.0``, ``123.5``), else
   ``1e-05``, ``1.5e+16``; ``-`` for a negative sign, ``0.0`` and ``-0.0``.

Every comparison within 1e-9 of a unit of a boundary (``d ≈ h``, a 16- or 17-digit tie) is left to Python, as are
powers of two that need more than 15 digits, 0's neighbours beyond ``1e-28``, ``1e17`` up, NaN (``NaN``) and the
infinities (``Infinity``, ``-Infinity``). The digits are written by groups of values of one layout (sign, exponent,
digit count), each group at once into its places in the output.
"""

from __future__ import annotations

import functools
import json
from collections.abc import Iterator
from typing import Any

import numpy as np

from emgpost.export.digits import DIG1, DIG4, KMAX, POW, TZ4, scaled_exact

BLOCK = 32_768  # values formatted at a time: their temporaries stay in cache
_TOL = 1e-9  # units of the 17th digit: every rounding error of step 1-3 is below 1e-13 of one
_LOW, _HIGH = 1e-28, 1e17  # the range done here: 0 <= k <= 44
_HALF = 0.5 * POW
_MANTISSA = np.uint64((1 << 52) - 1)
_EXPONENT = np.uint64(0x7FF << 52)
_ULP_SHIFT = np.uint64(52 << 52)  # an exponent field less 52: the value of the last significand bit
_E16, _E17 = 10**16, 10**17

_ROW = 32  # bytes of a value's characters: 7 free, its 17 digits (digit j at 7 + j), 8 free
_D0 = 7
_FIXED, _EXP, _ZERO, _PYTHON = 0, 1, 2, 3  # kinds of layout
_SPECIAL = {"nan": "NaN", "inf": "Infinity", "-inf": "-Infinity"}  # json.dumps' names (allow_nan)


def dumps(values: Any) -> bytes:
    """``json.dumps(values.tolist()).encode()`` for a 1-D or 2-D float array; anything else through json itself."""
    return b"".join(chunks(values))


def chunks(values: Any) -> Iterator[bytes | memoryview]:
    """``dumps(values)`` in pieces of about ``BLOCK`` values, to be written one after the other."""
    a = np.asarray(values)
    if a.dtype.kind != "f" or a.ndim not in (1, 2) or 0 in a.shape:
        yield json.dumps(a.tolist()).encode()
        return
    a = a.astype(np.float64, copy=False)
    bare = a.ndim == 1
    table = a.reshape(a.shape[0], -1)
    rows = max(1, BLOCK // table.shape[1])
    yield b"["
    for i in range(0, table.shape[0], rows):
        if i:
            yield b", "
        yield _rows(table[i : i + rows], bare).data
    yield b"]"


def reprs(values: Any) -> list[str]:
    """``[repr(v) for v in values]`` of a float array, in JSON's spelling of NaN and the infinities (for tests)."""
    x = np.asarray(values, dtype=np.float64).ravel()
    if x.size == 0:
        return []
    return _rows(x[:, None], True).tobytes().decode().split(", ")


def python_share(values: Any) -> float:
    """The share of ``values`` (floats) whose repr this module leaves to Python."""
    x = np.asarray(values, dtype=np.float64).ravel()
    return float(np.count_nonzero(_shortest(x)[0] == _PYTHON) / max(x.size, 1))


def _rows(table: np.ndarray, bare: bool) -> np.ndarray:
    """The rows of ``table`` as JSON arrays joined by ``", "`` (``bare``: its one column's values joined)."""
    n, c = table.shape
    x = np.ascontiguousarray(table).ravel()
    kind, neg, e, m, nd = _shortest(x)
    key = ((kind * 2 + neg) * 64 + (e + 32)) * 32 + nd  # the layout of each value
    present, dense, order, bounds = _group(key)
    layouts = [_layout(k) for k in present.tolist()]
    length = np.array([lay[2] for lay in layouts], dtype=np.int64)[dense]
    literal = _python(x, layouts, order, bounds, length)
    # each value is followed by ", ", by "], [" at the end of a row, by "]" (nothing if bare) at the end of the block
    mid, row_end, last = (b", ", b", ", b"") if bare else (b", ", b"], [", b"]")
    seps = np.full(c, len(mid), dtype=np.int64)
    seps[-1] = len(row_end)
    seplen = np.tile(seps, n)
    seplen[-1] = len(last)
    ends = (0 if bare else 1) + np.cumsum(length + seplen)
    start = ends - seplen - length
    out = np.empty(int(ends[-1]), dtype=np.uint8)
    out[:1] = ord("[")  # or the first value's, written over it
    after = start + length
    for j in range(c - 1):
        _fill(out, after[j::c], mid)
    _fill(out, after[c - 1 :: c][:-1], row_end)
    out[int(after[-1]) :] = np.frombuffer(last, dtype=np.uint8)
    _write(out, start[order], layouts, bounds, _chars(m[order]))
    for i, text in literal.items():
        out[start[i] : start[i] + len(text)] = np.frombuffer(text, dtype=np.uint8)
    return out


def _exponent(a: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """floor(log10 a) as e, and a·10^(16 - e) as hi + lo in [10^16, 10^17), for 1e-28 <= a < 1e17; where that fails
    (log10 is at most one off, but e may leave the range) the last array is False."""
    e = np.floor(np.log10(a)).astype(np.int64)
    hi, lo = scaled_exact(a, 16 - e)
    ok = np.ones(a.size, dtype=bool)
    i = np.flatnonzero((hi <= 1e16) | (hi >= 1e17))  # the few where log10 may be one off, next to a power of ten
    for _ in range(3):
        hs, ls = hi[i], lo[i]
        low = (hs < 1e16) | ((hs == 1e16) & (ls < 0))
        high = (hs > 1e17) | ((hs == 1e17) & (ls >= 0))
        i = i[low | high]
        if not i.size:
            break
        e[i] += high[low | high].astype(np.int64) - low[low | high]
        inside = (e[i] >= 16 - KMAX) & (e[i] <= 16)
        ok[i] = inside
        e[i] = np.where(inside, e[i], 0)  # and 1.0 in their place: finite numbers that are not used
        hi[i], lo[i] = scaled_exact(np.where(inside, a[i], 1.0), 16 - e[i])
    else:
        ok[i], e[i], hi[i], lo[i] = False, 0, 1e16, 0.0
    return e, hi, lo, ok


def _shortest(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Each value's layout kind, sign, decimal exponent, repr's digits as a 17-digit integer (zeros appended) and
    how many of them it writes."""
    a = np.abs(x)
    main = (a >= _LOW) & (a < _HIGH)  # False for 0, NaN and the infinities
    am = a if main.all() else np.where(main, a, 1.0)
    e, hi, lo, ok = _exponent(am)
    bits = am.view(np.uint64)
    h = ((bits & _EXPONENT) - _ULP_SHIFT).view(np.float64) * _HALF[16 - e]
    pow2 = (bits & _MANTISSA) == 0
    h[pow2] *= 0.5  # below a power of two the interval is half as wide: used on both sides, and 15 digits only
    n17 = np.rint(lo)
    f = lo - n17  # s = m17 + f exactly
    m17 = hi.astype(np.int64) + n17.astype(np.int64)
    r10 = m17 - (m17 // 10) * 10
    r100 = m17 - (m17 // 100) * 100
    t16, t15 = r10 + f, r100 + f  # s less the multiple of 10 (100) at or below m17
    d16 = np.minimum(np.abs(t16), 10.0 - t16)  # from s to the nearest multiple
    d15 = np.minimum(np.abs(t15), 100.0 - t15)
    below, above = h - _TOL, h + _TOL
    ok15, ok16 = d15 < below, d16 < below
    # Python decides: d within 1e-9 of h, two nearest decimals that both read back, a power of two
    unsure = ((d16 >= below) & (d16 <= above)) | (ok16 & (np.abs(d16 - 5.0) <= _TOL)) | pow2
    unsure |= ~ok16 & (np.abs(f) >= 0.5 - _TOL)
    unsure = ((d15 >= below) & (d15 <= above)) | (~ok15 & unsure)
    main &= ok & ~unsure
    m = np.where(ok15, m17 - r100 + (t15 > 50.0) * 100, np.where(ok16, m17 - r10 + (t16 > 5.0) * 10, m17))
    carry = m >= _E17  # rounded up to the next power of ten
    m[carry] = _E16
    e += carry
    nd = np.where(ok15, 15, np.where(ok16, 16, 17))
    short = np.flatnonzero(ok15)
    nd[short] = 17 - _zeros(m[short])
    kind = ((e < -4) | (e > 15)).astype(np.int64)  # _FIXED or _EXP
    odd = np.flatnonzero(~main)
    if odd.size:
        kind[odd] = np.where(a[odd] == 0, _ZERO, _PYTHON)
        e[odd], m[odd], nd[odd] = 0, _E16, 1
    return kind, np.signbit(x).astype(np.int64), e, m, nd


def _zeros(m: np.ndarray) -> np.ndarray:
    """Trailing zeros of each 17-digit m."""
    tz = np.zeros(m.size, dtype=np.int64)
    z = np.arange(m.size)
    rest = m
    for _ in range(4):
        group = rest - (rest // 10_000) * 10_000
        tz[z] += TZ4[group]
        zero = group == 0
        z, rest = z[zero], rest[zero] // 10_000
        if not z.size:
            break
    return tz


def _chars(m: np.ndarray) -> np.ndarray:
    """(n, _ROW) uint8: digit j of each 17-digit m at column 7 + j; the rest to be written over."""
    top = m // 10**8  # 9 digits, then 8: each part fits 32 bits
    low = (m - top * 10**8).astype(np.uint32)
    top = top.astype(np.uint32)
    a5 = top // 10_000
    d0 = a5 // 10_000
    low4 = low // 10_000
    words = np.empty((m.size, _ROW // 4), dtype=np.uint32)
    words[:, 1] = DIG1[d0]
    for g, group in enumerate((a5 - d0 * 10_000, top - a5 * 10_000, low4, low - low4 * 10_000), 2):
        words[:, g] = DIG4[group]
    return words.view(np.uint8)


def _group(key: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[int]]:
    """Group by layout: a radix sort on dense ids (a few dozen layouts occur). The layouts present, each value's
    layout among them, the order that sorts by it, and where each layout's run starts in that order."""
    counts = np.bincount(key)
    present = np.flatnonzero(counts)
    lut = np.zeros(counts.size, dtype=np.int16)
    lut[present] = np.arange(present.size, dtype=np.int16)
    dense = lut[key]
    order = np.argsort(dense, kind="stable")
    bounds = np.concatenate([[0], np.cumsum(counts[present])]).tolist()
    return present, dense, order, bounds


Layout = tuple[int, int, int, tuple[tuple[int, int, Any], ...], tuple[int, int, int]]


@functools.cache
def _layout(key: int) -> Layout:
    """How a layout key's text is made in a row of ``_chars``: (kind, first column, length, characters written at
    columns, a run of digits moved one column left (to, from, count) or (0, 0, 0))."""
    nd, e, neg, kind = key % 32, (key // 32) % 64 - 32, (key // 2048) % 2, key // 4096
    d0 = _D0
    move = (0, 0, 0)
    if kind == _ZERO:
        first, put = d0 - 3, [(d0 - 3, b"0.0")]
        end = d0
    elif kind == _FIXED and e < 0:
        prefix = b"0." + b"0" * (-e - 1)
        first, put, end = d0 - len(prefix), [(d0 - len(prefix), prefix)], d0 + nd
    elif kind == _FIXED:  # the integer digits one column left, then the point: "12.5", "3.0"
        move = (d0 - 1, d0, e + 1)
        first, put, end = d0 - 1, [(d0 + e, b".")], d0 + max(nd, e + 2)
    elif kind == _EXP:
        mark = f"e{'-' if e < 0 else '+'}{abs(e):02d}".encode()
        if nd > 1:  # "1.5e-05"
            move = (d0 - 1, d0, 1)
            first, put, end = d0 - 1, [(d0, b"."), (d0 + nd, mark)], d0 + nd + len(mark)
        else:  # "1e-05"
            first, put, end = d0, [(d0 + 1, mark)], d0 + 1 + len(mark)
    else:
        return kind, 0, 0, (), move
    if neg:
        first -= 1
        put.append((first, b"-"))
    # (column, width, the characters as one numpy void, or a single one as its code)
    cells = tuple((col, len(t), t[0] if len(t) == 1 else np.frombuffer(t, dtype=f"V{len(t)}")[0]) for col, t in put)
    return kind, first, end - first, cells, move


def _python(
    x: np.ndarray, layouts: list[Layout], order: np.ndarray, bounds: list[int], length: np.ndarray
) -> dict[int, bytes]:
    """What json.dumps writes for each value left to Python, with its length set."""
    literal = {}
    for j, lay in enumerate(layouts):
        if lay[0] == _PYTHON:
            for i in order[bounds[j] : bounds[j + 1]].tolist():
                text = float.__repr__(float(x[i]))
                literal[i] = _SPECIAL.get(text, text).encode()
                length[i] = len(literal[i])
    return literal


def _cells(buf: np.ndarray, offset: int, width: int, count: int, stride: int) -> np.ndarray:
    """``count`` items of ``width`` bytes of ``buf``, the first at ``offset``, ``stride`` bytes apart."""
    return np.ndarray((count,), dtype=f"V{width}", buffer=buf, offset=offset, strides=(stride,))


def _fill(out: np.ndarray, pos: np.ndarray, text: bytes) -> None:
    """out[p : p + len(text)] = text for every p of pos."""
    if pos.size:
        _cells(out, 0, len(text), out.size - len(text) + 1, 1)[pos] = np.frombuffer(text, dtype=f"V{len(text)}")[0]


def _write(out: np.ndarray, where: np.ndarray, layouts: list[Layout], bounds: list[int], chars: np.ndarray) -> None:
    """Every value of each layout at once, in sorted order (``where`` and ``chars`` are): its characters written
    into its rows of ``chars`` around the digits, then one copy a value into its place."""
    places: dict[int, np.ndarray] = {}  # out seen as items of each length, one a byte
    for j, (kind, first, length, put, (to, frm, count)) in enumerate(layouts):
        b0, b1 = bounds[j], bounds[j + 1]
        if kind == _PYTHON or b1 == b0:
            continue
        rows = chars[b0:b1]
        if count:
            rows[:, to : to + count] = rows[:, frm : frm + count].copy()
        for col, width, text in put:
            if width == 1:
                rows[:, col] = text
            else:
                _cells(rows, col, width, b1 - b0, _ROW)[...] = text
        if length not in places:
            places[length] = _cells(out, 0, length, out.size - length + 1, 1)
        places[length][where[b0:b1]] = _cells(rows, first, length, b1 - b0, _ROW)
