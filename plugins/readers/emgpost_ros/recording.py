"""From the messages of a recording to a ``Demonstration``; shared by the rosbag and mcap readers.

A reader wraps its file in a :class:`Source` (topics with types and counts;
the raw messages of the topics asked for, with a per-message decoder and,
for ROS wire formats, what the numpy fast path needs). :func:`build`
selects the topics (``options`` or automatic), turns messages into columns
(:class:`Columns`: numpy fast path when the layout is fixed, checked against
the per-message decoder; per-message otherwise), and assembles the pose,
stiffness and EMG streams on one time base.

Options (all optional; CLI ``--reader-option KEY=VALUE``):

``pose_topic``
    Topic with the pose: ``geometry_msgs/PoseStamped``, ``Pose``,
    ``PoseWithCovarianceStamped``, ``TransformStamped``, ``nav_msgs/Odometry``,
    ``foxglove.PoseInFrame``, TF (``tf2_msgs/TFMessage``), planar
    ``turtlesim/Pose`` / ``geometry_msgs/Pose2D`` (2 axes x, y) or
    ``sensor_msgs/JointState`` (joint demonstration). Automatic: the single
    topic of the best-ranked kind (stamped poses, then unstamped poses, then
    TF, then joint states).
``pose_field``
    For a custom type: dotted path to a Pose / Transform / JointState-like
    sub-message (e.g. ``joint_states``).
``tf_child_frame``, ``tf_parent_frame``
    Which transform of a TF topic is the pose (automatic when only one).
``joints``
    Joint names to keep, comma-separated, in this order (JointState).
``time_source``
    ``header`` (default where the type has a stamp that is set) or ``log``
    (the recorder's receive time). Binds the pose; sigma and EMG follow it
    where their type has a stamp and use the log time where it has none.
``emg_time_source``
    ``header`` or ``log`` for the EMG (and MVC) alone, strictly.
``sigma_topic``, ``sigma_field``
    Stiffness index in [0, 1]; resampled linearly onto the pose times.
    Automatic: the single topic whose name contains ``sigma`` or
    ``stiffness``. ``none`` disables. σ is *unknown* (the tolerance there is
    the tightest, ρ_min; the manifest's ``stiffness.unknown_intervals`` say
    where and why) at pose samples before the first or after the last σ
    message, inside gaps of the σ topic longer than ``sigma_bridge``, and
    where a σ message it is made from is NaN or outside [0, 1]. Nothing is
    held at an end value, interpolated over a long gap or clipped.
``sigma_bridge``
    Seconds (default 0.1, :data:`emgpost.sigma.SIGMA_BRIDGE_S`): the
    longest gap between two σ messages that is interpolated over.
``constant_sigma``
    A float in [0, 1] used at every pose sample (e.g. for a recording
    without sEMG); overrides any sigma topic.
``emg_topic``, ``emg_field``, ``emg_channels``, ``emg_samples_per_message``,
``emg_rate``, ``emg_layout`` (``interleaved`` | ``channel-major``),
``emg_stamp`` (``first`` | ``last`` sample of a batch), ``emg_scale`` (to mV)
    Raw sEMG. Automatic: the single topic whose name contains ``emg`` and not
    ``mvc``/``calib``/``sigma``/``stiffness``; ``none`` disables.
``mvc_topic``
    The MVC calibration recording, same fields as EMG (automatic: the single
    topic whose name contains ``mvc``).
``mvc``
    A separate file with the MVC calibration (path, relative to the
    recording's folder): an EMG CSV (``t,emg0,..``) or a bag / MCAP file whose
    ``mvc_topic`` (or single MVC / EMG topic) holds it.
``frame_id``
    The frame the pose is in, for exporters that write one (``ros2-mcap``):
    default the pose's own ``header.frame_id`` (``frame_id`` of a Foxglove
    pose, the parent frame of a TF), recorded as ``meta["frame_id"]``.

The demonstration's ``meta["t0_ns"]`` is the first pose stamp (ns, on the
clock ``time_source`` chose): t = 0 there.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Protocol

import numpy as np

from emgpost.companions import FILE_OPTIONS, input_folder, inside_input_folder, option_file, read_emg_file
from emgpost.errors import InputError
from emgpost.sigma import SIGMA_BRIDGE_S, reader_meta, sigma_on_pose_clock
from emgpost.types import Demonstration, EmgStream

from emgpost_ros.msglayout import fixed_columns

MIN_SAMPLES = 4  # same as the CSV reader: a cubic B-spline needs N + 1 <= n + 1 samples
NONE_VALUES = ("", "none", "off", "false")
MAX_LISTED = 25
FAST_PATH = True  # the numpy decoder of fixed-layout topics; tests and the benchmark switch it off to compare

OPTION_KEYS = frozenset({
    "pose_topic", "pose_field", "tf_child_frame", "tf_parent_frame", "joints", "time_source",
    "sigma_topic", "sigma_field", "constant_sigma", "sigma_bridge",
    "emg_topic", "emg_field", "emg_channels", "emg_samples_per_message", "emg_rate", "emg_layout",
    "emg_stamp", "emg_scale", "emg_time_source", "mvc_topic", "mvc", "frame_id",
})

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
STAMP_PARTS = (("sec", "nanosec"), ("secs", "nsecs"), ("sec", "nsec"), ("seconds", "nanos"))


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


# --------------------------------------------------------------------------- sources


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
        return self.buf[a:a + int(self.lengths[i])].tobytes()

    def __iter__(self) -> Iterator[bytes]:
        buf = self.buf
        for a, n in zip(self.starts.tolist(), self.lengths.tolist(), strict=True):
            yield buf[a:a + n].tobytes()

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
    decode_all: Callable[[list[bytes]], list[Any]] | None = None  # batch decoder (JSON), same results as decode


class Source(Protocol):
    """What a reader hands to :func:`build`."""

    path: Path
    label: str  # e.g. "ROS 1 bag", "rosbag2 (sqlite3)", "MCAP (json)"
    notes: list[str]

    def topics(self) -> dict[str, TopicInfo]: ...

    def collect(self, topics: Sequence[str]) -> dict[str, MessageSet]: ...


def log_times(path: Path, topic: str, values: Sequence[Any]) -> np.ndarray:
    """Recorder times as int64 ns; InputError when the file holds something else (damaged index)."""
    if all(type(v) is int for v in values):
        try:
            return np.array(values, dtype=np.int64).reshape(len(values))
        except OverflowError:
            pass
    bad = next((v for v in values if type(v) is not int or not -(2**63) <= v < 2**63), None)
    raise InputError(f"{path}: topic {topic}: a message has log time {bad!r}, not a time in ns; the file is damaged")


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
    except Exception as exc:  # noqa: BLE001 - third-party parsers of untrusted bytes raise anything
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


# --------------------------------------------------------------------------- columns


def resolve(obj: Any, path: str) -> Any:
    """Follow a dotted path through dataclasses, dicts and protobuf messages."""
    for part in path.split("."):
        if isinstance(obj, Mapping):
            obj = obj[part]
        elif isinstance(obj, (list, tuple)) and part.isdigit():
            obj = obj[int(part)]
        else:
            obj = getattr(obj, part)
    return obj


def children(obj: Any) -> list[tuple[str, Any]] | None:
    """Named fields of a message object, or None for a leaf."""
    if isinstance(obj, Mapping):
        return [(str(k), v) for k, v in obj.items()]
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return [(f.name, getattr(obj, f.name)) for f in dataclasses.fields(obj)]
    desc = getattr(obj, "DESCRIPTOR", None)
    if desc is not None and hasattr(desc, "fields"):
        return [(f.name, getattr(obj, f.name)) for f in desc.fields]
    return None


def leaves(obj: Any, prefix: str = "") -> list[tuple[str, Any]]:
    """Leaf (path, value) pairs of a decoded message."""
    kids = children(obj)
    if kids is None:
        return [(prefix.rstrip("."), obj)]
    out: list[tuple[str, Any]] = []
    for name, value in kids:
        if name.startswith("__"):
            continue
        out += leaves(value, f"{prefix}{name}.")
    return out


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)


def _is_numeric_array(v: Any) -> bool:
    if isinstance(v, np.ndarray):
        return v.dtype.kind in "iuf" and v.ndim == 1
    if isinstance(v, (list, tuple)) or type(v).__name__.startswith("Repeated"):
        return len(v) > 0 and all(_is_number(x) for x in v)
    return False


class Columns:
    """Field columns of one topic: numpy fast path when possible, per-message otherwise."""

    CHECK = 3  # messages compared between the fast path and the decoder

    def __init__(self, path: Path, ms: MessageSet) -> None:
        self.path, self.ms, self.n = path, ms, len(ms.raws)
        self._decoded: list[Any] | None = None
        self._levels: dict[str, list[Any]] = {}  # dotted prefix -> that sub-object of every message
        self._first: Any = None
        self.fast: dict[str, np.ndarray] | None = None
        self.decoder = "per-message"
        if FAST_PATH and ms.wire and ms.typestore is not None and self.n >= 2:
            fast = fixed_columns(ms.raws, ms.typename, ms.typestore, ms.wire)
            if fast is not None and self._agrees(fast):
                self.fast, self.decoder = fast, "numpy"

    def _decode(self, i: int) -> Any:
        try:
            return self.ms.decode(self.ms.raws[i])
        except InputError:
            raise
        except Exception as exc:  # noqa: BLE001 - decoder of untrusted bytes
            t = self.ms.log_ns[i] / 1e9
            raise InputError(
                f"{self.path}: topic {self.ms.topic} ({self.ms.msgtype}): message {i + 1} (log time {t:.9f} s) "
                f"does not decode with the type definition: {type(exc).__name__}: {str(exc)[:200]}"
            ) from exc

    def _agrees(self, fast: dict[str, np.ndarray]) -> bool:
        for i in sorted({0, self.n // 2, self.n - 1}):
            msg = self._decode(i)
            for key, col in fast.items():
                try:
                    want = resolve(msg, key)
                except (AttributeError, KeyError, IndexError, TypeError):
                    return False
                got = col[i]
                if col.dtype.kind == "S":
                    want_b = want.encode() if isinstance(want, str) else bytes(want)
                    if got.rstrip(b"\0") != want_b.rstrip(b"\0"):
                        return False
                elif not np.array_equal(np.asarray(got, dtype=np.float64), np.asarray(want, dtype=np.float64),
                                        equal_nan=True):
                    return False
        return True

    @property
    def first(self) -> Any:
        if self._first is None:
            self._first = self._decoded[0] if self._decoded else self._decode(0)
        return self._first

    def decoded(self) -> list[Any]:
        if self._decoded is None:
            if self.ms.decode_all is not None:
                try:
                    self._decoded = self.ms.decode_all(self.ms.raws)
                    self.decoder = "batch"
                except Exception:  # noqa: BLE001, S110 - the per-message pass below names the bad message
                    pass
            if self._decoded is None:
                self._decoded = [self._decode(i) for i in range(self.n)]
        return self._decoded

    def _gather(self, path: str) -> list[Any] | None:
        """The field at ``path`` of every message, one list comprehension per path level; None on any misfit."""
        level = self.decoded()
        parts = path.split(".")
        for k, part in enumerate(parts):
            key = ".".join(parts[: k + 1])
            cached = self._levels.get(key)
            if cached is None:
                try:
                    if level and isinstance(level[0], dict):
                        cached = [o[part] for o in level]
                    else:
                        cached = [getattr(o, part) for o in level]
                except (AttributeError, KeyError, TypeError):
                    return None
                self._levels[key] = cached
            level = cached
        return level

    def has(self, path: str) -> bool:
        if self.fast is not None and (path in self.fast or any(k.startswith(path + ".") for k in self.fast)):
            return True
        try:
            resolve(self.first, path)
        except (AttributeError, KeyError, IndexError, TypeError):
            return False
        return True

    def get(self, path: str, dtype: Any = np.float64) -> np.ndarray:
        """(n,) or (n, k) array of a numeric field; InputError if missing, ragged or not numeric."""
        if self.fast is not None and path in self.fast:
            return self.fast[path].astype(dtype)
        quick = self._gather(path)
        if quick is not None:
            try:
                return np.asarray(quick, dtype=dtype)
            except (ValueError, TypeError):
                pass  # the loop below says what is wrong
        values = []
        for i, msg in enumerate(self.decoded()):
            try:
                v = resolve(msg, path)
            except (AttributeError, KeyError, IndexError, TypeError):
                raise InputError(
                    f"{self.path}: topic {self.ms.topic} ({self.ms.msgtype}): message {i + 1} has no field {path!r}"
                ) from None
            values.append(np.asarray(v) if not _is_number(v) else v)
        try:
            return np.asarray(values, dtype=dtype)
        except (ValueError, TypeError):
            lens = sorted({np.size(v) for v in values})
            what = f"lengths vary ({lens[0]}..{lens[-1]})" if len(lens) > 1 else "values are not numeric"
            raise InputError(f"{self.path}: topic {self.ms.topic}: field {path!r}: {what}") from None

    def stamp_ns(self, prefix: str) -> np.ndarray | None:
        """Stamp at ``prefix`` (sec/nanosec and other spellings) in int64 ns, None if absent."""
        for sec, nsec in STAMP_PARTS:
            if self.has(f"{prefix}.{sec}") and self.has(f"{prefix}.{nsec}"):
                s = self.get(f"{prefix}.{sec}", np.int64)
                ns = self.get(f"{prefix}.{nsec}", np.int64)
                return s * 1_000_000_000 + ns
        return None


# --------------------------------------------------------------------------- options

@dataclass
class Options:
    pose_topic: str | None = None
    pose_field: str | None = None
    tf_child_frame: str | None = None
    tf_parent_frame: str | None = None
    joints: tuple[str, ...] | None = None
    time_source: str | None = None
    sigma_topic: str | None = None  # "" = disabled
    sigma_field: str | None = None
    constant_sigma: float | None = None
    sigma_bridge: float = SIGMA_BRIDGE_S
    emg: dict[str, Any] = field(default_factory=dict)
    emg_topic: str | None = None
    mvc_topic: str | None = None
    mvc_file: str | None = None
    emg_time_source: str | None = None
    frame_id: str | None = None


def parse_options(path: Path, options: Mapping[str, Any]) -> Options:
    unknown = sorted(set(options) - OPTION_KEYS)
    if unknown:
        raise InputError(f"{path}: unknown reader option(s) {', '.join(unknown)}; valid: {', '.join(sorted(OPTION_KEYS))}")
    o = Options()

    def text(key: str) -> str | None:
        v = options.get(key)
        return None if v is None else str(v).strip()

    def optional_topic(key: str) -> str | None:
        v = text(key)
        if v is not None and v.lower() in NONE_VALUES:
            return ""
        return v

    def number(key: str, kind: type, lo: float | None = None, hi: float | None = None, strict_lo: bool = False) -> Any:
        v = options.get(key)
        if v is None:
            return None
        try:
            x = kind(v)
            if kind is int and float(v) != x:
                raise ValueError
        except (TypeError, ValueError):
            raise InputError(f"{path}: reader option {key}={v!r} is not {'an integer' if kind is int else 'a number'}") from None
        if not math.isfinite(x) or (lo is not None and (x <= lo if strict_lo else x < lo)) or (hi is not None and x > hi):
            rng = f"{'(' if strict_lo else '['}{lo}, {hi if hi is not None else 'inf'}]"
            raise InputError(f"{path}: reader option {key}={v!r} must be in {rng}")
        return x

    o.pose_topic, o.pose_field = text("pose_topic"), text("pose_field")
    o.tf_child_frame, o.tf_parent_frame = text("tf_child_frame"), text("tf_parent_frame")
    j = options.get("joints")
    if j is not None:
        o.joints = tuple(s.strip() for s in (j.split(",") if isinstance(j, str) else map(str, j)) if s.strip())
    o.time_source = text("time_source")
    if o.time_source is not None and o.time_source not in ("header", "log"):
        raise InputError(f"{path}: reader option time_source={o.time_source!r}; valid: header, log")
    o.sigma_topic, o.sigma_field = optional_topic("sigma_topic"), text("sigma_field")
    o.constant_sigma = number("constant_sigma", float, 0.0, 1.0)
    bridge = number("sigma_bridge", float, 0.0, None)
    if bridge is not None:
        o.sigma_bridge = bridge
    o.emg_topic, o.mvc_topic = optional_topic("emg_topic"), optional_topic("mvc_topic")
    o.mvc_file = text("mvc") or None
    o.frame_id = text("frame_id") or None
    o.emg_time_source = text("emg_time_source")
    if o.emg_time_source is not None and o.emg_time_source not in ("header", "log"):
        raise InputError(f"{path}: reader option emg_time_source={o.emg_time_source!r}; valid: header, log")
    o.emg = {
        "field": text("emg_field"),
        "channels": number("emg_channels", int, 0, None, strict_lo=True),
        "spm": number("emg_samples_per_message", int, 0, None, strict_lo=True),
        "rate": number("emg_rate", float, 0, None, strict_lo=True),
        "layout": text("emg_layout") or "interleaved",
        "stamp": text("emg_stamp") or "first",
        "scale": number("emg_scale", float, 0, None, strict_lo=True) or 1.0,
    }
    if o.emg["layout"] not in ("interleaved", "channel-major"):
        raise InputError(f"{path}: reader option emg_layout={o.emg['layout']!r}; valid: interleaved, channel-major")
    if o.emg["stamp"] not in ("first", "last"):
        raise InputError(f"{path}: reader option emg_stamp={o.emg['stamp']!r}; valid: first, last")
    return o


# --------------------------------------------------------------------------- selection


def _require_topic(path: Path, topics: Mapping[str, TopicInfo], name: str, option: str) -> str:
    if name in topics:
        return name
    # A relative name resolves in the root namespace, as ROS resolves it (robot/pose is /robot/pose)
    if not name.startswith("/") and "/" + name in topics:
        return "/" + name
    raise InputError(f"{path}: reader option {option}={name!r}: no such topic; topics in the file: "
                     f"{describe_topics(topics)}")


def select_pose(path: Path, topics: Mapping[str, TopicInfo], o: Options) -> str:
    if o.pose_topic:
        return _require_topic(path, topics, o.pose_topic, "pose_topic")
    ranked: dict[int, list[str]] = {}
    for name, info in topics.items():
        r = pose_rank(info.msgtype)
        if r is not None and not (r == 2 and "static" in name):
            ranked.setdefault(r, []).append(name)
    if not ranked:
        raise InputError(
            f"{path}: no pose topic (none of type PoseStamped, Pose, PoseWithCovariance(Stamped), TransformStamped, "
            f"TF, Odometry, PoseInFrame, JointState, turtlesim/Pose, Pose2D); "
            f"topics in the file: {describe_topics(topics)}; set the reader option pose_topic=TOPIC "
            f"(and pose_field=FIELD for a custom type) if one of them holds the pose"
        )
    best = sorted(ranked[min(ranked)])
    if len(best) > 1:
        raise InputError(
            f"{path}: {len(best)} candidate pose topics: {describe_topics(topics, best)}; "
            f"set the reader option pose_topic=TOPIC (CLI: --reader-option pose_topic={best[0]})"
        )
    return best[0]


def select_optional(path: Path, topics: Mapping[str, TopicInfo], explicit: str | None, option: str,
                    match: Callable[[str], bool], exclude: Sequence[str | None]) -> str | None:
    if explicit == "":
        return None
    if explicit:
        return _require_topic(path, topics, explicit, option)
    found = sorted(t for t in topics if match(t.lower()) and t not in exclude)
    if len(found) > 1:
        raise InputError(
            f"{path}: {len(found)} candidate topics for {option.removesuffix('_topic')}: "
            f"{describe_topics(topics, found)}; set the reader option {option}=TOPIC (or {option}=none)"
        )
    return found[0] if found else None


# --------------------------------------------------------------------------- series


@dataclass
class PoseSeries:
    t_ns: np.ndarray
    q: np.ndarray
    axes: tuple[str, ...]
    kind: Literal["cartesian", "joint"]
    quat: np.ndarray | None
    time_source: str
    notes: list[str]
    frame_id: str | None = None  # the frame the pose is in, when the message says


def _times(path: Path, cols: Columns, stamp: str | None, o: Options, what: str) -> tuple[np.ndarray, str, list[str]]:
    """Message times in ns (header stamp or log time) and which was used.

    ``time_source`` binds the pose; sigma and EMG follow it where their type
    has a stamp and use the log time where it has none, unless
    ``emg_time_source`` says otherwise for the EMG.
    """
    ms, notes = cols.ms, []
    header = cols.stamp_ns(stamp) if stamp and cols.has(stamp) else None
    wanted, option = o.time_source, "time_source"
    if what in ("emg", "mvc") and o.emg_time_source:
        wanted, option = o.emg_time_source, "emg_time_source"
    strict = what == "pose" or option == "emg_time_source"
    if wanted == "header" and header is None:
        if strict:
            raise InputError(f"{path}: topic {ms.topic} ({ms.msgtype}) has no header stamp; "
                             f"use {option}=log (the recorder's receive time)")
        notes.append(f"{what} topic {ms.topic} has no header stamp; used the log time")
    if wanted == "header" and header is not None:
        return header, "header", notes
    if wanted == "log" or header is None:
        return ms.log_ns.astype(np.int64), "log", notes
    if np.all(header == 0):
        notes.append(f"{what} topic {ms.topic}: header stamps are all zero; used the log time")
        return ms.log_ns.astype(np.int64), "log", notes
    return header, "header", notes


def check_increasing(path: Path, topic: str, t_ns: np.ndarray, source: str, t0_ns: int) -> None:
    d = np.diff(t_ns)
    bad = np.flatnonzero(d <= 0)
    if bad.size:
        k = int(bad[0])
        what = "duplicated" if d[k] == 0 else "decreasing"
        hint = "; try time_source=log if the header stamps are wrong" if source == "header" else ""
        raise InputError(
            f"{path}: topic {topic}: {what} {source} timestamp at message {k + 2}: "
            f"t = {(t_ns[k + 1] - t0_ns) / 1e9:.9f} s after t = {(t_ns[k] - t0_ns) / 1e9:.9f} s "
            f"(relative to the first message; {bad.size} such step(s) in all); timestamps must strictly increase{hint}"
        )


def _vec(cols: Columns, prefix: str, names: str) -> np.ndarray:
    return np.column_stack([cols.get(f"{prefix}.{c}") for c in names])


def _structure_kind(obj: Any) -> str | None:
    keys = {k for k, _ in (children(obj) or [])}
    if {"position", "orientation"} <= keys:
        return "pose"
    if {"translation", "rotation"} <= keys:
        return "transform"
    if {"name", "position"} <= keys:
        return "joint"
    if {"pose"} <= keys:
        return "stamped"
    return None


def pose_series(path: Path, cols: Columns, o: Options) -> PoseSeries:
    ms = cols.ms
    mt = ms.msgtype
    if o.pose_field:
        try:
            sub = resolve(cols.first, o.pose_field)
        except (AttributeError, KeyError, IndexError, TypeError):
            fields = ", ".join(p for p, _ in leaves(cols.first)[:40])
            raise InputError(f"{path}: topic {ms.topic} ({mt}): no field {o.pose_field!r} (pose_field); fields: {fields}") from None
        kind = _structure_kind(sub)
        pf = o.pose_field
        stamp = f"{pf}.header.stamp" if cols.has(f"{pf}.header.stamp") else ("header.stamp" if cols.has("header.stamp") else None)
        if kind == "pose":
            return _cartesian(path, cols, o, stamp, f"{pf}.position", f"{pf}.orientation")
        if kind == "transform":
            return _cartesian(path, cols, o, stamp, f"{pf}.translation", f"{pf}.rotation")
        if kind == "stamped":
            return _cartesian(path, cols, o, stamp, f"{pf}.pose.position", f"{pf}.pose.orientation")
        if kind == "joint":
            return _joint(path, cols, o, stamp, pf + ".")
        raise InputError(f"{path}: topic {ms.topic}: field {o.pose_field!r} is not a pose, transform or joint state "
                         f"(needs position+orientation, translation+rotation, or name+position)")
    if mt in POSE_SPECS:
        stamp, pos, ori = POSE_SPECS[mt]
        return _cartesian(path, cols, o, stamp, pos, ori)
    if mt in PLANAR_TYPES:
        t, src, notes = _times(path, cols, None, o, "pose")
        x, y, th = cols.get("x"), cols.get("y"), cols.get("theta")
        quat = np.column_stack([np.zeros_like(th), np.zeros_like(th), np.sin(th / 2), np.cos(th / 2)])
        notes.append(f"pose topic {ms.topic} is planar ({mt.replace('/msg/', '/')}): a 2-axis cartesian demonstration "
                     f"(x, y in the file's units, taken as metres; theta as a rotation about z in quat)")
        return PoseSeries(t, np.column_stack([x, y]), ("x", "y"), "cartesian", quat, src, notes)
    if mt in TF_TYPES:
        return _tf(path, cols, o)
    if mt in JOINT_TYPES:
        return _joint(path, cols, o, "header.stamp", "")
    kind = _structure_kind(cols.first)
    if kind is not None:  # a custom type shaped like a known one
        stamp = "header.stamp" if cols.has("header.stamp") else None
        if kind == "pose":
            return _cartesian(path, cols, o, stamp, "position", "orientation")
        if kind == "transform":
            return _cartesian(path, cols, o, stamp, "translation", "rotation")
        if kind == "joint":
            return _joint(path, cols, o, stamp, "")
        if kind == "stamped" and _structure_kind(resolve(cols.first, "pose")) == "pose":
            return _cartesian(path, cols, o, stamp, "pose.position", "pose.orientation")
    fields = ", ".join(p for p, _ in leaves(cols.first)[:40])
    raise InputError(
        f"{path}: topic {ms.topic} has type {mt or 'unknown'}, which is not a pose type emgpost reads; "
        f"set pose_field=FIELD to a pose / transform / joint-state field (fields: {fields})"
    )


def _cartesian(path: Path, cols: Columns, o: Options, stamp: str | None, pos: str, ori: str) -> PoseSeries:
    t, src, notes = _times(path, cols, stamp, o, "pose")
    q = _vec(cols, pos, "xyz")
    quat = _vec(cols, ori, "xyzw") if cols.has(f"{ori}.w") else None
    if quat is not None:
        norm = np.linalg.norm(quat, axis=1)
        if np.all(norm == 0):
            quat = None
            notes.append(f"pose topic {cols.ms.topic}: orientation is all zeros (unset); no quaternion")
        else:
            off = ~(np.abs(norm - 1) <= 1e-3)
            if off.any():
                i = int(np.argmax(off))
                raise InputError(f"{path}: topic {cols.ms.topic}: orientation quaternion norm is {norm[i]:.6g} "
                                 f"at message {i + 1}, expected 1")
    return PoseSeries(t, q, ("x", "y", "z"), "cartesian", quat, src, notes)


def _tf(path: Path, cols: Columns, o: Options) -> PoseSeries:
    ms = cols.ms
    rows: dict[tuple[str, str], list[tuple[int, int, list[float]]]] = {}
    for i, msg in enumerate(cols.decoded()):
        try:
            transforms = list(resolve(msg, "transforms"))
            for tr in transforms:
                key = (str(resolve(tr, "header.frame_id")).lstrip("/"), str(resolve(tr, "child_frame_id")).lstrip("/"))
                st = resolve(tr, "header.stamp")
                ns = int(resolve(st, "sec")) * 1_000_000_000 + int(resolve(st, "nanosec"))
                v = [float(resolve(tr, f"transform.translation.{c}")) for c in "xyz"]
                v += [float(resolve(tr, f"transform.rotation.{c}")) for c in "xyzw"]
                rows.setdefault(key, []).append((ns, int(ms.log_ns[i]), v))
        except (AttributeError, KeyError, IndexError, TypeError, ValueError) as exc:
            raise InputError(f"{path}: topic {ms.topic}: message {i + 1} is not a TF message ({exc})") from None
    pairs = sorted(rows)
    child, parent = (o.tf_child_frame or "").lstrip("/"), (o.tf_parent_frame or "").lstrip("/")
    chosen = [p for p in pairs if (not child or p[1] == child) and (not parent or p[0] == parent)]
    listing = ", ".join(f"{p} -> {c} ({len(rows[(p, c)])})" for p, c in pairs[:MAX_LISTED])
    if len(chosen) != 1:
        what = "no transform matches" if not chosen else f"{len(chosen)} transforms match"
        raise InputError(f"{path}: TF topic {ms.topic}: {what}; transforms (parent -> child (count)): {listing or 'none'}; "
                         f"set the reader options tf_child_frame=FRAME (and tf_parent_frame=FRAME)")
    data = rows[chosen[0]]
    header = np.array([r[0] for r in data], dtype=np.int64)
    log = np.array([r[1] for r in data], dtype=np.int64)
    v = np.array([r[2] for r in data], dtype=np.float64)
    src = "log" if o.time_source == "log" or np.all(header == 0) else "header"
    notes = [f"pose from TF {chosen[0][0]} -> {chosen[0][1]} on {ms.topic} (that transform only; no chain is composed)"]
    return PoseSeries(header if src == "header" else log, v[:, :3], ("x", "y", "z"), "cartesian", v[:, 3:], src, notes,
                      frame_id=chosen[0][0] or None)


def _joint(path: Path, cols: Columns, o: Options, stamp: str | None, prefix: str) -> PoseSeries:
    ms = cols.ms
    t, src, notes = _times(path, cols, f"{prefix}header.stamp" if prefix else stamp, o, "pose")
    msgs = cols.decoded()
    names0 = [str(n) for n in resolve(msgs[0], prefix + "name")]
    want = list(o.joints) if o.joints else names0
    q = np.empty((len(msgs), len(want)))
    for i, m in enumerate(msgs):
        names = [str(n) for n in resolve(m, prefix + "name")]
        pos = np.asarray(resolve(m, prefix + "position"), dtype=np.float64)
        if not names and not want:
            raise InputError(f"{path}: topic {ms.topic}: joint states without joint names")
        idx = {n: k for k, n in enumerate(names)}
        missing = [n for n in want if n not in idx]
        if missing or len(pos) < len(names):
            raise InputError(f"{path}: topic {ms.topic}: message {i + 1} lacks position(s) for joint(s) "
                             f"{', '.join(missing) or '(positions shorter than names)'}; joints there: {', '.join(names)}; "
                             f"set joints=NAME,NAME,... to the joints every message has")
        q[i] = pos[[idx[n] for n in want]]
    notes.append(f"joint demonstration from {ms.topic}: {len(want)} joints ({', '.join(want)}), radians/metres as recorded")
    return PoseSeries(t, q, tuple(want), "joint", None, src, notes)


def pose_frame(cols: Columns, pose: PoseSeries, o: Options) -> tuple[str | None, str]:
    """The pose's frame id (input text: kept as data) and where it came from."""
    if o.frame_id:
        return o.frame_id, "reader option frame_id"
    if pose.frame_id:
        return pose.frame_id, f"TF parent frame on {cols.ms.topic}"
    pf = f"{o.pose_field}." if o.pose_field else ""
    for p in (f"{pf}header.frame_id", "header.frame_id", f"{pf}frame_id", "frame_id"):
        try:
            value = resolve(cols.first, p)
        except (AttributeError, KeyError, IndexError, TypeError, InputError):
            continue
        if isinstance(value, bytes):
            value = value.decode("utf-8", "replace")
        if isinstance(value, str) and value.strip():
            return value.strip(), f"{p} of the first message on {cols.ms.topic}"
    return None, ""


