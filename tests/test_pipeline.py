"""End to end: every constraint set × every solver on the bundled example."""

from __future__ import annotations

import json
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from scipy.interpolate import BSpline as ScipyBSpline

from emgpost.run import pipeline
from emgpost.errors import UsageError
from emgpost.fit.search import sample_parameters
from emgpost.run.plugins import Host

from . import fitref
from .conftest import EXAMPLE, ROOT

SCHEMA = json.loads((ROOT / "emgpost" / "schemas" / "manifest.schema.json").read_text())


def run(host: Host, path: Path, out: Path, **options: object) -> pipeline.JobResult:
    return pipeline.run(pipeline.Job(input=path, out=out, options=pipeline.JobOptions(**options)), host, progress=lambda _m: None)


def check_manifest(out: Path) -> dict:
    doc = json.loads((out / "manifest.json").read_text())
    jsonschema.validate(doc, SCHEMA)
    return doc


def test_bundled_example_every_constraint_and_solver(host: Host, constraint_set: object, solver: object, tmp_path: Path) -> None:
    """The issue's acceptance check, with the defaults (the default μ, ρ in [5, 25] mm)."""
    out = tmp_path / "out"
    res = run(host, EXAMPLE, out, constraints=constraint_set.name, solver=solver.name)
    doc = check_manifest(out)
    assert doc["verification"]["passed"] and doc["verification"]["worst_margin"] >= 0
    assert doc["verification"]["samples_checked"] == res.trajectory.demo.n
    c = doc["cost"]
    assert c["smoothing_J"] * (1 - 1e-9) <= c["J"] <= c["least_squares_J"] * (1 + 1e-9)
    needs_soc = "soc" in constraint_set.capabilities.emits
    assert doc["solver"]["approximation"] == [] and doc["solver"]["cones"] == "exact"  # cuts: exact on every backend
    assert ("cuts" in doc["solver"]["cone_handling"]) == (needs_soc and not solver.capabilities.second_order_cones)
    assert doc["input"]["sha256"] and {o["path"] for o in doc["outputs"]} == {"trajectory.json", "samples.csv", "samples.meta.json"}
    assert sorted(p.name for p in out.iterdir()) == ["manifest.json", "samples.csv", "samples.meta.json", "trajectory.json"]
    assert not list(tmp_path.glob(".*"))  # no staging or .part left over


@pytest.mark.parametrize("constraints", ["box", "ball", "cylinder"])
def test_active_constraints_every_solver(host: Host, solver: object, constraints: str, short_demo_csv: Path, tmp_path: Path) -> None:
    """With λ = 1e-3 the smoothing fit leaves the tolerance, so every backend must really solve."""
    out = tmp_path / "o"
    run(host, short_demo_csv, out, constraints=constraints, solver=solver.name, lam=1e-3, facets=12)
    doc = check_manifest(out)
    assert doc["solver"]["status"] == "solved" and doc["solver"]["iterations"] > 0
    c = doc["cost"]
    assert c["smoothing_J"] < c["J"] < c["least_squares_J"]
    assert doc["verification"]["worst_margin"] >= 0
    if not doc["solver"]["approximation"]:
        # at least one exact constraint is active: the margin is (almost) the safety shrink
        assert doc["verification"]["worst_margin"] < 10 * doc["constraints"]["safety_shrink"]


def test_backends_agree_on_exact_problems(host: Host, short_demo_csv: Path, tmp_path: Path) -> None:
    """Same optimum from every backend on box and, with exact cones, on ball; inscribed balls cost more, never less."""
    j = {}
    for name in host.registry.solvers:
        for cset in ("box", "ball"):
            j[name, cset] = run(host, short_demo_csv, tmp_path / f"{name}-{cset}", constraints=cset, solver=name, lam=1e-3).manifest["cost"]["J"]
        j[name, "inscribed"] = run(host, short_demo_csv, tmp_path / f"{name}-i", constraints="ball", solver=name, lam=1e-3,
                                   cones="inscribed", facets=12).manifest["cost"]["J"]
    for cset in ("box", "ball"):
        js = [j[n, cset] for n in host.registry.solvers]
        assert max(js) - min(js) <= 1e-6 * min(js), cset
    exact = [j[n, "ball"] for n, s in host.registry.solvers.items() if s.capabilities.second_order_cones]
    for n, s in host.registry.solvers.items():
        if not s.capabilities.second_order_cones and exact:
            assert j[n, "inscribed"] >= min(exact) * (1 - 1e-7)


