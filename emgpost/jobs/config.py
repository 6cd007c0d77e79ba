"""Job files: a TOML file → ``JobOptions``, validated with jsonschema against the schema generated from
the ``JobOptions`` fields (``emgpost.options``; ``emgpost config --schema`` prints it).

Every key is optional and mirrors an option of ``emgpost run`` (``lambda`` for ``--lambda``, ``[emg]``
for the sEMG chain, ``[reader_options]`` …). Errors name the file, the key, what was expected and the
valid choices. Precedence, lowest first: the job file, its matching ``[[inputs]]`` section, ``--set``
(``overrides``, validated like the file), the explicit command-line flags (``flags``: field values,
checked like any ``JobOptions``).
"""

from __future__ import annotations

import dataclasses
import fnmatch
import hashlib
import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from emgpost import job as jobs
from emgpost import options as fields
from emgpost.errors import ConfigError, UsageError, did_you_mean
from emgpost.job import JobOptions
from emgpost.jobs import options as checks

if TYPE_CHECKING:  # imported where a document is validated: a run from flags alone never needs it
    import jsonschema

PLUGIN_KEYS = {"reader": "reader", "mapper": "mapper", "constraints": "constraint", "solver": "solver"}


@dataclass(frozen=True, slots=True, kw_only=True)
class JobConfig:
    """A validated job file: the job's options plus what batch and watch do around it."""

    options: JobOptions = JobOptions()  # frozen, as Job.options
    source: str = "defaults"  # the file it came from (and "+ command line")
    # [[inputs]] sections: (glob, keys) in file order, over ``base`` (the file without them), under ``overrides``
    sections: tuple[tuple[str, Mapping[str, Any]], ...] = ()
    base: Mapping[str, Any] = dataclasses.field(default_factory=dict, compare=False)
    overrides: Mapping[str, Any] = dataclasses.field(default_factory=dict, compare=False)
    flags: Mapping[str, Any] = dataclasses.field(
        default_factory=dict, compare=False
    )  # explicit CLI flags: field values

    def digest(self) -> str:
        """sha256 of everything that changes the outputs (the options, report included)."""
        return config_hash(self.options)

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
        return from_mapping(doc, host=host, source=f"{self.source} [[inputs]] #{i + 1} ({glob})", flags=self.flags)


SCHEMA_ID = "https://emgpost.dev/schemas/job/1"


def schema(cls: type | None = None) -> dict[str, Any]:
    """The job-file schema, generated from the fields of ``cls`` (default ``emgpost.job.JobOptions``) and the keys
    batch and watch add."""
    sch = fields.job_schema(cls or jobs.JobOptions)  # looked up now: a test may put a subclass with a new field there
    sch["properties"]["inputs"] = {
        "type": "array",
        "maxItems": MAX_SECTIONS,
        "items": {"type": "object"},
        "description": '[[inputs]] sections for mixed folders: each has glob = "PATTERN" (matched against the input\'s path '
        "relative to DIR, or its file name; the first matching section wins) and any job keys except inputs and "
        "report, e.g. reader, reader_options, mapper, export_options. A section's keys go over the rest of the "
        "file; --set and the command line go over both.",
    }
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "$id": SCHEMA_ID,
        "title": "emgpost job file (TOML)",
        "description": "Everything a job can be told, as a TOML file for `emgpost run/batch/watch --config FILE`. Every key is "
        "optional; an absent key keeps the default of `emgpost run`. Plugin names and exporter options are "
        "checked against the installed plugins when the file is loaded (`emgpost config check FILE`).",
        **sch,
    }


def config_hash(opts: JobOptions) -> str:
    """A stable hash of a job's options, as recorded beside batch and watch outputs (``report`` beside the other
    options, where it was before it became one: the hashes of existing outputs stay current)."""
    options = dataclasses.asdict(opts)
    doc = {"options": options, "report": options.pop("report") is not False}  # unset is batch's and watch's yes
    return hashlib.sha256(json.dumps(doc, sort_keys=True, separators=(",", ":"), default=str).encode()).hexdigest()


# ------------------------------------------------------------------ validation


def _fmt(value: Any) -> str:
    return json.dumps(value) if isinstance(value, str) else repr(value)


def _where(path: Any) -> str:
    out = ""
    for p in path:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else str(p))
    return out


