"""Exact cones on QP-only backends, beside their baselines in the same run.

    python bench/cones_bench.py                  # tight-ρ 60 s ball and cylinder, then the 60 s fit times
    python bench/cones_bench.py --json out.json  # also write every figure

1. The 60 s demo at 1 kHz (``experiment1_demo(seed=11)``, as bench/bench.py)
   with a tight tolerance, ρ 2.5-12.5 mm, ball and cylinder constraints,
   μ = 3.6e-5 s³: for each backend the default N search and the constrained
   solve with exact cones (Clarabel natively, PIQP and ProxSuite by
   tangent-plane cuts) and the verification of every sample: N, J, its
   relative difference to Clarabel's, the fit time (search + solve +
   verify, the minimum of ``--repeat`` runs) and its ratio to Clarabel's.
   Beside each QP-only backend the baseline it replaces: the inscribed
   48-facet (3-D) / 16-facet (2-D) polytope, searched and solved on the
   polytope (``--cones inscribed``), once, in a child process stopped after
   ``--baseline-timeout`` s (the time is then a lower bound).
2. The fit time at 60 s, ρ 5-25 mm (bench/bench.py's demo), box, ball and
   cylinder on every backend, exact cones: the 100 ms target of part 5.

The machine is shared and timings are noisy: each figure is the minimum
of its repeats (a run over 5 s is not repeated); the fit times also give the
process CPU time, which another process's load inflates less than wall time.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench import in_child
from emgpost import atomic, problem
from emgpost.app import allocator
from emgpost.engine import search as fit
from emgpost.engine import solve
from emgpost.engine.verify import verify
from emgpost.jobs import plugins
from emgpost.testing.synth import experiment1_demo
from emgpost.types import Demonstration, ToleranceProfile


def demo_case(
    host: plugins.Host, rho_min: float, rho_max: float, smoothing: float, duration: float = 60.0
) -> dict[str, Any]:
    synth = experiment1_demo(duration=duration, rate=1000.0, seed=11)
    demo = Demonstration(t=synth.t, q=synth.q, axes=("x", "y", "z"), sigma=synth.sigma)
    u, w = fit.sample_parameters(demo.t), np.ones(demo.n)
    rho = host.registry.mappers["linear"].map(demo.sigma, rho_min, rho_max, {})
    return {
        "demo": demo,
        "u": u,
        "w": w,
        "tol": ToleranceProfile(rho=rho),
        "scale": float(np.median(rho)),
        "lam": smoothing * demo.n / demo.duration**3,
    }


def fit_once(case: dict[str, Any], exact: tuple, blocks: tuple, solver: Any) -> dict[str, Any]:
    demo, u, w, scale = case["demo"], case["u"], case["w"], case["scale"]
    c0, t0 = time.process_time(), time.perf_counter()
    search = fit.search_n(u, demo.q, w, blocks)
    t1 = time.perf_counter()
    res = solve.solve_constrained(u, demo.q, w, blocks, search.N, case["lam"], solver, scale=scale)
    t2 = time.perf_counter()
    check = verify(res.spline, u, demo.t, demo.q, exact, tolerance=solver.capabilities.accuracy * scale)
    t3, c3 = time.perf_counter(), time.process_time()
    return {
        "N": search.N,
        "J": res.J,
        "search_s": t1 - t0,
        "solve_s": t2 - t1,
        "verify_s": t3 - t2,
        "fit_s": t3 - t0,
        "fit_cpu_s": c3 - c0,
        "rounds": len(res.rounds),
        "rows_last_round": int(res.rounds[-1]["rows"]) if res.rounds else 0,
        "verified": bool(check.passed),
        "worst_margin_m": check.worst_margin,
    }


def best_of(fn: Any, repeat: int) -> dict[str, Any]:
    """``fn()`` ``repeat`` times (once if a run takes over 5 s); the last result, each time the minimum over the runs."""
    runs = [fn()]
    while len(runs) < repeat and runs[-1]["fit_s"] < 5.0:
        runs.append(fn())
    out = dict(runs[-1])
    for k in ("search_s", "solve_s", "verify_s", "fit_s", "fit_cpu_s"):
        out[k] = min(r[k] for r in runs)
    return out


def exact_and_shrunk(host: plugins.Host, cname: str, case: dict[str, Any]) -> tuple[Any, Any]:
    """Constraint set ``cname``'s exact rows on the case, and the same rows shrunk by 1 µm (what the solver gets)."""
    exact = host.registry.constraint_sets[cname].rows(case["demo"], case["u"], case["tol"], {}).blocks
    return exact, problem.shrink(exact, 1e-6)


