"""``'%.Pg'`` text (P <= 17) of a whole float table in numpy, byte for byte what Python's ``%`` operator writes.

Python formats a float in about 250 ns; a 60 s table at 1 kHz has 840 000 of
them (0.26 s). Here every value is rounded to ``P`` significant digits: for P
<= 12 in float64 (``|x|·10^(P-1-e)``; the product is within 3e-16 relative of
the exact value, so the nearest integer is the correctly rounded one unless the
fraction is within ``_tie(P)`` of one half), for 13 <= P <= 17 as an exact
product in two float64s (Dekker's two-product, the powers of ten exact: the
scaled value is then known to 1e-15 of a unit). Its digits come from a
10000-entry table, and the values of one shape (sign, exponent, digits kept) are
written as a block into their places in the output. Values this cannot do
exactly (near a rounding tie, NaN, infinities, beyond 1e±280, and for P > 12
below 1e-28 or from 10^(P-1) up) are formatted by Python itself.
"""

from __future__ import annotations

import functools

import numpy as np

from emgpost.export.digits import DIG1, DIG4, KMAX, TZ4, scaled_exact

_ROWS = 4096
PMAX = 17  # digits: %.17g is every float64 exactly
PFLOAT = 12  # up to here the scaled value |x|·10^(P-1-e) < 10^P is exact to 2.3e-16 · 10^P < 1e-3 of a unit in float64


def _tie(precision: int) -> float:
    """Distance from one half, in units of the last kept digit, inside which float64 may round wrong."""
    return max(1e-6, 1e-15 * 10.0**precision)  # the product is within 2.3e-16 relative of the exact value


_KMAX = 300
# Correctly rounded powers (10.0 ** k is not, for large k); below 1e-22 a division by 10^-k is inexact anyway.
_POW10 = np.array([float(f"1e{k}") for k in range(-_KMAX, _KMAX + 1)])


def _scaled(a: np.ndarray, k: np.ndarray) -> np.ndarray:
    """a · 10^k: one rounding after an exact power, or a correctly rounded power times a (two roundings)."""
    s: np.ndarray = a * _POW10[k + _KMAX]
    big = np.flatnonzero(k < 0)  # |x| >= 10^P: divide by the exact 10^-k (one rounding) where there is one
    if big.size:
        kb = k[big]
        exact = kb >= -22
        s[big[exact]] = a[big[exact]] / _POW10[_KMAX - kb[exact]]
    return s


def format_table(table: np.ndarray, precision: int = 9) -> bytes:
    """``((",".join(["%.Pg"] * c) + "\\n") * n) % tuple(table.ravel())`` for an (n, c) float array, encoded."""
    return b"".join([chunk.data for chunk in format_chunks(table, precision)])


def format_chunks(table: np.ndarray, precision: int = 9) -> list[np.ndarray]:
    """``format_table``'s bytes as uint8 arrays, to be written one after the other (no copy into one bytes)."""
    if not 1 <= precision <= PMAX:
        raise ValueError(f"precision must be 1..{PMAX}, got {precision}")
    table = np.asarray(table, dtype=np.float64)
    if table.ndim != 2:
        raise ValueError(f"expected an (n, c) table, got shape {table.shape}")
    # in row blocks: the temporaries of one block stay in cache and are reused (4096 rows measured best)
    return [_block(table[i : i + _ROWS], precision) for i in range(0, table.shape[0], _ROWS) if table.shape[1]]


