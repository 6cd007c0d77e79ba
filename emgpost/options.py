"""What a job option is: one ``Opt`` on each ``JobOptions`` field, and what is generated from it.

A field of ``emgpost.job.JobOptions`` (or of a nested group such as ``SigmaOptions``)
carries its command-line flag, help, unit, bounds and job-file key as
``dataclasses.field(metadata={"opt": Opt(...)})`` (``opt(default, ...)`` writes that). From
the fields alone come:

* the job-file JSON Schema (``job_schema``), which ``emgpost.jobs.config`` validates with jsonschema;
* the mapping between a job file's keys and the fields (``from_doc``, ``to_doc``);
* the bounds checks of a built ``JobOptions``, whatever made it (``check_bounds``);
* the click options of ``run``, ``batch`` and ``watch`` (``emgpost.app.flags``).

So adding a job option is one edit: a field with its ``Opt``. Every generator takes the
dataclass as an argument; the callers pass ``emgpost.job.JobOptions`` as it is when they run, so
a test that puts a subclass with a new field there sees it everywhere.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from typing import Any, Literal

from emgpost.errors import UsageError

Kind = Literal[
    "text", "number", "integer", "flag", "choice", "numbers", "names", "table", "exporter-tables", "pair", "group"
]

MAX_AXES = 64  # entries of --vmax/--amax/--axis-scale
MAX_NAMES = 64  # distinct entries of a list of names (--export): duplicates are dropped first
MAX_RATE_HZ = 100_000.0  # sampled exports
RATE_KEY = "rate"  # job-file key and --rate: export_options["*"]["rate"], every sampled export's rate


@dataclass(frozen=True, slots=True, kw_only=True)
class Opt:
    """How one field of a job's options is named, bounded and documented.

    ``lo``/``hi`` bound a number (or each number of ``numbers``/``pair``), ``lo_open``/``hi_open``
    make a bound exclusive. ``scale`` is the job file's and the command line's unit per field
    unit (degrees for a field in radians). ``load``/``dump`` convert between the job file's value and
    the field's where ``kind`` alone does not say how; ``parse`` turns the command line's text into
    the job file's value.
    """

    help: str
    kind: Kind
    flag: str | None = None  # long command-line flag; None: job file and --set only
    short: str | None = None
    key: str | None = None  # job-file key; None: the field's name
    unit: str = ""
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    choices: tuple[Any, ...] = ()
    metavar: str | None = None
    negate: bool = False  # a flag that sets the field False (--no-orientation)
    scalar_ok: bool = False  # numbers: a single number stands for one value for every axis
    pair: str | None = None  # pair: the field holding the second number
    scale: float = 1.0
    schema: Mapping[str, Any] | None = None  # merged over the generated schema fragment
    load: Callable[[Any], Any] | None = None
    dump: Callable[[Any], Any] | None = None
    parse: Callable[[str], Any] | None = None
    part_of: str | None = None  # the second field of a pair: named, bounded and mapped by the first

    def bounds_text(self) -> str:
        lo = "-inf" if self.lo is None else f"{self.lo:g}"
        hi = "inf" if self.hi is None else f"{self.hi:g}"
        unit = f" {self.unit}" if self.unit else ""
        return f"{'(' if self.lo_open or self.lo is None else '['}{lo}, {hi}{')' if self.hi_open or self.hi is None else ']'}{unit}"


def opt(default: Any = dataclasses.MISSING, *, factory: Callable[[], Any] | None = None, **meta: Any) -> Any:
    """``dataclasses.field`` with its ``Opt`` (``help`` and ``kind`` are required)."""
    md = {"opt": Opt(**meta)}
    if factory is not None:
        return dataclasses.field(default_factory=factory, metadata=md)
    return dataclasses.field(default=default, metadata=md)


@dataclass(frozen=True, slots=True)
class Option:
    """One field and its ``Opt``, with the dotted path of its job-file key (``emg.mains``)."""

    field: dataclasses.Field[Any]
    opt: Opt
    path: str  # dotted job-file key
    attr: str  # dotted attribute path (emg.mains_hz)
    group: type | None = None  # a nested dataclass (kind "group")

    @property
    def key(self) -> str:
        return self.path.rpartition(".")[2]

    @property
    def label(self) -> str:
        """How the user names it: ``--rho-min (rho_min)``, or the job-file key when it has no flag."""
        return f"{self.opt.flag} ({self.path})" if self.opt.flag else self.path

    def default(self) -> Any:
        f = self.field
        if f.default is not dataclasses.MISSING:
            return f.default
        if f.default_factory is not dataclasses.MISSING:
            return f.default_factory()
        return None


def options(cls: type, prefix: str = "", attr_prefix: str = "") -> Iterator[Option]:
    """Every field of ``cls`` with an ``Opt``, groups included (a group, then its own fields)."""
    for f in dataclasses.fields(cls):
        o = f.metadata.get("opt")
        if not isinstance(o, Opt) or o.part_of is not None:
            continue
        path = prefix + (o.key or f.name)
        attr = attr_prefix + f.name
        if o.kind == "group":
            group: type | None = type(f.default) if f.default is not dataclasses.MISSING else None
            if group is None or not dataclasses.is_dataclass(group):
                raise TypeError(f"{cls.__name__}.{f.name}: a group option needs a dataclass default")
            yield Option(f, o, path, attr, group)
            yield from options(group, path + ".", attr + ".")
        else:
            yield Option(f, o, path, attr)


# ------------------------------------------------------------------ the job-file schema


def _plain(x: float) -> float | int:
    return int(x) if float(x).is_integer() and abs(x) < 2**53 else x


def _number_schema(o: Opt, integer: bool = False) -> dict[str, Any]:
    out: dict[str, Any] = {"type": "integer" if integer else "number"}
    if o.lo is not None:
        out["exclusiveMinimum" if o.lo_open else "minimum"] = _plain(o.lo)
    if o.hi is not None:
        out["exclusiveMaximum" if o.hi_open else "maximum"] = _plain(o.hi)
    return out


def _fragment(item: Option, default: Any, cls_of_group: Callable[[type], dict[str, Any]]) -> dict[str, Any]:
    o = item.opt
    frag: dict[str, Any]
    if o.kind == "text":
        frag = {"type": "string"}
    elif o.kind in ("number", "integer"):
        frag = _number_schema(o, o.kind == "integer")
    elif o.kind == "flag":
        frag = {"type": "boolean"}
    elif o.kind == "choice":
        frag = {"enum": list(o.choices)}
    elif o.kind == "numbers":
        frag = {"type": "array", "minItems": 1, "maxItems": MAX_AXES, "items": _number_schema(o)}
        if o.scalar_ok:
            frag = {**_number_schema(o), **frag, "type": ["number", "array"]}
    elif o.kind == "pair":
        frag = {"type": "array", "minItems": 2, "maxItems": 2, "items": _number_schema(o)}
    elif o.kind == "names":
        frag = {"type": "array", "minItems": 1, "maxItems": MAX_NAMES, "items": {"type": "string"}}
    elif o.kind == "table":
        frag = {"type": "object"}
    elif o.kind == "exporter-tables":
        frag = {"type": "object", "additionalProperties": {"type": "object"}}
    else:  # group
        assert item.group is not None
        frag = cls_of_group(item.group)
    text = o.help
    if default is not None and "default" not in text:
        text = text.rstrip(".") + f" (default {json.dumps(default, ensure_ascii=False)})."
    frag["description"] = text
    return {**frag, **(o.schema or {})}


def _nested_schema(path: str, cls: type) -> dict[str, Any]:
    return group_schema(cls, path + ".")


def group_schema(cls: type, prefix: str = "") -> dict[str, Any]:
    """The JSON Schema of one options dataclass as a table: every key optional, no other key."""
    props: dict[str, Any] = {}
    doc = (cls.__doc__ or "").strip().splitlines()
    defaults = to_doc(cls())
    for item in options(cls, prefix):
        if "." in item.path[len(prefix) :]:
            continue  # a group's own fields are in its fragment
        default = None if item.opt.kind in ("group", "table", "exporter-tables") else defaults.get(item.key)
        props[item.key] = _fragment(item, default, functools.partial(_nested_schema, item.path))
        if item.opt.key is None and item.field.name == "export_options":
            props[RATE_KEY] = {**_number_schema(RATE), "description": RATE.help}
    out: dict[str, Any] = {"type": "object", "additionalProperties": False, "properties": props}
    if doc and prefix:
        out["description"] = doc[0]
    return out


RATE = Opt(
    help='Sample rate [Hz] of sampled exports (default: the demonstration\'s); the same as export_options."*".rate',
    kind="number",
    flag="--rate",
    unit="Hz",
    lo=0.0,
    hi=MAX_RATE_HZ,
    lo_open=True,
)


def job_schema(cls: type) -> dict[str, Any]:
    """The job-file schema of the options dataclass ``cls``: its keys only (the config adds report, inputs)."""
    return group_schema(cls)


# ------------------------------------------------------------------ job file <-> fields


def _load(item: Option, value: Any) -> Any:
    o = item.opt
    if o.load is not None:
        return o.load(value)
    if o.kind == "number":
        return float(value) * (1.0 / o.scale if o.scale != 1.0 else 1.0)
    if o.kind == "integer":
        return int(value)
    if o.kind in ("numbers",):
        return tuple(float(v) for v in value) if isinstance(value, (list, tuple)) else (float(value),)
    if o.kind == "pair":
        return tuple(float(v) / o.scale for v in value)
    if o.kind == "names":
        return unique_names(value)
    if o.kind == "table":
        return dict(value)
    if o.kind == "exporter-tables":
        return {str(k): dict(v) for k, v in value.items()}
    return value


def unique_names(values: Any) -> tuple[str, ...]:
    """A list of names as a job takes it: each once, in the order first given (``-e krl -e krl`` is one krl)."""
    return tuple(dict.fromkeys(str(v) for v in values))


def _dump(item: Option, value: Any) -> Any:
    o = item.opt
    if o.dump is not None:  # it says what None is in the file (emg.channels = 0, emg.mains = "none")
        return o.dump(value)
    if value is None:
        return None
    if o.kind == "pair":
        return [v * o.scale for v in value]
    if o.kind == "number" and o.scale != 1.0:
        return value * o.scale
    if isinstance(value, tuple):
        return list(value)
    if isinstance(value, dict):
        return {k: dict(v) if isinstance(v, dict) else v for k, v in value.items()}
    return value


def from_doc(doc: Mapping[str, Any], cls: type) -> Any:
    """The options dataclass ``cls`` from a job file already checked against its schema."""
    kw: dict[str, Any] = {}
    for item in options(cls):
        if "." in item.path or item.key not in doc:
            continue
        value = doc[item.key]
        if item.opt.kind == "group":
            assert item.group is not None
            kw[item.field.name] = from_doc(value, item.group)
        elif item.opt.kind == "pair":
            assert item.opt.pair is not None
            kw[item.field.name], kw[item.opt.pair] = _load(item, value)
        else:
            kw[item.field.name] = _load(item, value)
    if RATE_KEY in doc and "export_options" in {f.name for f in dataclasses.fields(cls)}:
        tables = dict(kw.get("export_options", {}))
        tables["*"] = {**tables.get("*", {}), "rate": float(doc[RATE_KEY])}
        kw["export_options"] = tables
    return cls(**kw)


def to_doc(obj: Any) -> dict[str, Any]:
    """The job-file table of an options dataclass: every key with a value (None is left out)."""
    out: dict[str, Any] = {}
    for item in options(type(obj)):
        if "." in item.path:
            continue
        value = getattr(obj, item.field.name)
        if item.opt.kind == "group":
            out[item.key] = to_doc(value)
            continue
        if item.opt.kind == "pair":
            assert item.opt.pair is not None
            value = (value, getattr(obj, item.opt.pair))
        if item.opt.kind in ("table", "exporter-tables") and not value:
            continue
        dumped = _dump(item, value)
        if dumped is not None:
            out[item.key] = dumped
    return out


# ------------------------------------------------------------------ bounds of built options


def _number(label: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) and not hasattr(value, "__float__"):
        raise UsageError(f"{label} must be a number, got {value!r}")
    try:
        return float(value)
    except (TypeError, ValueError):
        raise UsageError(f"{label} must be a number, got {value!r}") from None


def in_bounds(label: str, value: Any, o: Opt, *, integer: bool = False) -> float:
    """``value`` as a float, or a UsageError naming ``label``, the bounds and the unit."""
    x = _number(label, value)
    if not math.isfinite(x):
        raise UsageError(f"{label} must be a finite number in {o.bounds_text()}, got {value}")
    low = o.lo is not None and (x <= o.lo if o.lo_open else x < o.lo)
    high = o.hi is not None and (x >= o.hi if o.hi_open else x > o.hi)
    if low or high or (integer and x != int(x)):
        what = "an integer" if integer else "a number"
        raise UsageError(f"{label} must be {what} in {o.bounds_text()}, got {value}")
    return x


def check_bounds(obj: Any) -> None:
    """Every bounded field of an options dataclass (groups included) is finite and within its ``Opt``'s bounds."""
    for item in options(type(obj)):
        target = obj
        for part in item.attr.split(".")[:-1]:
            target = getattr(target, part)
        value = getattr(target, item.field.name)
        o = item.opt
        if value is None or o.kind not in ("number", "integer", "numbers", "pair", "choice"):
            continue
        if o.kind == "choice":
            shown = o.dump(value) if o.dump is not None else value
            if shown not in o.choices:
                raise UsageError(f"{item.label} must be one of {', '.join(map(str, o.choices))}, got {shown!r}")
            continue
        if o.lo is None and o.hi is None:
            continue
        if o.kind == "pair":
            assert o.pair is not None
            values = [v * o.scale for v in (value, getattr(target, o.pair))]
        elif o.kind == "numbers":
            values = [v * o.scale for v in value]
            if not values or len(values) > MAX_AXES:
                raise UsageError(f"{item.label} takes 1 to {MAX_AXES} values, got {len(values)}")
        else:
            values = [value * o.scale]
        for v in values:
            in_bounds(item.label, v, o, integer=o.kind == "integer")


