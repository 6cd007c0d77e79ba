"""Is this entry a regular, complete input?  Shared by ``batch`` and ``watch``.

Everything here looks with ``lstat`` and opens with ``O_NOFOLLOW | O_NONBLOCK``:
a FIFO, a device, a socket or a symlink is refused *without being opened*
(opening a FIFO blocks until a writer comes; ``/dev/zero`` never ends; a
symlink may lead to a file the caller must not read).
"""

from __future__ import annotations

import hashlib
import os
import re
import stat
import struct
from pathlib import Path
from typing import Any

from emgpost.errors import InputError, close_names

MCAP_MAGIC = b"\x89MCAP0\r\n"
ROSBAG1_MAGIC = b"#ROSBAG V2.0\n"
_CHUNK = 1 << 20


_KINDS = (
    (stat.S_ISREG, "regular file"),
    (stat.S_ISDIR, "directory"),
    (stat.S_ISLNK, "symlink"),
    (stat.S_ISFIFO, "FIFO (named pipe)"),
    (stat.S_ISCHR, "character device"),
    (stat.S_ISBLK, "block device"),
    (stat.S_ISSOCK, "socket"),
)


def kind_of(mode: int) -> str:
    """A human name for a file type (what a refusal says)."""
    return next((name for test, name in _KINDS if test(mode)), "special file")


def _nearby(path: Path) -> str:
    """`` (did you mean demo_small.csv?)`` for a missing input with a near namesake in its folder."""
    try:
        names = [p.name for p in path.parent.iterdir()] if path.parent.is_dir() else []
    except OSError:
        return ""
    close = close_names(path.name, names, cutoff=0.75)
    return f" (did you mean {path.with_name(close[0])}?)" if close else ""


def check_input(path: Path) -> None:
    """A regular file or a folder (rosbag2), after symlinks; FIFOs, devices and sockets are refused unopened."""
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        raise InputError(f"{path}: no such file or directory{_nearby(path)}") from None
    except OSError as exc:
        raise InputError(f"{path}: cannot be read: {exc.strerror or exc}") from None
    if not (stat.S_ISREG(mode) or stat.S_ISDIR(mode)):
        raise InputError(
            f"{path}: is a {kind_of(mode)}, not a file; emgpost reads regular files and rosbag2 folders "
            "(copy the recording into a file first)"
        )


def within(path: str | os.PathLike[str], root: str | os.PathLike[str]) -> bool:
    """True when the real path of ``path`` is ``root``'s real path or below it."""
    real, top = os.path.realpath(path), os.path.realpath(root)
    return real == top or real.startswith(top.rstrip(os.sep) + os.sep)


def refusal(
    path: Path, root: Path | None = None, *, follow_inside: bool = False, single_link: bool = False
) -> str | None:
    """None when ``path`` may be read; otherwise why it is refused (never mentions what the entry points to).

    A regular file passes; a directory passes when everything in it is a regular file or a
    directory (a rosbag2 folder). A symlink passes only with ``follow_inside`` and when it
    stays inside ``root`` and leads to something that passes. FIFOs, devices and sockets never pass.
    With ``single_link`` (a drop folder) a regular file with more than one hard link is refused too:
    its content lives elsewhere under another name, which whoever dropped it may not be allowed to read.
    """
    try:
        st = os.lstat(path)
    except OSError as exc:
        return f"cannot be examined ({exc.strerror})"
    if stat.S_ISLNK(st.st_mode):
        if not follow_inside or root is None:
            return "a symlink (drop the file itself, not a link to it)"
        if not within(path, root):
            return f"a symlink leading out of {Path(root).name}/ (not followed)"
        try:
            st = os.stat(path)
        except OSError:
            return "a dangling or looping symlink"
        if not (stat.S_ISREG(st.st_mode) or stat.S_ISDIR(st.st_mode)):
            return f"a symlink to a {kind_of(st.st_mode)}, not to a regular file"
        if stat.S_ISDIR(st.st_mode):
            return _tree_refusal(Path(os.path.realpath(path)))
        return None
    if stat.S_ISREG(st.st_mode):
        return _links(st, single_link)
    if stat.S_ISDIR(st.st_mode):
        return _tree_refusal(path, single_link)
    return f"a {kind_of(st.st_mode)}, not a regular file"


def _links(st: os.stat_result, single_link: bool) -> str | None:
    if single_link and st.st_nlink > 1:
        return f"a file with {st.st_nlink} hard links (its content is also elsewhere); copy or move the file in instead"
    return None


