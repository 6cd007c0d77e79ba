"""The job-option flags of ``run``, ``batch`` and ``watch``, generated from the ``JobOptions`` fields.

``--config FILE``, ``--set KEY=VALUE`` and one flag per field whose ``Opt`` has one (emgpost.options):
``JobCommand`` (run, batch, watch) adds them when its parameters are first read, so that ``emgpost --help``
and another command never import ``emgpost.job``; ``job_options`` is the same as a decorator. Every
generated flag defaults to None, so only the flags given on the command line override the job file and
``--set`` (``--help`` still shows the defaults). ``load_config`` applies them in that order: job file <
``--set`` < explicit flags.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from emgpost.errors import UsageError

if TYPE_CHECKING:
    from emgpost import options as face
    from emgpost.jobs.config import JobConfig

PREFIX = "opt__"  # click parameter names of the generated flags: opt__emg__mains_hz for emg.mains_hz


def _param(attr: str) -> str:
    return PREFIX + attr.replace(".", "__")


def _floats(text: str, flag: str) -> tuple[float, ...]:
    try:
        return tuple(float(v) for v in text.split(","))
    except ValueError:
        raise UsageError(f"{flag} must be comma-separated numbers, e.g. 1,1,0.5, got {text!r}") from None


def _value(raw: str) -> Any:
    try:
        return json.loads(raw)
    except json.JSONDecodeError:
        return raw


def _kv(pairs: tuple[str, ...], flag: str) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for pair in pairs:
        key, sep, raw = pair.partition("=")
        if not sep or not key.strip():
            raise UsageError(f"{flag} must look like KEY=VALUE, got {pair!r}")
        out[key.strip()] = _value(raw)
    return out


def _export_kv(pairs: tuple[str, ...], flag: str) -> dict[str, dict[str, Any]]:
    out: dict[str, dict[str, Any]] = {}
    for key, value in _kv(pairs, flag).items():
        name, dot, opt = key.partition(".")
        if not dot or not name or not opt:
            raise UsageError(f"{flag} must look like EXPORTER.KEY=VALUE, e.g. krl.motion=lin, got {key!r}")
        out.setdefault(name, {})[opt] = value
    return out


def _shown(item: face.Option, default_doc: dict[str, Any]) -> str | None:
    node: Any = default_doc
    for part in item.path.split("."):
        node = node.get(part) if isinstance(node, dict) else None
    if node is None or item.opt.kind in ("flag", "table", "exporter-tables"):
        return None
    return ",".join(f"{v:g}" if isinstance(v, float) else str(v) for v in node) if isinstance(node, list) else str(node)


Spec = tuple[list[str], dict[str, Any]]  # a click.Option's declarations and keyword arguments


def _click_option(item: face.Option, default_doc: dict[str, Any]) -> Spec:
    o = item.opt
    assert o.flag is not None
    decls = [o.flag, *([o.short] if o.short else []), _param(item.attr)]
    kw: dict[str, Any] = {"default": None, "help": o.help}
    shown = _shown(item, default_doc)
    if (
        shown is not None
    ):  # the default of the field, shown as click shows one (the flag itself defaults to "not given")
        kw["help"] = f"{o.help}  [default: {shown}]"
    if o.kind == "flag":
        kw.update(is_flag=True, flag_value=True)
    elif o.kind == "choice":
        kw["type"] = click.Choice([str(c) for c in o.choices])
    elif o.kind == "number" and o.parse is None:
        kw["type"] = float
    elif o.kind == "integer":
        kw["type"] = int
    elif o.kind in ("names", "table", "exporter-tables"):
        kw["multiple"] = True
        kw["default"] = ()
    if o.metavar:
        kw["metavar"] = o.metavar
    if item.attr in COMPLETES:
        kw["shell_complete"] = _complete_names(COMPLETES[item.attr])
    return decls, kw


# The flags that name a plugin object (or a robot model) complete to the installed names (`emgpost --help`:
# shell completion; docs/service.md); reader options complete their keys, a topic key the input's topics.
COMPLETES = {
    "reader": "reader",
    "mapper": "mapper",
    "constraints": "constraint",
    "solver": "solver",
    "exporters": "exporter",
    "robot": "robot",
    "reader_options": "reader-option",
}


def _complete_names(kind: str) -> Callable[[click.Context, click.Parameter, str], list[Any]]:
    """A click ``shell_complete`` callback: the registered names of ``kind`` that begin with what was typed."""

    def complete(ctx: click.Context, param: click.Parameter, incomplete: str) -> list[Any]:
        from click.shell_completion import CompletionItem

        try:
            names = _completion_names(kind, ctx, incomplete)
        except Exception:  # completion must never print a traceback into the user's shell
            return []
        return [CompletionItem(n) for n in names if n.startswith(incomplete)]

    return complete


def _completion_names(kind: str, ctx: click.Context, incomplete: str) -> list[str]:
    from emgpost.jobs import plugins  # the installed plugins, as a command sees them without --plugins options

    reg = plugins.load().registry
    if kind != "reader-option":
        head, _, _last = incomplete.rpartition(",")  # -e krl,ra<TAB>: the names after the comma
        prefix = head + "," if head else ""
        return [prefix + n for n in sorted(reg.objects[kind])]
    key, eq, _value = incomplete.partition("=")
    if not eq:
        return [f"{k}=" for k in ("pose_topic", "sigma_topic", "emg_topic", "fingers", "emg", "mvc", "frame_id")]
    # while completing, click leaves the positional INPUT in ctx.args rather than ctx.params
    given = ctx.params.get("input_path") or next((a for a in ctx.args if not a.startswith("-")), None)
    if not key.endswith("_topic") or given is None:
        return []
    return [f"{key}={t}" for t in _topics(Path(given))]


def _topics(path: Path) -> list[str]:
    """The topics of a bag or MCAP file, from its index (nothing is decoded): ROS 1, rosbag2 and plain MCAP."""
    if path.suffix == ".mcap" and path.is_file():
        from mcap.reader import make_reader

        with path.open("rb") as fh:
            summary = make_reader(fh).get_summary()
            return sorted({c.topic for c in summary.channels.values()}) if summary else []
    from rosbags.highlevel import AnyReader

    with AnyReader([path]) as reader:
        return sorted({c.topic for c in reader.connections})


def _field_values(item: face.Option, raw: Any) -> dict[str, Any]:
    """The field values (attribute path → value) one given flag sets."""
    from emgpost import options as face

    o, flag = item.opt, item.opt.flag or item.path
    if o.kind == "flag":
        return {item.attr: not o.negate}
    if o.kind == "names":
        names = face.unique_names(e.strip() for x in raw for e in x.split(",") if e.strip())
        if len(names) > face.MAX_NAMES:
            raise UsageError(f"{flag}: {len(names)} distinct names given; at most {face.MAX_NAMES}")
        return {item.attr: names} if raw else {}
    if o.kind == "table":
        return {item.attr: _kv(raw, flag)} if raw else {}
    if o.kind == "exporter-tables":
        return {item.attr: _export_kv(raw, flag)} if raw else {}
    doc_value: Any = o.parse(raw) if o.parse is not None else raw
    if o.kind == "choice" and o.parse is None:
        doc_value = next((c for c in o.choices if str(c) == raw), raw)
    if o.kind == "numbers" and o.parse is None:
        doc_value = list(_floats(raw, flag))
    if o.kind == "pair":
        vals = _floats(raw, flag)
        if len(vals) != 2:
            raise UsageError(f"{flag} must be two numbers MIN,MAX, got {raw!r}")
        assert o.pair is not None
        head = item.attr.rpartition(".")[0]
        return {item.attr: vals[0] / o.scale, (f"{head}." if head else "") + o.pair: vals[1] / o.scale}
    loaded = (
        o.load(doc_value)
        if o.load is not None
        else (
            tuple(float(v) for v in doc_value)
            if o.kind == "numbers"
            else doc_value / o.scale
            if o.kind == "number" and o.scale != 1
            else doc_value
        )
    )
    return {item.attr: loaded}


def job_option_specs() -> list[Spec]:
    """--config, --set and every job-option flag (one per ``Opt`` with a flag), in their --help order.

    The fields are those of ``emgpost.job.JobOptions`` when this is called.
    """
    from emgpost import options as face
    from emgpost.job import JobOptions

    cls = JobOptions
    default_doc = face.to_doc(cls())
    specs: list[Spec] = [
        (
            ["--config", "config_path"],
            {
                "type": click.Path(path_type=Path, dir_okay=False),
                "help": "TOML job file (`emgpost config --schema`); --set and the flags below override its keys.",
            },
        ),
        (
            ["--set", "assignments"],
            {
                "multiple": True,
                "metavar": "KEY=VALUE",
                "help": "Set a job-file key, e.g. rho_min=0.004 or krl.motion=lin or emg.mains=60 (repeatable; the "
                "flags below override it).",
            },
        ),
    ]
    specs += [_click_option(item, default_doc) for item in face.options(cls) if item.opt.flag]
    specs.append(
        ([face.RATE.flag or "--rate", PREFIX + "rate"], {"type": float, "default": None, "help": face.RATE.help})
    )
    return specs


def job_options(f: Callable[..., Any]) -> Callable[..., Any]:
    """--config, --set and every job-option flag, as a decorator (``JobCommand`` adds them when first read)."""
    for decls, kw in reversed(job_option_specs()):
        f = click.option(*decls, **kw)(f)
    return f


# --------------------------------------------------------------------------- flags of more than one command


def out_folder(dest: str, help: str) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """``--out``/``-o``, the folder a command writes into (required), passed as ``dest``."""
    return click.option("--out", "-o", dest, required=True, type=click.Path(path_type=Path, file_okay=False), help=help)


def json_summary(help: str) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """``--json``: print what the command did as one JSON object on stdout (``as_json``)."""
    return click.option("--json", "as_json", is_flag=True, help=help)


def job_timeout(help: str) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """``--timeout`` [s] of one job of batch or watch."""
    return click.option("--timeout", type=float, default=600.0, show_default=True, help=help)


#: ``--report/--no-report`` of batch and watch (None: the job file's ``report``, else yes)
REPORT = click.option(
    "--report/--no-report", default=None, help="Write report.html per job (default: yes; job-file key report)."
)


def given_flags(values: dict[str, Any], cls: type | None = None) -> dict[str, Any]:
    """Pop the generated flags out of a command's keyword arguments: the field values of those given."""
    from emgpost import options as face
    from emgpost.job import JobOptions

    out: dict[str, Any] = {}
    for item in face.options(cls or JobOptions):
        if not item.opt.flag:
            continue
        raw = values.pop(_param(item.attr), None)
        if raw is None or raw == ():
            continue
        out.update(_field_values(item, raw))
    rate = values.pop(PREFIX + "rate", None)
    if rate is not None:  # --rate is export_options."*".rate (what every sampled export reads)
        tables = dict(out.get("export_options", {}))
        tables["*"] = {**tables.get("*", {}), "rate": rate}
        out["export_options"] = tables
    return out


