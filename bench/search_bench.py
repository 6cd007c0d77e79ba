"""N search benchmark: the default (minimal) search against the paper's linear one and the fast one, N and time.

    python bench/search_bench.py                 # the issue's cases and the set of generated demos
    python bench/search_bench.py --quick         # fewer generated demos
    python bench/search_bench.py --json out.json
    python bench/search_bench.py --today DIR     # also today's fast search, from a checkout of the old commit in DIR
                                                 # (git archive <commit> | tar -x -C DIR), in child processes

1. The issue's cases: the 60 s demo at 1 kHz (``experiment1_demo``, seed 11) with ρ 2.5–12.5 mm, and with the
   bench's ρ 5–25 mm, for box, ball and cylinder: N found and time of ``--search minimal``, ``linear`` and
   ``fast``, each the median of ``--repeat`` runs interleaved, with CPU time beside wall time (the machine is
   shared: compare ratios within a row), and the minimal search with the fit loop in numpy (an install
   without a C compiler).
2. The paper's linear search against an independent implementation of it: N, N+1, … on
   ``tests/fitref.py``'s design-matrix least squares (basis values, sparse normal equations, banded Cholesky)
   checked by ``problem.MarginCheck``, on a case whose N lies near 100–140.
3. Generated demos in the style of the hidden runs: durations 10–60 s, rates 100 Hz–1 kHz, seeds, the three
   sets and three tolerance scales. For each, the N of minimal, linear and fast: how many runs the fast search
   ends above the minimum, that minimal never does, and the total time of each search.
4. The 10 min demo at 1 kHz (ρ 2.5–12.5 mm, ball; N near 2300, where most N are ruled out from windows of
   spans, ``emgpost/engine/local.py``): minimal against fast, N and time (``--no-long`` leaves it out).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from emgpost import problem  # noqa: E402  (after the path: bench runs from a checkout)
from emgpost.app import allocator  # noqa: E402
from emgpost.engine import prefix  # noqa: E402
from emgpost.engine import search as fit  # noqa: E402
from emgpost.jobs import plugins  # noqa: E402
from emgpost.testing.synth import experiment1_demo  # noqa: E402
from emgpost.types import ConeBlock, Demonstration, ToleranceProfile  # noqa: E402
from tests import fitref  # noqa: E402

SETS = ("box", "ball", "cylinder")


def case(host: plugins.Host, duration: float, rate: float, seed: int, cset: str, lo: float, hi: float) -> tuple:
    s = experiment1_demo(duration=duration, rate=rate, seed=seed)
    demo = Demonstration(t=s.t, q=s.q, axes=("x", "y", "z"), sigma=s.sigma)
    u, w = fit.sample_parameters(demo.t), np.ones(demo.n)
    rho = host.registry.mappers["linear"].map(demo.sigma, lo, hi, {})
    blocks = host.registry.constraint_sets[cset].rows(demo, u, ToleranceProfile(rho=rho), {}).blocks
    return u, demo.q, w, problem.shrink(blocks, 1e-6)


def timed(fn: Callable[[], Any]) -> tuple[float, float, Any]:
    w0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return time.perf_counter() - w0, time.process_time() - c0, out


def numpy_minimal(u, q, w, blocks) -> fit.SearchReport:
    """The minimal search with the fit loop in numpy (as an install without a C compiler runs it)."""
    compiled, prefix.kernel = prefix.kernel, None
    try:
        return fit.search_n(u, q, w, blocks)
    finally:
        prefix.kernel = compiled


def methods(u, q, w, blocks, repeat: int, numpy_path: bool = False) -> dict[str, dict[str, Any]]:
    """Median wall and CPU seconds and the N of each search, the runs interleaved."""
    names = ("minimal", "linear", "fast", *(("minimal_numpy",) if numpy_path else ()))
    runs: dict[str, list[tuple[float, float, int]]] = {m: [] for m in names}
    for _ in range(repeat):
        for m in runs:
            if m == "minimal_numpy":
                wall, cpu, rep = timed(lambda: numpy_minimal(u, q, w, blocks))
            else:
                wall, cpu, rep = timed(lambda m=m: fit.search_n(u, q, w, blocks, method=m))
            runs[m].append((wall, cpu, rep.N))
    return {
        m: {
            "N": r[0][2],
            "wall_s": statistics.median(x[0] for x in r),
            "cpu_s": statistics.median(x[1] for x in r),
        }
        for m, r in runs.items()
    }


TODAY = """
import json, statistics, sys, time
from emgpost.app import allocator
allocator.tune()  # as its command line ran (the environment's NUMPY_MADVISE_HUGEPAGE is this run's)
import numpy as np
from emgpost import problem
from emgpost.engine import search as fit
from emgpost.jobs import plugins
from emgpost.testing.synth import experiment1_demo
from emgpost.types import Demonstration, ToleranceProfile
cset, lo, hi, repeat = sys.argv[1], float(sys.argv[2]), float(sys.argv[3]), int(sys.argv[4])
duration = float(sys.argv[5])
host = plugins.load()
s = experiment1_demo(duration=duration, rate=1000.0, seed=11)
demo = Demonstration(t=s.t, q=s.q, axes=("x", "y", "z"), sigma=s.sigma)
u, w = fit.sample_parameters(demo.t), np.ones(demo.n)
rho = host.registry.mappers["linear"].map(demo.sigma, lo, hi, {})
blocks = problem.shrink(host.registry.constraint_sets[cset].rows(demo, u, ToleranceProfile(rho=rho), {}).blocks, 1e-6)
runs = []
fit.search_n(u, demo.q, w, blocks, method="fast")  # a first call untimed, as for this checkout's searches
for _ in range(repeat):
    w0, c0 = time.perf_counter(), time.process_time()
    n = fit.search_n(u, demo.q, w, blocks, method="fast").N
    runs.append((time.perf_counter() - w0, time.process_time() - c0))
