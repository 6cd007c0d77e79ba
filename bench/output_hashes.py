"""Hashes of every exporter's outputs on the bundled and generated demos, to show a refactor changed no output.

    python bench/output_hashes.py --write bench/results/output-hashes.json     # on the old commit
    python bench/output_hashes.py --check bench/results/output-hashes.json     # on the new one: exit 1 on a change

Each case (a demo, its options) is run once with every registered exporter that takes it; a refusal is recorded by
its message. What differs between two runs of the same code is taken out before hashing: the temporary folder's
path, timestamps, GUIDs, timings, emgpost's version and the ids matplotlib gives SVG elements. JSON is hashed
as parsed (keys sorted), bags and MCAP files by their messages (topic, type, log time, bytes), FMUs by their
members (the C sources and modelDescription.xml; the compiled library is the compiler's), other files by bytes.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import re
import sys
import tempfile
import zipfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

VOLATILE = re.compile(
    r"(^|_)(timing|timings|seconds|elapsed|created|date|datetime|generated|guid|uuid|version)($|_)|^(solve_)?time_s$"
)
ISO = re.compile(r"\d{4}-\d\d-\d\d[T ]\d\d:\d\d:\d\d(\.\d+)?(Z|[+-]\d\d:?\d\d)?")
GUID = re.compile(r"\{?[0-9a-fA-F]{8}-[0-9a-fA-F]{4}-[0-9a-fA-F]{4}-[0-9a-fA-F]{4}-[0-9a-fA-F]{12}\}?")
SVG_ID = re.compile(r'(id="|url\(#|href="#)[^")]+')


def _text(data: str, tmp: str) -> str:
    # the checkout's and the environment's folders too: a baseline checks from any worktree and any venv
    data = data.replace(tmp, "<tmp>").replace(str(ROOT), "<root>").replace(sys.prefix, "<venv>")
    data = ISO.sub("<date>", data)
    data = GUID.sub("<guid>", data)
    return SVG_ID.sub(r"\1<id>", data)


def _json(obj: Any, tmp: str) -> Any:
    if isinstance(obj, dict):
        # an output's own hash and size in the manifest: the output itself is hashed, normalised, beside it
        listed = "path" in obj and "sha256" in obj
        return {
            k: _json(v, tmp)
            for k, v in obj.items()
            if not VOLATILE.search(str(k).lower()) and not (listed and k in ("sha256", "bytes"))
        }
    if isinstance(obj, list):
        return [_json(v, tmp) for v in obj]
    if isinstance(obj, str):
        return _text(obj, tmp)
    return obj


def _messages(path: Path) -> str:
    from rosbags.highlevel import AnyReader

    h = hashlib.sha256()
    with AnyReader([path]) as reader:
        for conn, stamp, raw in reader.messages():
            h.update(f"{conn.topic}|{conn.msgtype}|{stamp}|".encode())
            h.update(bytes(raw))
    return h.hexdigest()


def digest(path: Path, tmp: str) -> str:
    """The hash of one output (a file or a rosbag2 folder) with what varies between runs taken out."""
    if path.is_dir():
        return "bag:" + _messages(path)
    name = path.name
    data = path.read_bytes()
    if name.endswith(".json"):
        return "json:" + _sha(json.dumps(_json(json.loads(data), tmp), sort_keys=True).encode())
    if name.endswith(".mcap"):
        return "mcap:" + _messages(path)
    if name.endswith(".fmu"):
        parts = []
        with zipfile.ZipFile(path) as z:
            for member in sorted(z.namelist()):
                if member.startswith("binaries/"):
                    continue
                parts.append(f"{member}:{_sha(_text(z.read(member).decode('utf-8', 'replace'), tmp).encode())}")
        return "fmu:" + _sha("\n".join(parts).encode())
    try:
        return "text:" + _sha(_text(data.decode("utf-8"), tmp).encode())
    except UnicodeDecodeError:
        return "bytes:" + _sha(data)


def _sha(b: bytes) -> str:
    return hashlib.sha256(b).hexdigest()


def cases(tmp: Path) -> Iterator[tuple[str, Path, list[str]]]:
    """(case name, input, extra CLI options)."""
    from emgpost.testing import armbag
    from emgpost.testing.synth import experiment1_demo, write_csv

    yield "bundled", ROOT / "fixtures" / "demo_small.csv", []
    yield "bundled-box-piqp", ROOT / "fixtures" / "demo_small.csv", ["-c", "box", "-s", "piqp"]
    yield "bundled-constant-speed", ROOT / "fixtures" / "demo_small.csv", ["--time-law", "constant-speed"]
    yield "bundled-time-optimal", ROOT / "fixtures" / "demo_small.csv", ["--time-law", "time-optimal"]
    try:
        import pinocchio  # noqa: F401

        yield "bundled-panda", ROOT / "fixtures" / "demo_small.csv", ["--robot", "panda"]
    except ImportError:
        pass
    gen = tmp / "gen1k.csv"
    write_csv(experiment1_demo(duration=10.0, rate=1000.0, seed=3), gen)
    yield "generated-1khz-ball-proxsuite", gen, ["-c", "ball", "-s", "proxsuite"]
    arm = armbag.write_arm(armbag.arm_recording(seed=2), tmp / "arm.bag", "ros1")
    yield "arm-bag", arm, []
    yield "arm-bag-joints", arm, ["--reader-option", "pose_topic=/joint_states"]


def run_case(name: str, src: Path, extra: list[str], exporters: list[str], work: Path) -> dict[str, Any]:
    """{exporter: {output: hash}, or the refusal}."""
    from emgpost.app import cli

    out: dict[str, Any] = {}
    for e in exporters:
        folder = work / f"{name}-{e}"
        err = work / "err.txt"
        with err.open("w") as fh:
            old = sys.stdout, sys.stderr
            sys.stdout = sys.stderr = fh
            try:
                rc = cli.main(["run", str(src), "--out", str(folder), "-q", "-e", e, *extra])
            finally:
                sys.stdout, sys.stderr = old
        if rc != 0:
            out[e] = f"exit {rc}: " + _text(err.read_text().strip(), str(work))
            continue
        out[e] = {p.name: digest(p, str(work)) for p in sorted(folder.iterdir())}
    return out


def collect(progress: Callable[[str], None]) -> dict[str, dict[str, Any]]:
    from emgpost.jobs import plugins

    host = plugins.load()
    exporters = sorted(host.registry.exporters)
    result: dict[str, dict[str, Any]] = {}
    with tempfile.TemporaryDirectory(prefix="emgpost-hashes-") as d:
        work = Path(d)
        for name, src, extra in cases(work):
            progress(name)
            result[name] = run_case(name, src, extra, exporters, work)
    return result


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    g = ap.add_mutually_exclusive_group(required=True)
    g.add_argument("--write", type=Path)
    g.add_argument("--check", type=Path)
    args = ap.parse_args()
    got = collect(lambda n: print(f"output_hashes: {n}", file=sys.stderr))
    if args.write:
        args.write.write_text(json.dumps(got, indent=1, sort_keys=True) + "\n")
        n = sum(len(v) for v in got.values())
        print(f"output_hashes: {n} (case, exporter) outputs written to {args.write}")
        return 0
    want = json.loads(args.check.read_text())
    diffs = [
        f"{c}/{e}: {want.get(c, {}).get(e)} -> {got.get(c, {}).get(e)}"
        for c in sorted(set(want) | set(got))
        for e in sorted(set(want.get(c, {})) | set(got.get(c, {})))
        if want.get(c, {}).get(e) != got.get(c, {}).get(e)
    ]
    n = sum(len(v) for v in got.values())
    print(f"output_hashes: {n} (case, exporter) outputs, {len(diffs)} differ from {args.check}")
    for line in diffs:
        print("  " + line)
    return 1 if diffs else 0


if __name__ == "__main__":
    sys.exit(main())
