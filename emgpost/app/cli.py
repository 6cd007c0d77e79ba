"""The ``emgpost`` command line.

Errors a user can fix exit with status 2 and one message naming the file,
option or plugin and what to do; no traceback ever reaches the terminal
unless ``--debug`` asks for it.
"""

from __future__ import annotations

import json
import logging
import os
import re
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from emgpost import lazy
from emgpost.app import allocator, commands, flags, tables, terminal
from emgpost.errors import EmgpostError

if TYPE_CHECKING:
    from emgpost.job import JobResult
    from emgpost.jobs import plugins

# The job machinery (emgpost.jobs.pipeline: fit, verification, the sEMG chain, exporters' shared code) is imported
# by the commands that run a job, never at start-up: `emgpost --help`, `--version` and `plugins` import nothing
# of scipy beyond `import scipy` itself (the floor: numpy, scipy, click, pluggy; tests/app/test_startup.py). The
# plugin host, the job options and what the commands need are imported when used as well: start-up is measured
# against that floor (bench/startup_bench.py), and `--version` imports no more than this module.

_HOST: plugins.Host | None = None
_LOAD: dict[str, Any] = {}  # plugin-control options of this invocation (see _plugin_options)


def host() -> plugins.Host:
    """The process-wide plugin host, loaded on first use."""
    global _HOST
    if _HOST is None:
        from emgpost.jobs import plugins

        _HOST = plugins.load(**_LOAD)
    return _HOST


def reset_host() -> None:
    """Forget the loaded plugin host: the next ``host()`` loads the plugins again (after their entry points changed)."""
    global _HOST
    _HOST = None


PLUGIN_FLAGS = ("--no-plugin-autoload", "--plugins", "--block-plugin", "--require-plugin")


def _plugin_options(argv: list[str]) -> dict[str, Any]:
    """The plugin-control options, read before click parses (plugins add commands)."""
    out: dict[str, Any] = {}
    blocked, required = [], []
    it = iter(argv)
    for arg in it:
        if not arg.startswith("-"):
            break  # global options come before the command
        name, eq, value = arg.partition("=")
        if name == "--no-plugin-autoload":
            out["entry_points"] = False
        elif name in ("--plugins", "--block-plugin", "--require-plugin"):
            value = value if eq else next(it, "")
            items = [v.strip() for v in value.split(",") if v.strip()]
            if name == "--plugins":
                out["only"] = items
            elif name == "--block-plugin":
                blocked += items
            else:
                required += items
    if blocked:
        out["blocked"] = blocked
    if required:
        out["required"] = required
    return out


def _print_version(ctx: click.Context, param: click.Parameter, value: bool) -> None:
    """click's ``version_option(package_name="emgpost")``, with the version read without importlib.metadata."""
    if not value or ctx.resilient_parsing:
        return
    from emgpost.jobs import entrypoints

    click.echo(f"{ctx.find_root().info_name}, version {entrypoints.version('emgpost')}", color=ctx.color)
    ctx.exit()


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.option(
    "--version",
    is_flag=True,
    expose_value=False,
    is_eager=True,
    callback=_print_version,
    help="Show the version and exit.",
)
@click.option("--debug", is_flag=True, help="Show Python tracebacks for errors.")
@click.option("--no-plugin-autoload", is_flag=True, help="Load no plugin entry points but those named with --plugins.")
@click.option(
    "--plugins", "only_plugins", metavar="NAMES", help="Load only these plugins (entry-point or distribution names)."
)
@click.option("--block-plugin", multiple=True, metavar="NAME", help="Never load this plugin (repeatable).")
@click.option(
    "--require-plugin", multiple=True, metavar="NAME", help="Fail at start unless this plugin is loaded (repeatable)."
)
@click.pass_context
def cli(
    ctx: click.Context,
    debug: bool,
    no_plugin_autoload: bool,
    only_plugins: str | None,
    block_plugin: tuple[str, ...],
    require_plugin: tuple[str, ...],
) -> None:
    """emgpost: smooth, verified robot trajectories from an sEMG-annotated demonstration."""
    ctx.ensure_object(dict)
    ctx.obj["debug"] = debug
    ctx.obj.setdefault(commands.HOST_KEY, host)  # how the commands of emgpost.app.commands reach the host
    if ctx.invoked_subcommand not in LISTINGS | IMPORTS_FIRST:
        allocator.collect_garbage(True)  # a job, a service or a plugin's command collects as usual