def stamp_path(cols: Columns) -> str | None:
    """Where a message keeps its stamp: ``header.stamp`` (ROS) or ``timestamp`` (Foxglove schemas)."""
    return next((p for p in ("header.stamp", "timestamp") if cols.has(p)), None)


def scalar_series(path: Path, cols: Columns, field_name: str | None, o: Options, what: str) -> tuple[np.ndarray, np.ndarray, str, str, list[str]]:
    ms = cols.ms
    stamp = stamp_path(cols)
    if field_name is None:
        if ms.msgtype in SCALAR_TYPES:
            field_name = "data"
        else:
            skip = ("header.", *((stamp + ".",) if stamp else ()))
            cands = [p for p, v in leaves(cols.first) if _is_number(v) and not p.startswith(skip)
                     and not p.split(".")[-1] in ("sec", "nanosec", "secs", "nsecs", "seq")]
            if len(cands) != 1:
                raise InputError(f"{path}: topic {ms.topic} ({ms.msgtype}): cannot tell which field holds {what} "
                                 f"(numeric fields: {', '.join(cands) or 'none'}); set the reader option sigma_field=FIELD")
            field_name = cands[0]
    values = cols.get(field_name)
    if values.ndim != 1:
        raise InputError(f"{path}: topic {ms.topic}: field {field_name!r} is not a scalar (shape {values.shape[1:]})")
    t, src, notes = _times(path, cols, stamp, o, what)
    return t, values, field_name, src, notes


