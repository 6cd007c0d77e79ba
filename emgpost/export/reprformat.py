"""``repr`` of every float64 of an array, and ``json.dumps`` of its nested list, in numpy, byte for byte.

``json.dumps`` writes a float as ``float.__repr__``: the shortest decimal that reads back as the same float64, the
nearest one to it among those of that length (David Gay's ``dtoa``, mode 0). Python spends about 500 ns a value on
``tolist`` and ``dumps``; a 60 s poses-json at 1 kHz has 900 000. Here, for ``1e-28 <= |x| < 1e17``:

1. ``s = |x|·10^k`` with ``k = 16 - floor(log10|x|)``, so ``10^16 <= s < 10^17``, as ``hi + lo`` (Dekker's two-
   product: exact for ``k <= 22``, where ``10^k`` is a float64; within 1e-15 of a unit for ``22 < k <= 44``, two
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
from typing import Any

import numpy as np

BLOCK = 32_768  # values formatted at a time: their temporaries stay in cache
_TOL = 1e-9  # units of the 17th digit: every rounding error of step 1-3 is below 1e-13 of one
_SPLIT = 134217729.0  # 2^27 + 1: Veltkamp's split of a float64 into two 26-bit halves
_EXACT = 22  # 10^k is a float64 exactly up to here
_KMAX = 2 * _EXACT
_LOW, _HIGH = 1e-28, 1e17  # the range done here: 0 <= k <= 44
_POW = np.array([float(f"1e{k}") for k in range(_KMAX + 1)])  # correctly rounded; exact up to 1e22
_POW_HI = _SPLIT * _POW - (_SPLIT * _POW - _POW)
_POW_LO = _POW - _POW_HI
_HALF = 0.5 * _POW
_MANTISSA = np.uint64((1 << 52) - 1)
_EXPONENT = np.uint64(0x7FF << 52)
_ULP_SHIFT = np.uint64(52 << 52)  # an exponent field less 52: the value of the last significand bit
_E16, _E17 = 10**16, 10**17
# Four digit characters of 0..9999 packed into one uint32 (memory order = text order), and their trailing zeros.
_NUM4 = np.arange(10_000)
_DIG4 = (
    np.ascontiguousarray(
        (np.stack([_NUM4 // 1000, _NUM4 // 100 % 10, _NUM4 // 10 % 10, _NUM4 % 10], axis=1) + ord("0")).astype(np.uint8)
    )
    .view(np.uint32)[:, 0]
    .copy()
)
_DIG1 = np.frombuffer("".join(f"\0\0\0{i}" for i in range(10)).encode(), dtype=np.uint32).copy()  # digit in byte 3
_TZ4 = np.array([4 if i == 0 else len(str(i)) - len(str(i).rstrip("0")) for i in range(10_000)], dtype=np.int64)
_FIXED, _EXP, _ZERO, _PYTHON = 0, 1, 2, 3  # kinds of layout
_SPECIAL = {"nan": "NaN", "inf": "Infinity", "-inf": "-Infinity"}  # json.dumps' names (allow_nan)


def dumps(values: Any) -> bytes:
    """``json.dumps(values.tolist()).encode()`` for a 1-D or 2-D float array; anything else through json itself."""
    a = np.asarray(values)
    if a.dtype.kind != "f" or a.ndim not in (1, 2) or 0 in a.shape:
        return json.dumps(a.tolist()).encode()
    a = a.astype(np.float64, copy=False)
    bare = a.ndim == 1
    table = a.reshape(a.shape[0], -1)
    rows = max(1, BLOCK // table.shape[1])
    return b"[" + b", ".join(_rows(table[i : i + rows], bare) for i in range(0, table.shape[0], rows)) + b"]"


def reprs(values: Any) -> list[str]:
    """``[repr(v) for v in values]`` of a float array, in JSON's spelling of NaN and the infinities (for tests)."""
    x = np.asarray(values, dtype=np.float64).ravel()
    if x.size == 0:
        return []
    return _rows(x[:, None], True).decode().split(", ")


def _rows(table: np.ndarray, bare: bool) -> bytes:
    """The rows of ``table`` as JSON arrays joined by ``", "`` (``bare``: its one column's values joined)."""
    n, c = table.shape
    x = np.ascontiguousarray(table).ravel()
    kind, neg, e, m = _shortest(x)
    nd, words = _digits(m)
    key = ((kind * 2 + neg) * 64 + (e + 32)) * 32 + nd  # the layout of each value
    present, dense, order, bounds = _group(key)
    length, literal = _lengths(x, present, dense, order, bounds)
    # each value is followed by ", ", by "], [" at the end of a row, by "]" (nothing if bare) at the end of the block
    mid, row_end, last = (b", ", b", ", b"") if bare else (b", ", b"], [", b"]")
    lead = 0 if bare else 1
    seps = np.full(c, len(mid), dtype=np.int64)
    seps[-1] = len(row_end)
    seplen = np.tile(seps, n)
    seplen[-1] = len(last)
    ends = lead + np.cumsum(length + seplen)
    start = ends - seplen - length
    out = np.empty(int(ends[-1]), dtype=np.uint8)
    if not bare:
        out[0] = ord("[")
    after = start + length
    for j in range(c - 1):
        _scatter(out, after[j::c], np.frombuffer(mid, dtype=np.uint8)[None, :])
    _scatter(out, after[c - 1 :: c][:-1], np.frombuffer(row_end, dtype=np.uint8)[None, :])
    out[int(after[-1]) :] = np.frombuffer(last, dtype=np.uint8)
    _write(out, start, present, order, bounds, words)
    for i, text in literal.items():
        out[start[i] : start[i] + len(text)] = np.frombuffer(text, dtype=np.uint8)
    return out.tobytes()