@cli.command(
    cls=flags.JobCommand,
    epilog="""Examples:

\b
  emgpost run demo.csv --out out/demo                         # spline JSON, samples CSV, manifest
  emgpost run demo.bag --out out/demo -e krl -e urscript      # robot programs, certified
  emgpost run demo.mcap --out out/demo --reader-option pose_topic=/arm/pose --rho-min 0.001
  emgpost run demo.bag --out out/demo --robot panda --time-law time-optimal
  emgpost run demo.csv --out out/demo --config job.toml --set emg.mains=60
""",
)
@click.argument("input_path", metavar="INPUT", type=click.Path(path_type=Path))
@click.option("--out", "-o", "out", required=True, type=click.Path(path_type=Path), help="Output directory (created).")
@click.option(
    "--report",
    "with_report",
    is_flag=True,
    help="Also write report.html (the report exporter: same as adding -e report).",
)
@click.option(
    "--force",
    is_flag=True,
    help="Replace an --out folder that emgpost did not write (a job replaces its folder whole).",
)
@flags.json_summary(
    "Print the summary (input, N, J, worst margin, outputs, out folder, timings) as one JSON object on stdout."
)
@click.option("--quiet", "-q", is_flag=True, help="No progress line or messages on stderr.")
def run(
    input_path: Path,
    out: Path,
    with_report: bool,
    force: bool,
    as_json: bool,
    quiet: bool,
    config_path: Path | None,
    assignments: tuple[str, ...],
    **values: Any,
) -> None:
    """Fit one demonstration INPUT and write its trajectory and manifest.json to --out.

    Options come from --config FILE (its [[inputs]] section matching INPUT's name, if any), then --set KEY=VALUE,
    then the flags given here, each over the one before.
    """
    import dataclasses

    from emgpost.job import Job
    from emgpost.jobs import pipeline

    h = host()
    for info in h.registry.failures():
        click.echo(f"warning: plugin {info.name!r}: {'; '.join(info.errors)}", err=True)
    cfg = flags.load_config(config_path, assignments, h, flags.given_flags(values))
    opts = cfg.for_input(input_path.name, host=h).options
    opts = dataclasses.replace(opts, exporters=_with_report(opts.exporters, with_report or bool(opts.report)))
    from emgpost.app import display

    allocator.collect_garbage(True)  # the job's modules are imported: its work collects as usual
    # a live display on a terminal, one line per stage elsewhere
    with display.progress(sys.stderr, quiet=quiet) as say:
        result = pipeline.run(Job(input=input_path, out=out, options=opts, force=force), h, progress=say)
    if as_json:
        click.echo(json.dumps(_run_summary(result, out), allow_nan=False))
    else:
        from emgpost.jobs.manifest import margin_text  # mm, or mrad for a joint demonstration

        v, fit = result.verification, result.fit
        click.echo(
            f"{result.input.name}: N={result.search.N} {result.constraints.name}/{fit.solver} "
            f"J1={fit.J1:.4g} J2={fit.J2:.4g} worst margin {margin_text(v.worst_margin, result.input.kind)} "
            f"({'verified' if v.passed else 'FAILED'}) -> {out}"
        )


def _with_report(exporters: tuple[str, ...], report: bool) -> tuple[str, ...]:
    """``--report`` is a shorthand for ``-e report`` on top of the exporters asked for (or the default ones)."""
    return (*exporters, "report") if report and "report" not in exporters else exporters