def test_spline_json_rebuilds_with_scipy(host: Host, tmp_path: Path) -> None:
    out = tmp_path / "o"
    res = run(host, EXAMPLE, out, constraints="box", solver="piqp")
    doc = json.loads((out / "trajectory.json").read_text())
    ref = ScipyBSpline(np.array(doc["knots"]), np.array(doc["control_points"]), doc["degree"])
    demo = res.trajectory.demo
    tm = doc["time_mapping"]
    u = (demo.t - tm["t0"]) / (tm["t1"] - tm["t0"])
    np.testing.assert_allclose(u, sample_parameters(demo.t), atol=1e-15)
    e = ref(u) - demo.q
    rho = res.trajectory.tolerance.rho
    assert np.all(np.abs(e) <= rho[:, None] + 1e-12)  # box: every axis within ρ at every sample
    np.testing.assert_allclose(ref(np.array([0.0, 1.0])), demo.q[[0, -1]], atol=1e-12)
    assert doc["units"] == "m" and doc["axes"] == ["x", "y", "z"]


def test_samples_csv_is_consistent(host: Host, tmp_path: Path) -> None:
    out = tmp_path / "o"
    res = pipeline.run(
        pipeline.Job(input=EXAMPLE, out=out, options=pipeline.JobOptions(constraints="box", solver="piqp", export_options={"*": {"rate": 500.0}})),
        host, progress=lambda _m: None,
    )
    text = (out / "samples.csv").read_text().splitlines()
    header = text[0].split(",")
    assert header == ["t", "x", "y", "z", "vx", "vy", "vz", "ax", "ay", "az", "rho"]
    meta = json.loads((out / "samples.meta.json").read_text())
    assert [c["name"] for c in meta["columns"]] == header and meta["rate_hz"] == 500.0
    assert [c["unit"] for c in meta["columns"]][:5] == ["s", "m", "m", "m", "m/s"] and meta["columns"][-1]["unit"] == "m"
    assert meta["tolerance"]["meaning"].startswith("box: |e| ≤ ρ on each of the 3 axes")
    data = np.loadtxt(text[1:], delimiter=",")
    t = data[:, 0]
    assert t[0] == res.trajectory.t0 and t[-1] == pytest.approx(res.trajectory.t1)
    np.testing.assert_allclose(np.diff(t)[:-1], 1 / 500.0, rtol=1e-6)
    # velocity is the time derivative of position (central differences, 2 ms step)
    vel_fd = np.gradient(data[:, 1:4], t, axis=0)[5:-5]
    np.testing.assert_allclose(data[5:-5, 4:7], vel_fd, atol=2e-3 * np.abs(vel_fd).max())
    acc_fd = np.gradient(data[:, 4:7], t, axis=0)[5:-5]
    assert np.median(np.abs(data[5:-5, 7:10] - acc_fd)) < 1e-2 * np.abs(acc_fd).max()


def test_inscribed_cones_are_kept_as_an_option(host: Host, tmp_path: Path) -> None:
    """--cones inscribed: today's polytope (manifest says so); --exact refuses it."""
    qp_only = [n for n, s in host.registry.solvers.items() if not s.capabilities.second_order_cones]
    if not qp_only:
        pytest.skip("no QP-only solver installed")
    doc = run(host, EXAMPLE, tmp_path / "i", constraints="cylinder", solver=qp_only[0], cones="inscribed").manifest
    assert doc["solver"]["cones"] == "inscribed" and "inscribed polytope" in doc["solver"]["cone_handling"]
    assert doc["solver"]["approximation"] and doc["options"]["cones"] == "inscribed" and doc["verification"]["passed"]
    with pytest.raises(UsageError, match=r"--exact refuses the inscribed-polytope approximation"):
        run(host, EXAMPLE, tmp_path / "o", constraints="cylinder", solver=qp_only[0], exact=True, cones="inscribed")
    assert not (tmp_path / "o").exists()


def test_default_solver_is_native(host: Host, tmp_path: Path) -> None:
    res = run(host, EXAMPLE, tmp_path / "o", constraints="ball")
    name = res.manifest["solver"]["name"]
    assert host.registry.solvers[name].capabilities.second_order_cones
    assert res.manifest["constraints"]["set"] == "ball"
    assert run(host, EXAMPLE, tmp_path / "p").manifest["constraints"]["set"] == "cylinder"  # default for 3-D


def test_cylinder_reports_stop_fallback(host: Host, tmp_path: Path) -> None:
    doc = run(host, EXAMPLE, tmp_path / "o", constraints="cylinder", solver="clarabel").manifest
    stops = doc["constraints"]["rows_per_block"]["stop-ball"]
    assert stops > 0 and any("fell back to a ball" in n for n in doc["constraints"]["notes"])
    assert doc["constraints"]["meta"]["stop_intervals_s"]