@dataclass(frozen=True, slots=True)
class Rule:
    """A rule between fields of an options dataclass, declared beside the fields (``emgpost.job.RULES``).

    ``holds`` is called with the values of ``fields`` in order (each already within its own ``Opt``'s kind and
    bounds) and is true for an acceptable combination. ``message`` names what to do; it is formatted with the
    fields' values by name, in the units of the command line and the job file (``{orientation_rho_min:g}`` in
    degrees: a field's ``Opt.scale``, or its pair's).
    """

    fields: tuple[str, ...]
    holds: Callable[..., bool]
    message: str


def _shown_scale(cls: type, name: str) -> float:
    """The command line's unit per field unit: the field's own ``Opt.scale``, or that of the pair it is part of."""
    fields = {f.name: f.metadata.get("opt") for f in dataclasses.fields(cls)}
    own = fields.get(name)
    if isinstance(own, Opt) and own.part_of is None:
        return own.scale
    owner = next((o for o in fields.values() if isinstance(o, Opt) and o.pair == name), None)
    return owner.scale if owner is not None else 1.0


def check_rules(obj: Any, rules: tuple[Rule, ...]) -> None:
    """The first rule ``obj`` breaks, as a UsageError with its message (exit 2); the one place rules are checked."""
    for rule in rules:
        values = [getattr(obj, name) for name in rule.fields]
        if not rule.holds(*values):
            scales = [_shown_scale(type(obj), name) for name in rule.fields]
            shown = {n: v * k if k != 1.0 else v for n, v, k in zip(rule.fields, values, scales, strict=True)}
            raise UsageError(rule.message.format(**shown))


