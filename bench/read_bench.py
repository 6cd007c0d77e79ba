"""Reading throughput of the bag readers, in messages per second, per format.

Writes a 60 s demonstration with the pose at 1 kHz (geometry_msgs/PoseStamped)
and 8-channel raw sEMG at 1 kHz (std_msgs/Float32MultiArray, one sample per
message): 120 000 messages, in every format of ``emgpost.testing.bagfixtures``, then
times ``reader.read(path, {})`` end to end (open, index, read, decode,
assemble the Demonstration) with the numpy fast path and with per-message
deserialisation, best of ``--repeat`` runs. Not a test: run it by hand::

    python bench/read_bench.py [--duration 60] [--repeat 3] [--formats ros1,mcap-json] [--keep DIR]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from emgpost.testing import bagfixtures
from emgpost.testing.synth import experiment1_demo


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=60.0, help="seconds of demonstration (default 60)")
    ap.add_argument("--rate", type=float, default=1000.0, help="pose and EMG rate in Hz (default 1000)")
    ap.add_argument("--repeat", type=int, default=3, help="timed reads per format; the best counts (default 3)")
    ap.add_argument("--formats", default=",".join(bagfixtures.FORMATS), help="comma-separated formats")
    ap.add_argument("--keep", type=Path, help="write the files here (and reuse them) instead of a temporary folder")
    args = ap.parse_args(argv)

    import emgpost_ros.columns as columns  # FAST_PATH lives where Columns reads it
    from emgpost_ros.mcap import McapReader
    from emgpost_ros.rosbag import RosbagReader

    demo = experiment1_demo(duration=args.duration, rate=args.rate, seed=7)
    emg = bagfixtures.synthetic_emg(demo, rate=args.rate, channels=8, seed=7)
    n_msgs = demo.t.size + emg.t.size
    print(
        f"demo: {args.duration:g} s, pose {demo.t.size} msgs at {args.rate:g} Hz + EMG {emg.t.size} msgs x 8 ch "
        f"= {n_msgs} messages"
    )
    folder = args.keep or Path(tempfile.mkdtemp(prefix="emgpost-bench-"))
    folder.mkdir(parents=True, exist_ok=True)
    print(
        f"{'format':<14}{'write s':>9}{'size MB':>9}{'numpy msg/s':>14}{'per-msg msg/s':>15}{'speed-up':>10}  decoders"
    )
    for fmt in args.formats.split(","):
        path = folder / f"bench-{fmt}{bagfixtures.SUFFIX[fmt]}"
        t0 = time.perf_counter()
        if not path.exists():
            bagfixtures.write_demo(demo, path, fmt, emg=emg, sigma_type="none")
        wrote = time.perf_counter() - t0
        size = sum(p.stat().st_size for p in ([path] if path.is_file() else path.iterdir())) / 1e6
        reader = McapReader() if fmt.startswith("mcap") else RosbagReader()
        rates, decoders = [], ""
        first = None
        for fast in (True, False):
            columns.FAST_PATH = fast
            best = np.inf
            for _ in range(args.repeat if fast else max(1, args.repeat - 1)):
                t1 = time.perf_counter()
                d = reader.read(path, {})
                best = min(best, time.perf_counter() - t1)
            if fast:
                first = d
                decoders = ",".join(f"{k}={v['decoder']}" for k, v in d.meta["topics"].items())
            else:  # the fast path must give exactly what per-message decoding gives
                assert first is not None
                same = (
                    np.array_equal(first.t, d.t)
                    and np.array_equal(first.q, d.q)
                    and np.array_equal(first.quat, d.quat)
                    and np.array_equal(first.emg.x, d.emg.x)
                    and np.array_equal(first.emg.t, d.emg.t)
                )
                if not same:
                    print(f"{fmt}: fast and per-message paths differ!", file=sys.stderr)
                    return 1
            rates.append(n_msgs / best)
        columns.FAST_PATH = True
        print(
            f"{fmt:<14}{wrote:>9.1f}{size:>9.1f}{rates[0]:>14,.0f}{rates[1]:>15,.0f}{rates[0] / rates[1]:>9.1f}x  {decoders}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
