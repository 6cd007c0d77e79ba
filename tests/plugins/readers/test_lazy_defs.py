"""rosbags typestores whose (de)serialisers are generated on first use (emgpost_ros.lazydefs): the same messages.

Every message of every real bag (ROS 1 and rosbag2, CDR and ROS 1 wire) decodes to the same values through the
lazy store as through rosbags' own, and what the lazy store does not generate itself (a serialiser) is rosbags'."""

from __future__ import annotations

import copy
import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

import emgpost_ros.rosbag
from emgpost.errors import InputError
from emgpost_ros import lazydefs

from .bags import ROSBAGS, needs_shared


def _plain(ts: Any) -> Any:
    """The same store with rosbags' own cache: every function of a type generated at once."""
    out = copy.copy(ts)
    out.cache = {}
    return out


def _value(obj: Any) -> Any:
    if dataclasses.is_dataclass(obj):
        return (type(obj).__name__, {f.name: _value(getattr(obj, f.name)) for f in dataclasses.fields(obj)})
    if isinstance(obj, np.ndarray):
        return (obj.dtype.str, obj.tolist())
    if isinstance(obj, list | tuple):
        return [_value(x) for x in obj]
    return obj


def _decoded(path: Path) -> dict[str, Any]:
    """Per topic: each message decoded by the lazy store and by rosbags' own (or the error both give)."""
    out: dict[str, Any] = {}
    with emgpost_ros.rosbag.RosbagSource(path) as source:
        for topic, ms in source.collect(sorted(source.topics())).items():
            if ms.typestore is None or not len(ms.raws):
                continue
            assert getattr(ms.typestore, lazydefs.MARK, False)
            plain = _plain(ms.typestore)
            deser = plain.deserialize_ros1 if ms.wire == "ros1" else plain.deserialize_cdr
            lazy, ref = [], []
            for raw in ms.raws:
                try:
                    lazy.append(_value(ms.decode(raw)))
                except Exception as exc:  # a message rosbags cannot decode either (a made-up definition)
                    lazy.append(type(exc).__name__)
                try:
                    ref.append(_value(deser(raw, ms.typename)))
                except Exception as exc:
                    ref.append(type(exc).__name__)
            out[topic] = (lazy, ref)
    return out


def _units() -> list[Path]:
    files = [p for p in ROSBAGS.rglob("*") if p.is_file() and p.suffix in (".bag", ".mcap", ".db3")]
    return sorted({*files, *(p.parent for p in ROSBAGS.rglob("metadata.yaml"))})


@needs_shared
def test_every_real_message_decodes_as_with_rosbags_own_store() -> None:
    decoded = 0
    for path in _units():
        try:
            topics = _decoded(path)
        except InputError:
            continue  # a bag the reader refuses (tests/plugins/readers/test_bag_third_party.py says which)
        for topic, (lazy, ref) in topics.items():
            assert lazy == ref, (path, topic)
            decoded += len(lazy)
    assert decoded > 20_000


def test_what_it_does_not_generate_is_rosbags_own() -> None:
    ts = lazydefs.install(get_typestore(Stores.ROS2_HUMBLE))
    plain = get_typestore(Stores.ROS2_HUMBLE)
    types = plain.types
    header = types["std_msgs/msg/Header"](types["builtin_interfaces/msg/Time"](3, 4), "frame")
    pose = types["geometry_msgs/msg/Pose"](
        types["geometry_msgs/msg/Point"](1.0, 2.0, 3.0), types["geometry_msgs/msg/Quaternion"](0.0, 0.0, 0.0, 1.0)
    )
    msg = types["geometry_msgs/msg/PoseStamped"](header, pose)
    raw = plain.serialize_cdr(msg, "geometry_msgs/msg/PoseStamped")
    assert bytes(ts.serialize_cdr(msg, "geometry_msgs/msg/PoseStamped")) == bytes(raw)  # the full Msgdef
    assert _value(ts.deserialize_cdr(raw, "geometry_msgs/msg/PoseStamped")) == _value(msg)
    ros1 = plain.serialize_ros1(msg, "geometry_msgs/msg/PoseStamped")
    assert _value(ts.deserialize_ros1(ros1, "geometry_msgs/msg/PoseStamped")) == _value(msg)
    with pytest.raises(KeyError):  # an unknown type fails as in rosbags
        ts.deserialize_cdr(raw, "no_such/msg/Type")


def test_a_store_already_in_use_is_left_alone() -> None:
    ts = get_typestore(Stores.EMPTY)
    ts.register(get_typestore(Stores.ROS2_HUMBLE).fielddefs)
    ts.get_msgdef("std_msgs/msg/Header")
    cache = ts.cache
    assert lazydefs.install(ts) is ts and ts.cache is cache and not getattr(ts, lazydefs.MARK, False)
