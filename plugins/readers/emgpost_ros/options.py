"""The reader options of the ``rosbag`` and ``mcap`` readers, and the topic selection they steer.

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
    Default: every joint of the first message but the gripper's, arm joints
    first (see ``fingers``).
``fingers``
    ``exclude`` (default) or ``include``: whether a JointState's finger /
    gripper joints (names containing ``finger`` or ``gripper``) are fitted.
    Included, they come after the arm joints. A topic with nothing but
    gripper joints fits them either way.
``prismatic_joints``
    Joint names, comma-separated, that are prismatic (positions in metres).
    Default: the names containing ``finger``, ``gripper``, ``prismatic``,
    ``slider``, ``rail`` or ``lift`` (a JointState has no joint types and
    there is no URDF here); every other joint is revolute (radians). A
    prismatic joint is held to the Cartesian tolerance ``--rho-min`` /
    ``--rho-max`` [m], a revolute one to ``--joint-tol`` [rad]; mixing them
    needs per-axis constraints (``-c box``, the default for joints).
    ``none`` makes every joint revolute. The demonstration's
    ``meta["axis_units"]`` holds each joint's unit.
``time_source``
    ``header`` (default where the type has a stamp that is set) or ``log``
    (the recorder's receive time). Binds the pose; sigma and EMG follow it
    where their type has a stamp and use the log time where it has none.
    ``meta["clock"]`` (the manifest's ``input.clock``) records the clock used
    and, for every pose-like topic of the file (poses, TF, joint states), how
    far its header stamps are from the log time; when a topic's clock is
    more than :data:`CLOCK_NOTE_S` (1 s) from the pose's, one note names the
    offset (a Pose without header is on log time, a JointState stamped by
    the robot's own clock need not be).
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

``sort``
    What to do when a topic's log times go backwards in the order the file
    holds its messages (a clock reset, bags joined out of order): ``check``
    (default) refuses, naming the topic, the message, its time and the step
    back; ``time`` reads the messages in log-time order (as ``rosbag play``
    and the readers did before, silently); ``keep`` reads them in the order
    recorded, so header stamps that do increase (``time_source=header``)
    still give the demonstration. Applies to ROS 1 bags, plain MCAP files
    and rosbag2 MCAP storage.

The demonstration's ``meta["t0_ns"]`` is the first pose stamp (ns, on the
clock ``time_source`` chose): t = 0 there.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from emgpost.errors import InputError, close_names
from emgpost.sigma import SIGMA_BRIDGE_S
from emgpost_ros.sources import SORTS, TopicInfo, describe_topics, pose_rank

NONE_VALUES = ("", "none", "off", "false")
FINGER_PATTERNS = ("finger", "gripper")  # a JointState's hand joints: left out unless fingers=include
PRISMATIC_PATTERNS = (*FINGER_PATTERNS, "prismatic", "slider", "rail", "lift")  # joints in metres, by name
CLOCK_NOTE_S = 1.0  # pose-like topics whose clocks differ by more than this get a note

OPTION_KEYS = frozenset(
    {
        "pose_topic",
        "pose_field",
        "tf_child_frame",
        "tf_parent_frame",
        "joints",
        "fingers",
        "prismatic_joints",
        "time_source",
        "sigma_topic",
        "sigma_field",
        "constant_sigma",
        "sigma_bridge",
        "emg_topic",
        "emg_field",
        "emg_channels",
        "emg_samples_per_message",
        "emg_rate",
        "emg_layout",
        "emg_stamp",
        "emg_scale",
        "emg_time_source",
        "mvc_topic",
        "mvc",
        "frame_id",
        "sort",
    }
)


@dataclass
class Options:
    """The reader options, parsed and checked (:func:`parse_options`); each is described in the module docstring."""

    pose_topic: str | None = None
    pose_field: str | None = None
    tf_child_frame: str | None = None
    tf_parent_frame: str | None = None
    joints: tuple[str, ...] | None = None
    fingers: bool = False
    prismatic_joints: tuple[str, ...] | None = None  # None: by name (PRISMATIC_PATTERNS)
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
    sort: str = "check"


def parse_options(path: Path, options: Mapping[str, Any]) -> Options:
    unknown = sorted(set(options) - OPTION_KEYS)
    if unknown:
        close = [c for k in unknown for c in close_names(k, sorted(OPTION_KEYS))]
        hint = f" (did you mean {', '.join(map(repr, close))}?)" if close else ""
        raise InputError(
            f"{path}: unknown reader option(s) {', '.join(unknown)}{hint}; valid: {', '.join(sorted(OPTION_KEYS))}"
        )
    o = Options()
    given = _Given(path, options)
    _pose_options(given, o)
    _sigma_options(given, o)
    _emg_options(given, o)
    return o


@dataclass(frozen=True)
class _Given:
    """The options as given, read one key at a time; an error names the file and the option."""

    path: Path
    options: Mapping[str, Any]

    def text(self, key: str) -> str | None:
        v = self.options.get(key)
        return None if v is None else str(v).strip()

    def optional_topic(self, key: str) -> str | None:
        """A topic, or "" when the option says none (the stream is not read)."""
        v = self.text(key)
        if v is not None and v.lower() in NONE_VALUES:
            return ""
        return v

    def names(self, key: str) -> list[str] | None:
        """A comma-separated string or a list, as names."""
        v = self.options.get(key)
        if v is None:
            return None
        return v.split(",") if isinstance(v, str) else list(map(str, v))

    def number(
        self, key: str, kind: type, lo: float | None = None, hi: float | None = None, strict_lo: bool = False
    ) -> Any:
        v = self.options.get(key)
        if v is None:
            return None
        try:
            x = kind(v)
            if kind is int and float(v) != x:
                raise ValueError
        except (TypeError, ValueError):
            raise InputError(
                f"{self.path}: reader option {key}={v!r} is not {'an integer' if kind is int else 'a number'}"
            ) from None
        if (
            not math.isfinite(x)
            or (lo is not None and (x <= lo if strict_lo else x < lo))
            or (hi is not None and x > hi)
        ):
            rng = f"{'(' if strict_lo else '['}{lo}, {hi if hi is not None else 'inf'}]"
            raise InputError(f"{self.path}: reader option {key}={v!r} must be in {rng}")
        return x

    def time_source(self, key: str) -> str | None:
        v = self.text(key)
        if v is not None and v not in ("header", "log"):
            raise InputError(f"{self.path}: reader option {key}={v!r}; valid: header, log")
        return v


def _pose_options(given: _Given, o: Options) -> None:
    """The pose topic and field, TF frames, joints (fingers, prismatic ones), the time source."""
    path, text = given.path, given.text
    o.pose_topic, o.pose_field = text("pose_topic"), text("pose_field")
    o.tf_child_frame, o.tf_parent_frame = text("tf_child_frame"), text("tf_parent_frame")
    joints = given.names("joints")
    if joints is not None:
        o.joints = tuple(s.strip() for s in joints if s.strip())
    fingers = (text("fingers") or "exclude").lower()
    if fingers not in ("include", "exclude", "true", "false", "yes", "no", "1", "0", "on", "off"):
        raise InputError(f"{path}: reader option fingers={given.options.get('fingers')!r}; valid: include, exclude")
    o.fingers = fingers in ("include", "true", "yes", "1", "on")
    prismatic = given.names("prismatic_joints")
    if prismatic is not None:
        o.prismatic_joints = tuple(n.strip() for n in prismatic if n.strip() and n.strip().lower() not in NONE_VALUES)
    o.time_source = given.time_source("time_source")


def _sigma_options(given: _Given, o: Options) -> None:
    """σ's topic and field, a constant σ (not in percent), the bridge over gaps."""
    path = given.path
    o.sigma_topic, o.sigma_field = given.optional_topic("sigma_topic"), given.text("sigma_field")
    cs = given.options.get("constant_sigma")
    with contextlib.suppress(TypeError, ValueError):
        if cs is not None and 1.0 < float(cs) <= 100.0:
            raise InputError(
                f"{path}: reader option constant_sigma={cs!r} must be in [0.0, 1.0] (a stiffness index, 1: stiff); "
                f"is it in percent? give constant_sigma={float(cs) / 100:g}"
            )
    o.constant_sigma = given.number("constant_sigma", float, 0.0, 1.0)
    bridge = given.number("sigma_bridge", float, 0.0, None)
    if bridge is not None:
        o.sigma_bridge = bridge