def tight_rows(host: plugins.Host, args: argparse.Namespace) -> list[dict[str, Any]]:
    case = demo_case(host, 0.0025, 0.0125, args.smoothing, args.duration)
    print(
        f"tight-rho demo: {args.duration:g} s at 1 kHz ({case['demo'].n} samples), rho 2.5-12.5 mm, mu = {args.smoothing:g} s^3 "
        f"(lambda = {case['lam']:.3g}); fit = search + solve + verify, ms, minimum of {args.repeat}",
        flush=True,
    )
    print(
        f"{'set':<9}{'solver':<10}{'cones':<10}{'N':>6}{'J':>14}{'J rel':>10}{'search':>9}{'solve':>9}{'verify':>8}"
        f"{'fit':>9}{'x clar':>8}{'rnd':>5}{'margin um':>10}",
        flush=True,
    )
    out = []
    for cname in args.constraints:
        exact, shrunk = exact_and_shrunk(host, cname, case)
        ref = None
        for sname in args.solvers:
            solver = host.registry.solvers[sname]
            row = {
                "demo": "60 s tight rho",
                "constraints": cname,
                "solver": sname,
                "cones": "exact",
                **best_of(lambda s=solver, e=exact, sh=shrunk: fit_once(case, e, sh, s), args.repeat),
            }
            ref = ref or row
            row["J_rel_vs_clarabel"] = (row["J"] - ref["J"]) / ref["J"]
            row["time_vs_clarabel"] = row["fit_s"] / ref["fit_s"]
            out.append(row)
            print(fmt(row), flush=True)
            if not solver.capabilities.second_order_cones:
                poly, _ = problem.inscribe(shrunk)
                got = in_child(lambda s=solver, e=exact, p=poly: fit_once(case, e, p, s), args.baseline_timeout)
                base = {"demo": "60 s tight rho", "constraints": cname, "solver": sname, "cones": "inscribed"}
                if got is None:
                    base.update(timed_out_s=args.baseline_timeout, fit_s=args.baseline_timeout)
                else:
                    base.update(got, J_rel_vs_clarabel=(got["J"] - ref["J"]) / ref["J"])
                base["time_vs_clarabel"] = base["fit_s"] / ref["fit_s"]
                base["exact_speedup"] = base["fit_s"] / row["fit_s"]
                out.append(base)
                print(fmt(base), flush=True)
    return out


def fit_time_rows(host: plugins.Host, args: argparse.Namespace) -> list[dict[str, Any]]:
    case = demo_case(host, 0.005, 0.025, args.smoothing, args.duration)
    print(
        f"\n{args.duration:g} s demo, rho 5-25 mm (bench/bench.py's): fit = search + solve + verify, ms, minimum of "
        f"{args.fit_repeat} runs taken round-robin over every set and backend (so a burst of load hits them alike); "
        f"target for cylinder <= 100 ms",
        flush=True,
    )
    print(
        f"{'set':<9}{'solver':<10}{'N':>6}{'search':>9}{'solve':>9}{'verify':>8}{'fit':>9}{'fit cpu':>9}{'rnd':>5}",
        flush=True,
    )
    combos = []
    for cname in args.fit_constraints:
        exact, shrunk = exact_and_shrunk(host, cname, case)
        combos += [(cname, sname, exact, shrunk) for sname in args.solvers]
    runs: dict[tuple[str, str], list[dict[str, Any]]] = {(c, s): [] for c, s, _, _ in combos}
    for _ in range(args.fit_repeat):
        for cname, sname, exact, shrunk in combos:
            runs[cname, sname].append(fit_once(case, exact, shrunk, host.registry.solvers[sname]))
    out = []
    for cname, sname, _, _ in combos:
        rs = runs[cname, sname]
        row = {"demo": f"{args.duration:g} s", "constraints": cname, "solver": sname, "cones": "exact", **rs[-1]}
        for k in ("search_s", "solve_s", "verify_s", "fit_s", "fit_cpu_s"):
            row[k] = min(r[k] for r in rs)
        out.append(row)
        print(
            f"{cname:<9}{sname:<10}{row['N']:>6}{ms(row['search_s'])}{ms(row['solve_s'])}{ms(row['verify_s'], 8)}"
            f"{ms(row['fit_s'])}{ms(row['fit_cpu_s'])}{row['rounds']:>5}",
            flush=True,
        )
    return out


def ms(x: float | None, width: int = 9) -> str:
    return f"{x * 1e3:{width}.1f}" if x is not None else " " * (width - 1) + "-"


