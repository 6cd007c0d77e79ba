"""rosbag reader: ROS 1 ``.bag``, rosbag2 directories and bare ``.db3`` / ``.mcap`` ROS 2 files.

Reads with rosbags (Ternaris) at the storage level (``rosbags.rosbag1`` /
``rosbags.rosbag2`` readers, as ``AnyReader`` does; an uncompressed rosbag2
bag or file in MCAP storage is opened by :mod:`emgpost_ros.bag2` into the same
objects without importing ``rosbags.rosbag2``, and reopened with rosbags if the
bulk read declines it), but parses message
definitions only for the topics it needs, one typestore per connection, so
one unparseable definition elsewhere in the bag (rosbag2 service events)
does not stop the read. Type definitions come from the file; a bag without
any (old sqlite3 schema) falls back to rosbags' bundled ROS 2 Humble / ROS 1
Noetic types for standard messages.

Checks the messages it got against the counts the bag's index or
``metadata.yaml`` declares: rosbag2 matches storage connections to metadata
topics by QoS too, and when they differ it silently yields nothing; the reader
then opens the storage files directly. Topic/field selection and the options
are described in :mod:`emgpost_ros.options`.
"""

from __future__ import annotations

import contextlib
import functools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from emgpost import hookimpl, lazy
from emgpost.errors import InputError
from emgpost.types import Demonstration, ReaderCapabilities
from emgpost_ros import lazydefs, sources
from emgpost_ros.sources import (
    MessageSet,
    PackedRaws,
    TopicInfo,
    canonical_type,
    failing_decoder,
    library_errors,
    log_times,
    mcap_profile,
)

if TYPE_CHECKING:
    from collections.abc import Callable

    import numpy as np

    from emgpost import events
    from emgpost.contracts import Reader
    from emgpost_ros import chunks
else:  # what a read uses (progress reports, the chunk checks): registering the reader needs no more than the class
    np = lazy.module("numpy")
    chunks = lazy.module("emgpost_ros.chunks")
    events = lazy.module("emgpost.events")

STORAGE_SUFFIXES = (".db3", ".mcap")
FAST_READ = True  # emgpost_ros.bulk for MCAP storage; tests switch it off to compare with rosbags' iterator


@functools.cache
def _bundled(ros2: bool) -> Any:
    from rosbags.typesys import Stores, get_typestore

    return lazydefs.install(get_typestore(Stores.ROS2_HUMBLE if ros2 else Stores.ROS1_NOETIC))


@functools.lru_cache(maxsize=64)
def _typestore(msg: bool, data: str, typename: str) -> Any:
    """A typestore of one stored definition; shared by the topics (and files) that carry the same text.

    rosbags generates a deserialiser per typestore on its first message (5-8 ms a type), so the EMG and
    the MVC topic of one type, and the files of a batch, share one. Nothing registers into it later.
    """
    from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore

    if msg:
        types = get_types_from_msg(data, typename)
    else:
        types = {}
        sep = "=" * 80 + "\n"
        parts = data.split(sep)[1:] if data.startswith(f"{sep}IDL: ") else [data]
        for part in parts:
            idl = part.split("\n", 1)[1] if part.startswith("IDL: ") else part
            types.update(get_types_from_idl(idl))
    ts = get_typestore(Stores.EMPTY)
    ts.register(types)
    return lazydefs.install(ts)  # only the deserialiser compiled, not all thirteen functions a type


def _light(mode: str, paths: Sequence[Path]) -> list[Any] | None:
    """rosbag2 MCAP storage opened by emgpost_ros.bag2, without importing rosbags.rosbag2; None: use rosbags."""
    from emgpost_ros import bag2

    readers: list[Any] = []
    for p in paths:
        r = bag2.open_dir(p) if mode == "dir" else bag2.open_file(p) if p.suffix == ".mcap" else None
        if r is None:
            for done in readers:
                done.close()
            return None
        readers.append(r)
    return readers


def _storage_files(folder: Path) -> list[Path]:
    return sorted(p for p in folder.iterdir() if p.is_file() and p.suffix in STORAGE_SUFFIXES)