def _run_summary(result: JobResult, out: Path) -> dict[str, Any]:
    """What ``run --json`` prints: the figures of the one-line summary, the outputs and the stage times."""
    import math

    v, c, sm, inp = result.verification, result.fit, result.smoothing, result.input

    def finite(x: Any) -> Any:  # JSON has no inf
        return x if isinstance(x, (int, float)) and math.isfinite(x) else None

    return {
        "input": str(inp.path),
        "samples": inp.samples,
        "duration_s": inp.duration,
        "out": str(out),
        "manifest": str(out / "manifest.json"),
        "N": result.search.N,
        "constraints": result.constraints.name,
        "solver": c.solver,
        "J": c.J,
        "J1": c.J1,
        "J2": c.J2,
        "lambda": sm.lam,
        "mu_s4": sm.mu,
        "smoothing_source": sm.source,
        "worst_margin_m": finite(v.worst_margin),
        "verified": bool(v.passed),
        "outputs": [p.relative_to(out).as_posix() for p in result.outputs],
        "timing_s": {**result.timings.stages, "total": result.timings.total},
    }


@cli.command("plugins")
@click.option("--json", "as_json", is_flag=True, help="JSON instead of a table.")
def plugins_cmd(as_json: bool) -> None:
    """List the plugins found through the 'emgpost' entry points and their status."""
    infos = sorted(host().registry.plugins.values(), key=lambda p: p.name)
    if as_json:
        click.echo(json.dumps([p.as_dict() for p in infos], indent=1))
        return
    rows = [("name", "version", "status", "provides")]
    for p in infos:
        origin = "" if p.distribution in (None, "emgpost") else f" ({p.distribution})"
        provides = ", ".join(p.provides) or "; ".join(p.errors)
        rows.append((p.name + origin, p.version or "-", p.status, provides))
    tables.table(rows, width=0)  # 0: no wrapping, one line a plugin, as scripts and the docs read it


def _caps(obj: Any) -> dict[str, Any]:
    caps = obj.capabilities
    out = {}
    for field in caps.__dataclass_fields__:
        value = getattr(caps, field)
        if field == "options" and value is not None:  # an exporter's: the keys (the declarations: _option_rows)
            value = [getattr(o, "key", o) for o in value]
        out[field] = (
            sorted(value) if isinstance(value, frozenset) else (list(value) if isinstance(value, tuple) else value)
        )
    return out


def _option_rows(obj: Any) -> list[dict[str, Any]]:
    """An exporter's declared options: key, what it accepts (checked before the read), its schema and help."""
    from emgpost import options as face

    rows: list[dict[str, Any]] = []
    for o in getattr(obj.capabilities, "options", None) or ():
        if isinstance(o, str):
            rows.append({"key": o, "accepts": "(any value: declared by name only)", "schema": None, "help": ""})
        else:
            rows.append({"key": o.key, "accepts": face.describe(o.schema), "schema": dict(o.schema), "help": o.help})
    return rows


