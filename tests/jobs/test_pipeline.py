"""End to end: every constraint set × every solver on the bundled example."""

from __future__ import annotations

import json
import re
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from scipy.interpolate import BSpline as ScipyBSpline

from emgpost.engine.search import sample_parameters
from emgpost.errors import UsageError
from emgpost.job import PAPER_LAMBDA
from emgpost.jobs import pipeline
from emgpost.jobs.plugins import Host
from emgpost.testing.synth import experiment1_demo

from .. import fitref, trajfile
from ..conftest import EXAMPLE, ROOT, cli_run

SCHEMA = json.loads((ROOT / "schemas" / "manifest.schema.json").read_text())


def run(host: Host, path: Path, out: Path, **options: object) -> pipeline.JobResult:
    return pipeline.run(
        pipeline.Job(input=path, out=out, options=pipeline.JobOptions(**options)), host, progress=lambda _m: None
    )


def check_manifest(out: Path) -> dict:
    doc = json.loads((out / "manifest.json").read_text())
    jsonschema.validate(doc, SCHEMA)
    return doc


def test_bundled_example_every_constraint_and_solver(
    host: Host, constraint_set: object, solver: object, tmp_path: Path
) -> None:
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
    assert doc["input"]["sha256"] and {o["path"] for o in doc["outputs"]} == {
        "trajectory.json",
        "samples.csv",
        "samples.meta.json",
    }
    assert sorted(p.name for p in out.iterdir()) == [
        "manifest.json",
        "samples.csv",
        "samples.meta.json",
        "trajectory.json",
    ]
    assert not list(tmp_path.glob(".*"))  # no staging or .part left over


@pytest.mark.parametrize("constraints", ["box", "ball", "cylinder"])
def test_active_constraints_every_solver(
    host: Host, solver: object, constraints: str, short_demo_csv: Path, tmp_path: Path
) -> None:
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
            j[name, cset] = run(
                host, short_demo_csv, tmp_path / f"{name}-{cset}", constraints=cset, solver=name, lam=1e-3
            ).manifest["cost"]["J"]
        j[name, "inscribed"] = run(
            host,
            short_demo_csv,
            tmp_path / f"{name}-i",
            constraints="ball",
            solver=name,
            lam=1e-3,
            cones="inscribed",
            facets=12,
        ).manifest["cost"]["J"]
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
    doc = trajfile.load(out / "trajectory.json")  # checked against schemas/trajectory.schema.json
    ref = ScipyBSpline(np.array(doc["knots"]), np.array(doc["control_points"]), doc["degree"])
    demo = res.trajectory.demo
    tm = doc["time_mapping"]
    assert (
        tm["kind"] == "linear"
        and tm["law"] == "demo"
        and doc["time_law"] == {"name": "demo", "info": {"duration_s": demo.duration}}
    )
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
        pipeline.Job(
            input=EXAMPLE,
            out=out,
            options=pipeline.JobOptions(constraints="box", solver="piqp", export_options={"*": {"rate": 500.0}}),
        ),
        host,
        progress=lambda _m: None,
    )
    text = (out / "samples.csv").read_text().splitlines()
    header = text[0].split(",")
    assert header == ["t", "x", "y", "z", "vx", "vy", "vz", "ax", "ay", "az", "rho"]
    meta = json.loads((out / "samples.meta.json").read_text())
    assert [c["name"] for c in meta["columns"]] == header and meta["rate_hz"] == 500.0
    assert [c["unit"] for c in meta["columns"]][:5] == ["s", "m", "m", "m", "m/s"] and meta["columns"][-1][
        "unit"
    ] == "m"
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
    paper = run(host, EXAMPLE, tmp_path / "p", constraints="box", exporters=(), lam=PAPER_LAMBDA).manifest
    assert paper["smoothing"]["source"] == "lambda" and paper["cost"]["lambda"] == PAPER_LAMBDA
    assert paper["smoothing"]["mu_s4"] == pytest.approx(PAPER_LAMBDA * dur**4 / n)
    # the default is the paper's λ on the 60 s, 1 kHz demo the benchmark times
    assert pipeline.smoothing_lambda(pipeline.DEFAULT_SMOOTHING, 60_001, 60.0) == pytest.approx(1e-5, rel=1e-4)


def test_default_smoothing_is_duration_invariant() -> None:
    """The same motion for 4x as long is smoothed the same (RMS error of the smoothing fit); a fixed λ over-smooths it."""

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
    smooth = run(
        host,
        EXAMPLE,
        tmp_path / "b",
        constraints="box",
        mapper_options={"antichatter": {"mode": "rate", "loosen_per_s": 0.005}},
    ).trajectory.tolerance.rho
    t = np.asarray(run(host, EXAMPLE, tmp_path / "c", constraints="box").trajectory.demo.t)
    assert np.all(smooth <= plain + 1e-15)  # never looser than asked
    assert np.max(np.diff(smooth) / np.diff(t)) <= 0.005 + 1e-9  # loosens at most 5 mm/s
    assert np.any(smooth < plain - 1e-4)