def emg_stream(path: Path, cols: Columns, e: Mapping[str, Any], o: Options, t0_ns: int, label: str) -> tuple[EmgStream, dict[str, Any], list[str]]:
    ms = cols.ms
    fname = e["field"]
    if fname is None:
        if ms.msgtype.endswith("MultiArray") or ms.msgtype == "ros_myo/msg/EmgArray":
            fname = "data"
        else:
            cands = [p for p, v in leaves(cols.first) if _is_numeric_array(v)]
            if len(cands) != 1:
                raise InputError(f"{path}: topic {ms.topic} ({ms.msgtype}): cannot tell which field holds the EMG samples "
                                 f"(numeric array fields: {', '.join(cands) or 'none'}); set the reader option emg_field=FIELD")
            fname = cands[0]
    X = cols.get(fname)
    if X.ndim == 1:
        X = X[:, None]
    n, w = X.shape
    c, spm = e["channels"], e["spm"]
    if c and spm and c * spm != w:
        raise InputError(f"{path}: topic {ms.topic}: {w} values per message, not emg_channels x emg_samples_per_message = {c} x {spm}")
    if c and not spm:
        if w % c:
            raise InputError(f"{path}: topic {ms.topic}: {w} values per message is not a multiple of emg_channels={c}")
        spm = w // c
    if spm and not c:
        if w % spm:
            raise InputError(f"{path}: topic {ms.topic}: {w} values per message is not a multiple of emg_samples_per_message={spm}")
        c = w // spm
    if not c:
        c, spm = w, 1
    if c == 0:
        raise InputError(f"{path}: topic {ms.topic}: messages carry no EMG values")
    if e["layout"] == "interleaved":
        x = X.reshape(n, spm, c).reshape(n * spm, c)
    else:
        x = X.reshape(n, c, spm).transpose(0, 2, 1).reshape(n * spm, c)
    t_msg, src, notes = _times(path, cols, stamp_path(cols), o, label)
    check_increasing(path, ms.topic, t_msg, src, t0_ns)
    rate = e["rate"]
    if spm > 1:
        if rate is None:
            if n < 2:
                raise InputError(f"{path}: topic {ms.topic}: one batched message; set emg_rate=HZ")
            rate = spm / (float(np.median(np.diff(t_msg))) / 1e9)
            notes.append(f"{label} topic {ms.topic}: {spm} samples per message; sample rate inferred as {rate:.6g} Hz")
        k = np.arange(spm)
        offs = k if e["stamp"] == "first" else k - (spm - 1)
        t = ((t_msg[:, None] - t0_ns) / 1e9 + offs[None, :] / rate).reshape(-1)
    else:
        t = (t_msg - t0_ns) / 1e9
    if np.any(np.diff(t) <= 0):
        i = int(np.argmax(np.diff(t) <= 0))
        raise InputError(f"{path}: topic {ms.topic}: EMG sample times do not increase at t = {t[i + 1]:.9f} s "
                         f"(batches overlap: check emg_rate, emg_samples_per_message, emg_stamp)")
    stream = EmgStream(t=t, x=x * e["scale"], channels=tuple(f"emg{i}" for i in range(c)),
                       source=f"{path.name}:{ms.topic}:{fname}")
    info = {"topic": ms.topic, "type": ms.msgtype, "field": fname, "channels": c, "samples_per_message": spm,
            "layout": e["layout"], "time_source": src, "messages": n, "samples": int(t.size),
            "decoder": cols.decoder, "scale_to_mV": e["scale"]}
    return stream, info, notes


