"""A strict numeric CSV table: ``#`` comments, one header line, named columns.

Errors name the file, the line and the column, and say what to do. With
``quote=False`` (a file that is not the job's input: an ``emg=`` / ``mvc=``
companion) they never quote the file's contents: no header names, field
text or values, only line numbers, column positions and counts.
"""

from __future__ import annotations

import io
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from emgpost import events
from emgpost.errors import InputError
from emgpost.limits import BYTES_PER_MESSAGE, BYTES_PER_SAMPLE, COUNT_PAST, check_samples, count_lines, memory_limit


@dataclass(frozen=True, eq=False, slots=True)
class Table:
    """The numeric columns of a CSV file that were asked for."""

    path: Path
    header: list[str]  # all column names, lower case
    header_line: int  # 1-based line of the header
    columns: dict[str, np.ndarray]  # name -> (rows,) float64, only the used columns
    line_no: np.ndarray  # (rows,) 1-based file line of each row
    quote: bool = True  # errors may quote the file's contents (False for companions of the input)

    def __len__(self) -> int:
        return int(self.line_no.shape[0])

    def check_finite(self, nan_ok: tuple[str, ...] = ()) -> None:
        """InputError at the first NaN/inf, naming line and column (NaN allowed in ``nan_ok``)."""
        for name, col in self.columns.items():
            bad = np.isinf(col) if name in nan_ok else ~np.isfinite(col)
            if bad.any():
                r = int(np.argmax(bad))
                total = sum(int(np.count_nonzero(~np.isfinite(c))) for n, c in self.columns.items() if n not in nan_ok)
                if not self.quote:
                    raise InputError(
                        f"{self.path}, line {self.line_no[r]}, column {name!r}: a non-finite value; remove or repair that row"
                    )
                raise InputError(
                    f"{self.path}, line {self.line_no[r]}, column {name!r}: value is {col[r]} "
                    f"({total} non-finite value(s) in all); remove or repair those rows"
                )

    def check_increasing(self, name: str = "t") -> None:
        """InputError at the first non-increasing value of ``name``."""
        t = self.columns[name]
        dt = np.diff(t)
        if np.any(dt <= 0):
            k = int(np.argmax(dt <= 0))
            what = "duplicated" if dt[k] == 0 else "decreasing"
            if not self.quote:
                raise InputError(
                    f"{self.path}, line {self.line_no[k + 1]}: {what} timestamp after line {self.line_no[k]}; "
                    "timestamps must strictly increase"
                )
            raise InputError(
                f"{self.path}, line {self.line_no[k + 1]}: {what} timestamp t = {float(t[k + 1])} after "
                f"t = {float(t[k])} on line {self.line_no[k]}; timestamps must strictly increase"
            )


# The number grammar of a CSV field (docs/limits.md, "Numbers in a CSV file"): ASCII only, blanks around it
# allowed; an optional sign, digits with an optional fraction (or a fraction alone), an optional exponent:
# 12, -0.5, .5, 5., 1e-3, +1.5E+03. Also nan and inf/infinity (any case, signed), which the column's own check
# then takes (nan: σ unknown, where the docs allow it) or refuses (every other non-finite value). Python's
# float() also takes "0.0_5", "١٢" (Arabic-Indic digits), "１２" (full-width) and a no-break space; those are
# refused, with the line, the column and the value.
NUMBER = re.compile(r"[ \t]*[+-]?(?:(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?|(?i:nan|inf|infinity))[ \t]*")
GRAMMAR = "ASCII digits with '.' as the decimal point and an optional exponent, e.g. 0.05, -12, 1.5e-3"
_SHOWN = 40  # characters of a refused field quoted in the message


def is_number(text: str) -> bool:
    """``text`` is a number of the CSV grammar (:data:`NUMBER`)."""
    return NUMBER.fullmatch(text) is not None


