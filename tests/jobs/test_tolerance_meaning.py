"""What ρ means as a straight-line distance, and loosening past ρ_max only on request."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any

import jsonschema
import numpy as np
import pytest

from emgpost import bounds
from emgpost.app import cli
from emgpost.errors import PluginError, UsageError
from emgpost.jobs import config, pipeline
from emgpost.jobs.plugins import Host
from emgpost.types import ToleranceProfile

from ..conftest import ROOT

RHO = np.array([0.005, 0.01, 0.025])
MANIFEST_SCHEMA = json.loads((ROOT / "schemas" / "manifest.schema.json").read_text())


def _run(host: Host, src: Path, out: Path, **kw: Any) -> pipeline.JobResult:
    return pipeline.run(
        pipeline.Job(input=src, out=out, options=pipeline.JobOptions(**kw)), host, progress=lambda _m: None
    )


# ------------------------------------------------------------------ the bound per set


def test_box_bound_is_rho_per_axis_and_rho_sqrt_d_in_a_straight_line() -> None:
    b = bounds.straight_line_bound("box", ToleranceProfile(rho=RHO), {}, dim=3)
    np.testing.assert_allclose(b.bound, RHO * math.sqrt(3))
    assert b.factor == pytest.approx(math.sqrt(3)) and b.largest == {"axis": 0.025} and b.loosened == ()
    assert "per axis" in b.description and "ρ·√3 = 1.732 ρ" in b.description
    scaled = ToleranceProfile(rho=RHO, rho_axis=RHO[:, None] * np.array([1.0, 1.0, 0.5]))
    b = bounds.straight_line_bound("box", scaled, {}, dim=3)
    assert b.factor == pytest.approx(1.5) and "(1, 1, 0.5)" in b.description and b.loosened == ()
    wide = ToleranceProfile(rho=RHO, rho_axis=RHO[:, None] * np.array([1.0, 2.0, 1.0]))
    b = bounds.straight_line_bound("box", wide, {}, dim=3)
    assert b.largest_max == pytest.approx(0.05) and b.factor == pytest.approx(math.sqrt(6))
    assert b.loosened and "axis-scale" in b.loosened[0]


def test_ball_bound_is_rho() -> None:
    b = bounds.straight_line_bound("ball", ToleranceProfile(rho=RHO), {}, dim=3)
    np.testing.assert_allclose(b.bound, RHO)
    assert b.factor == 1.0 and b.description == "ball: straight-line deviation ≤ ρ" and b.largest_max == 0.025


def test_cylinder_bound_is_the_hypotenuse_of_epsilon_and_delta() -> None:
    b = bounds.straight_line_bound("cylinder", ToleranceProfile(rho=RHO), {}, dim=3)
    assert b.factor == pytest.approx(math.sqrt(2)) and b.loosened == ()
    np.testing.assert_allclose(b.bound, RHO * math.sqrt(2))
    assert "axial ε = ρ, radial δ = ρ" in b.description and "√(ε²+δ²) = 1.414 ρ" in b.description
    b = bounds.straight_line_bound(
        "cylinder", ToleranceProfile(rho=RHO), {"epsilon_scale": 0.5, "delta_scale": 0.8}, dim=3
    )
    assert b.factor == pytest.approx(math.hypot(0.5, 0.8)) and b.largest == {
        "epsilon": pytest.approx(0.0125),
        "delta": pytest.approx(0.02),
    }
    b = bounds.straight_line_bound("cylinder", ToleranceProfile(rho=RHO), {"epsilon_scale": 1.5}, dim=3)
    assert b.loosened == ("constraint option epsilon_scale = 1.5 > 1",) and b.largest["epsilon"] == pytest.approx(
        0.0375
    )
    with pytest.raises(UsageError, match="cylinder option delta_scale must be a positive number"):
        bounds.straight_line_bound("cylinder", ToleranceProfile(rho=RHO), {"delta_scale": -1}, dim=3)


def test_the_cylinder_corner_is_feasible_and_as_far_as_stated(host: Host) -> None:
    """The bound is tight: e = ε t + δ n meets a moving sample's axial and radial rows, and ||e|| = √(ε²+δ²)."""
    from emgpost.engine.search import sample_parameters
    from emgpost.testing.synth import experiment1_demo
    from emgpost.types import Demonstration

    d = experiment1_demo(duration=6.0, rate=100.0, seed=3)
    demo = Demonstration(t=d.t, q=d.q, axes=("x", "y", "z"), sigma=d.sigma)
    tol = ToleranceProfile(rho=0.025 - 0.02 * demo.sigma)
    opts = {"epsilon_scale": 0.7, "delta_scale": 1.0}
    rows = host.registry.get("constraint", "cylinder").rows(demo, sample_parameters(demo.t), tol, opts)
    axial, radial = (next(b for b in rows.blocks if b.label == k) for k in ("cylinder-axial", "cylinder-radial"))
    assert np.array_equal(axial.samples, radial.samples) and len(axial.samples)
    j = axial.samples
    t_hat, n_hat = axial.G[:, 0], radial.G[:, 1]
    eps, delta = 0.7 * tol.rho[j], tol.rho[j]
    e = np.zeros((demo.n, 3))
    e[j] = (1 - 1e-9) * (eps[:, None] * t_hat + delta[:, None] * n_hat)
    assert axial.margin(e).min() >= 0 and radial.margin(e).min() >= 0
    b = bounds.straight_line_bound("cylinder", tol, opts, dim=3)
    np.testing.assert_allclose(np.linalg.norm(e[j], axis=1), b.bound[j], rtol=1e-8)


