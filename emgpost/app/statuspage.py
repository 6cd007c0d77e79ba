"""OUTBOX/index.html: the watched folder's status page, rewritten (atomically) whenever status.json is.

It shows what status.json says, for people: the queue, the job in hand with its stage, the last jobs (N, worst
margin, when, how long, a link to each report), the failures (their one-line error, a link to their error.json),
and the service's start time and version. It is static HTML that reloads itself (``<meta http-equiv="refresh">``)
and runs no script (its Content-Security-Policy allows none), so it works opened from a file share; every link is
relative, to a file that existed when the page was written.

Every name on it comes from whoever dropped a file into the inbox: each is shown with control, format and
undecodable characters replaced by U+FFFD, then ``html.escape``-d; each link is percent-encoded from the name's
bytes, so it opens the file whatever its name holds.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import html
import os
import unicodedata
from collections.abc import Iterable
from pathlib import Path
from typing import Any
from urllib.parse import quote

from emgpost import atomic
from emgpost.export import escape

PAGE = "index.html"
REFRESH_S = 5  # s between the browser's reloads of the page
SHOWN = 20  # jobs listed in "last jobs" and in "failures", newest first
QUEUE_SHOWN = 100  # names listed in the queue; the count says how many there are
ERROR_CHARS = 300  # characters of a failure's one-line error on the page (error.json has it whole)

_STYLE = """
body { font: 14px/1.4 system-ui, sans-serif; margin: 1.5em; color: #222; }
h1 { font-size: 1.4em; margin: 0 0 .2em; } h2 { font-size: 1.1em; margin: 1.4em 0 .4em; }
table { border-collapse: collapse; } td, th { padding: .2em .7em; border-bottom: 1px solid #ddd; text-align: left; }
td.num { text-align: right; font-variant-numeric: tabular-nums; } .muted { color: #777; }
.state-running { color: #06c; } .state-stopped { color: #a00; } .failed td { background: #fff4f4; }
code { font-size: .95em; word-break: break-all; }
"""


def write(outbox: Path, status: dict[str, Any]) -> Path | None:
    """OUTBOX/index.html from ``status`` (what status.json holds), atomically; None when it could not be written."""
    with contextlib.suppress(OSError):
        return atomic.write_text(outbox / PAGE, render(status, outbox))
    return None


def shown(text: object) -> str:
    """``text`` as HTML text: one line, control, format and undecodable characters as U+FFFD, escaped."""
    s = str(text)
    s = "".join("\ufffd" if unicodedata.category(ch)[0] == "C" else ch for ch in s)
    return html.escape(s, quote=True)


def href(*parts: str) -> str:
    """A relative link to ``parts`` (path components), each percent-encoded from its bytes, as an attribute value."""
    return html.escape("/".join(quote(os.fsencode(p), safe="") for p in parts), quote=True)


def link(text: str, target: Path, outbox: Path) -> str:
    """``text`` linked to ``target`` (relative to OUTBOX) if it exists, else ``text`` alone."""
    if not os.path.lexists(target):
        return shown(text)
    rel = os.path.relpath(target, outbox)
    return f'<a href="{href(*Path(rel).parts)}">{shown(text)}</a>'


def when(unix: object) -> str:
    """A Unix time as ``2026-12-24 07:11:15 UTC``; ``-`` when unknown."""
    if not isinstance(unix, int | float):
        return "-"
    return dt.datetime.fromtimestamp(float(unix), dt.UTC).strftime("%Y-%m-%d %H:%M:%S UTC")


def iso_shown(text: object) -> str:
    """An ISO time the service wrote (``…T07:11:15.123Z``) as ``2026-12-24 07:11:15 UTC``."""
    if not isinstance(text, str) or "T" not in text:
        return "-"
    return shown(text.replace("T", " ").split(".")[0].rstrip("Z") + " UTC")


def margin(entry: dict[str, Any]) -> str:
    """The worst margin of a job: mm for a Cartesian demonstration, mrad for a joint one."""
    value = entry.get("worst_margin")
    if not isinstance(value, int | float):
        return "-"
    unit = "mrad" if entry.get("kind") == "joint" else "mm"
    return f"{1000.0 * value:.3f} {unit}"


def _rows(rows: Iterable[Iterable[str]], cls: str = "") -> str:
    attr = f' class="{cls}"' if cls else ""
    return "".join(f"<tr{attr}>" + "".join(row) + "</tr>\n" for row in rows)


def _td(text: str, num: bool = False) -> str:
    return f'<td class="num">{text}</td>' if num else f"<td>{text}</td>"


def header(status: dict[str, Any]) -> str:
    """The service: its state, start time, version and folders."""
    state = str(status.get("state", "?"))
    counts = status.get("counts") or {}
    tally = ", ".join(f"{shown(k)} {int(v)}" for k, v in counts.items() if isinstance(v, int) and v)
    return (
        "<h1>emgpost watch</h1>\n"
        f'<p><span class="state-{shown(state)}" id="state">{shown(state)}</span>'
        f" · started {shown(when(status.get('started_unix')))}"
        f" · emgpost {shown(status.get('version') or 'unknown')}"
        f" · pid {shown(status.get('pid', '?'))}"
        f' · updated <span id="updated">{iso_shown(status.get("updated"))}</span></p>\n'
        f"<p>inbox <code>{shown(status.get('inbox', ''))}</code> → outbox <code>{shown(status.get('outbox', ''))}"
        f'</code></p>\n<p id="counts">{tally or "nothing converted yet"}</p>\n'
    )


def in_hand(status: dict[str, Any]) -> str:
    """The job in hand, with its stage."""
    running = status.get("running")
    if not isinstance(running, dict):
        return '<h2>In hand</h2>\n<p id="running" class="muted">no job</p>\n'
    stage = running.get("stage") or "starting"
    return (
        '<h2>In hand</h2>\n<p id="running">'
        f"<code>{shown(running.get('input', '?'))}</code> since {iso_shown(running.get('since'))}: "
        f'<span id="stage">{shown(escape.cut(str(stage), ERROR_CHARS))}</span></p>\n'
    )


def queue(status: dict[str, Any]) -> str:
    """The inputs ready to take, in order, then those still arriving (not yet unchanged for the settle time)."""
    queued = [str(n) for n in status.get("queued") or []]
    waiting = [str(n) for n in status.get("waiting") or []]
    rows = [(_td(str(k + 1), True), _td(f"<code>{shown(n)}</code>"), _td("queued")) for k, n in enumerate(queued)]
    rows += [(_td("", True), _td(f"<code>{shown(n)}</code>"), _td("arriving")) for n in waiting]
    more = len(rows) - QUEUE_SHOWN
    body = _rows(rows[:QUEUE_SHOWN])
    tail = f'<p class="muted">and {more} more</p>\n' if more > 0 else ""
    if not rows:
        return '<h2>Queue</h2>\n<p id="queue" class="muted">empty</p>\n'
    return (
        f"<h2>Queue ({len(queued)} queued, {len(waiting)} arriving)</h2>\n"
        f'<table id="queue"><tr><th>#</th><th>input</th><th></th></tr>\n{body}</table>\n{tail}'
    )


def newest(status: dict[str, Any], kind: str) -> list[dict[str, Any]]:
    """The last SHOWN entries of ``status["recent"][kind]``, newest first."""
    return [e for e in ((status.get("recent") or {}).get(kind) or []) if isinstance(e, dict)][-SHOWN:][::-1]


def nothing(title: str, ident: str, text: str) -> str:
    """A section with nothing in it yet."""
    return f'<h2>{title}</h2>\n<p id="{ident}" class="muted">{text}</p>\n'


def last_jobs(status: dict[str, Any], outbox: Path) -> str:
    """The last jobs done, newest first: N, worst margin, when, how long, a link to each report."""
    done = newest(status, "done")
    if not done:
        return nothing("Last jobs", "done", "none yet")
    rows = []
    for e in done:
        out = outbox / str(e.get("out") or "")
        target = next((out / f for f in ("report.html", "manifest.json") if (out / f).is_file()), out)
        what = "report" if target.name == "report.html" else "output"
        note = " (duplicate)" if e.get("status") == "skipped" else ""
        rows.append(
            (
                _td(f"<code>{shown(e.get('input', '?'))}</code>{note}"),
                _td(shown(e.get("N") if e.get("N") is not None else "-"), True),
                _td(margin(e), True),
                _td(iso_shown(e.get("finished"))),
                _td(f"{float(e.get('seconds') or 0.0):.1f} s", True),
                _td(link(what, target, outbox) if e.get("out") else "-"),
            )
        )
    return (
        f'<h2>Last {len(done)} jobs</h2>\n<table id="done"><tr><th>input</th><th>N</th><th>worst margin</th>'
        f"<th>finished</th><th>time</th><th></th></tr>\n{_rows(rows)}</table>\n"
    )


def failures(status: dict[str, Any], outbox: Path) -> str:
    """The last failures, newest first: the one-line error and a link to the error.json beside the filed input."""
    failed = newest(status, "failed")
    if not failed:
        return nothing("Failures", "failed", "none")
    folder = Path(str(status.get("inbox") or ".")) / "failed"
    rows = []
    for e in failed:
        error = escape.cut(str(e.get("error") or "-").strip(), ERROR_CHARS)  # one line: shown() drops line breaks
        rows.append(
            (
                _td(f"<code>{shown(e.get('input', '?'))}</code>"),
                _td(shown(error)),
                _td(iso_shown(e.get("finished"))),
                _td(link("error.json", folder / f"{e.get('filed') or e.get('input')}.error.json", outbox)),
            )
        )
    return (
        f'<h2>Last {len(failed)} failures</h2>\n<table id="failed"><tr><th>input</th><th>error</th><th>when</th>'
        f"<th></th></tr>\n{_rows(rows, 'failed')}</table>\n"
    )


def render(status: dict[str, Any], outbox: Path) -> str:
    """The page for ``status`` (what status.json holds), its links relative to ``outbox``."""
    return (
        '<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        f'<meta http-equiv="refresh" content="{REFRESH_S}">\n'
        "<meta http-equiv=\"Content-Security-Policy\" content=\"default-src 'none'; style-src 'unsafe-inline'\">\n"
        '<meta name="viewport" content="width=device-width, initial-scale=1">\n'
        f"<title>emgpost watch: {shown(status.get('state', '?'))}</title>\n<style>{_STYLE}</style>\n</head>\n<body>\n"
        + header(status)
        + in_hand(status)
        + queue(status)
        + last_jobs(status, outbox)
        + failures(status, outbox)
        + "</body>\n</html>\n"
    )
