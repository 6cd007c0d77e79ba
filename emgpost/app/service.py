"""The watched folder: ``emgpost watch INBOX --out OUTBOX``.

Life of an input dropped into INBOX:

1. **complete?** Hidden, ``.part`` and other temporary names are ignored;
   anything that is not a regular file (symlink, FIFO, device, socket) is
   moved to ``failed/`` unopened (``inputs.refusal``). A file is taken once
   its size and mtime have not changed for ``settle`` seconds *and* it is
   structurally whole (``inputs.incomplete``: a CSV's final newline, a ROS 1
   bag's index, an MCAP footer); a rosbag2 directory once its
   ``metadata.yaml`` and listed storage files exist and no file in it has
   changed for ``settle`` seconds. ``<stem>.emg.csv`` /
   ``<stem>.mvc.csv`` companions are never taken alone: they go with
   ``<stem>.csv`` (and must be stable too).
2. **claim**: an atomic rename into ``INBOX/processing/``. Whatever a crash
   leaves there is renamed back into INBOX when the service starts.
3. **dedupe**: the content hash (with companions) and the config hash are
   looked up in ``OUTBOX/.emgpost-watch/index.json`` (rebuilt from the
   outputs' ``emgpost-batch.json`` on start): content already converted is
   not converted again, content that already failed deterministically is not
   retried; transient failures (disk full, out of memory, kill, timeout) go
   back to INBOX and are retried with backoff.
4. **process** with ``batch.convert`` (in a worker process killed past
   ``timeout`` seconds, when one is set): outputs are staged in a hidden
   directory of OUTBOX and renamed to ``OUTBOX/<stem>/`` (``<stem>-<hash>``
   when that name holds other content) only when whole.
5. **file away**: ``INBOX/done/<name>``, or ``INBOX/failed/<name>`` with
   ``<name>.error.json`` (type, message, plugin) beside it.

Content that changes after it was taken goes back to INBOX and is converted
again as a new version; the earlier output is marked ``superseded_by``.
``OUTBOX/status.json`` (rewritten atomically) says what is queued, running (at which stage), done and failed,
and ``OUTBOX/index.html`` shows it (``statuspage``); events are JSON lines. Nothing listens on any socket.
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

from emgpost import atomic
from emgpost.app import batch, executors, statuspage
from emgpost.app import inbox as inboxes
from emgpost.app.inbox import companion_name, signature
from emgpost.errors import UsageError
from emgpost.export import escape
from emgpost.jobs import config, inputs, plugins

STATE_DIR = ".emgpost-watch"
AREAS = ("processing", "done", "failed")
RECENT = 50


class Requeue(BaseException):
    """Raised in the service thread to abandon the job in hand and put it back in INBOX."""


class Service:
    """The watch loop; ``poll_once`` does one scan-and-process pass, ``run`` loops until ``stop``."""

    def __init__(
        self,
        inbox: Path,
        outbox: Path,
        cfg: config.JobConfig | None = None,
        host: plugins.Host | None = None,
        *,
        settle: float = 2.0,
        poll_interval: float = 0.5,
        log: IO[str] | None = None,
        clock: Callable[[], float] = time.monotonic,
        timeout: float | None = None,
        retries: int = 3,
        backoff: float = 2.0,
        watch_after: float | None = None,
        grace: float | None = None,
    ) -> None:
        self.inbox = Path(inbox)
        self.outbox = Path(outbox)
        self.cfg = cfg or config.JobConfig()
        self.host = host or plugins.load()
        self.settle = float(settle)
        self.poll_interval = float(poll_interval)
        self.log_stream = log if log is not None else sys.stderr
        self.clock = clock
        self.cfg_hash = self.cfg.digest()
        self._seen: dict[str, tuple[tuple[Any, ...] | None, float]] = {}
        self._index: dict[str, dict[str, Any]] = {}
        self._running: dict[str, Any] | None = None
        self._recent: dict[str, list[dict[str, Any]]] = {"done": [], "failed": []}
        self.counts = {"done": 0, "failed": 0, "duplicates": 0, "requeued": 0, "recovered": 0}
        self._queued: list[str] = []
        self._waiting: list[str] = []
        self._started = False
        self._recovered: set[str] = set()
        self._lock_fh: IO[str] | None = None
        self.abandon = False  # set by ``interrupt``: whatever the job in hand raises now, it is requeued
        self._started_unix = time.time()
        self._staged = 0.0  # time.monotonic() of the last status write for a stage of the job in hand
        self._log_lock = threading.Lock()
        self.timeout = None if timeout is None else float(timeout)  # s; None: jobs run in this process, unlimited
        self.retries = int(retries)  # transient failures (disk full, out of memory, kill, timeout) retried this often
        self.backoff = float(backoff)  # s before the first retry, doubled each time
        self._worker: executors.Worker | None = None
        self._retry: dict[str, tuple[int, float, dict[str, Any]]] = {}  # name -> (attempts, not before, last error)
        self._incomplete: dict[str, str] = {}  # name -> why it is not taken yet (logged once per reason)
        # inputs filed in done/ are watched this long: content changed after it was taken is converted again
        self.watch_after = max(30.0, 10 * self.settle) if watch_after is None else float(watch_after)
        self._taken: dict[str, dict[str, Any]] = {}  # done/<file> -> its signature when filed, output, when
        self._supersedes: dict[str, str] = {}  # INBOX name -> the output its new version supersedes
        self._lock_fd: int | None = None
        self._outbox_fd: int | None = None
        # an input still incomplete but unchanged this long is taken as it is (the reader then says what is wrong)
        self.grace = max(10 * self.settle, 5.0) if grace is None else float(grace)

    # -------------------------------------------------------------- plumbing

    def log(self, event: str, **fields: Any) -> None:
        """One JSON line."""
        line = json.dumps(escape.cut_strings({"ts": inboxes.now_iso(), "event": event, **fields}), default=str)
        with self._log_lock, contextlib.suppress(ValueError, OSError):
            self.log_stream.write(line + "\n")
            self.log_stream.flush()

    @property
    def state_dir(self) -> Path:
        """OUTBOX/.emgpost-watch: the content index."""
        return self.outbox / STATE_DIR

    def area(self, name: str) -> Path:
        """INBOX/processing, done or failed."""
        return self.inbox / name

    def _save_index(self) -> None:
        atomic.write_text(self.state_dir / "index.json", json.dumps(self._index, indent=1, sort_keys=True) + "\n")

    def _load_index(self) -> None:
        try:
            self._index = json.loads((self.state_dir / "index.json").read_text(encoding="utf-8"))
        except (OSError, ValueError):
            self._index = {}
        inboxes.add_recorded_outputs(self.outbox, self._index)

    def write_status(self, state: str = "running") -> None:
        """OUTBOX/status.json and the status page made from it (OUTBOX/index.html), atomically."""
        doc = inboxes.status(self, state)
        with contextlib.suppress(OSError):
            atomic.write_text(self.outbox / "status.json", json.dumps(doc, indent=1) + "\n")
        statuspage.write(self.outbox, doc)

    # -------------------------------------------------------------- start

    def _lock(self) -> None:
        self._lock_fd = inboxes.lock(self.inbox)
        if os.path.realpath(self.outbox) != os.path.realpath(self.inbox):  # one flock per folder is enough
            try:
                self._outbox_fd = inboxes.lock(self.outbox, "OUTBOX", self.state_dir / "owner")
            except UsageError:
                os.close(self._lock_fd)
                self._lock_fd = None
                raise

    def close(self) -> None:
        """Stop the worker, release the INBOX lock."""
        if self._worker is not None:
            self._worker.kill()
            self._worker = None
        if self._lock_fh is not None:
            self._lock_fh.close()
            self._lock_fh = None
        for fd in (self._lock_fd, self._outbox_fd):
            if fd is not None:
                with contextlib.suppress(OSError):
                    os.close(fd)
        self._lock_fd = self._outbox_fd = None

    def start(self) -> None:
        """Create the folders, requeue what a crash left in processing/, clean stale staging, load the index."""
        for a in AREAS:
            self.area(a).mkdir(parents=True, exist_ok=True)
            if os.path.islink(self.area(a)) or not self.area(a).is_dir():  # inputs are renamed into these
                raise UsageError(f"{self.area(a)} must be a folder, not a symlink or a file; remove it and start again")
        self.outbox.mkdir(parents=True, exist_ok=True)
        self.state_dir.mkdir(exist_ok=True)
        self._lock()
        for d in (self.outbox, self.state_dir, self.area("failed"), self.area("done")):
            for tmp in d.glob(".*.part"):  # an atomic write cut short by a crash
                with contextlib.suppress(OSError):
                    tmp.unlink()
        for p in sorted(self.area("processing").iterdir()):
            target = inboxes.unique_path(self.inbox, p.name)
            os.rename(p, target)
            self.counts["recovered"] += 1
            self._recovered.add(target.name)
            self.log("recovered", input=p.name, to=str(target.relative_to(self.inbox)))
        for p in batch.clean_stale(self.outbox):
            self.log("cleaned", path=str(p))
        self._load_index()
        if self.timeout is not None:  # the worker imports while the first inputs settle
            self._worker = executors.Worker()
            self._worker.start()
        self._started = True
        self.log(
            "started",
            inbox=str(self.inbox),
            outbox=str(self.outbox),
            settle_s=self.settle,
            pid=os.getpid(),
            config=self.cfg.source,
            config_sha256=self.cfg_hash,
        )
        self.write_status()

    # -------------------------------------------------------------- scanning

    def scan(self) -> list[str]:
        """Names in INBOX that are complete, oldest first; updates queued/waiting.

        Complete: a regular file (or a folder of regular files) whose signature has not changed
        for ``settle`` s *and* that is structurally whole (``inputs.incomplete``). Anything else
        that is not a regular file (symlink, FIFO, device, socket) is refused at once, never opened.
        """
        now = self.clock()
        ready: list[tuple[float, str]] = []
        waiting: list[str] = []
        present: set[str] = set()
        try:
            entries = sorted(self.inbox.iterdir(), key=lambda p: p.name)
        except OSError:
            return []
        names = {p.name for p in entries}
        self._check_taken(now)
        for p in entries:
            name = p.name
            if name in AREAS or batch.ignored_name(name):
                continue
            why = inputs.refusal(p, single_link=True)
            if why:
                self._refuse(name, why)
                continue
            if companion_name(name):
                main = Path(name)
                if Path(main.stem).stem + main.suffix not in names:
                    waiting.append(name)  # its pose file has not arrived
                continue
            present.add(name)
            since = self._settled_since(p, now)
            if since is None:
                waiting.append(name)
            else:
                ready.append((since, name))
        for gone in set(self._seen) - present:
            del self._seen[gone]
        for gone in set(self._incomplete) - present:
            del self._incomplete[gone]
        self._queued = [n for _, n in sorted(ready)]
        self._waiting = waiting
        return list(self._queued)

    def _settled_since(self, p: Path, now: float) -> float | None:
        """Since when the input ``p`` (with its companions) has been unchanged, if it is ready to take; else None."""
        name = p.name
        sig = signature(p)
        if sig is not None:
            comps = batch.companions_of(p)
            sig = (*sig, *((c.name, signature(c)) for c in comps))
        prev = self._seen.get(name)
        if prev is None or prev[0] != sig:
            self._seen[name] = (sig, now)
            return None
        if sig is None or now - prev[1] < self.settle:
            return None
        retry = self._retry.get(name)
        if retry is not None and now < retry[1]:
            return None  # a transient failure: back off
        why = inputs.incomplete(p) or next(
            (f"{c.name}: {w}" for c in batch.companions_of(p) if (w := inputs.incomplete(c))), None
        )
        if why and now - prev[1] < self.grace:
            if self._incomplete.get(name) != why:
                self._incomplete[name] = why
                self.log("incomplete", input=name, reason=why, taken_anyway_after_s=self.grace)
            return None
        if why:
            self.log("taken-incomplete", input=name, reason=why, unchanged_s=round(now - prev[1], 3))
        self._incomplete.pop(name, None)
        return float(prev[1])

    def _refuse(self, name: str, why: str) -> None:
        """File a non-regular entry in failed/ by rename (never opened) with its reason; nothing it points to is read."""
        err = {"type": "Refused", "message": f"{name}: refused, {why}", "plugin": None, "exit_code": 2}
        err.update(expected=True, transient=False)
        target = inboxes.file_failed([self.inbox / name], self.area("failed"), {**err, "input": name}, self.cfg.source)
        if target is None:  # vanished
            return
        self._seen.pop(name, None)
        self.counts["failed"] += 1
        self.counts["refused"] = self.counts.get("refused", 0) + 1
        self.log("refused", input=name, filed=target.name, reason=why)
        self._finish("failed", name, batch.Record(input=target, out=self.outbox, status="failed", error=err))

    def _check_taken(self, now: float) -> None:
        """An input filed in done/ whose content changed since (its writer was not finished) goes back to INBOX.

        It is converted again as a new version; the earlier output is then marked superseded.
        """
        for filed, info in list(self._taken.items()):
            p = self.area("done") / filed
            if now - info["when"] > self.watch_after or inputs.refusal(p):
                del self._taken[filed]
                continue
            sig = signature(p)
            if sig is None or sig == info["sig"]:
                continue
            if sig != info.get("changed"):  # still changing: wait until it settles
                info["changed"], info["changed_at"] = sig, now
                continue
            if now - info["changed_at"] < self.settle or inputs.incomplete(p):
                continue
            del self._taken[filed]
            target = inboxes.unique_path(self.inbox, info["input"])
            with contextlib.suppress(OSError):
                os.rename(p, target)
                self._supersedes[target.name] = info["out"]
                self.log("changed-after-taken", input=info["input"], filed=filed, back_as=target.name, out=info["out"])

    def poll_once(self, stop: threading.Event | None = None) -> list[batch.Record]:
        """One pass: scan, then claim and process every complete input (stopping early if ``stop`` is set)."""
        if not self._started:
            self.start()
        done: list[batch.Record] = []
        for name in self.scan():
            if stop is not None and stop.is_set():
                break
            rec = self.handle(name)
            if rec is not None:
                done.append(rec)
            self._queued = [n for n in self._queued if n != name]
        self.write_status()
        return done

    def run(self, stop: threading.Event) -> None:
        """Poll until ``stop`` is set; the job in hand is finished first (``Requeue`` abandons it)."""
        if not self._started:
            self.start()
        try:
            while not stop.is_set():
                self.poll_once(stop)
                stop.wait(self.poll_interval)
        finally:
            self._running = None
            self.log("stopped", counts=self.counts)
            self.write_status("stopped")
            self.close()

    # -------------------------------------------------------------- one input

    def _vanished(self, name: str, claimed: list[Path], out: Path | None) -> None:
        """The input was taken away from processing/ mid-job: its companions go to failed/, the service goes on."""
        inboxes.move_group([p for p in claimed[1:] if os.path.lexists(p)], self.area("failed"), strict=False)
        self.counts["vanished"] = self.counts.get("vanished", 0) + 1
        why = "its output is complete and holds the input as claimed" if out is not None else "no output was made"
        self.log(
            "vanished", input=name, out=out and out.name, reason=f"deleted or renamed in processing/ mid-job; {why}"
        )

    def handle(self, name: str) -> batch.Record | None:
        """Claim, dedupe, process and file away one complete input."""
        src = self.inbox / name
        group = [src, *batch.companions_of(src)]
        try:
            claimed = inboxes.move_group(group, self.area("processing"))
        except (FileNotFoundError, inboxes.Vanished):  # someone took it away
            self._seen.pop(name, None)
            return None
        self._seen.pop(name, None)
        item = claimed[0]
        start = time.perf_counter()
        self._queued = [n for n in self._queued if n != name]  # running now: never listed as both
        self._running = {"input": name, "since": inboxes.now_iso()}
        self.write_status()
        self.log("claimed", input=name, companions=[p.name for p in claimed[1:]])
        sha = None
        claim_sig = signature(item)
        cfg, chash = self.cfg, self.cfg_hash
        try:
            cfg = self.cfg.for_input(name, host=self.host)  # its [[inputs]] section of the job file, if one matches
            chash = cfg.digest()
            why = batch.group_refusal(item)  # replaced between the scan and the claim?
            if why:
                raise batch.Refused(f"{name}: refused, {why}")
            sha = batch.content_sha(item)
            return self._process(inboxes.Claim(name, claimed, start, claim_sig), sha, cfg, chash)
        except (Requeue, KeyboardInterrupt):
            self._requeue(name, claimed)
            raise
        except inboxes.Vanished:  # taken away before the output was made (a duplicate's filing, say)
            self._vanished(name, claimed, None)
            return None
        except executors.JobFailed as jf:  # raised in the worker process: its error_info
            if not os.path.lexists(claimed[0]):
                self._vanished(name, claimed, None)
                return None
            return self._failed(name, claimed, jf.info, sha, start, chash)
        except Exception as exc:  # the input (or a plugin) is bad: file it with its reason, keep serving
            if not os.path.lexists(claimed[0]):  # it failed because someone took it away: not the input's fault
                self._vanished(name, claimed, None)
                return None
            if self.abandon:  # the interruption surfaced as another error (a solver wrapped it): not the input's fault
                self._requeue(name, claimed)
                raise Requeue() from exc
            return self._failed(name, claimed, batch.error_info(exc, self.host), sha, start, chash)
        finally:
            self._running = None

    def _process(self, job: inboxes.Claim, sha: str, cfg: config.JobConfig, chash: str) -> batch.Record | None:
        """A claimed input whose content hash is known: filed as a duplicate, or converted and filed in done/."""
        name, item = job.name, job.claimed[0]
        key = f"{sha}:{chash}"
        seen = self._index.get(key)
        recovered = name in self._recovered
        self._recovered.discard(name)
        if seen and seen.get("status") == "done" and batch.is_current(self.outbox / seen["out"], sha, chash):
            return self._already_done(job, seen, sha, recovered)
        if seen and seen.get("status") == "failed" and not inboxes.was_transient(seen.get("error") or {}):
            self.counts["duplicates"] += 1
            err = {**seen["error"], "duplicate_of": seen.get("input")}
            return self._fail(name, job.claimed, err, sha, job.start, key)
        out_name = Path(name).stem if item.is_file() else name
        out = self.outbox / out_name
        existing = batch.read_record(out)
        if out.exists() and (not existing or existing.get("input_sha256") != sha):
            out = self.outbox / atomic.fit_name(f"{out_name}-{sha[:8]}")
        if batch.is_current(out, sha, chash):
            self.log("already-converted", input=name, out=out.name)
            rec = batch.Record(input=item, out=out, status="done", input_sha256=sha)
        else:
            extra: dict[str, Any] = {"watch": {"name": name, "companions": [p.name for p in job.claimed[1:]]}}
            old = self._supersedes.get(name)
            if old:
                extra["supersedes"] = old
            rec = self._convert(item, out, sha, extra, cfg)
        self._index[key] = {"status": "done", "out": out.name, "input": name, "unix": time.time()}
        self._save_index()
        return self._file_done(job, rec, out, sha)

    def _already_done(self, job: inboxes.Claim, seen: dict[str, Any], sha: str, recovered: bool) -> batch.Record | None:
        """Content converted before: a duplicate, or (recovered) a crash after the output was renamed into place."""
        name = job.name
        filed = inboxes.move_group(job.claimed, self.area("done"))
        self.counts["done" if recovered else "duplicates"] += 1
        if recovered:
            self.log("already-converted", input=name, out=seen["out"], filed=filed[0].name)
        else:
            same = seen.get("input")
            self.log("duplicate", input=name, sha256=sha, same_as=same, out=seen["out"], filed=filed[0].name)
        status = "done" if recovered else "skipped"
        rec = batch.Record(input=filed[0], out=self.outbox / seen["out"], status=status, input_sha256=sha)
        rec.seconds = time.perf_counter() - job.start
        return self._finish("done", name, rec)

    def _file_done(self, job: inboxes.Claim, rec: batch.Record, out: Path, sha: str) -> batch.Record | None:
        """The converted input (and its companions) into done/, watched a while for a writer that was not finished."""
        name = job.name
        try:
            filed = inboxes.move_group(job.claimed, self.area("done"))
        except inboxes.Vanished:
            self._vanished(name, job.claimed, out)
            return None
        rec.input, rec.seconds = filed[0], time.perf_counter() - job.start
        self.counts["done"] += 1
        self._retry.pop(name, None)
        old = self._supersedes.pop(name, None)
        if old and old != out.name:
            self._mark_superseded(old, out.name)
        self._taken[filed[0].name] = {"sig": job.signature, "when": self.clock(), "out": out.name, "input": name}
        self.log(
            "done",
            input=name,
            out=out.name,
            N=rec.N,
            worst_margin=rec.worst_margin,
            seconds=round(rec.seconds, 3),
            sha256=sha,
        )
        return self._finish("done", name, rec)

    def _convert(self, item: Path, out: Path, sha: str, extra: dict[str, Any], cfg: config.JobConfig) -> batch.Record:
        """``batch.convert`` here, or, with a time limit, in the worker process (killed past ``timeout``)."""
        if self.timeout is None:
            return batch.convert(item, out, cfg, self.host, input_sha=sha, extra=extra, progress=self.stage)
        if self._worker is None:
            self._worker = executors.Worker()
        try:
            rec: batch.Record = self._worker.run(
                executors.convert_job, (item.absolute(), out.absolute(), cfg, sha, extra), self.timeout, self.stage
            )
            return rec
        except (batch.JobTimeout, batch.WorkerLost):
            batch.clean_stale(self.outbox)  # the killed worker's staging folder
            raise

    def _failed(
        self,
        name: str,
        claimed: list[Path],
        err: dict[str, Any],
        sha: str | None,
        start: float,
        chash: str | None = None,
    ) -> batch.Record | None:
        """A deterministic failure is filed (and remembered); a transient one is retried with backoff."""
        if not err.get("transient"):
            self._retry.pop(name, None)
            return self._fail(name, claimed, err, sha, start, f"{sha}:{chash or self.cfg_hash}" if sha else None)
        attempts = self._retry.get(name, (0, 0.0, {}))[0] + 1
        if attempts > self.retries:  # give up for now; not remembered, so the same content dropped again is tried again
            self._retry.pop(name, None)
            return self._fail(name, claimed, {**err, "attempts": attempts}, sha, start, None)
        delay = self.backoff * 2 ** (attempts - 1)
        targets = inboxes.move_back(claimed, self.inbox)
        back = targets[0].name if targets else name
        self._retry[back] = (attempts, self.clock() + delay, err)
        if name in self._supersedes and back != name:
            self._supersedes[back] = self._supersedes.pop(name)
        self.counts["retried"] = self.counts.get("retried", 0) + 1
        self.log("retry", input=name, back_as=back, attempt=attempts, of=self.retries, in_s=delay, error=err)
        return None

    def _mark_superseded(self, old: str, new: str) -> None:
        """The earlier output of an input whose content changed after it was taken: its record says which replaced it."""
        if inboxes.mark_superseded(self.outbox / old, new, self._index):
            self._save_index()
            self.log("superseded", out=old, by=new)

    def interrupt(self) -> None:
        """Abandon the job in hand (from a signal handler in the service's thread): it goes back to INBOX."""
        self.abandon = True
        raise Requeue()

    def _requeue(self, name: str, claimed: list[Path]) -> None:
        inboxes.move_back(claimed, self.inbox)
        if self.timeout is not None:
            batch.clean_stale(self.outbox)  # the killed worker's staging folder
        self.counts["requeued"] += 1
        # what the operator did, not how the interruption surfaced inside a plugin (that is no one's business here)
        self.log(
            "requeued",
            input=name,
            reason="a second stop signal interrupted the job; the input is back in the inbox "
            "and is converted when the service runs again",
        )

    def _fail(
        self, name: str, claimed: list[Path], err: dict[str, Any], sha: str | None, start: float, key: str | None
    ) -> batch.Record | None:
        target = inboxes.file_failed(
            claimed, self.area("failed"), {**err, "input": name, "sha256": sha}, self.cfg.source
        )
        if target is None:
            self._vanished(name, claimed, None)
            return None
        if key and "duplicate_of" not in err and not err.get("transient"):
            self._index[key] = {"status": "failed", "input": name, "error": err, "unix": time.time()}
            self._save_index()
        self.counts["failed"] += 1
        self.log("failed", input=name, filed=target.name, error=err)
        return self._finish(
            "failed",
            name,
            batch.Record(
                input=target,
                out=self.outbox,
                status="failed",
                input_sha256=sha,
                error=err,
                seconds=time.perf_counter() - start,
            ),
        )

    def _finish(self, kind: str, name: str, rec: batch.Record) -> batch.Record:
        self._recent[kind] = (self._recent[kind] + [inboxes.recent_entry(name, rec)])[-RECENT:]
        return rec

    def stage(self, text: str) -> None:
        """The job in hand's progress message: its stage, in status.json and on the status page (every 0.5 s at most)."""
        if self._running is not None:
            self._running["stage"] = text
            if time.monotonic() - self._staged > 0.5:
                self._staged = time.monotonic()
                self.write_status()