class RosbagSource:
    """A ROS 1 bag, a rosbag2 directory, or bare rosbag2 storage files."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.notes: list[str] = []
        self._decoders: dict[int, tuple[Any, Any, str]] = {}
        if not path.exists():
            raise InputError(f"{path}: no such file or directory")
        if path.is_dir():
            if (path / "metadata.yaml").is_file():
                self.mode, self.label = "dir", "rosbag2 bag"
            elif files := _storage_files(path):
                self.mode, self.label = "files", "rosbag2 storage files"
                self.notes.append(
                    f"{path} has no metadata.yaml; read its storage files {', '.join(f.name for f in files)} directly"
                )
            else:
                raise InputError(
                    f"{path}: directory is not a rosbag2 bag (no metadata.yaml and no .db3 or .mcap files in it)"
                )
        elif path.suffix == ".bag":
            self.mode, self.label = "ros1", "ROS 1 bag"
        elif path.suffix in STORAGE_SUFFIXES:
            self.mode, self.label = "file", f"rosbag2 {path.suffix[1:]} file"
            if path.suffix == ".mcap":
                profile = mcap_profile(path)
                if profile is None:
                    raise InputError(f"{path}: not an MCAP file (the MCAP magic bytes are missing)")
                if profile not in ("ros2", ""):
                    raise InputError(
                        f"{path}: MCAP file with profile {profile!r}, not a ROS 2 bag; read it with --reader mcap"
                    )
        else:
            raise InputError(
                f"{path}: not a ROS bag (expected a .bag file, a rosbag2 directory, or a .db3 / .mcap file)"
            )
        self.readers: list[Any] = []
        self._open()

    # -- opening --------------------------------------------------------------------

    def _make(self, paths: Sequence[Path], light: bool = True) -> list[Any]:
        reader: type[Any]
        if self.mode != "ros1" and light and (fast := _light(self.mode, paths)) is not None:
            return fast
        if self.mode == "ros1":  # each rosbags reader module costs ~20 ms to import: only the one needed
            from rosbags.rosbag1 import Reader as reader
        else:
            from rosbags.rosbag2 import Reader as reader

        readers = [reader(p) for p in paths]
        opened = []
        try:
            for r in readers:
                r.open()
                opened.append(r)
        except BaseException:
            for r in opened:
                r.close()
            raise
        return readers

    def _heavy(self) -> None:
        """The bag reopened with rosbags' readers, which have the message iterator the light ones lack."""
        paths = [r.path for r in self.readers]
        self.close()
        self.readers = self._make(paths, light=False)

    def _open(self) -> None:
        what = f"cannot open the {self.label}"
        # What rosbags decompresses when it opens a rosbag2 bag: compressed storage files, MCAP files it scans
        if self.mode == "dir":
            chunks.check_compressed_files(self.path)
        if self.mode != "ros1":
            for file in [self.path] if self.mode == "file" else _storage_files(self.path):
                if file.suffix == ".mcap":
                    chunks.check_mcap_scan(self.path, file)
        if self.mode == "files":
            with library_errors(self.path, what):
                self.readers = self._make(_storage_files(self.path))
            return
        try:
            with library_errors(self.path, what):
                self.readers = self._make([self.path])
        except InputError as exc:
            if self.mode == "ros1" and "not indexed" in str(exc).lower():
                raise InputError(
                    f"{self.path}: the ROS 1 bag has no index (was the recording cut off?); "
                    f"run `rosbag reindex` on a copy, then read that"
                ) from exc
            if self.mode == "dir" and (files := _storage_files(self.path)):
                first = str(exc).removeprefix(f"{self.path}: ")
                with library_errors(self.path, f"{first}; opening its storage files directly failed too"):
                    self.readers = self._make(files)
                self.mode = "files"
                self.notes.append(f"{first}; read the storage files directly")
                return
            raise

    def close(self) -> None:
        for r in self.readers:
            with contextlib.suppress(Exception):  # closing a broken file must not hide the real error
                r.close()
        self.readers = []

    def __enter__(self) -> RosbagSource:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- inventory ------------------------------------------------------------------

    def topics(self) -> dict[str, TopicInfo]:
        out: dict[str, TopicInfo] = {}
        with library_errors(self.path, f"cannot list the topics of the {self.label}"):
            for r in self.readers:
                for c in r.connections:
                    enc = "ros1" if self.mode == "ros1" else str(getattr(c.ext, "serialization_format", "cdr"))
                    info = out.get(c.topic)
                    if info is None:
                        out[c.topic] = TopicInfo(c.topic, canonical_type(c.msgtype), int(c.msgcount), enc)
                    else:
                        info.count = (info.count or 0) + int(c.msgcount)
        return out

    # -- messages -------------------------------------------------------------------

    def _gather(
        self, readers: Sequence[Any], topics: Sequence[str], sort: str = "check"
    ) -> tuple[dict[str, _Messages], dict[str, int]]:
        expected = dict.fromkeys(topics, 0)
        with library_errors(self.path, f"cannot read the messages of the {self.label}"):
            for r in readers:
                for c in r.connections:
                    if c.topic in expected:
                        expected[c.topic] += int(c.msgcount)
            if FAST_READ and self.mode != "ros1":
                from emgpost_ros import bulk

                packed = bulk.collect(readers, topics, self.path, sort, self.notes)
                if packed is not None:
                    return {t: _Messages(*packed[t]) for t in topics}, expected
            if readers is self.readers and self.mode != "ros1" and not all(hasattr(r, "messages") for r in readers):
                self._heavy()  # light readers (emgpost_ros.bag2) have no iterator
                readers = self.readers
            got: dict[str, list[Any]] = {t: [] for t in topics}
            for r in readers:
                self._read_one(r, got, sort, sum(expected.values()))
        return {t: _Messages.of(self.path, t, items) for t, items in got.items()}, expected

    def _read_one(self, r: Any, got: dict[str, list[Any]], sort: str, total: int | None = None) -> None:
        """The messages of one reader on the topics of ``got``, appended there as (log time, raw, connection);
        how many of the ``total`` the index lists are read so far is reported every 4096 (emgpost.events)."""
        conns = [c for c in r.connections if c.topic in got]
        if not conns:
            return
        # rosbags' iterator, with what it decompresses checked or bounded first (emgpost_ros.chunks);
        # a ROS 1 bag's recording order comes from its index, before anything is decompressed
        ranks: dict[str, Any] = {}
        if self.mode == "ros1":
            for t in got:
                ranks[t] = chunks.ros1_order(self.path, r, [c for c in conns if c.topic == t], sort, self.notes)
            chunks.bound_ros1(self.path, r, conns)
            messages = r.messages(connections=conns)
        elif getattr(getattr(r.storage, "metadata", None), "compression_mode", None) == "message":
            messages = chunks.compressed_messages(self.path, r, conns)
        else:
            chunks.check_mcap2(self.path, r, conns)
            messages = r.messages(connections=conns)
        done = sum(len(v) for v in got.values())
        for conn, t, raw in messages:
            got[conn.topic].append((t, raw, conn))
            done += 1
            if not done & 4095:
                events.report(done, total, "messages")
        events.report(done, total, "messages")
        for topic, rank in ranks.items():  # sort=keep: the order recorded
            if rank is not None and len(rank) == len(got[topic]):
                got[topic] = [got[topic][k] for k in rank]

    def collect(self, topics: Sequence[str], sort: str = "check") -> dict[str, MessageSet]:
        got, expected = self._gather(self.readers, topics, sort)
        short = {t: (got[t].n, expected[t]) for t in topics if got[t].n < expected[t]}
        if short and self.mode == "dir" and (files := _storage_files(self.path)):
            readers = []
            with library_errors(self.path, "cannot open the storage files directly"):
                readers = self._make(files, light=False)
            try:
                got2, _ = self._gather(readers, topics, sort)
            finally:
                for r in readers:
                    r.close()
            if all(got2[t].n >= expected[t] for t in topics):
                desc = ", ".join(f"{t}: {a} of {b}" for t, (a, b) in short.items())
                self.notes.append(
                    f"metadata.yaml yielded only ({desc}) messages (its QoS or connections differ from the "
                    f"storage files'); read the storage files {', '.join(f.name for f in files)} directly"
                )
                got, short = got2, {}
        if short:
            desc = ", ".join(f"{t}: {a} of {b}" for t, (a, b) in short.items())
            raise InputError(
                f"{self.path}: the {self.label} index lists more messages than could be read ({desc}); "
                f"the file is truncated or damaged"
            )
        return {t: self._message_set(t, got[t], sort) for t in topics}

    def _message_set(self, topic: str, got: _Messages, sort: str = "check") -> MessageSet:
        if not got.n:
            conns = [c for r in self.readers for c in r.connections if c.topic == topic]
            mt = canonical_type(conns[0].msgtype) if conns else ""
            return MessageSet(topic, mt, np.zeros(0, dtype=np.int64), [], lambda raw: None)
        log, raws, conn_of = got.log, got.raws, got.conn_of
        if sort != "keep" and np.any(np.diff(log) < 0):  # several storage files: merge by time, stable
            order = np.argsort(log, kind="stable")
            log, conn_of = log[order], conn_of[order]
            raws = (
                PackedRaws(raws.buf, raws.starts[order], raws.lengths[order])
                if isinstance(raws, PackedRaws)
                else [raws[k] for k in order]
            )
        # Connections in the order their first message comes, as the per-message path met them.
        _u, first = np.unique(conn_of, return_index=True)
        by_id = {id(c): c for c in (got.conns[int(conn_of[k])] for k in np.sort(first))}
        defs = {(canonical_type(c.msgtype), c.msgdef.data) for c in by_id.values()}
        if len(defs) > 1:
            raise InputError(
                f"{self.path}: topic {topic} mixes {len(defs)} message types/definitions across connections "
                f"({', '.join(sorted({d[0] for d in defs}))}); emgpost reads one type per topic"
            )
        conn = next(iter(by_id.values()))
        try:
            ts, deser, typename = self._decoder(topic, conn)
        except InputError as exc:  # the messages are there; decoding them fails when (if) they are needed
            return MessageSet(topic, canonical_type(conn.msgtype), log, raws, failing_decoder(exc))
        return MessageSet(
            topic,
            canonical_type(conn.msgtype),
            log,
            raws,
            lambda raw: deser(raw, typename),
            "ros1" if self.mode == "ros1" else "cdr",
            ts,
            typename,
        )

    def _decoder(self, topic: str, conn: Any) -> tuple[Any, Any, str]:
        from rosbags.interfaces import MessageDefinitionFormat

        ros2 = self.mode != "ros1"
        typename = canonical_type(conn.msgtype)
        if ros2 and str(getattr(conn.ext, "serialization_format", "cdr")) != "cdr":
            raise InputError(
                f"{self.path}: topic {topic}: serialization format "
                f"{conn.ext.serialization_format!r} is not CDR; emgpost reads CDR only"
            )
        fmt, data = conn.msgdef.format, conn.msgdef.data
        if fmt == MessageDefinitionFormat.NONE or not (data or "").strip():
            ts = _bundled(ros2)
            if typename not in ts.fielddefs:
                raise InputError(
                    f"{self.path}: topic {topic}: type {typename} has no definition in the file and is not a "
                    f"standard ROS type emgpost knows; re-record with a rosbag2 that stores definitions"
                )
            self.notes.append(
                f"topic {topic}: no type definition in the file; used the standard "
                f"{'ROS 2 Humble' if ros2 else 'ROS 1 Noetic'} definition of {typename}"
            )
        else:
            with library_errors(self.path, f"topic {topic}: cannot parse the definition of {typename}"):
                ts = _typestore(fmt == MessageDefinitionFormat.MSG, data, typename)
            if typename not in ts.fielddefs:
                raise InputError(
                    f"{self.path}: topic {topic}: the definition stored in the file does not define {typename}"
                )
        return ts, (ts.deserialize_ros1 if not ros2 else ts.deserialize_cdr), typename