def check_length(path: Path, quote: bool = True) -> None:
    """Before the file is read into memory: its line count against the memory limit.

    The job's input (``quote``) is a demonstration, every row a sample of the fit; a companion's rows (EMG at its
    own rate) are only held by the reader and the sEMG chain, so they count as messages.
    """
    per = BYTES_PER_SAMPLE if quote else BYTES_PER_MESSAGE
    stop = COUNT_PAST * int(memory_limit() // per)
    try:
        rows = count_lines(path, stop)
        size = path.stat().st_size
    except OSError:
        return  # read_text says what is wrong with the file
    if quote:
        check_samples(path, rows, "rows (lines)", at_least=rows > stop)
    else:
        check_samples(path, 0, "rows (lines)", messages=rows, payload=size, at_least=rows > stop)


READ_CHUNK = 1 << 22  # bytes read at a time: between two, the reader reports how far it is (emgpost.events)


def _read_text(path: Path) -> str:
    """The file as text (UTF-8, a BOM dropped), read in chunks with the bytes read reported of its size."""
    parts: list[bytes] = []
    done = 0
    with path.open("rb") as fh:
        size = os.fstat(fh.fileno()).st_size
        while chunk := fh.read(READ_CHUNK):
            parts.append(chunk)
            done += len(chunk)
            events.report(done, max(size, done), "bytes")
    return b"".join(parts).decode("utf-8-sig")  # splitlines() then reads "\r\n" as read_text's "\n"


def _is_number(text: str) -> bool:
    return is_number(text)


def _data(lines: list[str], start: int) -> list[int]:
    return [i for i in range(start, len(lines)) if lines[i].strip() and not lines[i].lstrip().startswith("#")]


def _commas(path: Path, lines: list[str], header_at: int, quote: bool) -> tuple[list[str], int]:
    """The lines with commas between fields: a ``;``-, tab- or blank-separated file (the header line says which, or
    a spreadsheet's ``sep=`` line) is read the same; one with decimal commas is refused with the fix."""
    head = lines[header_at].strip()
    if head.lower().startswith("sep=") and len(head) == 5:  # Excel's delimiter line
        sep: str | None = head[4]
        rest = _data(lines, header_at + 1)
        if not rest:
            raise InputError(f"{path}: no header line after {head!r}")
        header_at = rest[0]
    elif "," in head:
        return lines, header_at
    elif ";" in head:
        sep = ";"
    elif "\t" in head:
        sep = "\t"
    elif len(head.split()) > 1:
        sep = None  # runs of blanks
    else:
        return lines, header_at
    if sep == ",":
        return lines, header_at
    out = list(lines)
    name = {";": "';'", "\t": "tab", None: "blank"}.get(sep, repr(sep))
    for i in _data(lines, header_at):
        ln = lines[i]
        if "," in ln:
            what = "" if not quote else f" ({ln.strip()[:40]!r})"
            raise InputError(
                f"{path}, line {i + 1}: a {name}-separated file with decimal commas{what}; save it with '.' as "
                "the decimal separator (a spreadsheet's English number format), or comma-separated"
            )
        out[i] = ",".join(ln.split()) if sep is None else ln.replace(sep, ",")
    return out, header_at


def read_header(path: Path, expected: str, quote: bool = True) -> tuple[list[str], list[str], int]:
    """(lines, header names, header index) or InputError (quoting nothing of the file unless ``quote``)."""
    check_length(path, quote)
    try:
        text = _read_text(path)
    except FileNotFoundError:
        raise InputError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise InputError(f"{path}: is a directory, expected a CSV file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot read as UTF-8 text" + (f" ({exc})" if quote else "")) from None
    lines = text.splitlines()
    header_at = next((i for i, ln in enumerate(lines) if ln.strip() and not ln.lstrip().startswith("#")), None)
    if header_at is None:
        raise InputError(f"{path}: no header line; expected columns {expected}")
    lines, header_at = _commas(path, lines, header_at, quote)
    header = [h.strip().lower() for h in lines[header_at].split(",")]
    if all(_is_number(h) for h in header):
        raise InputError(
            f"{path}, line {header_at + 1}: the first line holds numbers, not column names; "
            f"add a header line above the data, e.g. {expected}"
        )
    if len(set(header)) != len(header):
        dup = sorted({h for h in header if header.count(h) > 1})
        if not quote:
            raise InputError(f"{path}, line {header_at + 1}: duplicated column name(s) in the header")
        raise InputError(f"{path}, line {header_at + 1}: duplicated column(s) {', '.join(dup)}")
    return lines, header, header_at


def _every_line_a_row(rest: list[str], width: int) -> np.ndarray | None:
    """Every line after the header as one row of ``width`` numbers, parsed by loadtxt in one call, or None.

    The common file (no comment or blank line below the header, every field a number) without a Python pass over
    its lines; anything else is None and goes the line-by-line way of :func:`read_table`. loadtxt skips blank lines
    (then it has fewer rows than lines), refuses a '#' line with comments off, and a row of another width (all columns
    read); on ASCII text its number grammar is NUMBER's.
    """
    if not rest:
        return None
    text = "\n".join(rest)
    if not text.isascii():
        return None
    try:
        table = np.loadtxt(io.StringIO(text), delimiter=",", ndmin=2, comments=None)
    except ValueError:
        return None
    return table if table.shape == (len(rest), width) else None


def _field_by_field(
    path: Path, body: list[tuple[int, str]], header: list[str], idx: list[int], empty_ok: tuple[str, ...], quote: bool
) -> np.ndarray:
    """The ``idx`` fields of every (line number, line) of ``body``, each checked: InputError at the first bad one."""
    width = len(header)
    out = np.empty((len(body), len(idx)))
    for r, (n, ln) in enumerate(body):
        fields = ln.split(",")
        if len(fields) != width:
            if not quote:
                raise InputError(f"{path}, line {n}: {len(fields)} field(s), the header has {width}")
            raise InputError(f"{path}, line {n}: {len(fields)} field(s), the header has {width} ({','.join(header)})")
        plain = ln.isascii() and ln.isprintable() and "_" not in ln
        for k, i in enumerate(idx):
            f = fields[i].strip(" \t")  # blanks only: str.strip() would take a no-break space too
            if not f and header[i] in empty_ok:
                out[r, k] = np.nan
                continue
            try:
                # on printable ASCII without '_', float() takes exactly NUMBER: the regex only where not
                if not (plain or is_number(f)):
                    raise ValueError(f)
                out[r, k] = float(f)
            except ValueError:
                if not quote:
                    raise InputError(f"{path}, line {n}, column {header[i]!r}: not a number; write {GRAMMAR}") from None
                shown = f if len(f) <= _SHOWN else f[: _SHOWN - 1] + "…"
                raise InputError(
                    f"{path}, line {n}, column {header[i]!r}: {shown!r} is not a number; write {GRAMMAR}"
                ) from None
    return out


def read_table(
    path: Path,
    lines: list[str],
    header: list[str],
    header_at: int,
    used: list[str],
    empty_ok: tuple[str, ...] = (),
    quote: bool = True,
) -> Table:
    """Parse the columns ``used`` (which must all be in ``header``); others may hold anything.

    An empty field of a column in ``empty_ok`` reads as NaN (a missing value); elsewhere it is an error.
    """
    whole = _every_line_a_row(lines[header_at + 1 :], len(header))
    if whole is not None:
        line_no = np.arange(header_at + 2, header_at + 2 + whole.shape[0], dtype=np.int64)
        cols = {u: whole[:, header.index(u)].copy() for u in used}
        return Table(path, header, header_at + 1, cols, line_no, quote)
    body = [
        (i + 1, ln)
        for i, ln in enumerate(lines[header_at + 1 :], start=header_at + 1)
        if ln.strip() and not ln.lstrip().startswith("#")
    ]
    width = len(header)
    idx = [header.index(u) for u in used]
    line_no = np.array([n for n, _ in body], dtype=np.int64)
    if not body:  # header only: loadtxt would warn "input contained no data"
        return Table(path, header, header_at + 1, {u: np.zeros(0) for u in used}, line_no, quote)
    try:
        text = "\n".join(ln for _, ln in body)
        # loadtxt's own grammar, on ASCII text, is NUMBER's: anything else (Unicode digits, a no-break space, or
        # text in a column not read) goes the field-by-field way below, which holds the used fields to NUMBER
        if text.isascii() and all(ln.count(",") == width - 1 for _, ln in body):
            table = np.loadtxt(io.StringIO(text), delimiter=",", ndmin=2, usecols=idx)
            return Table(
                path, header, header_at + 1, {u: table[:, k].copy() for k, u in enumerate(used)}, line_no, quote
            )
    except ValueError:
        pass
    # Slow path: say exactly where the file is wrong, or read empty fields of ``empty_ok`` columns as NaN.
    out = _field_by_field(path, body, header, idx, empty_ok, quote)
    return Table(path, header, header_at + 1, {u: out[:, k].copy() for k, u in enumerate(used)}, line_no, quote)
