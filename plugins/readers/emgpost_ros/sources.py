"""What a reader hands over: a :class:`Source` of topics and their raw messages, and the ROS type names.

A reader (``rosbag``, ``mcap``) wraps its file in a Source: topics with types
and counts (:class:`TopicInfo`), and the raw messages of the topics asked for
(:class:`MessageSet`, with a per-message decoder and, for ROS wire formats,
what the numpy fast path needs; :class:`PackedRaws` when a bulk reader holds
them in one buffer). Also the readers' shared error handling, the canonical
type names and which types are poses, and the file sniffing.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, Protocol

from emgpost import lazy
from emgpost.errors import InputError

if TYPE_CHECKING:
    import numpy as np
else:  # on first use: registration (`emgpost plugins`, `emgpost backends`) imports no numpy
    np = lazy.module("numpy")

MAX_LISTED = 25  # topics (or transforms) named in an error message, at most

# Pose types: (stamp path or None, position path, orientation path).
POSE_SPECS: dict[str, tuple[str | None, str, str]] = {
    "geometry_msgs/msg/PoseStamped": ("header.stamp", "pose.position", "pose.orientation"),
    "geometry_msgs/msg/PoseWithCovarianceStamped": ("header.stamp", "pose.pose.position", "pose.pose.orientation"),
    "nav_msgs/msg/Odometry": ("header.stamp", "pose.pose.position", "pose.pose.orientation"),
    "geometry_msgs/msg/TransformStamped": ("header.stamp", "transform.translation", "transform.rotation"),
    "foxglove/msg/PoseInFrame": ("timestamp", "pose.position", "pose.orientation"),
    "geometry_msgs/msg/Pose": (None, "position", "orientation"),
    "geometry_msgs/msg/PoseWithCovariance": (None, "pose.position", "pose.orientation"),
    "geometry_msgs/msg/Transform": (None, "translation", "rotation"),
}
PLANAR_TYPES = frozenset({"turtlesim/msg/Pose", "geometry_msgs/msg/Pose2D"})
TF_TYPES = frozenset({"tf2_msgs/msg/TFMessage", "tf/msg/tfMessage"})
JOINT_TYPES = frozenset({"sensor_msgs/msg/JointState"})
SCALAR_TYPES = frozenset(f"{p}/msg/{k}" for p in ("std_msgs", "emgpost") for k in ("Float32", "Float64"))


def canonical_type(name: str | None) -> str:
    """``pkg/msg/Type`` for ``pkg/Type``, ``pkg/msg/Type`` and ``pkg.Type`` spellings."""
    if not name:
        return ""
    if "/" not in name and "." in name:
        pkg, _, typ = name.rpartition(".")
        return f"{pkg.replace('.', '/')}/msg/{typ}"
    parts = name.split("/")
    if len(parts) == 2:
        return f"{parts[0]}/msg/{parts[1]}"
    return name


def pose_rank(msgtype: str) -> int | None:
    """0 stamped pose, 1 unstamped / planar pose, 2 TF, 3 joint states, None: not a pose type."""
    if msgtype in POSE_SPECS:
        return 0 if POSE_SPECS[msgtype][0] else 1
    if msgtype in PLANAR_TYPES:
        return 1
    if msgtype in TF_TYPES:
        return 2
    if msgtype in JOINT_TYPES:
        return 3
    return None


@dataclass
class TopicInfo:
    """One topic as the file's index describes it."""

    topic: str
    msgtype: str  # canonical pkg/msg/Type ("" when schemaless)
    count: int | None  # messages the index says it has (None: unknown)
    encoding: str  # ros1, cdr, json, protobuf, or what the file says


