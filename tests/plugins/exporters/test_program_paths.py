"""Every program exporter × {bundled example, tight-ρ demo, joint demo}: the written file, parsed here, keeps every sample.

The programs are parsed with the tests' own parsers (tests/plugins/exporters/programs.py,
and one for the Fanuc example), the controller path is rebuilt from the printed
numbers with a concrete blend curve (parabolic corner for KRL C_DIS, RAPID zones
and Fanuc CR; UR's circular arc for movep; the chord-length cubic per SPLINE block
for KRL SPL; straight lines between servoj targets), and every demonstrated
sample must have a point of that path inside its own constraint: the job's exact
rows against q_j, evaluated with ``emgpost.engine.verify.plain_margin``. The manifest's
certificate for the same file must agree.
"""

from __future__ import annotations

import functools
import json
import re
from pathlib import Path

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from emgpost.errors import ExportError
from emgpost.jobs import pipeline, plugins
from emgpost.testing.synth import experiment1_demo, write_csv

from ...conftest import EXAMPLE
from ...jobs.test_pipeline import SCHEMA
from .programs import blended_path, check_path, densify, parse_krl, parse_rapid, parse_urscript

HOST = plugins.load()
# The program exporters this file has a parser of its own for. An installed third party's program exporter is
# not one of them: it is skipped here and checked by its own tests (emgpost.testing.ProgramExporterContract).
PARSED = {"krl", "rapid", "urscript", "urscript-servoj", "fanuc-ls"}
FIRST_PARTY = {"robots", "fanuc"}  # the plugins (entry-point names) whose program exporters must all be parsed here
ALL_PROGRAMS = sorted(
    n for n, e in HOST.registry.exporters.items() if getattr(e.capabilities, "controller_path", False)
)
PROGRAMS = [n for n in ALL_PROGRAMS if n in PARSED]
OTHERS = [n for n in ALL_PROGRAMS if n not in PARSED]
VARIANTS = [
    ("krl", {"motion": "spl"}),
    ("krl", {"motion": "lin"}),
    ("krl", {"motion": "lin", "approximation": "none"}),
    *[(n, {}) for n in PROGRAMS if n != "krl"],
]


def test_every_program_exporter_is_covered() -> None:
    assert {"krl", "rapid", "urscript", "urscript-servoj"} <= set(PROGRAMS)
    unparsed = [n for n in OTHERS if HOST.registry.origin[("exporter", n)] in FIRST_PARTY]
    assert not unparsed, f"a first-party program exporter without a parser here: {unparsed}"


@pytest.mark.parametrize("program", OTHERS or ["(none installed)"])
def test_a_third_party_program_is_left_to_its_own_contract(program: str) -> None:
    pytest.skip(f"{program}: an installed third-party program exporter; this file has no parser for its language")


@functools.cache
def tight_demo(tmp: str) -> Path:
    path = Path(tmp) / "tight.csv"
    write_csv(experiment1_demo(duration=20.0, rate=100.0, seed=11), path)
    return path