def replace(obj: Any, values: Mapping[str, Any]) -> Any:
    """``obj`` with fields set from ``values`` (dotted attribute paths: ``emg.mains_hz``); option tables are merged
    key by key (per exporter for export options), so a flag adds to a job file's table instead of dropping it."""
    if not values:
        return obj
    by_field: dict[str, Any] = {}
    nested: dict[str, dict[str, Any]] = {}
    for path, value in values.items():
        head, dot, rest = path.partition(".")
        if dot:
            nested.setdefault(head, {})[rest] = value
        else:
            by_field[head] = value
    kinds = {f.name: f.metadata["opt"].kind for f in dataclasses.fields(obj) if isinstance(f.metadata.get("opt"), Opt)}
    for name, value in list(by_field.items()):
        old = getattr(obj, name)
        if kinds.get(name) == "table":
            by_field[name] = {**old, **value}
        elif kinds.get(name) == "exporter-tables":
            merged = {k: dict(v) for k, v in old.items()}
            for exporter, table in value.items():
                merged[exporter] = {**merged.get(exporter, {}), **table}
            by_field[name] = merged
    for name, sub in nested.items():
        by_field[name] = replace(getattr(obj, name), sub)
    return dataclasses.replace(obj, **by_field)


# ------------------------------------------------------------------ exporter options (emgpost.types.ExportOption)
#
# The schemas an exporter declares for its options, built here so every exporter writes its bounds the same way;
# emgpost.jobs.options validates the given values against them (jsonschema) before the read, and `emgpost backends`
# shows them with ``describe``.