def _emg_options(given: _Given, o: Options) -> None:
    """The sEMG and MVC topics, the MVC file, frame id, sort, and the sEMG message layout."""
    path, text, number = given.path, given.text, given.number
    o.emg_topic, o.mvc_topic = given.optional_topic("emg_topic"), given.optional_topic("mvc_topic")
    o.mvc_file = text("mvc") or None
    o.frame_id = text("frame_id") or None
    o.sort = (text("sort") or "check").lower()
    if o.sort not in SORTS:
        raise InputError(f"{path}: reader option sort={given.options.get('sort')!r}; valid: {', '.join(SORTS)}")
    o.emg_time_source = given.time_source("emg_time_source")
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


# --------------------------------------------------------------------------- selection


def _require_topic(path: Path, topics: Mapping[str, TopicInfo], name: str, option: str) -> str:
    if name in topics:
        return name
    # A relative name resolves in the root namespace, as ROS resolves it (robot/pose is /robot/pose)
    if not name.startswith("/") and "/" + name in topics:
        return "/" + name
    close = close_names(name if name.startswith("/") else "/" + name, list(topics), n=2, cutoff=0.6)
    import difflib  # only to rank close topic names, when one is misspelt

    ratio = [difflib.SequenceMatcher(None, name, c).ratio() for c in close]
    # one clear best match only: /c/pose among /a/pose and /b/pose is a guess, not a typo
    hint = (
        f" (did you mean {close[0]!r}? --reader-option {option}={close[0]})"
        if close and (len(close) == 1 or ratio[0] > ratio[1])
        else ""
    )
    raise InputError(
        f"{path}: reader option {option}={name!r}: no such topic{hint}; topics in the file: {describe_topics(topics)}"
    )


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