@cli.command()
@click.option("--json", "as_json", is_flag=True, help="JSON instead of a table.")
def backends(as_json: bool) -> None:
    """List every registered reader, mapper, constraint set, solver, exporter and robot model with its capabilities."""
    reg = host().registry
    items: list[dict[str, Any]] = []
    for kind in ("reader", "mapper", "constraint", "solver", "exporter", "robot"):
        for name, obj in sorted(reg.objects[kind].items()):
            plugin = reg.origin[(kind, name)]
            info = reg.plugins.get(plugin)
            items.append(
                {
                    "kind": kind,
                    "name": name,
                    "capabilities": _caps(obj),
                    **({"options": _option_rows(obj)} if kind == "exporter" else {}),
                    "plugin": plugin,
                    "distribution": info.distribution if info else None,
                    "version": info.version if info else None,
                }
            )
    from emgpost import problem  # the one cone decision (emgpost.problem.plan_cones), as a job makes it

    defaults: list[dict[str, Any]] = []
    h = host()
    for cname, cset in sorted(reg.constraint_sets.items()):
        for exact in (False, True):
            chosen = h.hook.select_solver(
                cones=cset.capabilities.emits, solvers=dict(reg.solvers), options={"exact": exact, "cones": "exact"}
            )
            if chosen is None:
                why = "no installed solver takes these cones" + (" exactly" if exact else "")
            elif problem.plan_cones(
                cset.capabilities.emits, chosen.capabilities.cones, solver=chosen.name, source=cname
            ).handling in ("native", "none"):
                why = (
                    "takes every cone natively ("
                    + ",".join(sorted(cset.capabilities.emits))
                    + "): exact, no approximation"
                )
            else:
                why = (
                    "QP only: second-order cones as tangent-plane cuts, exact (--cones inscribed: inscribed polytopes)"
                )
            defaults.append(
                {"constraints": cname, "exact": exact, "solver": chosen.name if chosen else None, "why": why}
            )
            break  # cuts make every backend exact: the --exact choice is the same
    if as_json:
        click.echo(json.dumps({"backends": items, "defaults": defaults}, indent=1))
        return
    rows: list[tuple[str, ...]] = [("kind", "name", "from", "capabilities")]
    for it in items:
        caps = " ".join(
            f"{k}={','.join(map(str, v)) if isinstance(v, list) else v}"
            for k, v in it["capabilities"].items()
            if v not in ("", None, [])
        )
        rows.append(
            (it["kind"], it["name"], f"{it['distribution'] or it['plugin']} {it['version'] or ''}".strip(), caps)
        )
    tables.table(rows)
    click.echo("\nexporter options (--export-option EXPORTER.KEY=VALUE, checked before the read):")
    tables.table(
        [("exporter", "option", "accepts", "meaning")]
        + [(it["name"], o["key"], o["accepts"], o["help"]) for it in items for o in it.get("options", [])]
    )
    click.echo("\ndefault solver per constraint set (select_solver; --solver overrides):")
    tables.table(
        [("constraints", "solver", "why")]
        + [(d["constraints"] + (" --exact" if d["exact"] else ""), d["solver"] or "-", d["why"]) for d in defaults]
    )


def _set_verbosity(ctx: click.Context, param: click.Parameter, value: Any) -> None:
    """-v: emgpost's INFO messages (-vv: DEBUG); -q: errors only. The command's own output is not affected."""
    if not value:
        return
    level = logging.ERROR if param.name in ("quiet_logs", "quiet") else (logging.INFO if value == 1 else logging.DEBUG)
    logging.getLogger("emgpost").setLevel(level)


def _quiet_too(ctx: click.Context, param: click.Parameter, value: Any) -> Any:
    """A command's own -q flag: lowers the log level as well, and keeps its value for the command."""
    _set_verbosity(ctx, param, value)
    return value


def add_verbosity(group: click.Group) -> None:
    """-v/--verbose and -q/--quiet on every command, plugin commands included (those that have -q keep theirs);
    on run, batch and watch once their job options are made (flags.JobCommand)."""
    for cmd in list(group.commands.values()):
        if isinstance(cmd, click.Group):
            add_verbosity(cmd)
        flags.when_built(cmd, _add_verbosity)


def _add_verbosity(params: list[click.Parameter]) -> None:
    names = {o for p in params for o in getattr(p, "opts", [])}
    if "-v" not in names and "--verbose" not in names:
        params.append(
            click.Option(
                ["--verbose", "-v"],
                count=True,
                expose_value=False,
                is_eager=True,
                callback=_set_verbosity,
                help="More messages: -v info, -vv debug.",
            )
        )
    if "-q" not in names and "--quiet" not in names:
        params.append(
            click.Option(
                ["--quiet", "-q", "quiet_logs"],
                is_flag=True,
                expose_value=False,
                is_eager=True,
                callback=_set_verbosity,
                help="Errors only: no warnings or notes on stderr.",
            )
        )
    else:  # the command's own -q (progress) also lowers the log level
        for p in params:
            if "-q" in getattr(p, "opts", []) and isinstance(p, click.Option) and p.callback is None:
                p.callback = _quiet_too