def load_config(
    config_path: Path | None,
    assignments: tuple[str, ...],
    host: Any,
    flags: dict[str, Any],
    extra: dict[str, Any] | None = None,
) -> JobConfig:
    """The job file under --set under the explicit flags (``extra``: job-file keys such as ``report``)."""
    from emgpost.jobs import config

    over = config.parse_assignments(assignments)
    if extra:
        over = config.merge(over, extra)
    return config.load(config_path, over, host=host, flags=flags)


# ------------------------------------------------------------------ --help in sections
#
# The options of run, batch and watch by what they are about, so --help reads as a form and not as 55 lines in a
# row. A table of data, keyed by click parameter name (the generated job-option flags by their field, as
# ``_param`` names them); a parameter in no section is listed under "Other options". Grouped by a click.Command
# subclass of a few lines rather than cloup or rich-click: measured here, cloup's import adds 20-25 ms to every
# start and rich-click imports rich to draw --help, against the start-up ceiling of 1.3x the import floor.
def _fields(*attrs: str) -> tuple[str, ...]:
    """The click parameter names of the generated flags of these JobOptions fields."""
    return tuple(map(_param, attrs))


HELP_SECTIONS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("Job file", ("config_path", "assignments")),
    ("Input", _fields("reader", "reader_options", "axis_scale", "allow_implausible")),
    (
        "sEMG and stiffness",
        _fields(
            "mapper",
            "mapper_options",
            "emg.calibration",
            "emg.e_max",
            "emg.mvc_window",
            "emg.mains_hz",
            "emg.causal",
            "emg.channels",
        ),
    ),
    (
        "Tolerance",
        _fields(
            "rho_min",
            "rho_max",
            "constraints",
            "constraint_options",
            "orientation",
            "orientation_rho_min",
            "joint_rho_min",
            "allow_loosen",
        ),
    ),
    (
        "Fit",
        _fields(
            "solver",
            "solver_options",
            "lam",
            "smoothing",
            "n_start",
            "n_ratio",
            "search",
            "strategy",
            "cones",
            "facets",
            "exact",
        ),
    ),
    ("Time law", _fields("time_law", "speed", "accel", "vmax", "amax")),
    (
        "Robot",
        _fields(
            "robot",
            "robot_urdf",
            "tool_frame",
            "base_frame",
            "robot_base",
            "joint_vmax",
            "joint_amax",
            "joint_time_law",
            "allow_uncertified",
        ),
    ),
    (
        "Outputs",
        (
            "out",
            "outbox",
            *_fields("exporters", "program_share", "export_options", "rate"),
            "with_report",
            "report",
            "force",
            "as_json",
            "quiet",
        ),
    ),
    ("Service", ("jobs", "timeout", "settle", "poll_interval", "retries", "log_path")),
    ("Cluster", ("executor", "address", "tls_ca_file", "tls_cert", "tls_key")),
)