def _block(table: np.ndarray, P: int) -> np.ndarray:
    """The text of up to _ROWS rows."""
    n, c = table.shape
    x = table.ravel()
    a, main, e, m = _decimal(x, P) if P <= PFLOAT else _decimal_exact(x, P)
    d0, groups, nd = _digits(m, P)
    # Shape of each value: kind 0 fixed, 1 exponent, 2 zero, 3 Python's own; sign; exponent; digits.
    fixed = (e >= -4) & (e < P)
    kind = np.where(main, 1 - fixed, np.where(a == 0, 2, 3))
    # The exponents of one block span a few dozen values: keys from the least make a short count (not 2^18 bins).
    e_lo = int(e.min())
    span = (int(e.max()) - e_lo + 1) * 32
    key = (kind * 2 + np.signbit(x)) * span + np.where(main, (e - e_lo) * 32 + nd, 0)
    present, order, bounds = _group(key)
    shape_keys = present // span * 32768 + (present % span // 32 + e_lo + 512) * 32 + present % 32  # _columns' keys
    length, shapes, literal = _layouts(x, P, shape_keys, order, bounds)
    out, pos = _separators(length, n, c)
    _write_digits(out, pos, shapes, order, bounds, d0, groups)
    for i, text in literal.items():
        out[pos[i] : pos[i] + len(text)] = np.frombuffer(text, dtype=np.uint8)
    return out


