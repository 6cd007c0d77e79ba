"""Job files: a TOML file → ``JobOptions``, validated against ``emgpost/schemas/job.schema.json``.

Every key is optional and mirrors an option of ``emgpost run`` (``lambda``
for ``--lambda``, ``[emg]`` for the sEMG chain, ``[reader_options]`` …).
Errors name the file, the key and the valid choices. Values given on the
command line (``overrides``) replace the file's, key by key, and are
validated the same way.

The validator here implements the part of JSON Schema the job schema uses
(type, enum, properties, additionalProperties, minimum, exclusiveMinimum,
minItems, maxItems, items), so loading a job file needs no extra package;
the tests check the schema itself with ``jsonschema``.
"""

from __future__ import annotations

import dataclasses
import difflib
import fnmatch
import hashlib
import json
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from emgpost.run import pipeline
from emgpost.errors import ConfigError
from emgpost.semg.stage import StiffnessOptions

SCHEMA_RESOURCE = "schemas/job.schema.json"  # package data of emgpost, read with importlib.resources
PLUGIN_KEYS = {"reader": "reader", "mapper": "mapper", "constraints": "constraint", "solver": "solver"}


@dataclass(frozen=True, slots=True, kw_only=True)
class JobConfig:
    """A validated job file: the job's options plus what batch and watch do around it."""

    options: pipeline.JobOptions = pipeline.JobOptions()  # noqa: RUF009 - frozen, as Job.options
    report: bool = True
    source: str = "defaults"  # the file it came from (and "+ command line")
    # [[inputs]] sections: (glob, keys) in file order, over ``base`` (the file without them), under ``overrides``
    sections: tuple[tuple[str, Mapping[str, Any]], ...] = ()
    base: Mapping[str, Any] = dataclasses.field(default_factory=dict, compare=False)
    overrides: Mapping[str, Any] = dataclasses.field(default_factory=dict, compare=False)

    def digest(self) -> str:
        """sha256 of everything that changes the outputs (options and report)."""
        return config_hash(self.options, report=self.report)

    def section_for(self, relpath: str | Path) -> tuple[int, str] | None:
        """(index, glob) of the first [[inputs]] section whose glob matches ``relpath`` (or its file name)."""
        rel = Path(relpath).as_posix()
        for i, (glob, _) in enumerate(self.sections):
            if fnmatch.fnmatchcase(rel, glob) or fnmatch.fnmatchcase(Path(rel).name, glob):
                return i, glob
        return None

    def for_input(self, relpath: str | Path, *, host: Any = None) -> JobConfig:
        """The configuration of one input: the first matching [[inputs]] section over the file, the command line over both."""
        hit = self.section_for(relpath)
        if hit is None:
            return self
        i, glob = hit
        doc = merge(merge(self.base, self.sections[i][1]), self.overrides)
        return from_mapping(doc, host=host, source=f"{self.source} [[inputs]] #{i + 1} ({glob})")


def schema() -> dict[str, Any]:
    """The job schema (``emgpost/schemas/job.schema.json``, package data)."""
    res = resources.files("emgpost").joinpath(SCHEMA_RESOURCE)
    try:
        return json.loads(res.read_text(encoding="utf-8"))
    except OSError as exc:  # a broken install without the package data
        raise ConfigError(f"the job schema {res} is missing ({exc}); reinstall emgpost") from None