class SectionedCommand(click.Command):
    """A command whose --help lists its options in :data:`HELP_SECTIONS`, then the rest, then its examples."""

    def format_options(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        records = {p.name: p.get_help_record(ctx) for p in self.get_params(ctx) if isinstance(p, click.Option)}
        shown: set[str | None] = set()
        for title, names in HELP_SECTIONS:
            rows = [records[n] for n in names if records.get(n) is not None]
            if rows:
                with formatter.section(title):
                    formatter.write_dl([r for r in rows if r is not None])
                shown.update(names)
        rest = [r for n, r in records.items() if n not in shown and r is not None]
        if rest:
            with formatter.section("Other options"):
                formatter.write_dl(rest)


class JobCommand(SectionedCommand):
    """run, batch and watch: their own parameters, then the job options (:func:`job_option_specs`), made when
    the parameters are first read (the command is run, or its help or completion asked for), so that every
    other command starts without building ~60 options from ``JobOptions``."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self._pending: list[Callable[[list[click.Parameter]], None]] = [_add_job_options]
        super().__init__(*args, **kwargs)

    @property
    def params(self) -> list[click.Parameter]:
        if self._pending:
            pending, self._pending = self._pending, []
            for add in pending:
                add(self._params)
        return self._params

    @params.setter
    def params(self, value: list[click.Parameter]) -> None:
        self._params = value

    def when_built(self, add: Callable[[list[click.Parameter]], None]) -> None:
        """Run ``add`` on the parameters once they are made (now, if they are)."""
        if self._pending:
            self._pending.append(add)
        else:
            add(self._params)


def _add_job_options(params: list[click.Parameter]) -> None:
    params.extend(click.Option(decls, **kw) for decls, kw in job_option_specs())


def when_built(cmd: click.Command, add: Callable[[list[click.Parameter]], None]) -> None:
    """Run ``add`` on ``cmd``'s parameters: once a :class:`JobCommand`'s are made, at once for any other command."""
    if isinstance(cmd, JobCommand):
        cmd.when_built(add)
    else:
        add(cmd.params)