def _two_product(a: np.ndarray, k: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """a·10^k = p + err exactly, 0 <= k <= 22 (Dekker; 10^k's halves from a table)."""
    b, bh, bl = _POW[k], _POW_HI[k], _POW_LO[k]
    p = a * b
    c = _SPLIT * a
    ah = c - (c - a)
    al = a - ah
    err = ((ah * bh - p) + ah * bl + al * bh) + al * bl
    return p, err


def _scaled(a: np.ndarray, k: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """a·10^k as hi + lo for 0 <= k <= 44: exact to 22, beyond that (a second product) to about 2^-106 of it."""
    first = np.minimum(k, _EXACT)
    hi, lo = _two_product(a, first)
    two = np.flatnonzero(k > _EXACT)
    if two.size:
        rest = k[two] - _EXACT
        h2, l2 = _two_product(hi[two], rest)
        hi[two], lo[two] = h2, l2 + lo[two] * _POW[rest]
    return hi, lo


def _exponent(a: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """floor(log10 a) as e, k = 16 - e, and a·10^k as hi + lo in [10^16, 10^17), for 1e-28 <= a < 1e17; where that
    fails (log10 is at most one off; e may leave the range) the last array is False."""
    e = np.floor(np.log10(a)).astype(np.int64)
    hi, lo = _scaled(a, 16 - e)
    ok = np.ones(a.size, dtype=bool)
    for _ in range(3):  # log10 may be one off next to a power of ten
        low = (hi < 1e16) | ((hi == 1e16) & (lo < 0))
        high = (hi > 1e17) | ((hi == 1e17) & (lo >= 0))
        i = np.flatnonzero(low | high)
        if not i.size:
            break
        e[i] += high[i].astype(np.int64) - low[i]
        ok[i] = (e[i] >= 16 - _KMAX) & (e[i] <= 16)
        hi[i], lo[i] = _scaled(a[i], np.clip(16 - e[i], 0, _KMAX))
    else:
        ok[i] = False
    return e, 16 - e, hi, lo, ok


def _nearest(big: np.ndarray, lo: np.ndarray, step: int) -> tuple[np.ndarray, np.ndarray]:
    """The multiple of ``step`` nearest to big + lo (big an int64, lo a small float) and its distance."""
    r = big - (big // step) * step
    t = r + lo
    q = np.rint(t * (1.0 / step))
    return big - r + (q.astype(np.int64) * step), np.abs(t - q * step)


def _shortest(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Each value's layout kind, sign, decimal exponent and repr's digits as a 17-digit integer (zeros appended)."""
    a = np.abs(x)
    main = (a >= _LOW) & (a < _HIGH)  # False for 0, NaN and the infinities
    am = np.where(main, a, 1.0)
    e, k, hi, lo, ok = _exponent(am)
    main &= ok
    bits = am.view(np.uint64)
    ulp = ((bits & _EXPONENT) - _ULP_SHIFT).view(np.float64)
    h = ulp * _HALF[np.clip(k, 0, _KMAX)]
    pow2 = (bits & _MANTISSA) == 0
    h[pow2] *= 0.5  # below a power of two the interval is half as wide: used on both sides, and 15 digits only
    H = hi.astype(np.int64)
    m15, d15 = _nearest(H, lo, 100)
    m16, d16 = _nearest(H, lo, 10)
    n17 = np.rint(lo)
    ok15 = d15 < h - _TOL
    ok16 = d16 < h - _TOL
    unsure = (np.abs(d16 - h) <= _TOL) | (np.abs(d16 - 5.0) <= _TOL) | pow2  # within 1e-9: Python decides
    unsure |= ~ok16 & (np.abs(lo - n17) >= 0.5 - _TOL)
    unsure = (np.abs(d15 - h) <= _TOL) | (~ok15 & unsure)
    main &= ~unsure
    m = np.where(ok15, m15, np.where(ok16, m16, H + n17.astype(np.int64)))
    carry = m >= _E17
    m[carry] //= 10
    e += carry
    m[~main] = _E16
    kind = np.where(main, np.where((e >= -4) & (e <= 15), _FIXED, _EXP), np.where(a == 0, _ZERO, _PYTHON))
    e[~main] = 0
    return kind, np.signbit(x).astype(np.int64), e, m


def _digits(m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """How many significant digits each 17-digit m has (trailing zeros dropped), and its digit characters: (n, 20)
    uint8, digit j at column 3 + j."""
    top = m // 10**8  # 9 digits, then 8: each part fits 32 bits
    low = (m - top * 10**8).astype(np.uint32)
    top = top.astype(np.uint32)
    a5 = top // 10_000
    d0 = a5 // 10_000
    groups = [a5 - d0 * 10_000, top - a5 * 10_000, low // 10_000, low % 10_000]
    tz = _TZ4[groups[-1]]
    z = np.flatnonzero(groups[-1] == 0)
    for group in groups[-2::-1]:
        tz[z] += _TZ4[group[z]]
        z = z[group[z] == 0]  # d0 is never 0
    words = np.empty((m.size, 5), dtype=np.uint32)
    words[:, 0] = _DIG1[d0]
    for g, group in enumerate(groups, 1):
        words[:, g] = _DIG4[group]
    return 17 - tz, words.view(np.uint8)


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


Piece = bytes | tuple[int, int]  # literal characters, or digits j0 up to j1 of m


def _pieces(key: int) -> tuple[int, list[Piece]]:
    """The kind of a layout key and its text: literal characters and runs of digits."""
    nd, e, neg, kind = key % 32, (key // 32) % 64 - 32, (key // 2048) % 2, key // 4096
    pieces: list[Piece]
    if kind == _ZERO:
        pieces = [b"0.0"]
    elif kind == _FIXED and e >= 0:
        pieces = [(0, e + 1), b".", (e + 1, nd)] if nd > e + 1 else [(0, e + 1), b".0"]
    elif kind == _FIXED:
        pieces = [b"0." + b"0" * (-e - 1), (0, nd)]
    elif kind == _EXP:
        pieces = [(0, 1), *([b".", (1, nd)] if nd > 1 else []), f"e{'-' if e < 0 else '+'}{abs(e):02d}".encode()]
    else:
        pieces = []
    return kind, ([b"-", *pieces] if neg and kind != _PYTHON else pieces)


@functools.cache
def _layout(key: int) -> tuple[int, np.ndarray, tuple[tuple[int, int, int], ...]]:
    """A layout's kind, its text with blanks for the digits, and where its runs of digits go (column, j0, j1)."""
    kind, pieces = _pieces(key)
    text = bytearray()
    runs = []
    for p in pieces:
        if isinstance(p, bytes):
            text += p
        else:
            runs.append((len(text), 3 + p[0], 3 + p[1]))  # digit j is at byte 3 + j of a value's digit characters
            text += b"0" * (p[1] - p[0])
    return kind, np.frombuffer(bytes(text), dtype=np.uint8), tuple(runs)


def _python(v: float) -> bytes:
    """What json.dumps writes for one float."""
    text = float.__repr__(v)
    return _SPECIAL.get(text, text).encode()


def _lengths(
    x: np.ndarray, present: np.ndarray, dense: np.ndarray, order: np.ndarray, bounds: list[int]
) -> tuple[np.ndarray, dict[int, bytes]]:
    """Each value's length, and the texts of the values Python formats itself."""
    layouts = [_layout(key) for key in present.tolist()]
    length = np.array([tpl.size for _kind, tpl, _runs in layouts], dtype=np.int64)[dense]
    literal = {}
    for j, (kind, _tpl, _runs) in enumerate(layouts):
        if kind == _PYTHON:
            for i in order[bounds[j] : bounds[j + 1]].tolist():
                literal[i] = _python(float(x[i]))
                length[i] = len(literal[i])
    return length, literal


def _scatter(out: np.ndarray, pos: np.ndarray, block: np.ndarray) -> None:
    """out[pos[i] : pos[i] + L] = block[i] (or block[0] for every i), one L-byte copy a value."""
    L = block.shape[1]
    view = np.ndarray((out.size - L + 1,), dtype=f"V{L}", buffer=out, strides=(1,))
    view[pos] = np.ascontiguousarray(block).view(f"V{L}")[:, 0]


def _write(
    out: np.ndarray, start: np.ndarray, present: np.ndarray, order: np.ndarray, bounds: list[int], digits: np.ndarray
) -> None:
    """Every value of each layout written at once: its template and digits side by side in a block, then one copy a
    value into its place."""
    ordered = digits.view("V20")[order][:, 0].view(np.uint8).reshape(-1, 20)  # sorted by layout: runs are slices
    where = start[order]
    for j, key in enumerate(present.tolist()):
        kind, tpl, runs = _layout(key)
        if kind == _PYTHON:
            continue
        b0, b1 = bounds[j], bounds[j + 1]
        block = np.empty((b1 - b0, tpl.size), dtype=np.uint8)
        block[:] = tpl
        for col, j0, j1 in runs:
            block[:, col : col + j1 - j0] = ordered[b0:b1, j0:j1]
        _scatter(out, where[b0:b1], block)
