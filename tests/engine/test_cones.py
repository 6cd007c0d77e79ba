"""Exact cones on QP-only backends: tangent-plane cuts reach Clarabel's N and J.

Real solvers on generated demonstrations, a tight-ρ one among them; the N
search checks the exact cones for every backend, and the cut loop must end
at the SOCP optimum (J within 1e-6 relative), feasible for the exact cones.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from emgpost import problem
from emgpost.engine import search as fit
from emgpost.engine import solve, workingset
from emgpost.engine.verify import verify
from emgpost.errors import SolverError
from emgpost.jobs import pipeline
from emgpost.jobs.plugins import Host
from emgpost.testing.synth import experiment1_demo, write_csv
from emgpost.types import Demonstration, ToleranceProfile

# (duration s, rate Hz, seed, rho_min, rho_max): the last two are tight (2.5-12.5 mm)
DEMOS = [(8.0, 200.0, 1, 0.005, 0.025), (10.0, 100.0, 2, 0.0025, 0.0125), (6.0, 500.0, 5, 0.0025, 0.0125)]
QP_ONLY = ["piqp", "proxsuite"]


def _case(host: Host, demo_args: tuple, cset: str):
    dur, rate, seed, rmin, rmax = demo_args
    synth = experiment1_demo(duration=dur, rate=rate, seed=seed)
    demo = Demonstration(t=synth.t, q=synth.q, axes=("x", "y", "z"), sigma=synth.sigma)
    u, w = fit.sample_parameters(demo.t), np.ones(demo.n)
    rho = host.registry.mappers["linear"].map(demo.sigma, rmin, rmax, {})
    exact = host.registry.constraint_sets[cset].rows(demo, u, ToleranceProfile(rho=rho), {}).blocks
    lam = 1e-2  # strong smoothing: the constraints are active
    return demo, u, w, exact, problem.shrink(exact, 1e-6), float(np.median(rho)), lam


@pytest.mark.parametrize("demo_args", DEMOS, ids=lambda d: f"{d[0]:g}s-{d[1]:g}Hz-rho{d[3] * 1e3:g}")
@pytest.mark.parametrize("cset", ["ball", "cylinder"])
def test_qp_backends_reach_clarabels_n_and_j(host: Host, demo_args: tuple, cset: str) -> None:
    demo, u, w, exact, blocks, scale, lam = _case(host, demo_args, cset)
    n = fit.search_n(u, demo.q, w, blocks).N  # the same exact rows for every backend, so the same N
    ref = solve.solve_constrained(u, demo.q, w, blocks, n, lam, host.registry.solvers["clarabel"], scale=scale)
    assert ref.solution is not None  # the constraints are active: a real solve
    for name in QP_ONLY:
        got = solve.solve_constrained(u, demo.q, w, blocks, n, lam, host.registry.solvers[name], scale=scale)
        assert pytest.approx(ref.J, rel=1e-6) == got.J, name
        assert len(got.rounds) >= 1 and "worst_margin" in got.rounds[-1]
        assert got.rounds[-1]["worst_margin"] >= -1e-7 * scale  # the loop's own stop: the exact cone met
        check = verify(got.spline, u, demo.t, demo.q, exact, tolerance=1e-7 * scale)
        assert check.passed and check.worst_margin >= 0.5e-6  # inside the exact cone, by about the safety shrink
        # a relaxation approached from outside: never (beyond the solver's accuracy) below the SOCP's J
        assert got.J >= ref.J * (1 - 1e-6)


def test_cuts_never_cut_off_the_cone(host: Host) -> None:
    """Every cut a solve makes holds at points sampled inside (and on) the cone."""
    demo, u, w, exact, blocks, scale, lam = _case(host, DEMOS[1], "ball")
    blk = next(b for b in blocks if b.kind == "soc")
    rng = np.random.default_rng(0)
    cs = workingset.CutSet(blk, fan=0.5)
    e = rng.normal(scale=0.02, size=(3, blk.samples.shape[0]))  # mostly outside the ball
    cs.add(np.ones(blk.samples.shape[0], bool), e, -math.inf)
    assert cs.cut_count > blk.samples.shape[0]  # the fans added planes
    np.testing.assert_allclose(np.linalg.norm(cs.dirs, axis=1), 1.0, atol=1e-12)
    cut_blk = cs.block(np.unique(blk.samples))
    r = blk.h[:, 0]  # the shrunk radius
    for scale_in in (1.0, 0.5):
        d = rng.normal(size=(blk.samples.shape[0], 3))
        d *= (scale_in * r / np.linalg.norm(d, axis=1))[:, None]
        ei = d[np.searchsorted(np.unique(blk.samples), blk.samples[cs.ent])]
        slack = cut_blk.h[:, 0] - np.einsum("kd,kd->k", cut_blk.G[:, 0, :], ei)
        assert slack.min() >= -1e-15


def test_an_active_set_backend_holds_only_the_cuts_it_can_tell_from_active(host: Host) -> None:
    """ProxSuite (warm-started, active-set) drops cuts once their slack exceeds its accuracy; PIQP, on the same
    cut rule, keeps them up to the default prune: far fewer rows in the last round, the same optimum."""
    demo, u, w, exact, blocks, scale, lam = _case(host, DEMOS[0], "ball")
    n = fit.search_n(u, demo.q, w, blocks).N
    fits = {
        name: solve.solve_constrained(u, demo.q, w, blocks, n, lam, host.registry.solvers[name], scale=scale)
        for name in ("clarabel", "piqp", "proxsuite")
    }
    assert host.registry.solvers["proxsuite"].capabilities.warm_start
    assert not host.registry.solvers["piqp"].capabilities.warm_start
    assert fits["proxsuite"].rounds[-1]["rows"] * 2 <= fits["piqp"].rounds[-1]["rows"]
    for name in ("piqp", "proxsuite"):
        assert pytest.approx(fits["clarabel"].J, rel=1e-7) == fits[name].J, name
        assert verify(fits[name].spline, u, demo.t, demo.q, exact, tolerance=1e-7 * scale).passed, name


def test_round_limit_is_a_clear_error(host: Host) -> None:
    demo, u, w, exact, blocks, scale, lam = _case(host, DEMOS[1], "ball")
    n = fit.search_n(u, demo.q, w, blocks).N
    with pytest.raises(SolverError, match=r"tangent-plane cuts .* did not converge in 1 rounds.*--cones inscribed"):
        solve.solve_constrained(u, demo.q, w, blocks, n, lam, host.registry.solvers["piqp"], scale=scale, max_rounds=1)


@pytest.mark.parametrize("cset", ["ball", "cylinder"])
def test_job_manifest_says_which_cones(host: Host, tmp_path, cset: str) -> None:
    src = tmp_path / "tight.csv"
    write_csv(experiment1_demo(duration=10.0, rate=100.0, seed=2), src)
    docs = {}
    for name, cones in (("clarabel", "exact"), ("piqp", "exact"), ("proxsuite", "exact"), ("piqp", "inscribed")):
        opts = pipeline.JobOptions(constraints=cset, solver=name, cones=cones, rho_min=0.0025, rho_max=0.0125, lam=1e-2)
        out = tmp_path / f"{name}-{cones}"
        pipeline.run(pipeline.Job(input=src, out=out, options=opts), host, progress=lambda _m: None)
        docs[name, cones] = json.loads((out / "manifest.json").read_text())
    ref = docs["clarabel", "exact"]
    assert ref["solver"]["cone_handling"] == "native second-order cones"
    for name in QP_ONLY:
        d = docs[name, "exact"]
        assert d["solver"]["cones"] == "exact" and "tangent-plane cuts" in d["solver"]["cone_handling"]
        assert d["solver"]["approximation"] == [] and d["verification"]["passed"]
        assert d["search"]["N"] == ref["search"]["N"]
        assert d["cost"]["J"] == pytest.approx(ref["cost"]["J"], rel=1e-6)
    ins = docs["piqp", "inscribed"]
    assert ins["solver"]["cones"] == "inscribed" and "inscribed polytope" in ins["solver"]["cone_handling"]
    assert ins["solver"]["approximation"] and ins["verification"]["passed"]
    assert ins["search"]["N"] >= ref["search"]["N"]  # the polytope is conservative


def test_job_file_key() -> None:
    from emgpost.errors import ConfigError
    from emgpost.jobs import config

    assert config.from_mapping({}).options.cones == "exact"
    assert config.from_mapping({"cones": "inscribed", "facets": 24}).options.cones == "inscribed"
    with pytest.raises(ConfigError, match=r"key 'cones'.*valid choices: exact, inscribed"):
        config.from_mapping({"cones": "polytope"})


def test_one_cone_plan_for_every_pairing() -> None:
    """plan_cones is the one decision: native, none, cuts, inscribed, and the refusals."""
    from emgpost.errors import CapabilityError

    socp, qp = frozenset({"zero", "nonneg", "soc"}), frozenset({"zero", "nonneg"})
    ball, box = frozenset({"soc"}), frozenset({"nonneg"})
    assert problem.plan_cones(ball, socp).handling == "native"
    assert problem.plan_cones(box, qp).handling == "none" and problem.plan_cones(box, socp).handling == "none"
    cuts = problem.plan_cones(ball, qp)
    assert cuts.handling == "cuts" and cuts.cuts and cuts.exact and "tangent-plane cuts" in cuts.description
    ins = problem.plan_cones(ball, qp, cones="inscribed", facets=12)
    assert ins.handling == "inscribed" and not ins.exact and not ins.cuts and "inscribed polytope" in ins.description
    assert problem.plan_cones(ball, socp, cones="inscribed").handling == "native"  # a cone solver is never approximated
    with pytest.raises(CapabilityError, match=r"solver 'qp' cannot take \['zero'\] cones emitted by 'mine'"):
        problem.plan_cones(frozenset({"zero", "nonneg"}), frozenset({"nonneg"}), solver="qp", source="mine")
    with pytest.raises(CapabilityError, match="--exact refuses the inscribed-polytope approximation"):
        problem.plan_cones(ball, qp, cones="inscribed", exact=True)
    # applying the plan: only an inscribed one changes the rows, into non-negative ones with one note per cone
    synth = experiment1_demo(duration=2.0, rate=50.0, seed=1)
    demo = Demonstration(t=synth.t, q=synth.q, axes=("x", "y", "z"), sigma=synth.sigma)
    from emgpost_constraints.ball import Ball

    rows = Ball().rows(demo, fit.sample_parameters(demo.t), ToleranceProfile(rho=np.full(demo.n, 0.01)), {}).blocks
    assert cuts.apply(rows) == (rows, [])
    blocks, notes = ins.apply(rows)
    assert {b.kind for b in blocks} == {"nonneg"} and len(notes) == len(rows) and "12 facets" in notes[0]