print(json.dumps({"N": n, "wall_s": statistics.median(r[0] for r in runs), "cpu_s": statistics.median(r[1] for r in runs)}))
"""


def today_fast(tree: Path, cset: str, lo: float, hi: float, repeat: int, duration: float = 60.0) -> dict[str, Any]:
    """The fast search of the code in ``tree`` (today's), on the issue's case, in a child process."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    cmd = [sys.executable, "-c", TODAY, cset, str(lo), str(hi), str(repeat), str(duration)]
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
    got: dict[str, Any] = json.loads(out.stdout.strip().splitlines()[-1])
    return got


def independent_linear(u, q, w, blocks: tuple[ConeBlock, ...]) -> int:
    """The paper's search written plainly on tests/fitref.py: N, N+1, … until feasible."""
    check = problem.MarginCheck(blocks)
    for n in range(fit.MIN_N, len(u)):
        s = fitref.System(u, q, w, n)
        if check(s.errors(s.solve(0.0)).T) >= 0:
            return n
    raise RuntimeError("no feasible N")


def issue_rows(host: plugins.Host, repeat: int, today: Path | None) -> list[dict[str, Any]]:
    rows = []
    for lo, hi in ((0.0025, 0.0125), (0.005, 0.025)):
        for cset in SETS:
            got = methods(*case(host, 60.0, 1000.0, 11, cset, lo, hi), repeat, numpy_path=True)
            if today is not None:
                got["today_fast"] = today_fast(today, cset, lo, hi, repeat)
            rows.append({"rho_mm": [lo * 1e3, hi * 1e3], "constraints": cset, **got})
    return rows


def independent_row(host: plugins.Host, repeat: int) -> dict[str, Any]:
    u, q, w, blocks = case(host, 60.0, 1000.0, 11, "box", 0.005, 0.025)
    ind, ours = [], []
    n_ind = n_ours = 0
    for _ in range(repeat):
        wall, cpu, n_ind = timed(lambda: independent_linear(u, q, w, blocks))
        ind.append((wall, cpu))
        wall, cpu, rep = timed(lambda: fit.search_n(u, q, w, blocks, method="linear"))
        ours.append((wall, cpu))
        n_ours = rep.N
    return {
        "N": n_ours,
        "N_independent": n_ind,
        "linear_wall_s": statistics.median(x[0] for x in ours),
        "linear_cpu_s": statistics.median(x[1] for x in ours),
        "independent_wall_s": statistics.median(x[0] for x in ind),
        "independent_cpu_s": statistics.median(x[1] for x in ind),
    }


def generated(host: plugins.Host, quick: bool) -> list[dict[str, Any]]:
    grid = [(10.0, 100.0), (20.0, 250.0), (30.0, 500.0), (60.0, 1000.0)]
    seeds = range(2) if quick else range(4)
    scales = (0.5, 1.0, 2.0)
    out = []
    for duration, rate in grid:
        for seed in seeds:
            for cset in SETS:
                for scale in scales:
                    args = case(host, duration, rate, 100 + seed, cset, 0.005 * scale, 0.025 * scale)
                    got = methods(*args, 1)
                    out.append({"duration_s": duration, "rate_hz": rate, "seed": 100 + seed, "constraints": cset,
                                "rho_scale": scale, **got})  # fmt: skip
    return out


def long_row(host: plugins.Host, repeat: int, today: Path | None) -> dict[str, Any]:
    """Minimal against fast on the 10 min demo, interleaved, the median of ``repeat`` runs each after an untimed
    first call of each (its page faults and first allocations went to whichever search ran first); today's fast too."""
    u, q, w, blocks = case(host, 600.0, 1000.0, 11, "ball", 0.0025, 0.0125)
    runs: dict[str, list[tuple[float, float, int]]] = {"minimal": [], "fast": []}
    for m in runs:
        fit.search_n(u, q, w, blocks, method=m)
    for _ in range(repeat):
        for m in runs:
            wall, cpu, rep = timed(lambda m=m: fit.search_n(u, q, w, blocks, method=m))
            runs[m].append((wall, cpu, rep.N))
    got: dict[str, Any] = {
        m: {"N": r[0][2], "wall_s": statistics.median(x[0] for x in r), "cpu_s": statistics.median(x[1] for x in r)}
        for m, r in runs.items()
    }
    if today is not None:
        got["today_fast"] = today_fast(today, "ball", 0.0025, 0.0125, repeat, duration=600.0)
    return got


def report(doc: dict[str, Any]) -> None:
    print("1. the issue's cases: 60 s demo at 1 kHz; ms median (CPU ms); ratio = minimal / fast, CPU")
    print(
        f"{'rho mm':>10} {'set':<9}{'N min':>6}{'N lin':>6}{'N fast':>7}{'minimal':>16}{'linear':>16}{'fast':>16}{'ratio':>7}"
    )
    for r in doc["issue"]:
        cells = "".join(
            f"{r[m]['wall_s'] * 1e3:8.0f} ({r[m]['cpu_s'] * 1e3:4.0f})" for m in ("minimal", "linear", "fast")
        )
        ratio = r["minimal"]["cpu_s"] / r["fast"]["cpu_s"]
        rho = f"{r['rho_mm'][0]:g}-{r['rho_mm'][1]:g}"
        line = f"{rho:>10} {r['constraints']:<9}{r['minimal']['N']:>6}{r['linear']['N']:>6}{r['fast']['N']:>7}{cells}{ratio:7.2f}"
        if "minimal_numpy" in r:
            line += f"   numpy path: {r['minimal_numpy']['cpu_s'] * 1e3:.0f} CPU ms"
        if "today_fast" in r:
            t = r["today_fast"]
            line += (
                f"   today's fast: N {t['N']}, {t['wall_s'] * 1e3:.0f} ({t['cpu_s'] * 1e3:.0f}) ms; "
                f"minimal / today's fast {r['minimal']['cpu_s'] / t['cpu_s']:.2f}x"
            )
        print(line)
    ind = doc["independent"]
    print(
        f"\n2. the paper's linear search (N = {ind['N']}) against an independent implementation on tests/fitref.py "
        f"(N = {ind['N_independent']}): {ind['linear_wall_s'] * 1e3:.0f} ms ({ind['linear_cpu_s'] * 1e3:.0f} CPU) "
        f"against {ind['independent_wall_s'] * 1e3:.0f} ms ({ind['independent_cpu_s'] * 1e3:.0f} CPU): "
        f"{ind['linear_cpu_s'] / ind['independent_cpu_s']:.2f}x (CPU)"
    )
    gen = doc["generated"]
    above = sum(r["fast"]["N"] > r["minimal"]["N"] for r in gen)
    wrong = sum(r["minimal"]["N"] != r["linear"]["N"] for r in gen)
    tot = {m: sum(r[m]["cpu_s"] for r in gen) for m in ("minimal", "linear", "fast")}
    print(
        f"\n3. {len(gen)} generated demos (10-60 s, 100 Hz-1 kHz, 3 sets, ρ x 0.5/1/2): fast ends above the "
        f"minimum in {above}, minimal in {wrong} (against linear); CPU total minimal {tot['minimal']:.2f} s, "
        f"linear {tot['linear']:.2f} s, fast {tot['fast']:.2f} s (minimal / fast {tot['minimal'] / tot['fast']:.2f}x)"
    )
    if "long" in doc:
        lg = doc["long"]
        mi, fa = lg["minimal"], lg["fast"]
        print(
            f"\n4. 10 min demo at 1 kHz (ρ 2.5-12.5 mm, ball): minimal N {mi['N']}, {mi['wall_s']:.2f} s "
            f"({mi['cpu_s']:.2f} CPU); fast N {fa['N']}, {fa['wall_s']:.2f} s ({fa['cpu_s']:.2f} CPU); "
            f"minimal / fast {mi['cpu_s'] / fa['cpu_s']:.2f}x (CPU)"
        )
        if "today_fast" in lg:
            t = lg["today_fast"]
            print(
                f"   today's fast: N {t['N']}, {t['wall_s']:.2f} s ({t['cpu_s']:.2f} CPU); "
                f"minimal / today's fast {mi['cpu_s'] / t['cpu_s']:.2f}x (CPU)"
            )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--quick", action="store_true", help="2 seeds per generated configuration instead of 4")
    ap.add_argument("--json", type=Path)
    ap.add_argument("--today", type=Path, help="a checkout of the old commit: its fast search beside, per issue case")
    ap.add_argument("--no-long", action="store_true", help="leave out the 10 min demo")
    args = ap.parse_args()
    allocator.tune()  # as the command line runs the search: glibc's thresholds, no huge-page advice from numpy
    host = plugins.load()
    doc = {
        "issue": issue_rows(host, args.repeat, args.today),
        "independent": independent_row(host, max(1, args.repeat // 2)),
        "generated": generated(host, args.quick),
    }
    if not args.no_long:
        doc["long"] = long_row(host, args.repeat, args.today)
    report(doc)
    if args.json:
        args.json.write_text(json.dumps(doc, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