# --------------------------------------------------------------------------- assembly


@dataclass
class TopicSurvey:
    """What reading every message of one topic gave (for inventories and tests)."""

    msgtype: str
    declared: int | None  # count in the file's index / statistics
    read: int = 0  # messages read
    decoded: int = 0  # of those, decoded with the type definition
    error: str = ""  # the first error, if any


def survey(source: Source) -> dict[str, TopicSurvey]:
    """Read and decode every message of every topic, topic by topic; errors are recorded, not raised."""
    out = {}
    for name, info in sorted(source.topics().items()):
        s = out[name] = TopicSurvey(info.msgtype, info.count)
        try:
            ms = source.collect([name])[name]
        except InputError as exc:
            s.error = str(exc)
            continue
        s.read = len(ms.raws)
        for raw in ms.raws:
            try:
                ms.decode(raw)
            except Exception as exc:  # noqa: BLE001 - recorded for the report
                s.error = s.error or f"{type(exc).__name__}: {str(exc)[:200]}"
            else:
                s.decoded += 1
    return out


def _mvc_from_file(path: Path, o: Options, opener: Callable[[Path], Any] | None) -> tuple[EmgStream, dict[str, Any]]:
    p = option_file(path, o.mvc_file or "", "mvc")
    if p.suffix.lower() == ".csv":
        return read_emg_file(p, o.emg["scale"], "MVC calibration"), {"file": str(p)}
    if opener is None:
        raise InputError(f"{path}: the MVC file {p} must be a CSV for this reader")
    with contextlib.closing(opener(p)) as src:
        topics = src.topics()
        name = o.mvc_topic if o.mvc_topic and o.mvc_topic in topics else None
        for option, match in (("mvc_topic", lambda t: "mvc" in t), ("emg_topic", lambda t: "emg" in t and "sigma" not in t)):
            if name:
                break
            found = sorted(t for t in topics if match(t.lower()))
            if len(found) > 1:  # the topic names of a file that is not the input are not listed
                raise InputError(f"{p}: {len(found)} candidate topics for {option.removesuffix('_topic')} in the MVC file; "
                                 "set the reader option mvc_topic=TOPIC")
            name = found[0] if found else None
        if not name:
            # Not the input: its topic names are not echoed (errors quote only the input's contents).
            raise InputError(f"{p}: no MVC or EMG topic in the MVC file ({len(topics)} topic(s)); set mvc_topic=TOPIC")
        ms = src.collect([name])[name]
        if not ms.raws:
            raise InputError(f"{p}: MVC topic {name} has no messages")
        cols = Columns(p, ms)
        stream, info, _notes = emg_stream(p, cols, o.emg, o, int(ms.log_ns.min()), "mvc")
    info["file"] = str(p)
    return stream, info