def test_plugins_describe_themselves_like_the_names(host: Host) -> None:
    tol = ToleranceProfile(rho=RHO)
    for name in ("box", "ball", "cylinder"):
        cset = host.registry.get("constraint", name)
        by_obj = bounds.straight_line_bound(name, tol, {}, dim=3, constraint_set=cset)
        by_name = bounds.straight_line_bound(name, tol, {}, dim=3)
        assert by_obj.description == by_name.description and by_obj.factor == by_name.factor


def test_third_party_sets_unknown_or_self_described() -> None:
    tol = ToleranceProfile(rho=RHO)
    b = bounds.straight_line_bound("slab", tol, {}, dim=3)
    assert not b.known and b.bound_max is None and "slab: straight-line bound unknown" in b.description

    class Old:  # a set written before straight_line_bound existed
        name = "old"

    assert not bounds.straight_line_bound("old", tol, {}, dim=3, constraint_set=Old()).known

    class Slab:
        name = "slab"

        def straight_line_bound(self, tolerance: ToleranceProfile, dim: int, options: Any) -> bounds.ToleranceBound:
            return bounds.ToleranceBound(
                name="slab",
                description="slab: |z| ≤ 2ρ",
                bound=2 * tolerance.rho,
                factor=2.0,
                largest={"z": float(2 * tolerance.rho.max())},
                loosened=("z doubled",),
            )

    b = bounds.straight_line_bound("slab", tol, {}, dim=3, constraint_set=Slab())
    assert b.description == "slab: |z| ≤ 2ρ" and b.bound_max == pytest.approx(0.05)

    class Broken:
        name = "broken"

        def straight_line_bound(self, tolerance: ToleranceProfile, dim: int, options: Any) -> Any:
            return 1.0

    with pytest.raises(PluginError, match="'broken': straight_line_bound returned float"):
        bounds.straight_line_bound("broken", tol, {}, dim=3, constraint_set=Broken())


@pytest.mark.parametrize(("cname", "factor"), [("cylinder", math.sqrt(2)), ("box", math.sqrt(3)), ("ball", 1.0)])
def test_measured_deviation_is_within_the_stated_bound(
    host: Host, short_demo_csv: Path, tmp_path: Path, cname: str, factor: float
) -> None:
    """Heavy smoothing pushes the spline to the edge of its set: ||e||/ρ reaches past 1 but never past the bound."""
    res = _run(host, short_demo_csv, tmp_path / "o", constraints=cname, lam=10.0, exporters=())
    traj = res.trajectory
    ratio = np.linalg.norm(traj.spline(traj.u) - traj.demo.q, axis=1) / traj.tolerance.rho
    tol = res.manifest["tolerance"]
    assert tol["straight_line_factor"] == pytest.approx(factor)
    assert ratio.max() <= factor * (1 + 1e-9)
    assert tol["straight_line_bound_max_m"] == pytest.approx(factor * tol["rho_used_max"])
    if cname != "ball":  # ρ alone would understate how far these sets let the path go
        assert ratio.max() > 1.2
    assert traj.info["tolerance_meaning"] == tol["meaning"]
    assert traj.info["straight_line_bound_max_m"] == pytest.approx(tol["straight_line_bound_max_m"])
    jsonschema.validate(res.manifest, MANIFEST_SCHEMA)


# ------------------------------------------------------------------ loosening needs the flag


def _cli(capsys: pytest.CaptureFixture[str], argv: list[str]) -> tuple[int, str]:
    rc = cli.main(argv)
    cap = capsys.readouterr()
    return rc, cap.err


@pytest.mark.parametrize(
    ("argv", "named"),
    [
        (["--constraint-option", "epsilon_scale=1.5"], "epsilon_scale = 1.5"),
        (["--constraint-option", "delta_scale=1.2"], "delta_scale = 1.2"),
        (["-c", "box", "--axis-scale", "1,1,2"], "--axis-scale"),
    ],
)
def test_loosening_needs_the_flag(
    capsys: pytest.CaptureFixture[str], short_demo_csv: Path, tmp_path: Path, argv: list[str], named: str
) -> None:
    out = tmp_path / "o"
    rc, err = _cli(capsys, ["run", str(short_demo_csv), "--out", str(out), "-q", *argv])
    assert rc == 2 and err.startswith("Error: ") and "Traceback" not in err
    assert named in err and "--allow-loosen" in err and "allow_loosen = true" in err, err
    assert not out.exists()


