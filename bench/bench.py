"""Fit benchmark: N search, constrained solve, verification — emgpost vs the baselines.

    python bench/bench.py                      # 1 s, 10 s, 60 s demos at 1 kHz, then `emgpost run` on 60 s
    python bench/bench.py --durations 600      # the 10 min demo (no full formulation, no linear search)
    python bench/bench.py --json out.json      # also write every figure

For each demo × constraint set × solver it prints the median of ``--repeat``
runs of: the default N search and the paper's linear one (N found, solves,
seconds), the working-set constrained solve (rounds, solver iterations), the
verification of every sample, and their sum (the fit); then, once each, the
full formulation (every sample's rows handed to the same backend) and the
same problem written in cvxpy (solved by Clarabel), the ratios of their time
to the fit's, and the relative J differences, all measured in the same run.
Each demo × set × solver runs in its own process, so the peak resident
memory reported is that combination's (demo, rows, search, solve, baselines). The smoothing is emgpost's default, duration-invariant (``--smoothing``
μ in s⁴, λ = μ n / T⁴ as ``emgpost.jobs.pipeline.smoothing_lambda``: the same
trade-off per second of motion; μ = 2.16e-3 is λ = 1e-5 at 60 s, 1 kHz);
``--lam`` fixes the paper's λ instead.

Last (bench/run_bench.py), ``emgpost run`` is timed as a user runs it (a new process, default
options: the spline JSON and the sampled CSV) on the 60 s demo as a ROS 2
MCAP bag with 8-channel raw EMG at 1 kHz, next to the start-up and import
time of the same interpreter, with the stage times from the manifest and the
process's peak memory; then the same end to end on the ``--long-run`` demo
(10 min by default): its job time against the 60 s one's (target: < 10x)
and its peak memory (< 500 MB), and once with the paper's fixed λ = 1e-5 as
the baseline; then each registered exporter's ``export`` on the 60 s demo's
trajectory, beside that job's fit time.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from scipy.interpolate import BSpline as SciBSpline

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from run_bench import bench_exporters, bench_run, demo_bag  # this folder's: the end-to-end `emgpost run` figures

from emgpost import atomic, problem
from emgpost import spline as bs
from emgpost.app import allocator
from emgpost.engine import search as fit
from emgpost.engine import solve
from emgpost.engine.verify import verify
from emgpost.jobs import pipeline, plugins
from emgpost.testing.synth import experiment1_demo
from emgpost.types import ConeBlock, Demonstration, ToleranceProfile


def median_time(fn: Any, repeat: int) -> tuple[float, Any]:
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def _timed_j(fn: Any) -> tuple[float, float]:
    t0 = time.perf_counter()
    res = fn()
    return time.perf_counter() - t0, float(res.J)


def in_child(fn: Any, timeout: float) -> Any:
    """``fn()`` in a forked process, or None if it is still running after ``timeout`` s (it is then killed)."""
    ctx = multiprocessing.get_context("fork")
    queue = ctx.SimpleQueue()
    proc = ctx.Process(target=lambda: queue.put(fn()), daemon=True)
    proc.start()
    proc.join(timeout)
    if proc.is_alive():
        proc.kill()
        proc.join()
        return None
    return queue.get() if not queue.empty() else None


def cvxpy_solve(
    u: np.ndarray, q: np.ndarray, blocks: tuple[ConeBlock, ...], n: int, lam: float
) -> tuple[float, float] | None:
    """The problem as a user would write it in cvxpy (sparse B; exact J2 by 2-point Gauss per span); (seconds, J)."""
    try:
        import cvxpy as cp
    except ImportError:
        return None
    t0 = time.perf_counter()
    knots = bs.clamped_uniform_knots(n + 1)
    design = bs.design_matrix(knots, 3, u)
    # s'' is linear on each span: 2-point Gauss-Legendre is exact for ∫ ||s''||²
    edges = np.linspace(0.0, 1.0, n - 1)
    mid, half = (edges[1:] + edges[:-1]) / 2, (edges[1:] - edges[:-1]) / 2
    gauss = np.concatenate([mid - half / np.sqrt(3), mid + half / np.sqrt(3)])
    weights = np.concatenate([half, half])
    d2 = np.sqrt(weights)[:, None] * SciBSpline(knots, np.eye(n + 1), 3).derivative(2)(gauss)
    p = cp.Variable((n + 1, q.shape[1]))
    e = design @ p - q
    cons = [p[0] == q[0], p[n] == q[-1]]
    for blk in blocks:
        es = e[blk.samples]
        lin = [cp.sum(cp.multiply(np.asarray(blk.G[:, r, :]), es), axis=1) for r in range(blk.G.shape[1])]
        if blk.kind == "nonneg":
            cons += [lin[r] <= np.asarray(blk.h[:, r]) for r in range(len(lin))]
        elif blk.kind == "zero":
            cons += [lin[r] == np.asarray(blk.h[:, r]) for r in range(len(lin))]
        else:
            v = cp.vstack([np.asarray(blk.h[:, r]) - lin[r] for r in range(1, len(lin))]).T
            cons.append(cp.SOC(np.asarray(blk.h[:, 0]) - lin[0], v, axis=1))
    prob = cp.Problem(cp.Minimize(cp.sum_squares(e) + lam * cp.sum_squares(d2 @ p)), cons)
    prob.solve(solver="CLARABEL")
    return time.perf_counter() - t0, float(prob.value)


def bench_demo(duration: float, host: plugins.Host, args: argparse.Namespace) -> list[dict[str, Any]]:
    synth = experiment1_demo(duration=duration, rate=1000.0, seed=11)
    demo = Demonstration(t=synth.t, q=synth.q, axes=("x", "y", "z"), sigma=synth.sigma)
    del synth
    u, w = fit.sample_parameters(demo.t), np.ones(demo.n)
    lam = args.lam if args.lam is not None else pipeline.smoothing_lambda(args.smoothing, float(w.sum()), demo.duration)
    rho = host.registry.mappers["linear"].map(demo.sigma, 0.005, 0.025, {})
    tol = ToleranceProfile(rho=rho)
    scale = float(np.median(rho))
    print(f"        {duration:g} s demo: {demo.n} samples, λ = {lam:.3g}", file=sys.stderr, flush=True)
    rows = []
    for cname in args.constraints:
        exact = host.registry.constraint_sets[cname].rows(demo, u, tol, {}).blocks
        shrunk = problem.shrink(exact, 1e-6)
        for sname in args.solvers:
            solver = host.registry.solvers[sname]
            blocks = shrunk
            if "soc" in {b.kind for b in blocks} and not solver.capabilities.second_order_cones:
                blocks, _ = problem.inscribe(blocks)
            t_fast, fast = median_time(lambda b=blocks: fit.search_n(u, demo.q, w, b, method="fast"), args.repeat)
            if args.linear_max >= duration:
                t_lin, lin = median_time(
                    lambda b=blocks: fit.search_n(u, demo.q, w, b, method="linear"), max(1, args.repeat // 2)
                )
            else:
                t_lin, lin = None, None
            n = fast.N
            t_ws, ws = median_time(
                lambda b=blocks, s=solver, n=n: solve.solve_constrained(u, demo.q, w, b, n, lam, s, scale=scale),
                args.repeat,
            )
            t_ver, check = median_time(
                lambda r=ws, e=exact: verify(r.spline, u, demo.t, demo.q, e, tolerance=1e-7 * scale), args.repeat
            )
            row: dict[str, Any] = {
                "duration_s": duration,
                "samples": demo.n,
                "lambda": lam,
                "constraints": cname,
                "solver": sname,
                "N_fast": fast.N,
                "solves_fast": fast.solves,
                "coarse_solves_fast": fast.coarse_solves,
                "search_fast_s": t_fast,
                "N_linear": lin.N if lin else None,
                "solves_linear": lin.solves if lin else None,
                "search_linear_s": t_lin,
                "N_diff": fast.N - lin.N if lin else None,
                "solve_ws_s": t_ws,
                "rounds": len(ws.rounds),
                "iterations": ws.solution.iterations if ws.solution else 0,
                "working_set_samples": int(ws.rounds[-1]["samples"]) if ws.rounds else 0,
                "verify_s": t_ver,
                "J1": ws.J1,
                "J2": ws.J2,
                "J": ws.J,
                "worst_margin_m": check.worst_margin,
                "verified": bool(check.passed),
                "fit_total_s": t_fast + t_ws + t_ver,
            }
            if duration <= args.full_max:
                got = in_child(
                    lambda b=blocks, s=solver, n=n: _timed_j(
                        lambda: solve.solve_constrained(u, demo.q, w, b, n, lam, s, scale=scale, strategy="full")
                    ),
                    args.full_timeout,
                )
                if got is None:  # still running at the time limit: the ratio is a lower bound
                    row.update(
                        solve_full_s=None, full_timeout_s=args.full_timeout, speedup_vs_full=args.full_timeout / t_ws
                    )
                else:
                    row.update(
                        solve_full_s=got[0], speedup_vs_full=got[0] / t_ws, J_rel_diff=abs(got[1] - ws.J) / got[1]
                    )
            if args.cvxpy_max >= duration and sname == "clarabel":
                got = in_child(lambda sh=shrunk, n=n: cvxpy_solve(u, demo.q, sh, n, lam), args.full_timeout)
                if got is not None:
                    row.update(
                        cvxpy_s=got[0],
                        speedup_vs_cvxpy=got[0] / row["fit_total_s"],
                        J_rel_diff_cvxpy=abs(got[1] - ws.J) / got[1],
                    )
            rows.append(row)
            print(format_row(row), file=sys.stderr, flush=True)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    for r in rows:
        r["peak_rss_mb"] = peak
    print(
        f"        peak resident memory of this process ({duration:g} s demo, {', '.join(args.constraints)} on "
        f"{', '.join(args.solvers)}): {peak:.0f} MB",
        file=sys.stderr,
        flush=True,
    )
    return rows


HEADER = (
    f"{'demo':>6} {'set':<9}{'solver':<10}{'N':>5}{'ΔN':>4}{'search':>8}{'linear':>8}{'solve':>8}{'rnd':>4}{'it':>4}"
    f"{'verify':>8}{'fit':>8}{'full':>9}{'×full':>7}{'cvxpy':>9}{'×cvx':>6}{'J rel':>9}{'margin µm':>10}"
)


def format_row(r: dict[str, Any]) -> str:
    def ms(x: float | None, width: int = 8) -> str:
        return f"{x * 1e3:{width}.1f}" if x is not None else " " * (width - 1) + "-"

    full = r.get("solve_full_s")
    ratio = (
        f"{r['speedup_vs_full']:7.1f}"
        if full is not None
        else (f">{r['speedup_vs_full']:6.0f}" if "full_timeout_s" in r else "      -")
    )
    cvx = r.get("cvxpy_s")
    cratio = f"{r['speedup_vs_cvxpy']:6.0f}" if cvx is not None else "     -"
    jrel = max([r[k] for k in ("J_rel_diff", "J_rel_diff_cvxpy") if k in r], default=None)
    jrel_s = f"{jrel:9.1e}" if jrel is not None else "        -"
    dn = f"{r['N_diff']:>4}" if r["N_diff"] is not None else "   -"
    return (
        f"{r['duration_s']:5.0f}s {r['constraints']:<9}{r['solver']:<10}{r['N_fast']:>5}{dn}"
        f"{ms(r['search_fast_s'])}{ms(r['search_linear_s'])}{ms(r['solve_ws_s'])}{r['rounds']:>4}{r['iterations']:>4}"
        f"{ms(r['verify_s'])}{ms(r['fit_total_s'])}{ms(full, 9)}{ratio}{ms(cvx, 9)}{cratio}{jrel_s}"
        f"{r['worst_margin_m'] * 1e6:10.3f}"
    )


def summary(rows: list[dict[str, Any]]) -> list[str]:
    out = []
    diffs = [r["N_diff"] for r in rows if r["N_diff"] is not None]
    if diffs:
        nz = [d for d in diffs if d]
        out.append(
            f"fast vs linear N search: same N in {len(diffs) - len(nz)} of {len(diffs)} cases; "
            f"otherwise fast N is above by {min(nz)}..{max(nz)} (median {statistics.median(nz):g})"
            if nz
            else f"fast vs linear N search: same N in all {len(diffs)} cases"
        )
    by = {(r["duration_s"], r["constraints"], r["solver"]): r for r in rows}
    durations = sorted({r["duration_s"] for r in rows})
    if 60.0 in durations and len(durations) > 1 and max(durations) > 60.0:
        long = max(durations)
        for (dur, c, s), r in sorted(by.items()):
            if dur == long and (60.0, c, s) in by:
                out.append(
                    f"{long:g} s / 60 s fit time, {c} on {s}: {r['fit_total_s'] / by[(60.0, c, s)]['fit_total_s']:.1f}x "
                    f"for {long / 60:g}x the samples"
                )
    timed_out = [r for r in rows if "full_timeout_s" in r]
    for r in timed_out:
        out.append(
            f"full formulation of {r['duration_s']:g} s {r['constraints']} on {r['solver']} still running after "
            f"{r['full_timeout_s']:g} s: speed-up > {r['speedup_vs_full']:.0f}x"
        )
    jr = [r["J_rel_diff"] for r in rows if "J_rel_diff" in r]
    if jr:
        out.append(
            f"working set vs full formulation: J within {max(jr):.1e} relative in {len(jr)} cases; "
            f"speed-up {min(r['speedup_vs_full'] for r in rows if 'speedup_vs_full' in r):.0f}x.."
            f"{max(r['speedup_vs_full'] for r in rows if 'J_rel_diff' in r):.0f}x"
        )
    jc = [r for r in rows if "J_rel_diff_cvxpy" in r]
    if jc:
        out.append(
            f"fit vs cvxpy (Clarabel): J within {max(r['J_rel_diff_cvxpy'] for r in jc):.1e} relative; "
            f"speed-up {min(r['speedup_vs_cvxpy'] for r in jc):.0f}x..{max(r['speedup_vs_cvxpy'] for r in jc):.0f}x"
        )
    return out


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--durations", type=float, nargs="+", default=[1.0, 10.0, 60.0])
    ap.add_argument("--constraints", nargs="+", default=["box", "ball", "cylinder"])
    ap.add_argument("--solvers", nargs="+", default=None)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument(
        "--smoothing",
        type=float,
        default=pipeline.DEFAULT_SMOOTHING,
        help="μ [s⁴]: λ = μ n / T⁴ (default emgpost's: λ = 1e-5 at 60 s, 1 kHz)",
    )
    ap.add_argument("--lam", type=float, default=None, help="a fixed λ on u in [0, 1] instead of --smoothing")
    ap.add_argument("--full-max", type=float, default=60.0, help="run the full formulation up to this duration [s]")
    ap.add_argument(
        "--linear-max", type=float, default=60.0, help="run the paper's linear N search up to this duration [s]"
    )
    ap.add_argument(
        "--full-timeout",
        type=float,
        default=120.0,
        help="stop a baseline solve after this long [s] (ratio then a lower bound)",
    )
    ap.add_argument(
        "--cvxpy-max", type=float, default=60.0, help="run the cvxpy baseline (if installed) up to this duration [s]"
    )
    ap.add_argument(
        "--no-run", action="store_true", help="skip timing `emgpost run` (60 s, --long-run) and the exporters"
    )
    ap.add_argument(
        "--long-run",
        type=float,
        default=600.0,
        metavar="S",
        help="also time `emgpost run` end to end with default options on an S s demo against the 60 s one (0: skip)",
    )
    ap.add_argument("--no-exporters", action="store_true", help="skip timing each exporter on the 60 s demo")
    ap.add_argument("--no-fit", action="store_true", help="skip the fit table (demo × constraint set × solver)")
    ap.add_argument(
        "--no-startup", action="store_true", help="skip the start-up row (bench/startup_bench.py's measure)"
    )
    ap.add_argument(
        "--no-cones", action="store_true", help="skip the QP-only backends on the tight-rho demo (bench/cones_bench.py)"
    )
    ap.add_argument("--json", type=Path)
    ap.add_argument("--worker", type=float, help=argparse.SUPPRESS)  # one demo, in this process; rows as JSON on stdout
    return ap


def _print_fit_header() -> None:
    print("times in ms (median); fit = search + solve + verify; full = every sample's rows handed to the same backend;")
    print("cvxpy = the same problem in cvxpy on Clarabel (clarabel rows); ΔN = default N - linear N;")
    print("rnd/it = working-set rounds / solver iterations in all; J1, J2 and peak memory per case are in --json")
    print(HEADER, flush=True)


def _fit_rows(args: argparse.Namespace) -> list[dict[str, Any]]:
    """The fit table: one worker process per demo duration, constraint set and solver."""
    rows: list[dict[str, Any]] = []
    base = _strip(_strip(_strip(sys.argv[1:], "--json"), "--constraints"), "--solvers")
    for d in [] if args.no_fit else args.durations:
        for c in args.constraints:
            for s in args.solvers:
                cmd = [sys.executable, __file__, *base, "--constraints", c, "--solvers", s, "--worker", str(d)]
                proc = subprocess.run(cmd, stdout=subprocess.PIPE, text=True, check=True)
                rows += json.loads(proc.stdout)
    return rows


def _print_run(run: dict[str, Any]) -> None:
    stages = ", ".join(f"{k} {v * 1e3:.0f}" for k, v in run["stages_s"].items() if k != "total")
    print(
        f"emgpost run, 60 s MCAP with 8-channel raw EMG, default options (-> spline JSON + CSV): {run['wall_s']:.2f} s wall, "
        f"{run['startup_imports_s']:.2f} s start-up and imports, {run['beyond_startup_s']:.2f} s beyond; "
        f"job {run['job_s_min']:.2f} s (min), peak {run['peak_rss_mb']:.0f} MB"
    )
    print(f"  stages (ms, median): {stages}; total {run['stages_s']['total'] * 1e3:.0f}")
    if "long" in run:
        _print_long_run(run)


def _print_long_run(run: dict[str, Any]) -> None:
    lg, pp = run["long"], run["long"]["paper_lambda"]
    stages = ", ".join(f"{k} {v * 1e3:.0f}" for k, v in lg["stages_s"].items() if k != "total")
    print(
        f"emgpost run, {lg['duration_s']:g} s MCAP with raw EMG, default options (μ = {lg['mu_s4']:.3g} s⁴: "
        f"λ = {lg['lambda']:.3g}, N = {lg['N']}): job {lg['job_s_min']:.2f} s = {lg['ratio_to_60s']:.1f}x the 60 s job "
        f"(target < 10x) for {lg['duration_s'] / 60:g}x the samples; {lg['wall_s']:.2f} s wall; "
        f"peak {lg['peak_rss_mb']:.0f} MB (target < 500 MB; 60 s: {run['peak_rss_mb']:.0f} MB)"
    )
    print(f"  stages (ms, best run): {stages}")
    print(
        f"  wall beyond start-up and imports (both runs' lazy imports taken out): {lg['beyond_startup_s']:.2f} s "
        f"against {run['wall_s_min'] - run['startup_imports_s']:.2f} s at 60 s (best walls): "
        f"{lg['ratio_beyond_startup']:.1f}x"
    )
    print(
        f"  baseline, same demo with the paper's fixed λ = 1e-5 (the old default): job {pp['job_s']:.2f} s "
        f"(solve {pp['stages_s']['solve']:.2f} s against {lg['stages_s']['solve']:.2f} s), peak {pp['peak_rss_mb']:.0f} MB"
    )


def _print_exporters(ex: dict[str, Any], repeat: int) -> None:
    print(
        f"each exporter's export on the 60 s demo ({ex['samples']} samples; fitted once with program share 0.1; "
        f"best of {repeat}, cold), beside the same job's fit {ex['fit_s'] * 1e3:.0f} ms "
        f"and its time without exporters {ex['job_without_export_s'] * 1e3:.0f} ms:"
    )
    for name, e in ex["exporters"].items():
        print(
            f"  {name:<16}"
            + (
                f"{e['seconds'] * 1e3:8.0f} ms  {e['seconds'] / ex['fit_s']:6.1f}x the fit"
                if e["seconds"] is not None
                else f"  not run: {e['error']}"
            )
        )


def _startup(repeat: int) -> dict[str, float]:
    from startup_bench import measure_startup

    best = measure_startup(max(3, repeat), Path(__file__).resolve().parents[1])
    print(
        'start-up (best wall of interleaved rounds), beside its baseline `python -c "import numpy, scipy.sparse, '
        f'scipy.linalg, click, pluggy"` {best["floor"] * 1e3:.0f} ms (target within 1.3x):'
    )
    for name, v in best.items():
        if name != "floor":
            print(f"  emgpost {name:<14}{v * 1e3:8.0f} ms  {v / best['floor']:5.2f}x the floor")
    return best


def _cones() -> None:
    """The QP-only backends with exact cones beside Clarabel and the inscribed polytope, in the same run."""
    cmd = [sys.executable, str(Path(__file__).with_name("cones_bench.py")), "--repeat", "1"]
    proc = subprocess.run(cmd, stdout=subprocess.PIPE, text=True, check=False)
    print(proc.stdout.rstrip() or f"cones_bench failed (exit {proc.returncode})")


def _has_cvxpy() -> bool:
    try:
        import cvxpy  # noqa: F401
    except ImportError:
        return False
    return True


def main() -> None:
    args = _parser().parse_args()
    tuned = allocator.tune()
    host = plugins.load()
    args.solvers = args.solvers or sorted(host.registry.solvers)
    if args.worker is not None:
        print(json.dumps(bench_demo(args.worker, host, args)))
        return
    has_cvxpy = _has_cvxpy()
    print(
        f"allocator: {'glibc thresholds raised (emgpost.app.allocator)' if tuned else 'system default'}; "
        f"cvxpy baseline: {'yes' if has_cvxpy else 'not installed (pip install -e .[bench])'}"
    )
    if not args.no_fit:
        _print_fit_header()
    rows = _fit_rows(args)
    for line in summary(rows):
        print(line)
    report: dict[str, Any] = {"rows": rows}
    shared = tempfile.TemporaryDirectory(prefix="emgpost-bench-")
    bag60 = demo_bag(60.0, Path(shared.name)) if not args.no_run else None
    if not args.no_run:
        report["emgpost_run"] = bench_run(max(3, args.repeat // 2 + 1), args.long_run, bag60)
        _print_run(report["emgpost_run"])
    if not (args.no_exporters or args.no_run):
        report["exporters_60s"] = bench_exporters(max(1, args.repeat // 2), bag60)
        _print_exporters(report["exporters_60s"], max(1, args.repeat // 2))
    if not args.no_startup:
        report["startup_s"] = _startup(args.repeat)
    if not args.no_cones:
        _cones()
    shared.cleanup()
    if args.json:
        atomic.write_text(args.json, json.dumps(report, indent=1))
        print(f"wrote {args.json}")


def _strip(argv: list[str], flag: str) -> list[str]:
    """argv without ``flag`` and its values (up to the next option)."""
    out, skip = [], False
    for a in argv:
        if skip and not a.startswith("--"):
            continue
        skip = False
        if a == flag:
            skip = True
            continue
        if a.startswith(flag + "="):
            continue
        out.append(a)
    return out


if __name__ == "__main__":
    main()
