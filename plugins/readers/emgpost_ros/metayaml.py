"""The YAML that ROS 2 writes in a rosbag2 ``metadata.yaml`` (and its QoS strings), without a YAML library.

rosbags loads ``metadata.yaml`` with ruamel.yaml, whose import costs about
25 ms, more than opening the bag. ROS 2 (rosbag2's C++ writer, yaml-cpp)
and rosbags' writer emit a small subset of YAML: block mappings and block
sequences by indentation, plain scalars (names, paths, integers, booleans,
``~``/``null``), quoted strings (the QoS profiles before metadata version 9,
folded over lines with escapes), and the empty flow collections ``[]`` and
``{}``. :func:`load` reads exactly that subset, giving what a YAML 1.2 safe
loader gives, and returns None for anything else (a float, an anchor, a
block scalar, a flow collection with items, a duplicate key, a comment after
a value...): the caller then loads the file with rosbags, so a document
this parser declines reads as it always did.
"""

from __future__ import annotations

import re
from typing import Any

_KEY = re.compile(r"([A-Za-z_][A-Za-z0-9_]*):(?: (.*))?$")
_INT = re.compile(r"-?(?:0|[1-9][0-9]*)$")
_PLAIN = re.compile(r"[A-Za-z_/][A-Za-z0-9_/.\-]*$")  # a name or path: never a number, bool or null in YAML 1.2
_WORDS: dict[str, Any] = {
    **dict.fromkeys(("true", "True", "TRUE"), True),
    **dict.fromkeys(("false", "False", "FALSE"), False),
    **dict.fromkeys(("null", "Null", "NULL", "~"), None),
}
_ESCAPES = {"n": "\n", "t": "\t", "\\": "\\", '"': '"', "/": "/", " ": " ", "r": "\r", "0": "\0"}
_EMPTY: dict[str, Any] = {"[]": [], "{}": {}}


class _Declined(Exception):
    """Not the subset this module reads."""


def load(text: str) -> Any:
    """The document's value (dict, list, str, int, bool, None), or None when it is not the subset read here."""
    try:
        lines = _lines(text)
        if not lines:
            return None
        if len(lines) == 1 and not (_KEY.match(lines[0][1]) or lines[0][1].startswith("- ")):
            return _scalar(lines[0][1])  # "[]": rosbags' writer stores an empty QoS list so
        value, end = _node(lines, 0, lines[0][0])
        if end != len(lines):
            raise _Declined
        return value
    except _Declined:
        return None


def _lines(text: str) -> list[tuple[int, str, int]]:
    """(indent, content, line number) of each line that is not blank or a whole-line comment; tabs, document
    markers and a backslash before trailing spaces (an escaped space the stripping would lose) declined."""
    out = []
    for no, raw in enumerate(text.split("\n")):
        line = raw.rstrip(" \r")
        body = line.lstrip(" ")
        if not body or body.startswith("#"):
            continue
        if "\t" in line or body.startswith(("---", "...", "%")) or (line.endswith("\\") and line != raw):
            raise _Declined
        out.append((len(line) - len(body), body, no))
    return out


def _node(lines: list[tuple[int, str, int]], i: int, indent: int) -> tuple[Any, int]:
    """The block node whose first line is lines[i], at ``indent``; and the index of the line after it."""
    ind, body, _no = lines[i]
    if ind != indent:
        raise _Declined
    if body == "-" or body.startswith("- "):
        return _sequence(lines, i, indent)
    if _KEY.match(body):
        return _mapping(lines, i, indent)
    raise _Declined  # a bare scalar document, or a line this parser does not know


def _sequence(lines: list[tuple[int, str, int]], i: int, indent: int) -> tuple[list[Any], int]:
    items: list[Any] = []
    while i < len(lines) and lines[i][0] == indent and lines[i][1].startswith("- "):
        rest = lines[i][1][2:]
        inner = indent + 2 + len(rest) - len(rest.lstrip(" "))
        rest = rest.lstrip(" ")
        if _KEY.match(rest):  # "- key: value": a mapping whose first line shares the dash's
            sub = [(inner, rest, lines[i][2]), *lines[i + 1 :]]
            value, end = _mapping(sub, 0, inner)
            items.append(value)
            i += end
        else:
            items.append(_scalar(rest))
            i += 1
    if i < len(lines) and lines[i][0] >= indent and not _closes(lines, i, indent):
        raise _Declined
    return items, i