def config_hash(opts: pipeline.JobOptions, *, report: bool = True) -> str:
    """A stable hash of a job's options, as recorded beside batch and watch outputs."""
    doc = {"options": pipeline._jsonable(dataclasses.asdict(opts)), "report": report}
    return hashlib.sha256(json.dumps(doc, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


# ------------------------------------------------------------------ validation

_TYPES: dict[str, tuple[type, ...]] = {
    "object": (dict,), "array": (list, tuple), "string": (str,), "boolean": (bool,), "integer": (int,), "number": (int, float),
}


def _is(value: Any, kind: str) -> bool:
    if kind in ("integer", "number") and isinstance(value, bool):
        return False
    return isinstance(value, _TYPES[kind])


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, bool) or isinstance(b, bool):
        return a is b
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        return a == b
    return type(a) is type(b) and a == b


def _fmt(value: Any) -> str:
    return json.dumps(value) if isinstance(value, str) else repr(value)


def validate(doc: Any, sch: Mapping[str, Any], where: str = "") -> None:
    """Raise ``ConfigError`` naming the first key of ``doc`` that ``sch`` rejects."""
    key = where or "(top level)"
    if "enum" in sch and not any(_same(doc, c) for c in sch["enum"]):
        raise ConfigError(f"key {key!r}: {_fmt(doc)} is not a valid choice; valid choices: {', '.join(str(c) for c in sch['enum'])}")
    kind = sch.get("type")
    if kind is not None:
        kinds = [kind] if isinstance(kind, str) else list(kind)
        if not any(_is(doc, k) for k in kinds):
            raise ConfigError(f"key {key!r}: expected {' or '.join(kinds)}, got {_fmt(doc)} ({type(doc).__name__})")
    if isinstance(doc, (int, float)) and not isinstance(doc, bool):
        if "minimum" in sch and not doc >= sch["minimum"]:
            raise ConfigError(f"key {key!r}: must be >= {sch['minimum']}, got {doc}")
        if "exclusiveMinimum" in sch and not doc > sch["exclusiveMinimum"]:
            raise ConfigError(f"key {key!r}: must be > {sch['exclusiveMinimum']}, got {doc}")
        if "maximum" in sch and not doc <= sch["maximum"]:
            raise ConfigError(f"key {key!r}: must be <= {sch['maximum']}, got {doc}")
    if isinstance(doc, (list, tuple)):
        if "minItems" in sch and len(doc) < sch["minItems"]:
            raise ConfigError(f"key {key!r}: needs at least {sch['minItems']} item(s), got {len(doc)}")
        if "maxItems" in sch and len(doc) > sch["maxItems"]:
            raise ConfigError(f"key {key!r}: takes at most {sch['maxItems']} item(s), got {len(doc)}")
        if "items" in sch:
            for i, item in enumerate(doc):
                validate(item, sch["items"], f"{key}[{i}]")
    if isinstance(doc, dict):
        props: Mapping[str, Any] = sch.get("properties", {})
        extra = sch.get("additionalProperties", True)
        for name, value in doc.items():
            sub = f"{where}.{name}" if where else name
            if name in props:
                validate(value, props[name], sub)
            elif extra is False:
                close = difflib.get_close_matches(name, list(props), n=1)
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                where_txt = f" in [{where}]" if where else ""
                raise ConfigError(f"unknown key {sub!r}{where_txt}{hint}; valid keys: {', '.join(props)}")
            elif isinstance(extra, dict):
                validate(value, extra, sub)


# Keys that would name a program to run. A job file (or a service client's job
# request) chooses options, never an executable: a C compiler comes from $CC
# in the environment of whoever runs emgpost.
EXECUTABLE_KEYS = frozenset({
    "cc", "cxx", "compiler", "c_compiler", "cxx_compiler", "exe", "executable", "command", "cmd", "program_path",
    "linker", "ld", "shell", "interpreter",
})


def check_no_executables(doc: Any, where: str = "") -> None:
    """ConfigError for any key, at any depth, that names an executable (``export_options.fmu.cc`` …)."""
    if isinstance(doc, Mapping):
        for name, value in doc.items():
            sub = f"{where}.{name}" if where else str(name)
            if str(name).strip().lower().replace("-", "_") in EXECUTABLE_KEYS:
                raise ConfigError(
                    f"key {sub!r}: a job file does not choose programs to run; remove it "
                    "(for the FMU exporter's C compiler set $CC in the environment of emgpost)"
                )
            check_no_executables(value, sub)
    elif isinstance(doc, (list, tuple)):
        for i, item in enumerate(doc):
            check_no_executables(item, f"{where}[{i}]")


def check_plugins(doc: Mapping[str, Any], host: Any) -> None:
    """Plugin names in ``doc`` must be installed; the error names the key and the registered choices."""
    reg = host.registry
    named = [(k, kind, doc[k]) for k, kind in PLUGIN_KEYS.items() if k in doc]
    named += [(f"exporters[{i}]", "exporter", n) for i, n in enumerate(doc.get("exporters", []))]
    for key, kind, name in named:
        table = reg.objects[kind]
        if name not in table:
            close = difflib.get_close_matches(name, list(table), n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise ConfigError(f"key {key!r}: no {kind} named {name!r} is installed{hint}; valid choices: {', '.join(sorted(table)) or 'none'}")


# ------------------------------------------------------------------ loading


def read(path: Path) -> dict[str, Any]:
    """The raw table of a TOML job file; syntax errors name the file, line and column."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read the job file ({exc.strerror or exc})") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None


def set_dotted(doc: dict[str, Any], dotted: str, value: Any) -> None:
    """``doc["emg"]["mains"] = value`` for ``"emg.mains"``; used for command-line overrides."""
    parts = dotted.split(".")
    node = doc
    for p in parts[:-1]:
        nxt = node.get(p)
        if not isinstance(nxt, dict):
            nxt = node[p] = {}
        node = nxt
    node[parts[-1]] = value


def parse_assignments(pairs: tuple[str, ...] | list[str]) -> dict[str, Any]:
    """``KEY=VALUE`` strings (dotted keys, JSON or bare-string values) → a nested table."""
    out: dict[str, Any] = {}
    for pair in pairs:
        key, sep, raw = pair.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"--set must look like KEY=VALUE (e.g. rho_min=0.004, emg.mains=60), got {pair!r}")
        try:
            value = json.loads(raw)
        except json.JSONDecodeError:
            value = raw
        set_dotted(out, key.strip(), value)
    return out


def merge(base: Mapping[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    """``over`` replaces ``base`` key by key; tables are merged recursively."""
    out = dict(base)
    for k, v in over.items():
        out[k] = merge(out[k], v) if isinstance(v, Mapping) and isinstance(out.get(k), Mapping) else v
    return out


def _sections(doc: Mapping[str, Any], source: str) -> tuple[tuple[str, Mapping[str, Any]], ...]:
    """The [[inputs]] tables of a job file: each a ``glob`` and the keys it sets for the inputs it matches."""
    raw = doc.get("inputs", [])
    if not isinstance(raw, list) or not all(isinstance(s, Mapping) for s in raw):
        raise ConfigError(f"{source}: key 'inputs' must be [[inputs]] tables, each with a glob and the keys it sets")
    if len(raw) > MAX_SECTIONS:
        raise ConfigError(f"{source}: at most {MAX_SECTIONS} [[inputs]] sections, got {len(raw)}")
    out = []
    for i, s in enumerate(raw):
        glob = s.get("glob")
        if not isinstance(glob, str) or not glob.strip() or len(glob) > 1000:
            raise ConfigError(f"{source}: [[inputs]] #{i + 1} needs glob = \"PATTERN\" (e.g. \"*.bag\" or \"cell2/*.mcap\"), "
                              f"got {glob!r}")
        keys = {k: v for k, v in s.items() if k != "glob"}
        for bad in ("inputs", "report"):
            if bad in keys:
                raise ConfigError(f"{source}: [[inputs]] #{i + 1} ({glob}): key {bad!r} belongs at the top level of the job file")
        out.append((glob, keys))
    return tuple(out)


MAX_SECTIONS = 64


def from_mapping(doc: Mapping[str, Any], *, host: Any = None, source: str = "job file",
                 overrides: Mapping[str, Any] | None = None) -> JobConfig:
    """Validate ``doc`` (schema, then plugin names if ``host`` is given) and build the ``JobConfig``.

    ``doc`` may hold [[inputs]] sections; each is validated now, merged over the rest of ``doc`` and
    under ``overrides`` (the command line), so a bad section fails before any input is read.
    """
    if "inputs" in doc:
        sections = _sections(doc, source)
        base = {k: v for k, v in doc.items() if k != "inputs"}
        top = from_mapping(merge(base, overrides or {}), host=host, source=source)
        cfg = dataclasses.replace(top, sections=sections, base=base, overrides=dict(overrides or {}))
        for i in range(len(sections)):  # each section's whole job must be valid too
            try:
                from_mapping(merge(merge(base, sections[i][1]), overrides or {}), host=host, source=source)
            except ConfigError as exc:
                raise ConfigError(f"[[inputs]] #{i + 1} ({sections[i][0]}): {exc}") from None
        return cfg
    if overrides:
        doc = merge(doc, overrides)
    try:
        check_no_executables(doc)
        validate(dict(doc), schema())
        if host is not None:
            check_plugins(doc, host)
        if "lambda" in doc and "smoothing" in doc:
            raise ConfigError("keys 'lambda' and 'smoothing' exclude each other; give one")
        if doc.get("rho_min", 0.005) > doc.get("rho_max", 0.025):
            raise ConfigError(f"key 'rho_min' ({doc.get('rho_min', 0.005)} m) is larger than 'rho_max' ({doc.get('rho_max', 0.025)} m); swap them")
    except ConfigError as exc:
        raise ConfigError(f"{source}: {exc}") from None
    kw: dict[str, Any] = {}
    simple = ("reader", "mapper", "constraints", "solver", "smoothing", "rho_min", "rho_max", "n_start", "n_ratio", "search",
              "strategy", "cones", "facets", "exact", "safety", "orientation", "time_law", "speed", "accel", "allow_loosen",
              "program_share")
    for k in simple:
        if k in doc:
            kw[k] = doc[k]
    for k in ("smoothing", "rho_min", "rho_max", "n_ratio", "safety", "speed", "accel", "program_share"):
        if k in kw:
            kw[k] = float(kw[k])
    if "lambda" in doc:
        kw["lam"] = float(doc["lambda"])
    if "exporters" in doc:
        kw["exporters"] = tuple(doc["exporters"])
    if "axis_scale" in doc:
        kw["axis_scale"] = tuple(float(v) for v in doc["axis_scale"])
    for k in ("vmax", "amax"):
        if k in doc:
            v = doc[k]
            kw[k] = tuple(float(x) for x in v) if isinstance(v, (list, tuple)) else (float(v),)
    if "orientation_tol_deg" in doc:
        lo, hi = (math.radians(float(v)) for v in doc["orientation_tol_deg"])
        kw["orientation_rho_min"], kw["orientation_rho_max"] = lo, hi
    if "joint_tol" in doc:
        kw["joint_rho_min"], kw["joint_rho_max"] = (float(v) for v in doc["joint_tol"])
    for k in ("reader_options", "mapper_options", "constraint_options", "solver_options"):
        if k in doc:
            kw[k] = dict(doc[k])
    export_options = {name: dict(v) for name, v in doc.get("export_options", {}).items()}
    if "rate" in doc:
        export_options.setdefault("*", {})["rate"] = float(doc["rate"])
    if export_options:
        kw["export_options"] = export_options
    if "emg" in doc:
        e = doc["emg"]
        ekw: dict[str, Any] = {}
        for k in ("calibration", "causal", "expected_squeezes"):
            if k in e:
                ekw[k] = e[k]
        if "e_max" in e:
            ekw["e_max"] = float(e["e_max"])
        if "mvc_window" in e:
            ekw["mvc_window"] = (float(e["mvc_window"][0]), float(e["mvc_window"][1]))
        if "mains" in e:
            ekw["mains_hz"] = None if e["mains"] == "none" else float(e["mains"])
        if "channels" in e:
            ekw["channels"] = e["channels"] or None
        kw["emg"] = StiffnessOptions(**ekw)
    known = {f.name for f in dataclasses.fields(pipeline.JobOptions)}
    unsupported = sorted(k for k in kw if k not in known)
    if unsupported:  # the schema is ahead of this build's JobOptions
        raise ConfigError(f"{source}: this emgpost does not support {', '.join(unsupported)}; remove the key(s)")
    return JobConfig(options=pipeline.JobOptions(**kw), report=bool(doc.get("report", True)), source=source)


def load(path: Path | None, overrides: Mapping[str, Any] | None = None, *, host: Any = None) -> JobConfig:
    """The job file at ``path`` (or the defaults when None) with ``overrides`` from the command line applied."""
    doc = read(path) if path is not None else {}
    source = str(path) if path is not None else "defaults"
    if overrides:
        for a, b in (("lambda", "smoothing"), ("smoothing", "lambda")):
            if a in overrides and b not in overrides:
                doc.pop(b, None)  # λ and μ exclude each other: the command line's choice wins
                for s in doc.get("inputs", []) if isinstance(doc.get("inputs"), list) else []:
                    if isinstance(s, dict):
                        s.pop(b, None)
        source += " + command line"
    return from_mapping(doc, host=host, source=source, overrides=overrides)


def to_mapping(cfg: JobConfig) -> dict[str, Any]:
    """The job file equivalent of ``cfg`` (every key, defaults included), for ``emgpost config check``."""
    o = cfg.options
    doc: dict[str, Any] = {}
    for k in ("reader", "mapper", "constraints", "solver"):
        if getattr(o, k) is not None:
            doc[k] = getattr(o, k)
    if o.lam is not None:
        doc["lambda"] = o.lam
    for k in ("smoothing", "rho_min", "rho_max", "n_start", "n_ratio", "search", "strategy", "cones", "facets", "exact", "safety"):
        if getattr(o, k) is not None:
            doc[k] = getattr(o, k)
    doc["exporters"] = list(o.exporters)
    if o.axis_scale is not None:
        doc["axis_scale"] = list(o.axis_scale)
    if getattr(o, "allow_loosen", False):
        doc["allow_loosen"] = True
    if getattr(o, "program_share", None) is not None:
        doc["program_share"] = o.program_share
    for k in ("orientation", "time_law", "speed", "accel"):
        if hasattr(o, k):
            doc[k] = getattr(o, k)
    for k in ("vmax", "amax"):
        if getattr(o, k, None):
            doc[k] = list(getattr(o, k))
    if hasattr(o, "orientation_rho_min"):
        doc["orientation_tol_deg"] = [math.degrees(o.orientation_rho_min), math.degrees(o.orientation_rho_max)]
    if hasattr(o, "joint_rho_min"):
        doc["joint_tol"] = [o.joint_rho_min, o.joint_rho_max]
    doc["report"] = cfg.report
    for k in ("reader_options", "mapper_options", "constraint_options", "solver_options", "export_options"):
        if getattr(o, k):
            doc[k] = getattr(o, k)
    e = o.emg
    emg: dict[str, Any] = {"calibration": e.calibration, "mains": "none" if e.mains_hz is None else e.mains_hz, "causal": e.causal,
                           "channels": e.channels or 0, "expected_squeezes": e.expected_squeezes}
    if e.e_max is not None:
        emg["e_max"] = e.e_max
    if e.mvc_window is not None:
        emg["mvc_window"] = list(e.mvc_window)
    doc["emg"] = emg
    if cfg.sections:
        doc["inputs"] = [{"glob": g, **dict(keys)} for g, keys in cfg.sections]
    return doc