def test_smoothing_parameter_is_duration_invariant(host: Host, tmp_path: Path) -> None:
    res = run(host, EXAMPLE, tmp_path / "o", constraints="box", smoothing=4e-3)
    sm = res.manifest["smoothing"]
    n, dur = res.manifest["input"]["samples"], res.manifest["input"]["duration_s"]
    assert sm["source"] == "smoothing" and sm["lambda"] == pytest.approx(4e-3 * n / dur**4)
    assert sm["mu_s4"] == pytest.approx(4e-3) and sm["default_mu_s4"] == pipeline.DEFAULT_SMOOTHING


def test_default_smoothing_and_the_papers_lambda(host: Host, tmp_path: Path) -> None:
    """No option: the default μ (λ from the duration); --lambda: the paper's λ as given, μ what it amounts to."""
    doc = run(host, EXAMPLE, tmp_path / "d", constraints="box", exporters=()).manifest
    sm, n, dur = doc["smoothing"], doc["input"]["samples"], doc["input"]["duration_s"]
    assert sm["source"] == "default" and sm["mu_s4"] == pytest.approx(pipeline.DEFAULT_SMOOTHING)
    assert sm["lambda"] == pytest.approx(pipeline.DEFAULT_SMOOTHING * n / dur**4) == doc["cost"]["lambda"]
    paper = run(host, EXAMPLE, tmp_path / "p", constraints="box", exporters=(), lam=pipeline.PAPER_LAMBDA).manifest
    assert paper["smoothing"]["source"] == "lambda" and paper["cost"]["lambda"] == pipeline.PAPER_LAMBDA
    assert paper["smoothing"]["mu_s4"] == pytest.approx(pipeline.PAPER_LAMBDA * dur**4 / n)
    # the default is the paper's λ on the 60 s, 1 kHz demo the benchmark times
    assert pipeline.smoothing_lambda(pipeline.DEFAULT_SMOOTHING, 60_001, 60.0) == pytest.approx(1e-5, rel=1e-4)


def test_default_smoothing_is_duration_invariant() -> None:
    """The same motion for 4x as long is smoothed the same (RMS error of the smoothing fit); a fixed λ over-smooths it."""
    from emgpost.testing.synth import experiment1_demo

    rms = {}
    for dur in (30.0, 120.0):
        s = experiment1_demo(duration=dur, rate=200.0, seed=11)
        u, w = sample_parameters(s.t), np.ones(s.t.size)
        system = fitref.System(u, s.q, w, int(4 * dur))  # control points per second as the N search gives
        for name, lam in (("mu", pipeline.smoothing_lambda(pipeline.DEFAULT_SMOOTHING, w.sum(), dur)), ("fixed", 1e-5)):
            rms[name, dur] = np.sqrt(system.costs(system.solve(lam))[0] / w.sum())
    assert rms["mu", 120.0] == pytest.approx(rms["mu", 30.0], rel=0.05)
    assert rms["fixed", 120.0] > 2 * rms["fixed", 30.0]


def test_per_axis_box_tolerance(host: Host, tmp_path: Path) -> None:
    res = run(host, EXAMPLE, tmp_path / "o", constraints="box", axis_scale=(1.0, 1.0, 0.25), lam=1e-3)
    e = res.trajectory.position(res.trajectory.demo.t) - res.trajectory.demo.q
    rho = res.trajectory.tolerance.rho
    assert np.all(np.abs(e[:, 2]) <= 0.25 * rho + 1e-12) and np.all(np.abs(e[:, :2]) <= rho[:, None] + 1e-12)
    assert np.abs(e[:, 2]).max() < 0.3 * rho.max() < np.abs(e[:, :2]).max()  # z really is tighter


def test_antichatter_through_mapper_options(host: Host, tmp_path: Path) -> None:
    plain = run(host, EXAMPLE, tmp_path / "a", constraints="box").trajectory.tolerance.rho
    smooth = run(host, EXAMPLE, tmp_path / "b", constraints="box",
                 mapper_options={"antichatter": {"mode": "rate", "loosen_per_s": 0.005}}).trajectory.tolerance.rho
    t = np.asarray(run(host, EXAMPLE, tmp_path / "c", constraints="box").trajectory.demo.t)
    assert np.all(smooth <= plain + 1e-15)  # never looser than asked
    assert np.max(np.diff(smooth) / np.diff(t)) <= 0.005 + 1e-9  # loosens at most 5 mm/s
    assert np.any(smooth < plain - 1e-4)