def _closes(lines: list[tuple[int, str, int]], i: int, indent: int) -> bool:
    """True if lines[i] (at indent or less) starts a sibling of the enclosing node, not more of this one."""
    ind, body, _no = lines[i]
    return ind < indent or (ind == indent and not body.startswith("- ") and bool(_KEY.match(body)))


def _mapping(lines: list[tuple[int, str, int]], i: int, indent: int) -> tuple[dict[str, Any], int]:
    out: dict[str, Any] = {}
    while i < len(lines) and lines[i][0] == indent:
        m = _KEY.match(lines[i][1])
        if m is None:
            break
        key, rest = m.group(1), (m.group(2) or "").strip(" ")
        if key in out:
            raise _Declined  # a YAML loader refuses duplicate keys
        i += 1
        if rest:
            if rest.startswith('"') and not _closed_quote(rest):
                out[key], i = _folded_quote(lines, i, rest, indent)
            else:
                out[key] = _scalar(rest)
            continue
        nxt = lines[i] if i < len(lines) else None
        if nxt is None or nxt[0] < indent or (nxt[0] == indent and not nxt[1].startswith("- ")):
            out[key] = None  # "key:" and nothing under it
        elif nxt[0] == indent or _KEY.match(nxt[1]) or nxt[1].startswith("- "):
            out[key], i = _node(lines, i, nxt[0])  # a sequence may sit at its key's indent
        else:  # a plain scalar on the following, deeper lines (yaml-cpp breaks long values so)
            parts = []
            while i < len(lines) and lines[i][0] > indent:
                if lines[i][2] != lines[i - 1][2] + 1:
                    raise _Declined  # a blank line or comment inside the scalar: it would fold differently
                parts.append(lines[i][1])
                i += 1
            out[key] = _scalar(" ".join(parts))
    if i < len(lines) and lines[i][0] > indent:
        raise _Declined
    return out, i


def _closed_quote(text: str) -> bool:
    """True if the double-quoted scalar starting ``text`` also ends on this line."""
    k = 1
    while k < len(text):
        if text[k] == "\\":
            k += 2
            continue
        if text[k] == '"':
            return True
        k += 1
    return False


def _folded_quote(lines: list[tuple[int, str, int]], i: int, first: str, indent: int) -> tuple[str, int]:
    """A double-quoted scalar over several lines: the lines after ``first``, deeper than it, up to the closing quote."""
    parts = [first]
    while not _closed_quote("\n".join(parts)):
        if i >= len(lines) or lines[i][2] != lines[i - 1][2] + 1 or lines[i][0] <= indent:
            raise _Declined  # unclosed, or a blank line or comment inside it: it would fold differently
        parts.append(lines[i][1])
        i += 1
    return _double("\n".join(parts)), i


def _scalar(text: str) -> Any:
    if text in _EMPTY:
        return type(_EMPTY[text])()
    if text.startswith('"'):
        return _double(text)
    if text.startswith("'"):
        if len(text) < 2 or not text.endswith("'") or "'" in text[1:-1].replace("''", ""):
            raise _Declined
        return text[1:-1].replace("''", "'")
    if text in _WORDS:
        return _WORDS[text]
    if _INT.match(text):
        return int(text)
    if _PLAIN.match(text) and text.lower() not in (".inf", ".nan"):
        return text
    raise _Declined


def _double(text: str) -> str:
    """A double-quoted scalar, its quotes included: escapes, and line breaks folded as YAML folds them."""
    if not text.endswith('"') or not _closed_quote(text) or len(text) < 2:
        raise _Declined
    body = text[1:-1]
    out: list[str] = []
    k = 0
    while k < len(body):
        ch = body[k]
        if ch == "\\":
            nxt = body[k + 1 : k + 2]
            if nxt == "\n":  # an escaped line break: nothing, and the next line's indentation dropped
                k += 2
                while k < len(body) and body[k] == " ":
                    k += 1
                continue
            if nxt not in _ESCAPES:
                raise _Declined
            out.append(_ESCAPES[nxt])
            k += 2
        elif ch == '"':
            raise _Declined  # the quote closed before the end: text after a quoted scalar
        elif ch == "\n":  # a line break folds to a space (n breaks to n - 1 newlines); spaces around it go
            while out and out[-1] == " ":
                out.pop()
            breaks = 0
            while k < len(body) and body[k] in "\n ":
                breaks += body[k] == "\n"
                k += 1
            out.append("\n" * (breaks - 1) if breaks > 1 else " ")
        else:
            out.append(ch)
            k += 1
    return "".join(out)