@dataclass
class _Messages:
    """One topic's messages as read: log times, payloads, and which connection each came on."""

    log: np.ndarray  # (n,) int64 ns
    raws: Sequence[bytes]  # list or PackedRaws
    conn_of: np.ndarray  # (n,) index into conns
    conns: list[Any]

    @property
    def n(self) -> int:
        return len(self.raws)

    @classmethod
    def of(cls, path: Path, topic: str, items: list[Any]) -> _Messages:
        """From rosbags' (log time, raw, connection) tuples."""
        log = log_times(path, topic, [i[0] for i in items])
        where: dict[int, int] = {}
        conns: list[Any] = []
        conn_of = np.empty(len(items), dtype=np.int64)
        for k, i in enumerate(items):
            j = where.get(id(i[2]))
            if j is None:
                j = where[id(i[2])] = len(conns)
                conns.append(i[2])
            conn_of[k] = j
        return cls(log, [i[1] for i in items], conn_of, conns)


class RosbagReader:
    """Reads ROS 1 bags and ROS 2 bags (sqlite3 or MCAP storage) with rosbags."""

    name = "rosbag"
    capabilities = ReaderCapabilities(
        suffixes=(".bag", ".db3", ".mcap"),
        directories=True,
        reports=("bytes", "messages"),
        description="ROS 1 .bag (any compression), rosbag2 directories and bare .db3/.mcap (profile ros2) files; "
        "pose from PoseStamped/Pose/TransformStamped/TF/Odometry/JointState/turtlesim Pose, "
        "sigma and sEMG from their topics (options: pose_topic, sigma_topic, emg_topic, ...)",
    )

    def can_read(self, path: Path) -> bool:
        """True for .bag / .db3 files, ROS 2 MCAP files and rosbag2 directories."""
        try:
            if path.is_dir():
                return (path / "metadata.yaml").is_file() or bool(_storage_files(path))
            if not path.is_file():
                return False
            if path.suffix == ".mcap":
                return mcap_profile(path) == "ros2"
            return path.suffix in (".bag", ".db3")
        except OSError:
            return False

    def read(self, path: Path, options: Mapping[str, Any]) -> Demonstration:
        """Read the demonstration; every failure is an InputError naming the file and the reason."""
        path = Path(path)
        from emgpost_ros.recording import build  # the message semantics: with the read, not at plugin load

        with RosbagSource(path) as source:
            return build(source, options, self.name, sources.open_source)


sources.add_opener(RosbagSource)


@hookimpl
def register_readers(register: Callable[[Reader], None]) -> None:
    """Register the rosbag reader."""
    register(RosbagReader())


def survey(path: Path) -> dict[str, Any]:
    """Per topic: declared / read / decoded message counts and the first error (see ``emgpost_ros.recording.survey``)."""
    from emgpost_ros.recording import survey as _survey

    with RosbagSource(Path(path)) as source:
        return _survey(source)