def _tree_refusal(d: Path, single_link: bool = False) -> str | None:
    for top, dirs, files in os.walk(d, followlinks=False):
        for n in dirs + files:
            p = os.path.join(top, n)
            try:
                st = os.lstat(p)
            except OSError:
                return f"{os.path.relpath(p, d)} vanished"
            if not (stat.S_ISREG(st.st_mode) or stat.S_ISDIR(st.st_mode)):
                return f"{os.path.relpath(p, d)} is a {kind_of(st.st_mode)}, not a regular file"
            why = _links(st, single_link) if stat.S_ISREG(st.st_mode) else None
            if why:
                return f"{os.path.relpath(p, d)} is {why}"
    return None


def open_regular(path: str | os.PathLike[str]) -> int:
    """A read-only descriptor of a regular file; OSError for a symlink, FIFO, device or socket (never blocks)."""
    fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise OSError(f"{os.fspath(path)}: a {kind_of(st.st_mode)}, not a regular file")
        os.set_blocking(fd, True)
    except BaseException:
        os.close(fd)
        raise
    return fd


def _feed(h: Any, path: str | os.PathLike[str]) -> None:
    fd = open_regular(path)
    try:
        while chunk := os.read(fd, _CHUNK):
            h.update(chunk)
    finally:
        os.close(fd)


def sha256_of(path: Path) -> str:
    """Same digest as ``manifest.sha256_of`` (a file, or a folder's files in sorted order), read without following links."""
    h = hashlib.sha256()
    path = Path(path)
    if stat.S_ISDIR(os.lstat(path).st_mode):
        files: list[Path] = []
        for top, _dirs, names in os.walk(path, followlinks=False):
            files.extend(Path(top) / n for n in names)
        for f in sorted(files):
            h.update(str(f.relative_to(path)).encode() + b"\0")
            _feed(h, f)
    else:
        _feed(h, path)
    return h.hexdigest()


def _tail(fd: int, size: int, n: int) -> bytes:
    return os.pread(fd, n, max(0, size - n))


def incomplete(path: Path) -> str | None:
    """None when the input is structurally whole; otherwise what is still missing.

    A CSV ends in a newline; a ROS 1 bag has its index (non-zero ``index_pos`` in the bag
    header); an MCAP file ends with the footer magic; a rosbag2 folder has ``metadata.yaml``
    and every storage file it lists. Other kinds are taken as they are.
    """
    try:
        if stat.S_ISDIR(os.lstat(path).st_mode):
            return _rosbag2_incomplete(path)
        suffix = path.suffix.lower()
        if suffix not in (".csv", ".bag", ".mcap"):
            return None
        fd = open_regular(path)
        try:
            size = os.fstat(fd).st_size
            if size == 0:
                return "empty"
            if suffix == ".csv":
                return None if _tail(fd, size, 1) == b"\n" else "no final newline yet (still being written?)"
            if suffix == ".mcap":
                if os.pread(fd, len(MCAP_MAGIC), 0) != MCAP_MAGIC:
                    return None  # not MCAP at all: the reader says what it is
                return (
                    None
                    if _tail(fd, size, len(MCAP_MAGIC)) == MCAP_MAGIC and size > 2 * len(MCAP_MAGIC)
                    else "no MCAP footer magic at the end yet"
                )
            return _rosbag1_incomplete(os.pread(fd, 4096, 0))
        finally:
            os.close(fd)
    except OSError as exc:
        return f"cannot be read ({exc.strerror or exc})"


def _rosbag1_incomplete(head: bytes) -> str | None:
    if not head.startswith(ROSBAG1_MAGIC):
        return None  # not a ROS 1 bag v2.0: the reader says what it is
    pos = len(ROSBAG1_MAGIC)
    if len(head) < pos + 4:
        return "bag header not written yet"
    (hlen,) = struct.unpack_from("<I", head, pos)
    header = head[pos + 4 : pos + 4 + hlen]
    if len(header) < hlen:
        return "bag header not written yet"
    i = 0
    while i + 4 <= len(header):
        (flen,) = struct.unpack_from("<I", header, i)
        field = header[i + 4 : i + 4 + flen]
        i += 4 + flen
        name, eq, value = field.partition(b"=")
        if eq and name == b"index_pos" and len(value) == 8:
            return None if struct.unpack("<Q", value)[0] != 0 else "bag index not written yet (index_pos is 0)"
    return "bag header has no index_pos"


def _rosbag2_incomplete(d: Path) -> str | None:
    meta = d / "metadata.yaml"
    try:
        text = meta.read_text(encoding="utf-8", errors="replace") if stat.S_ISREG(os.lstat(meta).st_mode) else None
    except OSError:
        text = None
    if text is None:
        return "no metadata.yaml yet"
    m = re.search(r"^\s*relative_file_paths:\s*\n((?:\s*-\s*.+\n?)+)", text, re.MULTILINE)
    if not m:
        return None
    for line in m.group(1).splitlines():
        name = line.strip().lstrip("-").strip().strip("'\"")
        if name and not (d / name).is_file():
            return f"storage file {name} listed in metadata.yaml is missing"
    return None