def _message(err: jsonschema.ValidationError, name: Any) -> str:
    """One clear sentence for a jsonschema error: the key as the user wrote it, what was expected, what was found."""
    where = _where(err.absolute_path)
    key = name(where)
    v, x, kind = err.validator_value, err.instance, err.validator
    if kind == "additionalProperties" and isinstance(x, Mapping):
        return _unknown_keys([err])
    if kind == "enum":
        return f"{key}: {_fmt(x)} is not a valid choice; valid choices: {', '.join(str(c) for c in v)}"
    if kind == "type":
        kinds = [v] if isinstance(v, str) else list(v)
        return f"{key}: expected {' or '.join(kinds)}, got {_fmt(x)} ({type(x).__name__})"
    ops = {"minimum": ">=", "exclusiveMinimum": ">", "maximum": "<=", "exclusiveMaximum": "<"}
    if kind in ops:
        return f"{key}: must be {ops[kind]} {v:g}, got {x}"
    if kind == "minItems":
        return f"{key}: needs at least {v} item(s), got {len(x)}"
    if kind == "maxItems":
        return f"{key}: takes at most {v} item(s), got {len(x)}"
    return f"{key}: {err.message}"


def _unknown_keys(errs: list[jsonschema.ValidationError]) -> str:
    """Every unknown key of a job file in one line, each with its "did you mean", then the valid keys of each table."""
    parts: list[str] = []
    valid: dict[str, list[str]] = {}
    for err in errs:
        where, x = _where(err.absolute_path), err.instance
        props = list(err.schema.get("properties", {}))
        valid[where] = props
        for extra in (k for k in x if k not in props):
            sub = f"{where}.{extra}" if where else extra
            inside = f" in [{where}]" if where else ""
            parts.append(f"unknown key {sub!r}{inside}{did_you_mean(extra, props)}")
    tables = "; ".join(
        f"valid keys{f' in [{where}]' if where else ''}: {', '.join(props)}" for where, props in valid.items()
    )
    return f"{', '.join(parts)}; {tables}"


def validate(doc: Any, sch: Mapping[str, Any], *, name: Any = None) -> None:
    """Raise ``ConfigError`` naming the key of ``doc`` that ``sch`` rejects (``name``: how a key path is shown);
    every unknown key at once, so one run shows them all."""
    import jsonschema

    validator = jsonschema.Draft202012Validator(sch)
    errors = list(validator.iter_errors(doc))
    unknown = [e for e in errors if e.validator == "additionalProperties" and isinstance(e.instance, Mapping)]
    if unknown:
        raise ConfigError(_unknown_keys(unknown))
    err = jsonschema.exceptions.best_match(errors)
    if err is not None:
        raise ConfigError(_message(err, name or (lambda where: f"key {where or '(top level)'!r}")))


# Keys that would name a program to run. A job file (or a service client's job
# request) chooses options, never an executable: a C compiler comes from $CC
# in the environment of whoever runs emgpost.
EXECUTABLE_KEYS = frozenset(
    {
        "cc",
        "cxx",
        "compiler",
        "c_compiler",
        "cxx_compiler",
        "exe",
        "executable",
        "command",
        "cmd",
        "program_path",
        "linker",
        "ld",
        "shell",
        "interpreter",
    }
)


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
            hint = did_you_mean(name, list(table))
            raise ConfigError(
                f"key {key!r}: no {kind} named {name!r} is installed{hint}; valid choices: {', '.join(sorted(table)) or 'none'}"
            )
    if isinstance(doc.get("export_options"), Mapping):
        exporters = doc.get("exporters") or list(JobOptions().exporters)
        try:
            checks.check_export_options(doc["export_options"], exporters, reg)
        except UsageError as exc:
            raise ConfigError(f"key 'export_options': {exc}") from None


# ------------------------------------------------------------------ loading


MAX_JOB_FILE_BYTES = 1 << 20  # a job file is a page of settings; anything larger is not one (docs/limits.md)
MAX_NESTING = 16  # tables and arrays inside each other; a job file needs three


def read(path: Path) -> dict[str, Any]:
    """The raw table of a TOML job file; syntax errors name the file, line and column."""
    try:
        with Path(path).open("rb") as fh:
            data = fh.read(MAX_JOB_FILE_BYTES + 1)
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read the job file ({exc.strerror or exc})") from None
    if len(data) > MAX_JOB_FILE_BYTES:
        raise ConfigError(f"{path}: a job file of more than {MAX_JOB_FILE_BYTES} bytes is refused; is it a job file?")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise ConfigError(
            f"{path}: line {line}: byte 0x{data[exc.start]:02x} is not UTF-8; TOML job files are UTF-8 "
            "(comments too): save the file as UTF-8"
        ) from None
    import tomllib  # a job file's only: a run from flags alone never parses TOML

    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    except RecursionError:
        doc = None
    if doc is None or _depth(doc) > MAX_NESTING:
        raise ConfigError(f"{path}: tables or arrays nested more than {MAX_NESTING} deep; a job file needs three")
    return doc