# Commands that list what is installed and exit: the garbage collector stays paused to their end (main).
LISTINGS = frozenset({"plugins", "backends"})
# Commands that import their job's modules first, the collector still paused, and resume it themselves: collections
# during those imports scan the long-lived objects every import makes, 10-20 ms of a job.
IMPORTS_FIRST = frozenset({"run"})


# scipy.sparse's deprecated namespaces (scipy.sparse.csr, …), imported by scipy.sparse for old code
SPARSE_SHIMS = "base bsr compressed construct coo csc csr data dia dok extract lil sparsetools sputils"
# Imported by scipy on the way to what a job uses, read by nothing the command line runs (emgpost.lazy.defer):
# scipy's clone of the numpy namespace imports every numpy submodule, its docstring parser pydoc. A job that reads
# one (a time law's numpy.polynomial) runs it then.
UNUSED_MODULES = (
    "numpy.f2py",
    "numpy.testing",
    "numpy.polynomial",
    "numpy.char",
    "numpy.strings",
    "numpy.rec",
    "numpy.core",
    "numpy.ctypeslib",
    "pydoc",
    "scipy._lib.array_api_compat.numpy.fft",  # scipy's array-API clone of numpy.fft (the sEMG chain calls numpy's)
    *(f"scipy.sparse.{m}" for m in SPARSE_SHIMS.split()),
)


def main(argv: list[str] | None = None) -> int:
    """Console entry point: runs the CLI and turns every error into a message and an exit status.

    The garbage collector is paused while the plugins are imported and the command line is parsed: start-up
    allocates many objects and frees few, and the collections this triggers over numpy's and the plugins'
    objects cost 10-20 ms of every ``--help``. It runs again before a command's work starts (the group's
    callback), or when ``main`` returns.
    """
    logging.basicConfig(level=logging.WARNING, format="emgpost: %(message)s")
    allocator.collect_garbage(False)
    lazy.defer(UNUSED_MODULES)
    try:
        with terminal.sanitised_std():  # names from the input never reach the terminal raw
            return _main(argv)
    finally:
        allocator.collect_garbage(True)


def _main(argv: list[str] | None) -> int:
    logging.basicConfig(level=logging.WARNING, format="emgpost: %(message)s")
    logging.getLogger("emgpost").setLevel(logging.NOTSET)  # -v/-q of an earlier call in this process do not stick
    args = list(argv if argv is not None else sys.argv[1:])
    debug = "--debug" in args
    global _HOST, _LOAD
    new = _plugin_options(args)
    if new != _LOAD:
        _HOST, _LOAD = None, new
    try:
        if _required_plugins():
            host()  # a required plugin that is missing stops here, with its reason
        if _plugin_commands_needed(args):
            hook = _command_host().hook
            try:
                hook.register_commands(cli=cli)
            except Exception as exc:  # a plugin's command must not break the CLI
                click.echo(f"warning: a plugin's register_commands failed: {exc}", err=True)
        add_verbosity(cli)
        rv = cli.main(args=argv, prog_name="emgpost", standalone_mode=False)
        return int(rv) if isinstance(rv, int) else 0
    except (Exception, KeyboardInterrupt) as exc:
        return _exit_status(exc, args, debug)


def _command_host() -> plugins.Host:
    """The loaded host, else one of the plugins that may add commands (the host's own add none): the command
    list imports no plugin it does not need, and a command that needs the host loads it whole (``host()``)."""
    if _HOST is not None:
        return _HOST
    from emgpost.jobs import plugins

    return plugins.load(**_LOAD, commands_only=True)


def _required_plugins() -> bool:
    return bool(_LOAD.get("required") or os.environ.get("EMGPOST_REQUIRED_PLUGINS"))