def _decimal(x: np.ndarray, P: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """|x|, where the fast path applies, and each value as m x 10^(e - P + 1) with P-digit integer m."""
    lo, hi = 10 ** (P - 1), 10**P
    a = np.abs(x)
    main = (a >= 1e-280) & (a <= 1e280)  # False for 0, NaN, inf
    am = np.where(main, a, 1.0)
    e = np.floor(np.log10(am)).astype(np.int32)
    s = _scaled(am, (P - 1) - e)
    # log10 can be one off next to a power of ten; one correction each way settles it.
    for fix, cond in ((-1, s < lo), (1, s >= hi)):
        i = np.flatnonzero(cond)
        if i.size:
            e[i] += fix
            s[i] = _scaled(am[i], (P - 1) - e[i])
    main &= (s >= lo) & (s < hi)
    tie = np.abs(s - np.floor(s) - 0.5) < _tie(P)  # near a tie the exact binary value decides
    near = np.flatnonzero(main & tie)
    main &= ~tie
    m = np.rint(np.where(main, s, lo)).astype(np.int64)
    up = np.flatnonzero(m == hi)
    m[up] = lo
    e[up] += 1
    if near.size:  # the exact product settles all but true ties (those are Python's job), ~0.2% of values
        _, main[near], e[near], m[near] = _decimal_exact(x[near], P)
    return a, main, e, m


def _decimal_exact(x: np.ndarray, P: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """As ``_decimal`` for 13 <= P <= 17 (and any P near a rounding tie): |x|·10^(P-1-e) as hi + lo, hi the product rounded and lo its error (one
    exact power, or two with the second product's error carried over), so the scaled value is known to far better
    than 1e-6 of a unit; hi >= 10^(P-1) > 2^40, so the nearest integer is hi's integer part and lo's rounding."""
    lo_m, hi_m = 10 ** (P - 1), 10**P
    a = np.abs(x)
    main = (a >= 1e-28) & (a < float(lo_m))  # 10^k with 0 < k <= 2·22: every factor of ten exact
    am = np.where(main, a, 1.0)
    e = np.floor(np.log10(am)).astype(np.int32)
    for _ in range(3):  # log10 can be one off next to a power of ten
        k = (P - 1) - e
        hi, lo = scaled_exact(am, np.clip(k, 0, KMAX))  # k outside 1..44 only where main is False
        # the exact value hi + lo against the bounds (hi alone may have rounded onto one)
        low = (hi < lo_m) | ((hi == lo_m) & (lo < 0))
        high = (hi > hi_m) | ((hi == hi_m) & (lo >= 0))
        if not (low.any() or high.any()):
            break
        e = e - low + high
    main &= ~(low | high) & (k > 0) & (k <= KMAX)
    whole = np.floor(hi)
    frac = (hi - whole) + lo  # hi is an integer from 2^53 up; below, its fraction is exact
    up = np.floor(frac + 0.5)
    main &= np.abs(frac - np.floor(frac) - 0.5) >= 1e-6  # near a tie the exact binary value decides: Python's job
    m = np.where(main, whole.astype(np.int64) + up.astype(np.int64), lo_m)
    m[m < lo_m] = lo_m  # only where main is False
    carry = np.flatnonzero(m == hi_m)
    m[carry] = lo_m
    e[carry] += 1
    return a, main, e, m


def _digits(m: np.ndarray, P: int) -> tuple[np.ndarray, list[np.ndarray], np.ndarray]:
    """Digits of m left-aligned in 13 places (17 for P > 13; a short P pads with zeros that are never written): d0,
    then groups of 4; and how many are significant (trailing zeros of the fraction are dropped)."""
    places = 13 if P <= 13 else 17
    m13 = m * np.int64(10 ** (places - P))
    groups: list[np.ndarray] = []
    q = m13
    for _ in range((places - 1) // 4):  # a division by a constant is a multiply (numpy's libdivide); % is not
        q, low = q // 10_000, q
        low -= q * 10_000
        groups.insert(0, low)
    d0 = q
    tz = TZ4[groups[-1]]
    z = np.flatnonzero(groups[-1] == 0)
    for group in groups[-2::-1]:
        tz[z] += TZ4[group[z]]
        z = z[group[z] == 0]  # d0 is never 0: at most places - 1 trailing zeros
    return d0, groups, places - tz


def _group(key: np.ndarray) -> tuple[np.ndarray, np.ndarray, list[int]]:
    """Group by shape: a radix sort on dense ids (a few dozen shapes occur)."""
    present = np.flatnonzero(np.bincount(key))
    lut = np.zeros(int(present[-1]) + 1, dtype=np.int16)
    lut[present] = np.arange(present.size, dtype=np.int16)
    dense = lut[key]
    order = np.argsort(dense, kind="stable")
    bounds = np.concatenate([[0], np.cumsum(np.bincount(dense, minlength=present.size))]).tolist()
    return present, order, bounds


def _columns(kk: int) -> tuple[int, list[int | str]]:
    """The kind of a shape key and what its text is made of: digit positions of m (ints) and literal characters."""
    negk, kindk, rest = (kk // 32768) % 2, kk // 65536, kk % 32768
    ek, ndk = rest // 32 - 512, rest % 32
    cols: list[int | str] = []
    if kindk == 2:
        cols = ["0"]
    elif kindk == 0 and ek >= 0:
        cols = list(range(ek + 1))  # integer digits (zeros of m past nd included)
        if ndk > ek + 1:
            cols += [".", *range(ek + 1, ndk)]
    elif kindk == 0:
        cols = ["0", "."] + ["0"] * (-ek - 1) + list(range(ndk))
    elif kindk == 1:
        cols = [0] + ([".", *range(1, ndk)] if ndk > 1 else []) + ["e", "-" if ek < 0 else "+", *f"{abs(ek):02d}"]
    if negk and kindk != 3:
        cols = ["-", *cols]
    return kindk, cols


def _layouts(
    x: np.ndarray, P: int, present: np.ndarray, order: np.ndarray, bounds: list[int]
) -> tuple[np.ndarray, list[tuple[int, list[int | str]]], dict[int, bytes]]:
    """Each value's length; the shapes written column-wise; the values Python formats itself."""
    length = np.empty(x.size, dtype=np.int64)
    shapes = []
    literal = {}
    for j, kk in enumerate(present.tolist()):
        idx = order[bounds[j] : bounds[j + 1]]
        kindk, cols = _columns(kk)
        if kindk == 3 or len(cols) > 26:  # NaN, inf, beyond 1e±280, near a tie (26: the longest %.17g is 24)
            for i in idx.tolist():
                literal[i] = (f"%.{P}g" % x[i]).encode()
                length[i] = len(literal[i])
            continue
        length[idx] = len(cols)
        shapes.append((j, cols))
    return length, shapes, literal


def _separators(length: np.ndarray, n: int, c: int) -> tuple[np.ndarray, np.ndarray]:
    """The output buffer with every ',' and '\\n' in place, and where each value starts."""
    ends = np.cumsum(length + 1)  # each value is followed by ',' or '\n'
    out = np.empty(int(ends[-1]), dtype=np.uint8)
    sep = np.full(c, ord(","), dtype=np.uint8)
    sep[-1] = ord("\n")
    out[ends - 1] = np.tile(sep, n)
    return out, ends - length - 1


def _pieces(cols: list[int | str]) -> list[tuple[int, int | bytes, int]]:
    """A shape's columns as runs: (offset in the text, its first digit or its literal bytes, length)."""
    runs: list[tuple[int, int | bytes, int]] = []
    for jj, col in enumerate(cols):
        if runs:
            off, what, ln = runs[-1]
            if isinstance(col, int) and isinstance(what, int) and what + ln == col:
                runs[-1] = (off, what, ln + 1)
                continue
            if isinstance(col, str) and isinstance(what, bytes):
                runs[-1] = (off, what + col.encode(), ln + 1)
                continue
        runs.append((jj, col if isinstance(col, int) else col.encode(), 1))
    return runs


_D0 = 11  # byte of a row where digit 0 of m is: the bytes before it hold a text's sign, "0." and zeros


@functools.lru_cache(maxsize=4096)
def _plan(cols: tuple[int | str, ...]) -> tuple[int, list[tuple[int, int, int]], list[tuple[int, bytes]]]:
    """How a shape's text is made inside its rows: where it starts (its last run of digits stays in place), the
    runs of digits moved there (to, from, length; always leftwards, in text order), the characters stored (at)."""
    runs = _pieces(list(cols))
    digit_runs = [(off, what, ln) for off, what, ln in runs if isinstance(what, int)]
    start = _D0 + digit_runs[-1][1] - digit_runs[-1][0] if digit_runs else _D0
    moves = [(start + off, _D0 + what, ln) for off, what, ln in digit_runs if start + off != _D0 + what]
    chars = [(start + off, what) for off, what, _ in runs if isinstance(what, bytes)]
    return start, moves, chars


def _write_digits(
    out: np.ndarray,
    pos: np.ndarray,
    shapes: list[tuple[int, list[int | str]]],
    order: np.ndarray,
    bounds: list[int],
    d0: np.ndarray,
    groups: list[np.ndarray],
) -> None:
    """Every value of each shape written at once: the digits of all values as rows of text in shape order, each
    shape's text made in its rows (a few slice copies) and copied to its places, one L-byte copy a value."""
    width = 2 + len(groups) + 3  # words: the sign and prefix, d0's word, the groups, room for an exponent
    words = np.empty((d0.size, width), dtype=np.uint32)  # digit j of value i at byte _D0 + j of row i
    words[:, 2] = DIG1[d0]
    for g, group in enumerate(groups, 3):
        words[:, g] = DIG4[group]
    # take: a row gather, 10x faster than words[order]; each shape's rows are then one slice
    rows, starts = np.take(words, order, axis=0), pos[order]
    row = width * 4

    def column(b0: int, b1: int, at: int, ln: int) -> np.ndarray:
        """Bytes at..at + ln of rows b0..b1 as one ln-byte item a row."""
        return np.ndarray((b1 - b0,), dtype=f"V{ln}", buffer=rows, offset=b0 * row + at, strides=(row,))

    for j, cols in shapes:
        b0, b1 = bounds[j], bounds[j + 1]
        start, moves, chars = _plan(tuple(cols))
        for to, frm, ln in moves:  # overlapping views of one buffer: numpy copies through a temporary
            column(b0, b1, to, ln)[...] = column(b0, b1, frm, ln)
        for at, text in chars:
            column(b0, b1, at, len(text))[...] = np.frombuffer(text, dtype=f"V{len(text)}")[0]
        L = len(cols)
        # Item p of this view is the L bytes out[p:p + L]: one L-byte copy per value.
        dst = np.ndarray((out.size - L + 1,), dtype=f"V{L}", buffer=out, strides=(1,))
        dst[starts[b0:b1]] = column(b0, b1, start, L)