class PackedRaws(Sequence[bytes]):
    """Message payloads as (start, length) slices of one shared byte buffer.

    A bulk reader fills one buffer per file; making 10⁵ ``bytes`` objects
    only for the numpy fast path to join them again would cost more than the
    read. Indexing gives ``bytes``, so per-message decoders still work.
    """

    def __init__(self, buf: np.ndarray, starts: np.ndarray, lengths: np.ndarray) -> None:
        self.buf = buf  # (m,) uint8
        self.starts = np.asarray(starts, dtype=np.int64)
        self.lengths = np.asarray(lengths, dtype=np.int64)

    def __len__(self) -> int:
        return int(self.starts.size)

    def __getitem__(self, i: Any) -> Any:
        if isinstance(i, slice):
            return [self[k] for k in range(*i.indices(len(self)))]
        a = int(self.starts[i])
        return self.buf[a : a + int(self.lengths[i])].tobytes()

    def __iter__(self) -> Iterator[bytes]:
        buf = self.buf
        for a, n in zip(self.starts.tolist(), self.lengths.tolist(), strict=True):
            yield buf[a : a + n].tobytes()

    def stacked(self) -> np.ndarray | None:
        """(n, length) uint8 copy of the payloads, or None when their lengths differ."""
        n = len(self)
        if n == 0 or np.any(self.lengths != self.lengths[0]):
            return None
        length = int(self.lengths[0])
        if length == 0:
            return np.zeros((n, 0), dtype=np.uint8)
        return np.lib.stride_tricks.sliding_window_view(self.buf, length)[self.starts]


@dataclass
class MessageSet:
    """The messages of one topic in log-time order."""

    topic: str
    msgtype: str
    log_ns: np.ndarray  # (n,) int64
    raws: Sequence[bytes]  # a list, or PackedRaws from a bulk reader
    decode: Callable[[bytes], Any]  # raw -> message object (dataclass, dict, protobuf)
    wire: Literal["ros1", "cdr"] | None = None  # ROS wire format: the fast path may apply
    typestore: Any = None
    typename: str = ""  # the name the typestore knows the type by
    decode_all: Callable[[Sequence[bytes]], list[Any]] | None = None  # batch decoder (JSON), same results as decode


class Source(Protocol):
    """What a reader hands to :func:`build`."""

    path: Path
    label: str  # e.g. "ROS 1 bag", "rosbag2 (sqlite3)", "MCAP (json)"
    notes: list[str]

    def topics(self) -> dict[str, TopicInfo]: ...

    def collect(self, topics: Sequence[str], sort: str = "check") -> dict[str, MessageSet]: ...


def log_times(path: Path, topic: str, values: Sequence[Any]) -> np.ndarray:
    """Recorder times as int64 ns; InputError when the file holds something else (damaged index)."""
    if all(type(v) is int for v in values):
        try:
            return np.array(values, dtype=np.int64).reshape(len(values))
        except OverflowError:
            pass
    bad = next((v for v in values if type(v) is not int or not -(2**63) <= v < 2**63), None)
    raise InputError(f"{path}: topic {topic}: a message has log time {bad!r}, not a time in ns; the file is damaged")


SORTS = ("check", "time", "keep")  # the reader option sort: refuse log times that go backwards, sort them, keep them
SORT_JITTER_S = 0.01  # with sort=check, steps back this small (a recorder's threads) are sorted, with a note


def recorded_order(
    path: Path, topic: str, log: np.ndarray, sort: str, notes: list[str] | None = None
) -> np.ndarray | None:
    """How to take messages whose log times, in the order the file holds them, are ``log``: None as they are,
    else the permutation that sorts them. ``sort=check`` refuses a step back of more than SORT_JITTER_S (an
    InputError naming where and by how much) and sorts smaller ones, noting it in ``notes``; ``sort=time``
    sorts; ``sort=keep`` keeps the order recorded (a later check names a step back in the stamps it uses)."""
    steps = np.diff(log)
    back = np.flatnonzero(steps < 0)
    if not back.size or sort == "keep":
        return None
    order = np.argsort(log, kind="stable")
    if sort == "time":
        return order
    worst = int(-steps[back].min())
    if worst <= SORT_JITTER_S * 1e9:
        if notes is not None:
            notes.append(
                f"topic {topic}: {back.size} message(s) come before the one ahead of them in log time, by at most "
                f"{worst / 1e9:.3g} s; read in log-time order"
            )
        return order
    k = int(back[np.argmax(-steps[back] > SORT_JITTER_S * 1e9)]) + 1
    raise InputError(
        f"{path}: topic {topic}: the log times go backwards at message {k + 1} of {log.size} in the order the file "
        f"holds them (t = {(int(log[k]) - int(log[0])) / 1e9:.6f} s from the first message, "
        f"{(int(log[k - 1]) - int(log[k])) / 1e9:.6g} s before the message ahead of it; {back.size} step(s) back, "
        f"the largest {worst / 1e9:.6g} s); set the reader option sort=time to read the messages in log-time order "
        "(as rosbag play does) or sort=keep to read them in the order recorded"
    )