def _depth(doc: Any) -> int:
    """How deep tables and arrays nest, without recursion (so no input can exhaust the stack)."""
    deepest, stack = 0, [(doc, 0)]
    while stack:
        node, d = stack.pop()
        deepest = max(deepest, d)
        if d <= MAX_NESTING and isinstance(node, dict | list):
            stack.extend((v, d + 1) for v in (node.values() if isinstance(node, dict) else node))
    return deepest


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
    """``KEY=VALUE`` strings (dotted keys, JSON or bare-string values) → a nested table.

    ``EXPORTER.KEY`` (a head that is no job-file key, e.g. ``krl.motion=lin``) is ``export_options.EXPORTER.KEY``.
    """
    out: dict[str, Any] = {}
    for pair in pairs:
        key, sep, raw = pair.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"--set must look like KEY=VALUE (e.g. rho_min=0.004, emg.mains=60), got {pair!r}")
        try:
            value = json.loads(raw)
        except json.JSONDecodeError:
            value = raw
        key = key.strip()
        head, dot, _ = key.partition(".")
        if dot and head not in schema()["properties"]:
            key = f"export_options.{key}"  # krl.motion=lin: an exporter's option
        set_dotted(out, key, value)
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
            raise ConfigError(
                f'{source}: [[inputs]] #{i + 1} needs glob = "PATTERN" (e.g. "*.bag" or "cell2/*.mcap"), got {glob!r}'
            )
        keys = {k: v for k, v in s.items() if k != "glob"}
        for bad in ("inputs", "report"):
            if bad in keys:
                raise ConfigError(
                    f"{source}: [[inputs]] #{i + 1} ({glob}): key {bad!r} belongs at the top level of the job file"
                )
        out.append((glob, keys))
    return tuple(out)


MAX_SECTIONS = 64


def from_mapping(
    doc: Mapping[str, Any],
    *,
    host: Any = None,
    source: str = "job file",
    overrides: Mapping[str, Any] | None = None,
    flags: Mapping[str, Any] | None = None,
) -> JobConfig:
    """Validate ``doc`` (schema, then plugin names and exporter options if ``host`` is given) and build the ``JobConfig``.

    ``doc`` may hold [[inputs]] sections; each is validated now, merged over the rest of ``doc`` and
    under ``overrides`` (``--set``) and ``flags`` (the explicit command-line flags: field values), so a
    bad section fails before any input is read.
    """
    flags = dict(flags or {})
    if "inputs" in doc:
        sections = _sections(doc, source)
        base = {k: v for k, v in doc.items() if k != "inputs"}
        top = from_mapping(merge(base, overrides or {}), host=host, source=source, flags=flags)
        cfg = dataclasses.replace(top, sections=sections, base=base, overrides=dict(overrides or {}))
        for i in range(len(sections)):  # each section's whole job must be valid too
            try:
                from_mapping(merge(merge(base, sections[i][1]), overrides or {}), host=host, source=source, flags=flags)
            except ConfigError as exc:
                raise ConfigError(f"[[inputs]] #{i + 1} ({sections[i][0]}): {exc}") from None
        return cfg
    if overrides:
        doc = merge(doc, overrides)
    try:
        check_no_executables(doc)
        if doc:  # the schema takes an empty document (a run from flags alone): no jsonschema import for it
            validate(dict(doc), schema())
        if host is not None:
            check_plugins(doc, host)
    except ConfigError as exc:
        raise ConfigError(f"{source}: {exc}") from None
    opts = fields.replace(fields.from_doc(doc, jobs.JobOptions), flags)
    try:
        check_no_executables(fields.to_doc(opts))  # the command line's export options too
        checks.check_options(opts, host)  # bounds and the rules between keys (emgpost.job.RULES), on the merged job
    except UsageError as exc:
        if source in ("defaults", "command line"):
            raise
        raise type(exc)(f"{source}: {exc}") from None
    return JobConfig(options=opts, source=source, flags=flags)


def load(
    path: Path | None,
    overrides: Mapping[str, Any] | None = None,
    *,
    host: Any = None,
    flags: Mapping[str, Any] | None = None,
) -> JobConfig:
    """The job file at ``path`` (or the defaults when None) under ``overrides`` (--set) and ``flags`` (explicit CLI flags)."""
    doc = read(path) if path is not None else {}
    source = str(path) if path is not None else "defaults"
    given = set(overrides or {}) | {"lambda" if k == "lam" else k for k in flags or {}}
    for a, b in (("lambda", "smoothing"), ("smoothing", "lambda")):
        if a in given and b not in given:
            doc.pop(b, None)  # λ and μ exclude each other: the command line's choice wins
            for s in doc.get("inputs", []) if isinstance(doc.get("inputs"), list) else []:
                if isinstance(s, dict):
                    s.pop(b, None)
    if overrides or flags:
        source = "command line" if path is None else source + " + command line"
    return from_mapping(doc, host=host, source=source, overrides=overrides, flags=flags)


def to_mapping(cfg: JobConfig) -> dict[str, Any]:
    """The job file equivalent of ``cfg`` (every key, defaults included), for ``emgpost config check``."""
    doc = fields.to_doc(cfg.options)
    if cfg.sections:
        doc["inputs"] = [{"glob": g, **dict(keys)} for g, keys in cfg.sections]
    return doc