def select_optional(
    path: Path,
    topics: Mapping[str, TopicInfo],
    explicit: str | None,
    option: str,
    match: Callable[[str], bool],
    exclude: Sequence[str | None],
) -> str | None:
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


@dataclass(frozen=True)
class Topics:
    """The topics a demonstration is read from (None: not in the file, or disabled)."""

    pose: str
    sigma: str | None
    emg: str | None
    mvc: str | None

    def wanted(self) -> list[str]:
        return [t for t in (self.pose, self.sigma, self.emg, self.mvc) if t]


def select_topics(path: Path, topics: Mapping[str, TopicInfo], o: Options) -> Topics:
    """The pose topic, then σ, MVC and EMG topics: named by the options, else found by name; none taken twice."""
    pose_topic = select_pose(path, topics, o)
    taken: list[str | None] = [pose_topic]
    sigma_topic = None
    if o.constant_sigma is None:
        sigma_topic = select_optional(
            path, topics, o.sigma_topic, "sigma_topic", lambda t: "sigma" in t or "stiffness" in t, taken
        )
    taken.append(sigma_topic)
    mvc_topic = select_optional(path, topics, o.mvc_topic, "mvc_topic", lambda t: "mvc" in t, taken)
    taken.append(mvc_topic)
    emg_topic = select_optional(
        path,
        topics,
        o.emg_topic,
        "emg_topic",
        lambda t: "emg" in t and not any(w in t for w in ("mvc", "calib", "sigma", "stiffness")),
        taken,
    )
    return Topics(pose=pose_topic, sigma=sigma_topic, emg=emg_topic, mvc=mvc_topic)