def failing_decoder(error: InputError) -> Callable[[bytes], Any]:
    """A decoder that raises ``error``: the messages are there, their type cannot be decoded."""

    def decode(raw: bytes) -> Any:
        raise error

    return decode


@contextlib.contextmanager
def library_errors(path: Path, what: str) -> Iterator[None]:
    """Turn any exception of a storage or decoding library into an InputError naming the file."""
    try:
        yield
    except InputError:
        raise
    except Exception as exc:
        reason = f"{type(exc).__name__}: {exc}".strip().rstrip(":")
        if len(reason) > 300:
            reason = reason[:300] + "..."
        raise InputError(f"{path}: {what}: {reason}") from exc


def describe_topics(topics: Mapping[str, TopicInfo], only: Sequence[str] | None = None) -> str:
    names = sorted(only if only is not None else topics)
    items = []
    for name in names[:MAX_LISTED]:
        info = topics[name]
        count = "?" if info.count is None else str(info.count)
        items.append(f"{name} ({info.msgtype or 'no schema'}, {count} msgs)")
    if len(names) > MAX_LISTED:
        items.append(f"... {len(names) - MAX_LISTED} more")
    return ", ".join(items) if items else "none"


MCAP_MAGIC = b"\x89MCAP0\r\n"
ROSBAG1_MAGIC = b"#ROSBAG V2.0\n"


def mcap_profile(path: Path) -> str | None:
    """The header profile of an MCAP file ("" for none), or None if ``path`` is not an MCAP file."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(8 + 1 + 8 + 4 + 256)
    except OSError:
        return None
    if not head.startswith(MCAP_MAGIC):
        return None
    if len(head) < 21 or head[8] != 0x01:
        return ""
    n = int.from_bytes(head[17:21], "little")
    return head[21 : 21 + n].decode("utf-8", "replace")


# The Sources a recording can be opened as, added by the reader modules as they load (the package imports both):
# the MVC recording an input names (mvc=PATH) is opened by whichever takes it, plain MCAP by the mcap reader's,
# anything else by the rosbag reader's (the fallback, whose errors name what it expected).
_OPENERS: list[tuple[Callable[[Path], bool], Callable[[Path], Any]]] = []
_FALLBACK: list[Callable[[Path], Any]] = []


def add_opener(open_: Callable[[Path], Any], can_open: Callable[[Path], bool] | None = None) -> None:
    """Let :func:`open_source` open the recordings ``can_open`` takes with ``open_`` (None: everything else)."""
    if can_open is None:
        _FALLBACK[:] = [open_]
    elif all(o is not open_ for _, o in _OPENERS):
        _OPENERS.append((can_open, open_))


def open_source(path: Path) -> Any:
    """A Source for any recording the ROS readers take (the opener ``build`` hands to ``mvc=PATH``)."""
    path = Path(path)
    for can_open, open_ in _OPENERS:
        if can_open(path):
            return open_(path)
    if not _FALLBACK:
        raise InputError(f"{path}: no ROS reader is loaded to open this recording (import emgpost_ros)")
    return _FALLBACK[0](path)


def connection_map(stored: Sequence[Any], conns: Sequence[Any]) -> dict[int, Any]:
    """rosbag2 storage connection id -> the reader's connection, matched as rosbags' DirectoryReader.messages
    matches them (topic, type, QoS, digest); a stored connection with no match is left out."""
    out: dict[int, Any] = {}
    for x in stored:
        same = (
            y
            for y in conns
            if y.topic == x.topic
            and y.msgtype == x.msgtype
            and y.ext == x.ext
            and (not x.digest or not y.digest or y.digest == x.digest)
        )
        if (conn := next(same, None)) is not None:
            out[x.id] = conn
    return out
