"""Commands beyond ``run``, ``plugins`` and ``backends`` (service, batch, config, example).

Ordinary click commands, added to the ``emgpost`` group by ``emgpost.app.cli``; they reach the process-wide
plugin host through ``ctx.obj`` (``HOST_KEY``), so this module never imports the CLI. Each command's logic lives
in its own module, only the click wiring here.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import sys
import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

import click

from emgpost.app import flags
from emgpost.errors import UsageError

if TYPE_CHECKING:
    from emgpost.app.batch import Record
    from emgpost.app.executors import DaskTLS
    from emgpost.app.service import Service
    from emgpost.jobs import plugins
    from emgpost.jobs.config import JobConfig


HOST_KEY = "host"  # ctx.obj[HOST_KEY]: a callable returning the plugin host, set by the emgpost group


def _host() -> plugins.Host:
    """The plugin host of the running ``emgpost`` invocation (loaded on first use by the group's loader)."""
    loader: Callable[[], plugins.Host] = click.get_current_context().find_root().ensure_object(dict)[HOST_KEY]
    return loader()


def _load_config(
    config_path: Path | None,
    assignments: tuple[str, ...],
    host: plugins.Host,
    values: dict[str, Any],
    report: bool | None = None,
) -> JobConfig:
    """The job file < --set < the explicit flags (``values``: the command's keyword arguments)."""
    return flags.load_config(
        config_path, assignments, host, flags.given_flags(values), extra=None if report is None else {"report": report}
    )


def _check_out(out: Path) -> None:
    """OUT can be made (before any input is looked at)."""
    from emgpost.jobs import options

    if not os.path.isdir(out):  # os.path, as Path.is_dir raises on a name too long to be a file
        options.check_out(out)


@click.group("config", invoke_without_command=True)
@click.option(
    "--schema",
    is_flag=True,
    help="Print the job-file JSON Schema (generated from the JobOptions fields; schemas/job.schema.json is a copy).",
)
@click.pass_context
def config_group(ctx: click.Context, schema: bool) -> None:
    """Job files (TOML): print the schema, or check a file."""
    from emgpost.jobs import config

    if schema:
        click.echo(json.dumps(config.schema(), indent=1))
    elif ctx.invoked_subcommand is None:
        click.echo(ctx.get_help())


@config_group.command("check")
@click.argument("file", type=click.Path(path_type=Path, dir_okay=False))
@click.option(
    "--set", "assignments", multiple=True, metavar="KEY=VALUE", help="Override a key, as batch and watch would."
)
@click.option("--json", "as_json", is_flag=True, help="Print the effective job (every key) as JSON.")
def config_check(file: Path, assignments: tuple[str, ...], as_json: bool) -> None:
    """Validate FILE against the schema and the installed plugins; print the effective job."""
    from emgpost.jobs import config

    cfg = _load_config(file, assignments, _host(), {})
    doc = config.to_mapping(cfg)
    if as_json:
        click.echo(json.dumps(doc, indent=1))
    else:
        click.echo(f"{file}: OK (config sha256 {cfg.digest()[:12]})")
        for k, v in doc.items():
            click.echo(f"  {k} = {json.dumps(v)}")


@click.command(
    "batch",
    cls=flags.JobCommand,
    epilog="""Examples:

\b
  emgpost batch demos/ --out results/ -j 2
  emgpost batch demos/ --out results/ --config job.toml -e krl --export-option krl.name=PICK
  emgpost batch demos/ --out results/ --executor dask --address tcp://scheduler:8786 --timeout 300
""",
)
@click.argument("directory", metavar="DIR", type=click.Path(path_type=Path, file_okay=False))
@flags.out_folder("out", "Output folder: OUT/<input stem>/.")
@click.option("--jobs", "-j", type=int, default=1, show_default=True, help="Parallel worker processes.")
@click.option(
    "--executor",
    type=click.Choice(["process", "dask", "ray"]),
    default="process",
    show_default=True,
    help="Where jobs run: local processes, or an installed Dask distributed / Ray cluster.",
)
@click.option(
    "--address",
    help="Scheduler address for --executor dask|ray (default: a local cluster). The cluster must be trusted.",
)
@click.option(
    "--tls-ca-file", type=click.Path(path_type=Path, dir_okay=False), help="CA (PEM) of a tls:// Dask scheduler."
)
@click.option(
    "--tls-cert",
    type=click.Path(path_type=Path, dir_okay=False),
    help="This client's certificate (PEM) for a tls:// Dask scheduler.",
)
@click.option("--tls-key", type=click.Path(path_type=Path, dir_okay=False), help="The private key (PEM) of --tls-cert.")
@click.option("--force", is_flag=True, help="Convert again even when the outputs are current.")
@flags.job_timeout("Seconds a job may run before it is killed (a timeout).")
@flags.json_summary("Print the summary as one JSON object on stdout (every input's record, the counts).")
@click.option("--quiet", "-q", is_flag=True, help="No progress bar.")
@flags.REPORT
@click.pass_context
def batch_cmd(
    ctx: click.Context,
    /,
    directory: Path,
    out: Path,
    jobs: int,
    executor: str,
    address: str | None,
    tls_ca_file: Path | None,
    tls_cert: Path | None,
    tls_key: Path | None,
    force: bool,
    timeout: float,
    as_json: bool,
    quiet: bool,
    report: bool | None,
    config_path: Path | None,
    assignments: tuple[str, ...],
    **values: Any,
) -> None:
    """Convert every recording in DIR (files and rosbag2 folders) into OUT/<stem>/, skipping current outputs."""
    from emgpost.app import batch, outplan

    tls = _dask_tls(executor, address, tls_ca_file, tls_cert, tls_key)
    h = _host()
    cfg = _load_config(config_path, assignments, h, values, report)
    _check_out(out)
    inputs = batch.discover(directory, h, exclude=[out])
    if not inputs:
        suffixes, _ = batch.input_kinds(h)
        raise UsageError(
            f"{directory}: no inputs found (files ending in {', '.join(sorted(suffixes))}, or rosbag2 folders with metadata.yaml)"
        )
    targets = outplan.plan_outputs(inputs, directory, out)
    out.mkdir(parents=True, exist_ok=True)
    batch.clean_stale(out)
    with _progress_stream(quiet) as err:
        records = _run_batch(
            targets,
            cfg,
            h,
            err,
            jobs=jobs,
            executor=executor,
            address=address,
            force=force,
            timeout=timeout,
            root=directory,
            tls=tls,
        )
    _print_batch_summary(records, directory, out, cfg, as_json)
    if any(r.status == "failed" for r in records):
        ctx.exit(1)


def _dask_tls(
    executor: str, address: str | None, ca_file: Path | None, cert: Path | None, key: Path | None
) -> DaskTLS | None:
    """The TLS of a Dask scheduler, checked before any input is read (None: plain TCP, warned about if remote)."""
    if ca_file is None and cert is None and key is None:
        if address and executor != "process":
            click.echo(
                f"batch: jobs go to the {executor} cluster at {address} without TLS; it runs what it is sent, so it "
                "must be trusted (docs/service.md)",
                err=True,
            )
        return None
    if ca_file is None:
        raise UsageError("--tls-cert/--tls-key need --tls-ca-file: the CA that signed the scheduler's certificate")
    from emgpost.app import executors

    tls = executors.DaskTLS(ca_file, cert, key)
    tls.check(executor, address)
    return tls


@contextlib.contextmanager
def _progress_stream(quiet: bool) -> Iterator[TextIO]:
    """Where the progress bar goes: stderr, or nowhere with --quiet."""
    if not quiet:
        yield sys.stderr
        return
    with open(os.devnull, "w", encoding="utf-8") as sink:
        yield sink


def _run_batch(targets: dict[Path, Path], cfg: JobConfig, h: plugins.Host, err: TextIO, **how: Any) -> list[Record]:
    """Every target's record, in the order they finish, with a progress bar on ``err``."""
    from emgpost.app import dispatch
    from emgpost.jobs import progress

    records: list[Record] = []
    jobs = how["jobs"]
    if progress.is_terminal(err):  # rich's live display: files done of all, the last one's name
        return _run_batch_live(targets, cfg, h, err, **how)
    with click.progressbar(  # type: ignore[var-annotated]
        length=len(targets),
        label=f"batch: {len(targets)} input(s), -j {jobs}",
        file=err,
        show_pos=True,
        item_show_func=lambda r: r.input.name if r else "",
    ) as bar:
        for rec in dispatch.run_all(targets, cfg, h, **how):
            records.append(rec)
            bar.update(1, rec)
    return records


def _run_batch_live(
    targets: dict[Path, Path], cfg: JobConfig, h: plugins.Host, err: TextIO, **how: Any
) -> list[Record]:
    """``_run_batch`` on a terminal."""
    from emgpost import events
    from emgpost.app import dispatch, live

    records: list[Record] = []
    label = f"batch: {len(targets)} input(s), -j {how['jobs']}"
    with live.Display(err) as shown:
        shown.update(None, label)
        shown.event(events.Progress(0, len(targets), "files"))
        for rec in dispatch.run_all(targets, cfg, h, **how):
            records.append(rec)
            shown.event(events.Progress(len(records), len(targets), "files"), f"{label}: {rec.input.name}")
    return records


def _print_batch_summary(records: list[Record], directory: Path, out: Path, cfg: JobConfig, as_json: bool) -> None:
    """The table (or the JSON object) on stdout, and one line per failed input on stderr."""
    from emgpost.app import batch

    counts = {s: sum(r.status == s for r in records) for s in ("done", "skipped", "failed")}
    if as_json:
        doc = {
            "directory": str(directory),
            "out": str(out),
            "config_sha256": cfg.digest(),
            "counts": counts,
            "inputs": [r.as_dict() for r in sorted(records, key=lambda r: str(r.input))],
        }
        click.echo(json.dumps(doc, indent=1))
    else:
        click.echo(batch.format_table(batch.summary_rows(records, directory)))
        click.echo(
            f"{len(records)} input(s): {counts['done']} converted, {counts['skipped']} current (skipped), "
            f"{counts['failed']} failed -> {out}"
        )
    for r in records:
        if r.status == "failed":
            e = r.error or {}
            plugin = f" [plugin {e['plugin']}]" if e.get("plugin") else ""
            click.echo(f"failed: {r.input}: {e.get('type')}: {e.get('message')}{plugin}", err=True)


@click.command("example")
@click.argument("out", metavar="[OUT.csv]", required=False, type=click.Path(path_type=Path))
@click.option("--force", is_flag=True, help="Replace OUT.csv if it exists.")
def example_cmd(out: Path | None, force: bool) -> None:
    """Write the bundled example demonstration to OUT.csv (default ./demo_small.csv), to try `emgpost run` on."""
    from emgpost.app import example

    click.echo(example.write(out, force=force))


@click.command(
    "watch",
    cls=flags.JobCommand,
    epilog="""Examples:

\b
  emgpost watch inbox/ --out outbox/                   # drop recordings into inbox/, results appear in outbox/
  emgpost watch inbox/ --out outbox/ --timeout 300 --retries 2
  emgpost watch inbox/ --out outbox/ --config job.toml --robot panda
""",
)
@click.argument("inbox", metavar="INBOX", type=click.Path(path_type=Path, file_okay=False))
@flags.out_folder("outbox", "OUTBOX: outputs and status.json.")
@click.option(
    "--settle",
    type=float,
    default=2.0,
    show_default=True,
    help="Seconds an input must stay unchanged before it is taken.",
)
@click.option(
    "--poll", "poll_interval", type=float, default=0.5, show_default=True, help="Seconds between scans of INBOX."
)
@click.option(
    "--log",
    "log_path",
    type=click.Path(path_type=Path, dir_okay=False),
    help="Append JSON-line logs here (default: stderr).",
)
@flags.job_timeout("Seconds a job may run before it is killed and retried.")
@click.option(
    "--retries",
    type=int,
    default=3,
    show_default=True,
    help="Retries (with backoff) of a transient failure: disk full, out of memory, kill, timeout.",
)
@flags.REPORT
def watch_cmd(
    inbox: Path,
    outbox: Path,
    settle: float,
    poll_interval: float,
    log_path: Path | None,
    timeout: float,
    retries: int,
    report: bool | None,
    config_path: Path | None,
    assignments: tuple[str, ...],
    **values: Any,
) -> None:
    """Serve a drop folder: convert each complete input in INBOX into OUTBOX until SIGTERM/SIGINT (docs/service.md: signals)."""
    from emgpost.app import service

    if not settle >= 0 or not poll_interval > 0:
        raise UsageError(f"--settle must be >= 0 and --poll > 0 seconds, got {settle} and {poll_interval}")
    if not timeout > 0 or retries < 0:
        raise UsageError(f"--timeout must be > 0 seconds and --retries >= 0, got {timeout} and {retries}")
    h = _host()
    cfg = _load_config(config_path, assignments, h, values, report)
    _check_out(outbox)
    if log_path is not None:
        log_path.parent.mkdir(parents=True, exist_ok=True)
    log = log_path.open("a", encoding="utf-8", buffering=1) if log_path is not None else sys.stderr
    try:
        svc = service.Service(
            inbox,
            outbox,
            cfg,
            h,
            settle=settle,
            poll_interval=poll_interval,
            log=log,
            timeout=timeout,
            retries=retries,
        )
        _serve(svc)
    finally:
        if log is not sys.stderr:
            log.close()


def _serve(svc: Service) -> None:
    """Run the service until a signal stops it: SIGTERM/SIGINT finish the job in hand, a second one or SIGQUIT
    requeue it, SIGHUP is ignored (docs/service.md: signals)."""
    from emgpost.app import service

    stop = threading.Event()

    def on_signal(signum: int, _frame: Any) -> None:
        name = signal.Signals(signum).name
        if signum == signal.SIGHUP:  # a changed job file would change what "already converted" means
            svc.log("signal", signal=name, action="ignored: the job file is read at start only; restart")
            return
        if stop.is_set() or signum == signal.SIGQUIT:
            stop.set()
            svc.log("signal", signal=name, action="requeue the job in hand and exit")
            svc.interrupt()
        svc.log("signal", signal=name, action="finish the job in hand and exit")
        stop.set()

    handled = (signal.SIGTERM, signal.SIGINT, signal.SIGHUP, signal.SIGQUIT)
    old = {s: signal.signal(s, on_signal) for s in handled}
    try:
        svc.run(stop)
    except service.Requeue:
        pass
    finally:
        for s, h_old in old.items():
            signal.signal(s, h_old)
