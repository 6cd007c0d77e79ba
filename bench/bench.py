"""Fit benchmark: N search, constrained solve, verification — emgpost vs the baselines.

    python bench/bench.py                    # 1 s, 10 s, 60 s demos at 1 kHz
    python bench/bench.py --durations 600    # the 10 min demo
    python bench/bench.py --json out.json    # also write the figures

For each demo × constraint set × solver it prints the median of ``--repeat``
runs of: the default (fast) N search and the paper's linear search (N found,
solves, seconds), the working-set constrained solve, the full formulation (all
samples handed to the solver at once) on the same backend, their ratio, the
verification of every sample, J1, J2, the relative J difference between the
two formulations and the worst margin. cvxpy is used as a further baseline
when installed (it is not a dependency). Peak memory is the process's peak
resident set size after each demo (ru_maxrss). Every ratio is measured in the
same run.
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from emgpost import allocator, fit, plugins, problem  # noqa: E402
from emgpost.synth import experiment1_demo  # noqa: E402
from emgpost.types import Demonstration, ToleranceProfile  # noqa: E402
from emgpost.verify import verify  # noqa: E402


def median_time(fn: Any, repeat: int) -> tuple[float, Any]:
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def cvxpy_solve(u: np.ndarray, q: np.ndarray, blocks: tuple, n: int, lam: float) -> float | None:
    try:
        import cvxpy as cp
    except ImportError:
        return None
    system = fit.System(u, q, np.ones(len(u)), n)
    b = system.design.toarray()
    g = system.gram.toarray()
    p = cp.Variable((n + 1, q.shape[1]))
    cons = [p[0] == q[0], p[n] == q[-1]]
    e = b @ p - q
    for blk in blocks:
        if blk.kind == "nonneg":
            for r in range(blk.G.shape[1]):
                cons.append(cp.sum(cp.multiply(blk.G[:, r, :], e[blk.samples]), axis=1) <= blk.h[:, r])
        else:
            v = cp.hstack([cp.reshape(cp.sum(cp.multiply(blk.G[:, r, :], e[blk.samples]), axis=1), (len(blk.samples), 1), order="C") for r in range(1, blk.G.shape[1])])
            cons.append(cp.SOC(blk.h[:, 0], -v + blk.h[:, 1:], axis=1))
    chol = np.linalg.cholesky(g + 1e-12 * np.eye(n + 1))
    obj = cp.sum_squares(e) + lam * cp.sum_squares(chol.T @ p)
    t0 = time.perf_counter()
    cp.Problem(cp.Minimize(obj), cons).solve(solver="CLARABEL")
    return time.perf_counter() - t0


def bench_demo(duration: float, host: plugins.Host, args: argparse.Namespace) -> list[dict[str, Any]]:
    synth = experiment1_demo(duration=duration, rate=1000.0, seed=11)
    demo = Demonstration(t=synth.t, q=synth.q, axes=("x", "y", "z"), sigma=synth.sigma)
    u, w = fit.sample_parameters(demo.t), np.ones(demo.n)
    rho = host.registry.mappers["linear"].map(demo.sigma, 0.005, 0.025, {})
    tol = ToleranceProfile(rho=rho)
    scale = float(np.median(rho))
    rows = []
    for cname in args.constraints:
        exact = host.registry.constraint_sets[cname].rows(demo, u, tol, {}).blocks
        for sname in args.solvers:
            solver = host.registry.solvers[sname]
            blocks = problem.shrink(exact, 1e-6)
            if "soc" in {b.kind for b in blocks} and not solver.capabilities.second_order_cones:
                blocks, _ = problem.inscribe(blocks)
            t_fast, fast = median_time(lambda b=blocks: fit.search_n(u, demo.q, w, b, method="fast"), args.repeat)
            if args.linear_max >= duration:
                t_lin, lin = median_time(lambda b=blocks: fit.search_n(u, demo.q, w, b, method="linear"), max(1, args.repeat // 2))
            else:
                t_lin, lin = None, None
            n = fast.N
            t_ws, ws = median_time(lambda b=blocks, s=solver: fit.solve_constrained(u, demo.q, w, b, n, args.lam, s, scale=scale), args.repeat)
            t_ver, check = median_time(lambda r=ws: verify(r.spline, u, demo.t, demo.q, exact, tolerance=1e-7 * scale), args.repeat)
            row: dict[str, Any] = {
                "duration_s": duration, "samples": demo.n, "constraints": cname, "solver": sname,
                "N_fast": fast.N, "solves_fast": fast.solves, "search_fast_s": t_fast,
                "N_linear": lin.N if lin else None, "solves_linear": lin.solves if lin else None, "search_linear_s": t_lin,
                "N_diff": fast.N - lin.N if lin else None,
                "solve_ws_s": t_ws, "rounds": len(ws.rounds), "iterations": ws.solution.iterations if ws.solution else 0,
                "verify_s": t_ver, "J1": ws.J1, "J2": ws.J2, "J": ws.J, "worst_margin_m": check.worst_margin,
                "fit_total_s": t_fast + t_ws + t_ver,
            }
            if duration <= args.full_max:
                t_full, full = median_time(lambda b=blocks, s=solver: fit.solve_constrained(u, demo.q, w, b, n, args.lam, s, scale=scale, strategy="full"), 1)
                row.update(solve_full_s=t_full, speedup_vs_full=t_full / t_ws, J_rel_diff=abs(full.J - ws.J) / full.J)
            if args.cvxpy and duration <= args.full_max and sname == args.solvers[0]:
                t_cvx = cvxpy_solve(u, demo.q, exact, n, args.lam)
                if t_cvx is not None:
                    row.update(cvxpy_s=t_cvx, speedup_vs_cvxpy=t_cvx / (t_fast + t_ws + t_ver))
            rows.append(row)
            print(format_row(row), flush=True)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    for r in rows:
        r["peak_rss_mb"] = peak
    print(f"        peak resident memory after the {duration:g} s demo: {peak:.0f} MB", flush=True)
    return rows


HEADER = (f"{'demo':>6} {'set':<9}{'solver':<10}{'N':>5}{'ΔN':>4}{'search':>8}{'linear':>8}{'solve':>8}"
          f"{'full':>9}{'×full':>7}{'verify':>8}{'fit':>8}{'J rel':>9}{'margin µm':>10}")


def format_row(r: dict[str, Any]) -> str:
    def ms(x: float | None, width: int = 8) -> str:
        return f"{x * 1e3:{width}.1f}" if x is not None else " " * (width - 1) + "-"

    full = r.get("solve_full_s")
    ratio = f"{r['speedup_vs_full']:7.1f}" if full is not None else "      -"
    jrel = f"{r['J_rel_diff']:9.1e}" if full is not None else "        -"
    dn = f"{r['N_diff']:>4}" if r["N_diff"] is not None else "   -"
    return (f"{r['duration_s']:5.0f}s {r['constraints']:<9}{r['solver']:<10}{r['N_fast']:>5}{dn}"
            f"{ms(r['search_fast_s'])}{ms(r['search_linear_s'])}{ms(r['solve_ws_s'])}{ms(full, 9)}{ratio}"
            f"{ms(r['verify_s'])}{ms(r['fit_total_s'])}{jrel}{r['worst_margin_m'] * 1e6:10.3f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--durations", type=float, nargs="+", default=[1.0, 10.0, 60.0])
    ap.add_argument("--constraints", nargs="+", default=["box", "ball", "cylinder"])
    ap.add_argument("--solvers", nargs="+", default=None)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--lam", type=float, default=1e-5)
    ap.add_argument("--full-max", type=float, default=60.0, help="run the full formulation up to this duration [s]")
    ap.add_argument("--linear-max", type=float, default=60.0, help="run the paper's linear N search up to this duration [s]")
    ap.add_argument("--cvxpy", action="store_true", help="also time the problem written in cvxpy (if installed)")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    tuned = allocator.tune()
    print(f"allocator: {'glibc thresholds raised (emgpost.allocator)' if tuned else 'system default'}")
    host = plugins.load()
    args.solvers = args.solvers or sorted(host.registry.solvers)
    print("times in ms (median); 'full' = every sample handed to the solver at once; ΔN = fast N - linear N")
    print(HEADER)
    rows = [r for d in args.durations for r in bench_demo(d, host, args)]
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