def test_loosening_with_the_flag_is_recorded(
    capsys: pytest.CaptureFixture[str], short_demo_csv: Path, tmp_path: Path
) -> None:
    out = tmp_path / "o"
    rc, err = _cli(
        capsys,
        [
            "run",
            str(short_demo_csv),
            "--out",
            str(out),
            "-q",
            "--allow-loosen",
            "--constraint-option",
            "epsilon_scale=1.5",
        ],
    )
    assert rc == 0, err
    doc = json.loads((out / "manifest.json").read_text())
    jsonschema.validate(doc, MANIFEST_SCHEMA)
    tol = doc["tolerance"]
    assert tol["allow_loosen"] is True and doc["options"]["allow_loosen"] is True
    assert tol["loosened"] == ["constraint option epsilon_scale = 1.5 > 1"]
    assert tol["largest_tolerance_used"]["epsilon"] == pytest.approx(1.5 * tol["rho_used_max"])
    assert tol["largest_tolerance_used_m"] == pytest.approx(1.5 * tol["rho_used_max"])
    assert tol["straight_line_factor"] == pytest.approx(math.hypot(1.5, 1.0))
    assert "axial ε = 1.5 ρ" in tol["meaning"]
    meta = json.loads((out / "samples.meta.json").read_text())["tolerance"]
    assert meta["largest_tolerance_used"] == pytest.approx(1.5 * tol["rho_used_max"]) and meta["unit"] == "m"


def test_axis_scale_with_the_flag_reports_the_scaled_tolerance(
    host: Host, short_demo_csv: Path, tmp_path: Path
) -> None:
    res = _run(
        host,
        short_demo_csv,
        tmp_path / "o",
        constraints="box",
        axis_scale=(1.0, 1.0, 2.0),
        allow_loosen=True,
        exporters=(),
    )
    tol = res.manifest["tolerance"]
    assert tol["largest_tolerance_used"] == {"axis": pytest.approx(2 * tol["rho_used_max"])}
    assert tol["straight_line_factor"] == pytest.approx(math.sqrt(6)) and tol["allow_loosen"] is True


def test_tightening_needs_no_flag(host: Host, short_demo_csv: Path, tmp_path: Path) -> None:
    res = _run(
        host,
        short_demo_csv,
        tmp_path / "o",
        constraint_options={"epsilon_scale": 0.5, "delta_scale": 0.8},
        exporters=(),
    )
    tol = res.manifest["tolerance"]
    assert tol["loosened"] == [] and tol["allow_loosen"] is False
    assert tol["straight_line_factor"] == pytest.approx(math.hypot(0.5, 0.8))
    assert tol["largest_tolerance_used"]["delta"] == pytest.approx(0.8 * tol["rho_used_max"])


def test_job_file_key(tmp_path: Path) -> None:
    path = tmp_path / "job.toml"
    path.write_text("allow_loosen = true\n[constraint_options]\nepsilon_scale = 1.5\n")
    cfg = config.load(path)
    assert cfg.options.allow_loosen is True and config.to_mapping(cfg)["allow_loosen"] is True
    jsonschema.validate(config.to_mapping(cfg), config.schema())
    with pytest.raises(Exception, match="allow_loosen"):
        config.from_mapping({"allow_loosen": "yes"})


# ------------------------------------------------------------------ samples.csv


def test_samples_meta_states_the_bound(host: Host, short_demo_csv: Path, tmp_path: Path) -> None:
    res = _run(host, short_demo_csv, tmp_path / "o", exporters=("samples-csv",))
    lines = (tmp_path / "o" / "samples.csv").read_text().splitlines()
    tol = res.manifest["tolerance"]
    meta = json.loads((tmp_path / "o" / "samples.meta.json").read_text())["tolerance"]
    assert meta["meaning"] == tol["meaning"] and meta["meaning"].startswith("cylinder: axial ε = ρ, radial δ = ρ")
    assert meta["straight_line_bound_max"] == pytest.approx(tol["straight_line_bound_max_m"])
    assert meta["largest_tolerance_used"] == pytest.approx(tol["rho_used_max"])
    assert lines[0].startswith("t,x,y,z,")
    # a trajectory from before these keys still exports, with no tolerance entry
    old = dataclasses.replace(res.trajectory, info={"source": "old.csv", "emgpost_version": "0.0"})
    paths = host.registry.get("exporter", "samples-csv").export(old, tmp_path, {})
    assert [p.name for p in paths] == ["samples.csv", "samples.meta.json"]
    assert json.loads(paths[1].read_text())["tolerance"] == {} and paths[0].read_text().startswith("t,x,y,z,")