def _plugin_commands_needed(args: list[str]) -> bool:
    """Whether the plugins' commands must be added first: for the command list (``emgpost``, ``--help``,
    completion) and for a command that is not built in. A built-in command, its ``--help`` and ``--version``
    import no plugin here; the host is loaded by a command that uses it."""
    if args == ["--version"]:
        return False
    it = iter(args)
    for arg in it:
        if arg in ("--plugins", "--block-plugin", "--require-plugin"):
            next(it, None)  # the option's value
        elif not arg.startswith("-"):
            return arg not in BUILT_IN
    return True


def _exit_status(exc: BaseException, args: list[str], debug: bool) -> int:
    """The one line (or, with --debug, the traceback) and the exit status of an error that ended the command; with
    --json also one JSON object on stdout (``error``, ``type``, ``exit_code``, ``file`` and ``line`` when the
    message names them), so a script reading stdout gets a record instead of nothing."""
    if isinstance(exc, click.exceptions.Exit):
        return int(exc.exit_code)
    if debug and not isinstance(exc, click.ClickException | click.Abort | KeyboardInterrupt):
        raise exc
    message, code = _error_line(exc, args)
    click.echo(f"Error: {message}" if code not in (130,) else message, err=True)
    if "--json" in args:
        click.echo(json.dumps(_error_record(message, type(exc).__name__, code), allow_nan=False))
    return code


def _error_line(exc: BaseException, args: list[str]) -> tuple[str, int]:
    """What the error says, on one line, and its exit status."""
    if isinstance(exc, click.Abort):
        return "Aborted.", 130
    if isinstance(exc, KeyboardInterrupt):
        return "Interrupted.", 130
    if isinstance(exc, click.UsageError):
        return _usage_error(exc, args)
    if isinstance(exc, click.ClickException):
        return exc.format_message(), int(exc.exit_code)
    from emgpost.export import escape

    if isinstance(exc, EmgpostError):
        return terminal.printable(escape.cut_runs(str(exc)), one_line=True), exc.exit_code
    if isinstance(exc, MemoryError):
        # Not a bug and not "Internal error": the job (within the option bounds) needed more memory than there is.
        return (
            "out of memory; reduce --rate (sampled exports), --facets, --n-start or the length of the input "
            "(split the recording), or run on a machine with more memory"
        ), 1
    text = terminal.printable(escape.cut_runs(str(exc)), one_line=True)
    return f"Internal error: {type(exc).__name__}: {text} (a bug in emgpost; rerun with --debug and report it)", 1


FILE_AT_START = re.compile(r"^(?P<file>[^:\n]+?)(?:, line (?P<line>\d+))?: ")


def _error_record(message: str, kind: str, code: int) -> dict[str, Any]:
    """``--json``'s error object: the message, its type and exit status, and the file (and line) it starts with."""
    record: dict[str, Any] = {"error": message, "type": kind, "exit_code": code, "file": None}
    m = FILE_AT_START.match(message)
    if m and ("/" in m["file"] or "." in m["file"]) and " " not in m["file"].strip():
        record["file"] = m["file"]
        if m["line"]:
            record["line"] = int(m["line"])
    return record


def _usage_error(exc: click.UsageError, args: list[str]) -> tuple[str, int]:
    """One line, like every other error (click's own adds a usage block); an input given as a command says so."""
    where = exc.ctx.command_path if exc.ctx is not None else "emgpost"
    first = next((a for a in args if not a.startswith("-")), "")
    if exc.format_message().startswith("No such command") and first and os.path.exists(first):
        return f"{first} is an input, not a command; run it with: emgpost run {first} --out OUT", int(exc.exit_code)
    return f"{exc.format_message()} (see '{where} --help')", int(exc.exit_code)


def console() -> None:
    """setuptools console-script wrapper around ``main``."""
    allocator.tune()
    sys.exit(main())


for _command in (commands.config_group, commands.batch_cmd, commands.example_cmd, commands.watch_cmd):
    cli.add_command(_command)
BUILT_IN = frozenset(cli.commands)  # the commands a plugin's register_commands is not needed for


if __name__ == "__main__":
    console()