IDENTIFIER_PATTERN = "^[A-Za-z][A-Za-z0-9_]*$"  # a program/module/data name in KRL, RAPID, URScript and C


def number(lo: float, hi: float, *, lo_open: bool = False, hi_open: bool = False) -> dict[str, Any]:
    """A finite number in [lo, hi] (``lo_open``/``hi_open``: that bound excluded)."""
    return {
        "type": "number",
        "exclusiveMinimum" if lo_open else "minimum": _plain(lo),
        "exclusiveMaximum" if hi_open else "maximum": _plain(hi),
    }


def integer(lo: int, hi: int) -> dict[str, Any]:
    """An integer in lo..hi (not a float, not a bool)."""
    return {"type": "integer", "minimum": lo, "maximum": hi}


def text(max_length: int, *, min_length: int = 0, pattern: str | None = None) -> dict[str, Any]:
    """A string of at most ``max_length`` characters (and matching ``pattern``)."""
    out: dict[str, Any] = {"type": "string", "minLength": min_length, "maxLength": max_length}
    if pattern is not None:
        out["pattern"] = pattern
    return out


def identifier(max_length: int) -> dict[str, Any]:
    """A name: a letter, then letters, digits or ``_``, at most ``max_length`` characters."""
    return text(max_length, min_length=1, pattern=IDENTIFIER_PATTERN)


