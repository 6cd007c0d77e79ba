"""rosbags' per-type (de)serialisers generated on first use of each, not all thirteen at a type's first message.

A rosbags typestore builds a type's ``Msgdef`` the first time a message of it is
decoded: thirteen generated and compiled functions (CDR and ROS 1, both
endiannesses, serialisers, size functions, converters), and those of every
nested type. A reader only deserialises, so for the pose and EMG types of a
60 s recording that is about 20 ms of compiling, 90 % of it never called.

:func:`install` gives a typestore a cache whose entries generate each function
with rosbags' own generator the first time it is asked for; the functions are
rosbags' own, so a message decodes to the same object. Anything else about a
type (the serialisers, the converters) is the full ``Msgdef`` rosbags builds.
Where the rosbags in use is not laid out as this module expects, the typestore is
left as it is.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

MARK = "_emgpost_lazy_msgdefs"


def _generators() -> dict[str, Callable[[Any, Any], Any]] | None:
    """Each lazily made attribute of a Msgdef and how rosbags generates it from (fields, typestore)."""
    try:
        from rosbags.serde.cdr import generate_deserialize_cdr, generate_getsize_cdr
        from rosbags.serde.ros1 import generate_deserialize_ros1, generate_getsize_ros1
    except ImportError:
        return None
    return {
        "deserialize_cdr_le": lambda f, ts: generate_deserialize_cdr(f, ts, "le"),
        "deserialize_cdr_be": lambda f, ts: generate_deserialize_cdr(f, ts, "be"),
        "deserialize_ros1": generate_deserialize_ros1,
        "getsize_cdr": lambda f, ts: generate_getsize_cdr(f, ts)[0],
        "size_cdr": lambda f, ts: generate_getsize_cdr(f, ts)[1],
        "getsize_ros1": lambda f, ts: generate_getsize_ros1(f, ts)[0],
        "size_ros1": lambda f, ts: generate_getsize_ros1(f, ts)[1],
    }


class _LazyMsgdef:
    """A type's Msgdef whose functions are generated when first read."""

    def __init__(self, ts: Any, typename: str, made: dict[str, Callable[[Any, Any], Any]]) -> None:
        from rosbags.typesys.base import normalize_fieldname

        self.name = typename
        self.fields = [(normalize_fieldname(name), desc) for name, desc in ts.fielddefs[typename][1]]
        self.cls = ts.types[typename]
        self._ts, self._made = ts, made

    def __getattr__(self, attr: str) -> Any:
        if attr.startswith("_"):
            raise AttributeError(attr)
        make = self._made.get(attr)
        value = make(self.fields, self._ts) if make is not None else getattr(self._full(), attr)
        setattr(self, attr, value)
        return value

    def _full(self) -> Any:
        """rosbags' complete Msgdef of this type, generated as rosbags generates it (with a plain cache)."""
        ts = self._ts
        lazy, ts.cache = ts.cache, {}
        try:
            return type(ts).get_msgdef(ts, self.name)
        finally:
            ts.cache = lazy


class _LazyCache(dict[str, Any]):
    """``Typestore.cache``: every type the store defines is 'in' it; an entry is made when first looked up."""

    def __init__(self, ts: Any, made: dict[str, Callable[[Any, Any], Any]]) -> None:
        super().__init__()
        self._ts, self._made = ts, made

    def __contains__(self, key: object) -> bool:
        return dict.__contains__(self, key) or key in self._ts.fielddefs

    def __missing__(self, key: str) -> Any:
        value = self[key] = _LazyMsgdef(self._ts, key, self._made)
        return value


def install(ts: Any) -> Any:
    """``ts`` with the lazy cache (once; a store already used, or an unexpected rosbags, is left alone)."""
    made = _generators()
    cache = getattr(ts, "cache", None)
    if made is None or getattr(ts, MARK, False) or not isinstance(cache, dict) or cache:
        return ts
    if not (hasattr(ts, "fielddefs") and hasattr(ts, "types") and hasattr(type(ts), "get_msgdef")):
        return ts
    ts.cache = _LazyCache(ts, made)
    setattr(ts, MARK, True)
    return ts
