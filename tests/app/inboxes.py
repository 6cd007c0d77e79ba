"""What the batch, watch and hostile-inbox tests share: the command line as a subprocess, a bad input, the check
that an output set is complete, and a watch service in this process on a clock the test advances."""

from __future__ import annotations

import contextlib
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from emgpost.app import batch, service
from emgpost.job import JobOptions
from emgpost.jobs import config
from emgpost.jobs.plugins import Host

from ..conftest import short_csv

CLI = [sys.executable, "-c", "from emgpost.app.cli import console; console()"]
BAD_CSV = "t,x,z\n0,1,2\n0.1,1,2\n"  # no y column: an InputError from the csv reader


def good_and_bad(src: Path, seed: int = 40, prefix: str = "k") -> Path:
    """``src`` made with three short good CSVs (``{prefix}0.csv``.., seeds ``seed``..) and ``bad.csv``."""
    src.mkdir()
    for k in range(3):
        short_csv(src / f"{prefix}{k}.csv", seed=seed + k)
    (src / "bad.csv").write_text(BAD_CSV)
    return src


def complete(out: Path) -> bool:
    """``out`` holds a whole output set, current for the input and job it records."""
    rec = batch.read_record(out)
    return bool(rec) and batch.is_current(out, rec["input_sha256"], rec["config_sha256"])


class Clock:
    """A clock that moves only when the test moves it (``now``)."""

    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


@contextlib.contextmanager
def serving(
    tmp_path: Path, host: Host, inbox: str = "inbox", outbox: str = "outbox", **kw: Any
) -> Iterator[service.Service]:
    """A watch service in this process on ``tmp_path/inbox`` → ``tmp_path/outbox``, without the report, logging to
    ``tmp_path/log.jsonl``; by default it settles after 1 s of a ``Clock`` (``clock=time.monotonic`` for real time)."""
    with (tmp_path / "log.jsonl").open("w", encoding="utf-8") as log:
        options = {"settle": 1.0, "clock": Clock(), **kw}
        cfg = config.JobConfig(options=JobOptions(report=False))
        s = service.Service(tmp_path / inbox, tmp_path / outbox, cfg, host, log=log, **options)
        try:
            yield s
        finally:
            s.close()


def start_watch(inbox: Path, outbox: Path, *extra: str) -> subprocess.Popen[bytes]:
    """``emgpost watch`` as a process (settle 0.2 s, poll 0.05 s), its stderr appended to ``inbox/../watch.stderr``."""
    with (inbox.parent / "watch.stderr").open("ab") as err:
        return subprocess.Popen(
            [*CLI, "watch", str(inbox), "--out", str(outbox), "--settle", "0.2", "--poll", "0.05", *extra],
            stdout=subprocess.DEVNULL,
            stderr=err,
        )