def choice(*values: Any) -> dict[str, Any]:
    """One of ``values``."""
    return {"enum": list(values)}


def flag() -> dict[str, Any]:
    """true or false."""
    return {"type": "boolean"}


def numbers(*items: Mapping[str, Any]) -> dict[str, Any]:
    """A list of exactly ``len(items)`` values, each its own schema (e.g. x, y, z then rx, ry, rz)."""
    return {"type": "array", "prefixItems": [dict(i) for i in items], "items": False, "minItems": len(items)}


def any_of(*schemas: Mapping[str, Any]) -> dict[str, Any]:
    """Any one of ``schemas`` (``"tolerance"``, ``"none"`` or a number)."""
    return {"anyOf": [dict(s) for s in schemas]}


def _bound_text(schema: Mapping[str, Any]) -> str:
    lo = schema.get("minimum", schema.get("exclusiveMinimum"))
    hi = schema.get("maximum", schema.get("exclusiveMaximum"))
    if schema.get("type") == "integer":
        return f"an integer in {lo}..{hi}"
    left = "(" if "exclusiveMinimum" in schema else "["
    right = ")" if "exclusiveMaximum" in schema else "]"
    return f"a number in {left}{lo:g}, {hi:g}{right}"


def _describe_tuple(parts: list[str]) -> str:
    """``3 values, each …``, or ``4 values: 3 x …, then 1 x …`` (runs of equal neighbours)."""
    runs: list[list[Any]] = []  # [count, text] of equal neighbours: "3 x a number in [-1, 1]"
    for part in parts:
        if runs and runs[-1][1] == part:
            runs[-1][0] += 1
        else:
            runs.append([1, part])
    if len(runs) == 1:
        return f"{len(parts)} values, each {parts[0]}"
    return f"{len(parts)} values: " + ", then ".join(f"{n} x {text}" for n, text in runs)