def fmt(r: dict[str, Any]) -> str:
    if "timed_out_s" in r:
        return (
            f"{r['constraints']:<9}{r['solver']:<10}{r['cones']:<10}{'-':>6}{'-':>14}{'-':>10}{'':>9}{'':>9}{'':>8}"
            f"{'>' + format(r['fit_s'] * 1e3, '.0f'):>9}{'>' + format(r['time_vs_clarabel'], '.0f'):>8}  (stopped)"
        )
    jrel = f"{r['J_rel_vs_clarabel']:10.1e}"
    return (
        f"{r['constraints']:<9}{r['solver']:<10}{r['cones']:<10}{r['N']:>6}{r['J']:14.8g}{jrel}{ms(r['search_s'])}"
        f"{ms(r['solve_s'])}{ms(r['verify_s'], 8)}{ms(r['fit_s'])}{r['time_vs_clarabel']:8.2f}{r['rounds']:>5}"
        f"{r['worst_margin_m'] * 1e6:10.3f}"
    )


def summary(tight: list[dict[str, Any]], fits: list[dict[str, Any]], duration: float) -> list[str]:
    lines = []
    for r in tight:
        if r["cones"] == "exact" and r["solver"] != "clarabel":
            ref = next(x for x in tight if x["constraints"] == r["constraints"] and x["solver"] == "clarabel")
            base = next(
                (
                    x
                    for x in tight
                    if x["constraints"] == r["constraints"] and x["solver"] == r["solver"] and x["cones"] == "inscribed"
                ),
                None,
            )
            b = (
                ""
                if base is None
                else f"; inscribed baseline N {base.get('N', '-')}, {'>' if 'timed_out_s' in base else ''}{base['fit_s']:.2f} s "
                f"(baseline / exact time {'>' if 'timed_out_s' in base else ''}{base['exact_speedup']:.2f})"
            )
            lines.append(
                f"tight {r['constraints']} on {r['solver']}: N {r['N']} (clarabel {ref['N']}), J rel "
                f"{r['J_rel_vs_clarabel']:.1e}, time {r['time_vs_clarabel']:.2f}x clarabel's{b}"
            )
    cyl = [r for r in fits if r["constraints"] == "cylinder"]
    if cyl:
        lines.append(
            f"cylinder fit at {duration:g} s: "
            + ", ".join(f"{r['solver']} {r['fit_s'] * 1e3:.0f} ms ({r['fit_cpu_s'] * 1e3:.0f} ms CPU)" for r in cyl)
            + " (target <= 100 ms)"
        )
        for cname in ("box", "ball"):
            other = {r["solver"]: r for r in fits if r["constraints"] == cname}
            if other:
                lines.append(
                    f"  same run, {cname}: " + ", ".join(f"{n} {r['fit_s'] * 1e3:.0f} ms" for n, r in other.items())
                )
    return lines


def load_host(args: argparse.Namespace) -> plugins.Host:
    """The tuned allocator and the plugin host; ``args.solvers`` defaults to every installed backend, clarabel
    first. Prints which."""
    tuned = allocator.tune()
    host = plugins.load()
    names = sorted(host.registry.solvers)
    args.solvers = args.solvers or (["clarabel"] if "clarabel" in names else []) + [n for n in names if n != "clarabel"]
    print(f"allocator: {'glibc thresholds raised' if tuned else 'system default'}; solvers: {', '.join(args.solvers)}")
    return host


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--constraints", nargs="+", default=["ball", "cylinder"])
    ap.add_argument("--fit-constraints", nargs="+", default=["box", "ball", "cylinder"])
    ap.add_argument("--solvers", nargs="+", default=None, help="default: every installed backend, clarabel first")
    ap.add_argument("--duration", type=float, default=60.0, help="demo length [s] (the reference figures are at 60 s)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--fit-repeat", type=int, default=7)
    ap.add_argument("--smoothing", type=float, default=3.6e-5, help="mu [s^3]: lambda = mu n / T^3 (bench/bench.py's)")
    ap.add_argument(
        "--baseline-timeout", type=float, default=300.0, help="stop an inscribed-polytope baseline after this long [s]"
    )
    ap.add_argument("--no-fit-times", action="store_true")
    ap.add_argument(
        "--no-tight", action="store_true", help="only the fit times (e.g. to time an older checkout the same way)"
    )
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    host = load_host(args)
    tight = [] if args.no_tight else tight_rows(host, args)
    fits = [] if args.no_fit_times else fit_time_rows(host, args)
    print()
    for line in summary(tight, fits, args.duration):
        print(line)
    if args.json:
        atomic.write_text(args.json, json.dumps({"tight": tight, "fit_times": fits}, indent=1))
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