def joint_bag(tmp: Path) -> Path:
    """A real rosbag2 (sqlite3) with sensor_msgs/JointState of a 6-axis arm at 100 Hz."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    JointState, Header, Time = (
        ts.types["sensor_msgs/msg/JointState"],
        ts.types["std_msgs/msg/Header"],
        ts.types["builtin_interfaces/msg/Time"],
    )
    path = tmp / "arm_bag"
    t = np.arange(800) / 100.0
    q = np.column_stack([0.4 * np.sin(2 * np.pi * t / 8.0 + k) + 0.05 * k for k in range(6)])
    q += np.random.default_rng(3).normal(scale=3e-4, size=q.shape)
    names = [f"joint_{k + 1}" for k in range(6)]
    w = Writer(path, version=9, storage_plugin=StoragePlugin.SQLITE3)
    with w:
        c = w.add_connection("/joint_states", "sensor_msgs/msg/JointState", typestore=ts)
        for ti, qi in zip(t, q, strict=True):
            ns = 1_700_000_000_000_000_000 + int(round(ti * 1e9))
            msg = JointState(
                header=Header(stamp=Time(sec=ns // 10**9, nanosec=ns % 10**9), frame_id=""),
                name=names,
                position=qi.astype(np.float64),
                velocity=np.zeros(0),
                effort=np.zeros(0),
            )
            w.write(c, ns, ts.serialize_cdr(msg, "sensor_msgs/msg/JointState"))
    return path


def run_case(case: str, exporter: str, options: dict, tmp: Path) -> pipeline.JobResult:
    common: dict = {}
    if case == "bundled":
        src = EXAMPLE
    elif case == "tight":  # the 20 s demo with ρ 2.5-12.5 mm and ball constraints
        src = tight_demo(str(tmp.parent))
        common = {"constraints": "ball", "rho_min": 0.0025, "rho_max": 0.0125}
    else:
        src = joint_bag(tmp)
        common = {"reader_options": {"constant_sigma": 0.5}}
    opts = pipeline.JobOptions(exporters=(exporter,), export_options={exporter: options}, **common)
    return pipeline.run(pipeline.Job(input=src, out=tmp / "out", options=opts), HOST, progress=lambda _m: None)


def rebuild(exporter: str, options: dict, out: Path) -> np.ndarray:
    """The controller path of the written program, densified, in SI units."""
    if exporter == "krl":
        src = next(out.glob("*.src"))
        prog = parse_krl(src.read_bytes().decode(), src.with_suffix(".dat").read_bytes().decode())
        pts = {k: v[:3] / 1e3 for k, v in prog["points"].items()}
        if options.get("motion") == "spl":
            curves, start = [], prog["motions"][0][1]
            for block in prog["blocks"]:
                bp = np.array([pts[n] for n in (start, *block)])
                chord = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(bp, axis=0), axis=1))])
                curves.append(
                    CubicSpline(chord, bp, bc_type="natural")(np.linspace(0, chord[-1], 60 * len(bp)))
                    if len(bp) > 2
                    else bp
                )
                start = block[-1]
            return densify(np.concatenate(curves), 2e-4)
        xyz = np.array([pts[m[1]] for m in prog["motions"]])
        r = np.array([m[2] for m in prog["motions"]]) / 1e3
        return blended_path(xyz, r, "parabolic")
    if exporter == "rapid":
        prog = parse_rapid(next(out.glob("*.mod")).read_text())
        xyz = np.array([prog["targets"][m[1]][:3] for m in prog["motions"]]) / 1e3
        r = np.array([0.0] + [prog["zones"][m[3]] for m in prog["motions"][1:]]) / 1e3
        return blended_path(xyz, r, "parabolic")
    if exporter == "urscript":
        calls = parse_urscript(
            next(p for p in out.glob("*.script") if not p.name.endswith("_servoj.script")).read_text()
        )["calls"]
        poses = np.array([calls[0][1][0][1][0][1]] + [c[1][0][1] for c in calls[1:] if c[0] == "movep"])
        r = np.array([0.0] + [c[2]["r"] for c in calls[1:] if c[0] == "movep"])
        return blended_path(poses[:, :3], r, "circular")
    if exporter == "urscript-servoj":
        calls = parse_urscript(next(out.glob("*_servoj.script")).read_text())["calls"]
        ik = [c[2][1][0][1][:3] for c in calls if c[0] == "assign" and c[2][0] == "get_inverse_kin"]
        joints = [c[1][0] for c in calls if c[0] == "servoj" and isinstance(c[1][0], list)]
        return densify(np.array(ik if ik else joints, dtype=float), 2e-4)
    if exporter == "fanuc-ls":
        text = next(out.glob("*.LS")).read_text()
        xyz = (
            np.array(
                re.findall(r"X =\s*(-?[\d.]+)\s+mm,\s*Y =\s*(-?[\d.]+)\s+mm,\s*Z =\s*(-?[\d.]+)\s+mm", text), float
            )
            / 1e3
        )
        terms = re.findall(r":\s+[JL] P\[\d+\] \S+ (FINE|CR([\d.]+)) ;", text)
        return blended_path(xyz, np.array([0.0 if t == "FINE" else float(v) / 1e3 for t, v in terms]), "parabolic")
    raise AssertionError(f"no parser for {exporter}")


@pytest.mark.parametrize("case", ["bundled", "tight", "joint"])
@pytest.mark.parametrize(
    "program,popts", VARIANTS, ids=[f"{n}-{'-'.join(map(str, o.values())) or 'default'}" for n, o in VARIANTS]
)
def test_written_program_keeps_every_demonstrated_sample(case: str, program: str, popts: dict, tmp_path: Path) -> None:
    exporter, options = program, popts
    kinds = HOST.registry.get("exporter", exporter).capabilities.kinds
    if case == "joint" and "joint" not in kinds:
        with pytest.raises(Exception, match="joint"):
            run_case(case, exporter, options, tmp_path)
        assert not (tmp_path / "out").exists()
        return
    res = run_case(case, exporter, options, tmp_path)
    traj, out = res.trajectory, tmp_path / "out"
    worst = check_path(traj, rebuild(exporter, options, out))
    cert = res.manifest["programs"]["certificates"][exporter]
    assert cert["passed"] and cert["samples_checked"] == traj.demo.n and cert["worst_margin"] >= 0
    assert res.manifest["programs"]["program_share"] == pipeline.PROGRAM_SHARE
    # the certificate checked one point per sample of the same path model: it cannot claim more than exists
    assert cert["worst_margin"] <= worst + 2e-6
    assert json.loads(next(out.glob(f"*.{exporter}.certificate.json")).read_text()) == cert
    if options.get("approximation") == "none":
        assert not re.search(r"^LIN \w+ C_DIS", next(out.glob("*.src")).read_bytes().decode(), flags=re.M)
    jsonschema = pytest.importorskip("jsonschema")
    jsonschema.validate(json.loads(json.dumps(res.manifest, default=str)), SCHEMA)


def test_the_fit_keeps_the_program_share_free(tmp_path: Path) -> None:
    """With β the fit is verified against (1 - β) ρ, so every sample has at least β ρ (minus solver accuracy) for the program."""
    res = run_case("tight", "rapid", {}, tmp_path)
    traj = res.trajectory
    from emgpost.export.program import sample_constraints

    m = sample_constraints(traj).all_margins(traj.spline(traj.u))
    inner = np.isfinite(m)
    assert np.all(m[inner] >= pipeline.PROGRAM_SHARE * traj.tolerance.rho[inner] - 2e-6)
    assert res.manifest["programs"]["fit_tolerance_scale"] == pytest.approx(1 - pipeline.PROGRAM_SHARE)


def test_without_a_share_the_certificate_still_decides(tmp_path: Path) -> None:
    """β = 0: the programs get only the spline's own slack; the written file is still checked, and kept only if it holds."""
    opts = pipeline.JobOptions(exporters=("rapid", "urscript"), program_share=0.0, constraints="ball")
    try:
        res = pipeline.run(
            pipeline.Job(input=EXAMPLE, out=tmp_path / "o", options=opts), HOST, progress=lambda _m: None
        )
    except ExportError as exc:  # a clear refusal, nothing left behind
        assert "leaves the demonstration's tolerance" in str(exc) and not (tmp_path / "o").exists()
        return
    for name in ("rapid", "urscript"):
        assert res.manifest["programs"]["certificates"][name]["passed"]
    check_path(res.trajectory, rebuild("rapid", {}, tmp_path / "o"))