def describe(schema: Mapping[str, Any]) -> str:
    """A short text of what ``schema`` accepts: ``a number in (0, 2]``, ``spl|lin``, ``an identifier (<= 24)``."""
    if "anyOf" in schema:
        return " or ".join(describe(s) for s in schema["anyOf"])
    if "const" in schema:
        return json.dumps(schema["const"])
    if "enum" in schema:
        return "|".join(v if isinstance(v, str) and v else json.dumps(v) for v in schema["enum"])
    kind = schema.get("type")
    if kind in ("number", "integer"):
        return _bound_text(schema)
    if kind == "boolean":
        return "true|false"
    if kind == "string":
        if schema.get("pattern") == IDENTIFIER_PATTERN:
            return f"an identifier of at most {schema.get('maxLength')} characters"
        pattern = f" matching {schema['pattern']}" if "pattern" in schema else ""
        return f"text of at most {schema.get('maxLength')} characters{pattern}"
    if kind == "array" and "prefixItems" in schema:
        return _describe_tuple([describe(i) for i in schema["prefixItems"]])
    if kind == "array" and isinstance(schema.get("items"), Mapping):
        return f"{schema.get('minItems', 0)} to {schema.get('maxItems')} values, each {describe(schema['items'])}"
    return json.dumps(schema)


def unbounded(schema: Mapping[str, Any], where: str = "value") -> list[str]:
    """The parts of an exporter option's schema that accept values without a finite bound (empty: bounded).

    A number or integer needs a finite minimum and maximum, a string a ``maxLength`` (or an ``enum``/``const``), an
    array a bounded length and bounded items; ``anyOf`` is bounded when each alternative is.
    """

    def finite(key_a: str, key_b: str) -> bool:
        v = schema.get(key_a, schema.get(key_b))
        return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)

    if "anyOf" in schema:
        return [p for i, s in enumerate(schema["anyOf"]) for p in unbounded(s, f"{where} (alternative {i + 1})")]
    if "const" in schema or "enum" in schema:
        return []
    kind = schema.get("type")
    if kind in ("number", "integer"):
        ok = finite("minimum", "exclusiveMinimum") and finite("maximum", "exclusiveMaximum")
        return [] if ok else [f"{where}: a {kind} without a finite minimum and maximum"]
    if kind == "boolean":
        return []
    if kind == "string":
        ok = isinstance(schema.get("maxLength"), int)
        return [] if ok else [f"{where}: a string without maxLength"]
    if kind == "array":
        if "prefixItems" in schema and schema.get("items") is False:
            return [p for i, s in enumerate(schema["prefixItems"]) for p in unbounded(s, f"{where}[{i}]")]
        if isinstance(schema.get("items"), Mapping) and isinstance(schema.get("maxItems"), int):
            return unbounded(schema["items"], f"{where}[]")
        return [f"{where}: an array without a bounded length (prefixItems with items false, or maxItems)"]
    return [f"{where}: no type, enum or anyOf"]
