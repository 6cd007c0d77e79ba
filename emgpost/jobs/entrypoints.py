"""One entry-point group, and a distribution's version, read from the metadata folders on ``sys.path``.

What ``importlib.metadata.entry_points(group=...)`` and ``importlib.metadata.version`` return, in the same
order and with the same first-on-``sys.path``-wins rule, without importing ``importlib.metadata``: its
import (email, zipfile, csv, socket, ...) and its scan of every distribution's metadata cost 15-25 ms of
each start-up, as much as the rest of ``emgpost --help``. Only plain folders are read here
(``*.dist-info`` and ``*.egg-info`` in the directories of ``sys.path``); where ``importlib.metadata``
would look elsewhere as well (a zip file or an ``.egg`` on ``sys.path``, a finder on ``sys.meta_path``
with distributions of its own, a folder name it would normalise differently), it answers instead.
"""

from __future__ import annotations

import importlib
import os
import re
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

SUFFIXES = (".dist-info", ".egg-info")


class _Elsewhere(Exception):
    """This environment has distributions this module does not read: ask importlib.metadata."""


@dataclass(frozen=True, slots=True)
class Dist:
    """An installed distribution's metadata folder (the part of ``importlib.metadata.PathDistribution`` used here)."""

    _path: str

    def read_text(self, filename: str) -> str | None:
        """The text of one metadata file, None if it cannot be read (as ``PathDistribution.read_text``)."""
        try:
            with open(os.path.join(self._path, filename), encoding="utf-8") as fh:
                return fh.read()
        except (OSError, UnicodeDecodeError):
            return None

    @property
    def metadata(self) -> Any:
        """The whole parse, by importlib.metadata (only where the header lines do not name and version it)."""
        import importlib.metadata as md

        return md.PathDistribution(_as_path(self._path)).metadata


@dataclass(frozen=True, slots=True)
class EntryPoint:
    """One entry point (``importlib.metadata.EntryPoint``'s fields and ``load``)."""

    name: str
    value: str
    group: str
    dist: Dist | None = None

    def load(self) -> Any:
        """Import the module the value names and return it, or the attribute after its colon."""
        module, _, attr = self.value.partition(":")
        obj: Any = importlib.import_module(module.strip())
        for part in attr.strip().split(".") if attr.strip() else ():
            obj = getattr(obj, part)
        return obj


def _as_path(path: str) -> Any:
    import pathlib

    return pathlib.Path(path)


def normalize(name: str) -> str:
    """A distribution name as importlib.metadata compares them (``Prepared.normalize``)."""
    return re.sub(r"[-_.]+", "-", name).lower().replace("-", "_")


def _folders(entry: str) -> Iterator[tuple[str, str]]:
    """(normalised name, path) of each metadata folder in one ``sys.path`` entry, in importlib.metadata's order."""
    root = entry or "."
    try:
        children = os.listdir(root)
    except OSError:
        if os.path.isfile(root):  # a zip on sys.path
            raise _Elsewhere(root) from None
        return
    if os.path.basename(entry).lower().endswith(".egg"):
        raise _Elsewhere(entry)
    found: dict[str, list[str]] = {}  # grouped by name in first-seen order, as importlib.metadata's Lookup does
    for child in children:
        low = child.lower()
        if not low.endswith(SUFFIXES):
            continue
        if not child.endswith(SUFFIXES):  # named from its metadata by importlib.metadata, not from its folder
            raise _Elsewhere(child)
        found.setdefault(normalize(low.rpartition(".")[0].partition("-")[0]), []).append(os.path.join(entry, child))
    for name, paths in found.items():
        for path in paths:
            yield name, path


def _check_finders() -> None:
    from importlib.machinery import PathFinder

    for finder in sys.meta_path:
        if finder is not PathFinder and callable(getattr(finder, "find_distributions", None)):
            raise _Elsewhere(repr(finder))


def distributions() -> Iterator[tuple[str, Dist]]:
    """(normalised name, distribution) of every installed distribution, the first of each name only."""
    _check_finders()
    found, stop = _walk()
    yield from found
    if stop is not None:  # where the walk met what importlib.metadata reads and this module does not
        raise _Elsewhere(*stop.args)


_WALKS: dict[tuple[tuple[str, int | None], ...], tuple[list[tuple[str, Dist]], _Elsewhere | None]] = {}


def _walk() -> tuple[list[tuple[str, Dist]], _Elsewhere | None]:
    """The metadata folders of ``sys.path`` in order, the first of each name, and the error that ended the walk early.

    Walked once while ``sys.path`` and its directories are unchanged (each directory's path and modification
    time: installing or removing a distribution changes them): the plugin host's entry points and the
    manifest's versions (emgpost's and each dependency's) each read the same listing, 1-2 ms a walk.
    """
    entries = [e for e in sys.path if isinstance(e, str)]
    key = tuple((os.path.abspath(e or "."), _mtime(e or ".")) for e in entries)
    walked = _WALKS.get(key)
    if walked is None:
        found: list[tuple[str, Dist]] = []
        seen: set[str] = set()
        stop = None
        try:
            for entry in entries:
                for name, path in _folders(entry):
                    if name not in seen:
                        seen.add(name)
                        found.append((name, Dist(path)))
        except _Elsewhere as exc:
            stop = exc
        walked = (found, stop)
        _WALKS.clear()  # the latest listing only
        _WALKS[key] = walked
    return walked


def _mtime(path: str) -> int | None:
    try:
        return os.stat(path).st_mtime_ns
    except OSError:
        return None


def _parse(text: str, group: str, dist: Dist) -> Iterator[EntryPoint]:
    """The entry points of ``group`` in an ``entry_points.txt`` (importlib.metadata's ``Sectioned`` reading)."""
    section = None
    for raw in text.splitlines():
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        if line.startswith("[") and line.endswith("]"):
            section = line.strip("[]")
            continue
        if section == group and section is not None:
            name, _, value = line.partition("=")
            yield EntryPoint(name=name.strip(), value=value.strip(), group=group, dist=dist)


def select(group: str) -> list[Any]:
    """The entry points of ``group`` as ``importlib.metadata.entry_points(group=group)`` lists them."""
    try:
        found: list[Any] = []
        for _name, dist in list(distributions()):
            text = dist.read_text("entry_points.txt")
            if text:
                found.extend(_parse(text, group, dist))
        return found
    except _Elsewhere:
        import importlib.metadata as md

        return list(md.entry_points(group=group))


def version(name: str) -> str:
    """``importlib.metadata.version(name)``: the Version of the first distribution of that name on sys.path."""
    try:
        want = normalize(name)
        dist = next((d for n, d in distributions() if n == want), None)
        text = dist.read_text("METADATA") or dist.read_text("PKG-INFO") if dist is not None else None
        for line in (text or "").splitlines():
            if not line.strip():
                break
            key, sep, value = line.partition(":")
            if sep and key == "Version" and not line[0].isspace():
                return value.strip()
    except _Elsewhere:
        pass
    import importlib.metadata as md  # not found here, or not from the header: its answer, or its error

    return md.version(name)
