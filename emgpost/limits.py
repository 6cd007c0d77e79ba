"""The memory limit, and the estimates made from an input's size before it is parsed or decompressed.

One limit, ``$EMGPOST_MEMORY_LIMIT_GB`` (default 2 GB), bounds what a job may plan to hold: the option-driven
array families checked after the read (:mod:`emgpost.jobs.options`), the rows or messages an input declares
before it is parsed (:func:`check_samples`), and every decompression a reader makes (:func:`check_inflate`:
the size a compressed chunk declares, and the total of the chunks read). Readers, first-party or not, call
these so every refusal reads the same: exit 2, naming the file, what would be held, the estimate and the limit.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

from emgpost.errors import InputError, UsageError

MEMORY_LIMIT_GB = 2.0
# Bytes a job holds per input sample, all stages together (the reader's lines, σ, cone rows, the N search's
# solves, verification, sampled exports at the input's rate): a default CSV job of 10⁶ samples peaks at 820 MB
# RSS, 720 bytes a sample above the interpreter's 100 MB; with room for orientation and sEMG, rounded up.
BYTES_PER_SAMPLE = 1024
# Bytes a reader holds per stored message beyond its payload (the record, its bytes object, the log time).
BYTES_PER_MESSAGE = 160
# A chunk that declares more than this many times its compressed size is a bomb unless it is small (below
# RATIO_FLOOR bytes): ROS and MCAP recordings compress 2-20 times, an all-zero payload 30 000 times.
MAX_RATIO = 1000
RATIO_FLOOR = 64 * 2**20
LINE_BLOCK = 1 << 20  # bytes read at a time when counting lines
COUNT_PAST = 10  # lines are counted up to this many times what fits, then the count stops (a 100 GB file)


def memory_limit() -> float:
    """Bytes a job may plan to hold for one array family (default 2 GB)."""
    raw = os.environ.get("EMGPOST_MEMORY_LIMIT_GB", "")
    try:
        gb = float(raw) if raw.strip() else MEMORY_LIMIT_GB
    except ValueError:
        raise UsageError(f"$EMGPOST_MEMORY_LIMIT_GB must be a number of gigabytes, got {raw!r}") from None
    if not (math.isfinite(gb) and gb > 0):
        raise UsageError(f"$EMGPOST_MEMORY_LIMIT_GB must be a positive number of gigabytes, got {raw!r}")
    return gb * 1e9


def _gb(n: float) -> str:
    return f"{n / 1e9:.3g} GB"


def _limit_text(limit: float) -> str:
    return f"the {limit / 1e9:g} GB limit (set $EMGPOST_MEMORY_LIMIT_GB to change it)"


def check_samples(
    path: Path, samples: int, what: str, messages: int = 0, payload: int = 0, at_least: bool = False
) -> None:
    """Refuse an input whose ``samples`` (rows, pose messages) would need more than the limit, before parsing.

    ``messages`` (all messages to read) and ``payload`` (their bytes) add what the reader itself holds;
    ``at_least``: the count stopped early (the file holds more).
    """
    limit = memory_limit()
    need = float(samples) * BYTES_PER_SAMPLE + float(messages) * BYTES_PER_MESSAGE + float(payload)
    if need > limit:
        most = int(limit // BYTES_PER_SAMPLE)
        raise InputError(
            f"{path}: {'at least ' if at_least else ''}{samples or messages} {what} would need about {_gb(need)} to convert, more than {_limit_text(limit)}; "
            f"cut the recording into parts of at most {most} samples, or resample it"
        )


def check_inflate(
    path: Path, what: str, compressed: int, declared: int, total: int = 0, compression: str = "compressed"
) -> None:
    """Refuse to decompress a chunk ``what`` that declares ``declared`` bytes from ``compressed`` bytes.

    ``total`` is what the reader already holds (messages kept from other chunks, or the chunks themselves).
    Past the limit, or past MAX_RATIO times its compressed size (above RATIO_FLOOR), or with ``total`` past
    the limit, it is refused before anything is allocated.
    """
    limit = memory_limit()
    if declared > limit:
        raise InputError(
            f"{path}: {what} declares {_gb(declared)} uncompressed ({compression}, {compressed} bytes in the file), "
            f"more than {_limit_text(limit)}; the file is a decompression bomb or needs more memory"
        )
    if declared > RATIO_FLOOR and declared > MAX_RATIO * max(compressed, 1):
        raise InputError(
            f"{path}: {what} declares {_gb(declared)} uncompressed from {compressed} bytes ({compression}), "
            f"{declared / max(compressed, 1):.0f} times its size, more than the {MAX_RATIO}x emgpost takes; "
            "the file is a decompression bomb"
        )
    if total + declared > limit:
        raise InputError(
            f"{path}: {what} declares {_gb(declared)} uncompressed, and with the {_gb(total)} already read that is "
            f"more than {_limit_text(limit)}; read fewer topics or cut the recording"
        )


def overflow(path: Path, what: str, declared: int, compression: str) -> InputError:
    """The error for a chunk that decompresses to more than it declared (the stream is stopped there)."""
    return InputError(
        f"{path}: {what} decompresses ({compression}) to more than the {declared} bytes it declares; "
        "the file is damaged or a decompression bomb"
    )


def count_lines(path: Path, stop: int | None = None) -> int:
    """Newlines in ``path`` (one more if the last line has none), read LINE_BLOCK bytes at a time; once past
    ``stop`` the count so far (more than ``stop``), so a file of any size is counted in bounded time."""
    n = 0
    last = b"\n"
    with open(path, "rb") as fh:
        while block := fh.read(LINE_BLOCK):
            n += block.count(b"\n")
            last = block[-1:]
            if stop is not None and n > stop:
                return n
    return n + (last != b"\n")
