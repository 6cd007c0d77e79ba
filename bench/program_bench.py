"""Program exporters: points kept, J, worst margin against the demonstration and export time, per program share β.

    python bench/program_bench.py                        # bundled example, 20 s tight-ρ demo, 60 s at 1 kHz; β 0, 0.05, 0.1, 0.2
    python bench/program_bench.py --durations 600 --shares 0.1   # the 10 min demo
    python bench/program_bench.py --json out.json

For each demo and β the job is fitted once (the fit keeps (1 - β) of every
tolerance, as ``emgpost run -e krl`` does), then every program exporter writes
into its own directory and is timed as a call of its ``export`` (the
reduction, the writing, the re-read of its own file and the certificate of
every demonstrated sample). The first exporter of a job pays for the
reduction; the other blended-lines exporters reuse it, as they do in one
job, and are also timed with the plan cache cleared ("cold"). With β = 0 a
program whose printed path cannot keep a sample is refused: that is
reported as "refused" with the reason, not as a failure of the benchmark.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from emgpost import atomic
from emgpost.errors import ExportError
from emgpost.export import program
from emgpost.jobs import (
    pipeline,
    plugins,
)
from emgpost.testing.synth import experiment1_demo, write_csv

ROOT = Path(__file__).resolve().parents[1]
EXPORTS = [
    ("krl", {"motion": "spl"}),
    ("krl", {"motion": "lin"}),
    ("rapid", {}),
    ("urscript", {}),
    ("urscript-servoj", {}),
]


def demos(durations: list[float], tmp: Path) -> list[tuple[str, Path, dict[str, Any]]]:
    out: list[tuple[str, Path, dict[str, Any]]] = [
        ("bundled example (20 s, 100 Hz)", ROOT / "fixtures" / "demo_small.csv", {})
    ]
    tight = tmp / "tight20.csv"
    write_csv(experiment1_demo(duration=20.0, rate=100.0, seed=11), tight)
    out.append(
        ("20 s 100 Hz, rho 2.5-12.5 mm, ball", tight, {"constraints": "ball", "rho_min": 0.0025, "rho_max": 0.0125})
    )
    for d in durations:
        p = tmp / f"demo{int(d)}.csv"
        write_csv(experiment1_demo(duration=d, rate=1000.0, seed=3), p)
        out.append((f"{d:g} s at 1 kHz (cylinder)", p, {}))
    return out


def bench(label: str, path: Path, extra: dict[str, Any], share: float, host: plugins.Host) -> dict[str, Any]:
    opts = pipeline.JobOptions(exporters=("krl",), program_share=share, **extra)
    t0 = time.perf_counter()
    res = pipeline.run(
        pipeline.Job(input=path, out=Path(tempfile.mkdtemp()) / "o", options=opts), host, progress=lambda _m: None
    )
    fit_s = time.perf_counter() - t0
    traj = res.trajectory
    row: dict[str, Any] = {
        "demo": label,
        "share": share,
        "N": res.manifest["search"]["N"],
        "J": res.manifest["cost"]["J"],
        "J1": res.manifest["cost"]["J1"],
        "J2": res.manifest["cost"]["J2"],
        "samples": traj.demo.n,
        "job_s": fit_s,
        "exporters": {},
    }
    program._PLANS.clear()
    for name, o in EXPORTS:
        key = name + ("-" + o["motion"] if "motion" in o else "")
        entry: dict[str, Any] = {}
        for mode in ("cold", "in a job"):
            if mode == "cold":
                program._PLANS.clear()
                program._CONSTRAINTS.clear()
            d = Path(tempfile.mkdtemp())
            t = time.perf_counter()
            try:
                out = host.registry.get("exporter", name).export(traj, d, o)
            except ExportError as exc:
                entry = {"refused": str(exc)[:160]}
                break
            entry[f"{mode} s"] = time.perf_counter() - t
            cert = json.loads(next(p for p in out if p.name.endswith(".certificate.json")).read_text())
            entry.update(kept=cert["points_kept"], worst_margin_m=cert["worst_margin"], model=cert["path_model"])
        row["exporters"][key] = entry
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--durations", type=float, nargs="*", default=[60.0], help="extra demos at 1 kHz [s]")
    ap.add_argument("--shares", type=float, nargs="*", default=[0.0, 0.05, 0.1, 0.2], help="program shares β")
    ap.add_argument("--json", type=Path, help="write every figure here")
    args = ap.parse_args()
    host = plugins.load()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for label, path, extra in demos(args.durations, Path(tmp)):
            for share in args.shares:
                r = bench(label, path, extra, share, host)
                rows.append(r)
                cells = []
                for k, e in r["exporters"].items():
                    if "refused" in e:
                        cells.append(f"{k}: refused")
                    else:
                        cells.append(
                            f"{k}: {e['kept']} pts, worst {e['worst_margin_m'] * 1e3:.4f} mm, "
                            f"{e['cold s']:.3f} s cold / {e['in a job s']:.3f} s in a job"
                        )
                print(
                    f"{label} | beta {share:g} | N {r['N']} J {r['J']:.6g} (J1 {r['J1']:.4g} J2 {r['J2']:.4g}) | job {r['job_s']:.2f} s"
                )
                for c in cells:
                    print(f"    {c}")
                sys.stdout.flush()
    if args.json:
        atomic.write_text(args.json, json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