def test_typed_result_is_what_the_manifest_says(host: Host, tmp_path: Path) -> None:
    """JobResult carries the search, fit, verification (per-sample margins), rows, metrics and timings; the manifest is their JSON."""
    out = tmp_path / "o"
    res = run(host, EXAMPLE, out, lam=1e-3, exporters=("spline-json",))
    doc = check_manifest(out)
    assert res.manifest == doc
    s, f, v, c = res.search, res.fit, res.verification, res.constraints
    assert (s.N, s.method, s.n_start, s.solves, s.lam, s.strategy) == (
        doc["search"]["N"],
        doc["search"]["method"],
        doc["search"]["n_start"],
        doc["search"]["solves"],
        doc["cost"]["lambda"],
        doc["solver"]["strategy"],
    )
    assert [list(x) for x in s.tried] == doc["search"]["tried"]
    assert s.minimal is doc["search"]["minimal"] is True
    assert s.N in [n for n, margin in s.tried if margin >= 0]
    assert (f.J1, f.J2, f.J, f.solver, f.iterations) == (
        doc["cost"]["J1"],
        doc["cost"]["J2"],
        doc["cost"]["J"],
        doc["solver"]["name"],
        doc["solver"]["iterations"],
    )
    assert f.status == doc["solver"]["status"] == "solved" and f.cone_handling == doc["solver"]["cone_handling"]
    assert c.name == doc["constraints"]["set"] == "cylinder" and sorted(c.cones) == doc["constraints"]["cones"]
    assert dict(c.rows_per_block) == doc["constraints"]["rows_per_block"]
    # the verification: worst margin and where, and every per-sample margin it computed
    assert v.passed and v.worst_margin == doc["verification"]["worst_margin"]
    where = v.where
    assert where is not None and where.margin == v.worst_margin
    assert doc["verification"]["worst_by_constraint"][where.label] == {
        "margin": where.margin,
        "sample": where.sample,
        "t": where.t,
    }
    assert {label for label, _, _ in v.margins} == set(c.rows_per_block)
    for label, idx, margin in v.margins:
        assert len(idx) == len(margin) == c.rows_per_block[label] and margin.min() >= v.worst_margin
    assert min(float(m.min()) for _, _, m in v.margins) == v.worst_margin
    assert (
        res.input.samples == doc["input"]["samples"]
        and res.input.kind == "cartesian"
        and res.input.name == EXAMPLE.name
    )
    assert res.metrics.after == doc["metrics"]["after"] and res.metrics.change == doc["metrics"]["change"]
    assert (
        res.smoothing.source == doc["smoothing"]["source"] == "lambda" and res.smoothing.mu == doc["smoothing"]["mu_s4"]
    )
    assert {**res.timings.stages, "total": res.timings.total} == doc["timing_s"] and "export" in res.timings.stages
    assert res.outputs == (out / "trajectory.json", out / "manifest.json") and res.orientation is None
    assert res.position.problem == "position"


def test_mapper_gets_the_pose_clock_as_an_argument(tmp_path: Path) -> None:
    """The host passes t= to a mapper whose map takes it and injects nothing into anybody's options."""
    import types

    from emgpost import hookimpl
    from emgpost.jobs import plugins
    from emgpost.types import MapperCapabilities

    seen: dict[str, object] = {}

    class Timed:
        name = "timed"
        capabilities = MapperCapabilities(description="records the times it is given")

        def map(self, sigma, rho_min, rho_max, options, *, t=None):
            seen["timed"], seen["timed_options"] = t, dict(options)
            return rho_max - (rho_max - rho_min) * np.clip(sigma, 0.0, 1.0)

    class Plain:
        name = "plain"
        capabilities = MapperCapabilities(description="no t")

        def map(self, sigma, rho_min, rho_max, options):
            seen["plain"] = dict(options)
            return rho_max - (rho_max - rho_min) * np.clip(sigma, 0.0, 1.0)

    @hookimpl
    def register_stiffness_mappers(register):
        register(Timed())
        register(Plain())

    h = plugins.load(
        environ={},
        modules=[
            types.SimpleNamespace(__name__="clock-mappers", register_stiffness_mappers=register_stiffness_mappers)
        ],
    )
    assert h.registry.mapper_takes_times["timed"] and not h.registry.mapper_takes_times["plain"]
    assert h.registry.mapper_takes_times["linear"]
    ac = {"antichatter": {"mode": "rate", "loosen_per_s": 0.005}}
    res = run(h, EXAMPLE, tmp_path / "a", constraints="box", mapper="timed", mapper_options=ac, exporters=())
    np.testing.assert_array_equal(seen["timed"], res.trajectory.demo.t)
    assert seen["timed_options"] == ac  # no "t" put into the options
    run(h, EXAMPLE, tmp_path / "b", constraints="box", mapper="plain", exporters=())
    assert seen["plain"] == {}


def test_joint_margins_are_radians_not_mm(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from emgpost.jobs import manifest

    from ..plugins.exporters.test_program_paths import joint_bag

    src = tmp_path / "in"
    src.mkdir()
    joint_bag(src)
    rc, out, err = cli_run(
        capsys,
        [
            "batch",
            str(src),
            "--out",
            str(tmp_path / "out"),
            "--no-report",
            "--set",
            "reader_options.constant_sigma=0.5",
        ],
    )
    assert rc == 0, out + err
    (row,) = [ln for ln in out.splitlines() if ln.startswith("arm_bag")]
    assert row.split()[1] == "done" and row.split()[-3] == "mrad" and " mm" not in row
    rc, out, err = cli_run(
        capsys, ["run", str(src / "arm_bag"), "--out", str(tmp_path / "one"), "--reader-option", "constant_sigma=0.5"]
    )
    assert rc == 0 and re.search(r"worst margin \d+\.\d{4} mrad \(verified\)", out) and " mm " not in out, out
    assert (
        manifest.margin_text(0.0012, "joint") == "1.2000 mrad"
        and manifest.margin_text(0.0012, "cartesian") == "1.2000 mm"
    )
