"""ProxSuite at large N and on a tight ball, beside Clarabel and PIQP in the same run.

    python bench/proxsuite_bench.py                  # both cases, every installed backend, clarabel first
    python bench/proxsuite_bench.py --json out.json  # also write every figure

The two cases of the 60 s demo at 1 kHz (``experiment1_demo(seed=11)``, bench/bench.py's, μ = 3.6e-5 s³):

1. large N: ρ × 0.1 of the default (0.5-2.5 mm), box constraints: N ≈ 1130 with the minimal search,
   about 5000 samples' rows in the last working set;
2. tight ball: ρ 2.5-12.5 mm, ball constraints (tangent-plane cuts on the QP-only backends).

For each backend: the default N search, the working-set solve and the verification of every sample (the
fit), as the minimum of ``--repeat`` runs taken round-robin over the backends (so a burst of load from
other processes hits them alike), in wall time and in process CPU time (which another process's load
inflates less); N, J and its relative difference to Clarabel's, the rounds, and each backend's ratio to
Clarabel's fit. The machine is shared: read the ratios, not the seconds.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from cones_bench import demo_case, fit_once, load_host  # this folder's: the demo, one timed fit, the host

from emgpost import atomic, problem
from emgpost.jobs import plugins

CASES = {
    "large-N box": (0.0005, 0.0025, "box"),
    "tight ball": (0.0025, 0.0125, "ball"),
}


def case_rows(host: plugins.Host, name: str, args: argparse.Namespace) -> list[dict[str, Any]]:
    rho_min, rho_max, cname = CASES[name]
    case = demo_case(host, rho_min, rho_max, args.smoothing, args.duration)
    exact = host.registry.constraint_sets[cname].rows(case["demo"], case["u"], case["tol"], {}).blocks
    shrunk = problem.shrink(exact, 1e-6)
    runs: dict[str, list[dict[str, Any]]] = {s: [] for s in args.solvers}
    for _ in range(args.repeat):
        for sname in args.solvers:
            runs[sname].append(fit_once(case, exact, shrunk, host.registry.solvers[sname]))
    out = []
    for sname in args.solvers:
        rs = runs[sname]
        row: dict[str, Any] = {"case": name, "constraints": cname, "solver": sname, **rs[-1]}
        for k in ("search_s", "solve_s", "verify_s", "fit_s", "fit_cpu_s"):
            row[k] = min(r[k] for r in rs)
        out.append(row)
    ref = out[0]
    for row in out:
        row["J_rel_vs_first"] = (row["J"] - ref["J"]) / ref["J"]
        row["fit_vs_first"] = row["fit_s"] / ref["fit_s"]
        row["fit_cpu_vs_first"] = row["fit_cpu_s"] / ref["fit_cpu_s"]
    return out


def fmt(r: dict[str, Any]) -> str:
    return (
        f"{r['case']:<13}{r['solver']:<10}{r['N']:>6}{r['J']:14.9g}{r['J_rel_vs_first']:10.1e}"
        f"{r['search_s']:9.3f}{r['solve_s']:9.3f}{r['verify_s']:8.3f}{r['fit_s']:9.3f}{r['fit_cpu_s']:9.3f}"
        f"{r['fit_vs_first']:8.2f}{r['fit_cpu_vs_first']:8.2f}{r['rounds']:>5}{r['rows_last_round']:>7}"
        f"  {'verified' if r['verified'] else 'NOT VERIFIED'}"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", nargs="+", default=list(CASES), choices=list(CASES))
    ap.add_argument("--solvers", nargs="+", default=None, help="default: every installed backend, clarabel first")
    ap.add_argument("--duration", type=float, default=60.0, help="demo length [s]")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--smoothing", type=float, default=3.6e-5, help="mu [s^3]: lambda = mu n / T^3")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    host = load_host(args)
    print(
        f"{args.duration:g} s demo at 1 kHz; fit = search + solve + verify [s], minimum of {args.repeat} round-robin "
        f"runs; ratios against {args.solvers[0]} in this run (wall, CPU)",
        flush=True,
    )
    print(
        f"{'case':<13}{'solver':<10}{'N':>6}{'J':>14}{'J rel':>10}{'search':>9}{'solve':>9}{'verify':>8}{'fit':>9}"
        f"{'fit cpu':>9}{'x wall':>8}{'x cpu':>8}{'rnd':>5}{'rows':>7}",
        flush=True,
    )
    rows = []
    for name in args.cases:
        got = case_rows(host, name, args)
        for r in got:
            print(fmt(r), flush=True)
        rows += got
    print()
    for r in rows:
        if r["solver"] == "proxsuite":
            print(
                f"{r['case']}: proxsuite fit {r['fit_vs_first']:.2f}x {args.solvers[0]}'s wall, "
                f"{r['fit_cpu_vs_first']:.2f}x its CPU (target <= 3x); N {r['N']}, J rel {r['J_rel_vs_first']:.1e}"
            )
    if args.json:
        atomic.write_text(args.json, json.dumps(rows, indent=1))
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