def build(source: Source, options: Mapping[str, Any], reader: str,
          opener: Callable[[Path], Any] | None = None) -> Demonstration:
    """Select topics, read them and return the demonstration on the pose clock (t = 0 at the first pose).

    ``opener`` opens another recording as a Source (for ``mvc=PATH``).
    """
    path = source.path
    o = parse_options(path, options)
    topics = source.topics()
    if not topics or all(info.count == 0 for info in topics.values()):
        raise InputError(f"{path}: the {source.label} holds no messages (empty recording); topics: {describe_topics(topics)}")
    pose_topic = select_pose(path, topics, o)
    taken: list[str | None] = [pose_topic]
    sigma_topic = None
    if o.constant_sigma is None:
        sigma_topic = select_optional(path, topics, o.sigma_topic, "sigma_topic",
                                      lambda t: "sigma" in t or "stiffness" in t, taken)
    taken.append(sigma_topic)
    mvc_topic = select_optional(path, topics, o.mvc_topic, "mvc_topic", lambda t: "mvc" in t, taken)
    taken.append(mvc_topic)
    emg_topic = select_optional(
        path, topics, o.emg_topic, "emg_topic",
        lambda t: "emg" in t and not any(w in t for w in ("mvc", "calib", "sigma", "stiffness")), taken)
    wanted = [t for t in (pose_topic, sigma_topic, emg_topic, mvc_topic) if t]
    sets = source.collect(wanted)
    notes = list(source.notes)
    meta: dict[str, Any] = {"reader": reader, "format": source.label, "topics": {}}

    pose_ms = sets[pose_topic]
    if len(pose_ms.raws) == 0:
        raise InputError(f"{path}: pose topic {pose_topic} has no messages")
    pcols = Columns(path, pose_ms)
    pose = pose_series(path, pcols, o)
    notes += pose.notes
    if pose.t_ns.size < MIN_SAMPLES:
        raise InputError(f"{path}: pose topic {pose_topic}: {pose.t_ns.size} sample(s); a cubic B-spline needs at least {MIN_SAMPLES}")
    t0 = int(pose.t_ns[0])
    check_increasing(path, pose_topic, pose.t_ns, pose.time_source, t0)
    t = (pose.t_ns - t0) / 1e9
    bad = ~np.isfinite(pose.q)
    if pose.quat is not None:
        bad = bad | ~np.isfinite(pose.quat).all(axis=1, keepdims=True)
    if bad.any():
        i = int(np.argwhere(bad)[0, 0])
        raise InputError(f"{path}: topic {pose_topic}: non-finite pose at message {i + 1} (t = {t[i]:.6f} s)")
    meta["topics"]["pose"] = {"topic": pose_topic, "type": pose_ms.msgtype, "time_source": pose.time_source,
                              "messages": len(pose_ms.raws), "decoder": pcols.decoder}
    meta["t0_ns"] = t0
    frame, frame_src = pose_frame(pcols, pose, o)
    if frame:
        meta["frame_id"], meta["frame_id_source"] = frame, frame_src

    sigma = None
    if o.constant_sigma is not None:
        sigma = np.full(t.shape, o.constant_sigma)
        notes.append(f"sigma = {o.constant_sigma} at every sample (reader option constant_sigma)")
        meta["sigma"] = {"source": f"constant sigma {o.constant_sigma:g} (reader option constant_sigma)"}
    elif sigma_topic:
        sms = sets[sigma_topic]
        if len(sms.raws) == 0:
            raise InputError(f"{path}: sigma topic {sigma_topic} has no messages; set sigma_topic=none or constant_sigma")
        scols = Columns(path, sms)
        ts_ns, sv, sfield, ssrc, snotes = scalar_series(path, scols, o.sigma_field, o, "sigma")
        notes += snotes
        check_increasing(path, sigma_topic, ts_ns, ssrc, t0)
        if np.any(np.isinf(sv)):  # NaN is a missing value (σ unknown there); inf is a broken stream
            i = int(np.argmax(np.isinf(sv)))
            raise InputError(f"{path}: topic {sigma_topic}: infinite sigma at message {i + 1}")
        ts = (ts_ns - t0) / 1e9
        if ts[-1] < t[0] or ts[0] > t[-1]:
            raise InputError(f"{path}: sigma topic {sigma_topic} ({ts[0]:.3f}..{ts[-1]:.3f} s) and pose topic "
                             f"{pose_topic} (0..{t[-1]:.3f} s) do not overlap in time")
        same = ts.shape == t.shape and np.array_equal(ts_ns, pose.t_ns)
        what = f"sigma topic {sigma_topic}"
        on = sigma_on_pose_clock(t, sv, None if same else ts, bridge_s=o.sigma_bridge, what=what)
        sigma = on.sigma  # NaN where unknown
        meta["sigma"] = reader_meta(on, what)
        if not same:
            meta["sigma"]["stream_s"] = [float(ts[0]), float(ts[-1])]
        k = int(np.count_nonzero(np.isnan(sigma)))
        if k:
            notes.append(f"sigma unknown at {k} pose samples (outside the sigma topic's {ts[0]:.3f}..{ts[-1]:.3f} s, "
                         f"gaps longer than {o.sigma_bridge:g} s, NaN or outside [0, 1]): tolerance ρ_min there")
        meta["topics"]["sigma"] = {"topic": sigma_topic, "type": sms.msgtype, "field": sfield, "time_source": ssrc,
                                   "messages": len(sms.raws), "resampled": not same, "decoder": scols.decoder}
    else:
        notes.append("no sigma topic (name containing 'sigma' or 'stiffness'); set sigma_topic or constant_sigma")

    streams: dict[str, EmgStream | None] = {"emg": None, "mvc": None}
    for key, topic in (("emg", emg_topic), ("mvc", mvc_topic)):
        if not topic:
            continue
        ems = sets[topic]
        if len(ems.raws) == 0:
            notes.append(f"{key} topic {topic} has no messages; ignored")
            continue
        ecols = Columns(path, ems)
        try:
            stream, info, enotes = emg_stream(path, ecols, o.emg, o, t0, key)
        except ValueError as exc:  # EmgStream invariants
            raise InputError(f"{path}: topic {topic}: {exc}") from None
        notes += enotes
        if key == "emg" and (stream.t[-1] < t[0] or stream.t[0] > t[-1]):
            raise InputError(f"{path}: EMG topic {topic} ({stream.t[0]:.3f}..{stream.t[-1]:.3f} s) and pose topic "
                             f"{pose_topic} (0..{t[-1]:.3f} s) do not overlap in time")
        streams[key] = stream
        meta["topics"][key] = info
    if o.mvc_file:
        if streams["mvc"] is not None:
            notes.append(f"MVC topic {mvc_topic} ignored: the reader option mvc= names a file")
        try:
            streams["mvc"], meta["topics"]["mvc"] = _mvc_from_file(path, o, opener)
        except ValueError as exc:
            raise InputError(f"{path}: MVC file {o.mvc_file}: {exc}") from None
    meta["notes"] = notes
    meta["units"] = {"t": "s", "q": "m" if pose.kind == "cartesian" else "rad (or m for prismatic joints)", "sigma": "1",
                     "emg": "mV (times emg_scale)"}
    try:
        return Demonstration(t=t, q=pose.q, axes=pose.axes, kind=pose.kind, quat=pose.quat, sigma=sigma,
                             emg=streams["emg"], mvc=streams["mvc"], source=path, meta=meta)
    except ValueError as exc:
        raise InputError(f"{path}: {exc}") from None


# --------------------------------------------------------------------------- sniffing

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
    return head[21:21 + n].decode("utf-8", "replace")