def test_a_violating_program_is_refused_and_leaves_nothing(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """If the printed program left a sample's tolerance, the exporter raises and removes its files."""
    import emgpost_robots.rapid as rapid

    real = rapid.robtarget

    def shifted(p_mm: np.ndarray, q: np.ndarray) -> str:  # what a unit bug would do: 4 cm off in y
        return real(p_mm + np.array([0.0, 40.0, 0.0]), q)

    monkeypatch.setattr(rapid, "robtarget", shifted)
    opts = pipeline.JobOptions(exporters=("rapid",))
    with pytest.raises(
        ExportError,
        match=r"rapid: the program as written leaves the demonstration's tolerance .* outside its tolerance",
    ):
        pipeline.run(pipeline.Job(input=EXAMPLE, out=tmp_path / "o", options=opts), HOST, progress=lambda _m: None)
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("program", ["krl", "rapid", "urscript"])
def test_a_point_budget_too_small_is_refused(program: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from emgpost.app import cli

    code = cli.main(
        [
            "run",
            str(EXAMPLE),
            "-o",
            str(tmp_path / "o"),
            "-q",
            "-e",
            program,
            "--export-option",
            f"{program}.max_points=4",
        ]
    )
    err = capsys.readouterr().err
    assert code == 2 and "Traceback" not in err and not (tmp_path / "o").exists()
    m = re.search(r"needs (\d+) points, more than the budget max_points = 4", err)
    assert m and int(m.group(1)) > 4 and "raise max_points" in err
    # the budget it asked for is enough
    assert (
        cli.main(
            [
                "run",
                str(EXAMPLE),
                "-o",
                str(tmp_path / "p"),
                "-q",
                "-e",
                program,
                "--export-option",
                f"{program}.max_points={m.group(1)}",
            ]
        )
        == 0
    )


def test_program_header_states_the_tolerance_meaning(tmp_path: Path) -> None:
    res = run_case("bundled", "rapid", {}, tmp_path)
    head = [ln for ln in next((tmp_path / "out").glob("*.mod")).read_text().splitlines() if ln.strip().startswith("!")]
    text = "\n".join(head)
    assert "straight-line deviation <= sqrt(eps^2+delta^2) = 1.414 rho" in text  # the default cylinder's bound
    assert (
        f"largest straight-line deviation allowed {res.manifest['tolerance']['straight_line_bound_max_m'] * 1e3:.3f} mm"
        in text
    )
    assert "program share: the fit kept 90 % of each tolerance" in text
    assert all(" " <= ch <= "~" for ch in text.replace("\n", ""))  # printable ASCII only


def test_long_exports_report_their_stages(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from emgpost.export import program

    monkeypatch.setattr(program, "LONG", 1000)  # the bundled example's 2000 samples count as long here
    lines: list[str] = []
    opts = pipeline.JobOptions(exporters=("rapid",))
    pipeline.run(pipeline.Job(input=EXAMPLE, out=tmp_path / "o", options=opts), HOST, progress=lines.append)
    stages = [ln for ln in lines if ln.startswith("rapid: ")]
    assert stages[0] == "rapid: choosing blended-lines via points for 2000 samples"
    assert any(re.fullmatch(r"rapid: \d+ via points", ln) for ln in stages)
    assert stages[-1].startswith("rapid: checking every demonstrated sample on the written program")
