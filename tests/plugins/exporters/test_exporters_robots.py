"""Robot programs (KRL, RAPID, URScript): parsed back and checked against the fitted spline.

Each program is read by a small parser written here for exactly the subset
emgpost writes (anything else is a failure), the controller path it describes
is rebuilt (straight segments plus an explicit corner blend of the programmed
radius, or the interpolating model for KRL SPL) and compared with the spline
in both directions. Units and angle conventions are checked on a demonstration
whose orientation is a known function of position, with C crossing ±180°.
"""

from __future__ import annotations

import ast
import importlib.util
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.interpolate import CubicSpline
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation, Slerp

import emgpost_robots
from emgpost.engine.verify import plain_margin
from emgpost.errors import ExportError, UsageError
from emgpost.export import files as robot_files
from emgpost.export import robot as export_robot
from emgpost.jobs import pipeline, plugins
from emgpost.spline import BSpline
from emgpost.testing.synth import experiment1_demo
from emgpost.trajectory import Trajectory
from emgpost.types import Demonstration, ToleranceProfile
from emgpost_robots import viapoints

from ...conftest import EXAMPLE

ALL = ("krl", "rapid", "urscript", "urscript-servoj")


def known_rotation(q: np.ndarray) -> Rotation:
    """Orientation as a function of position: A, B, C (ZYX, deg) linear in x, y, z; C crosses 180°."""
    abc = np.column_stack([300 * (q[:, 0] - 0.5), 150 * q[:, 1], 180 - 200 * (q[:, 2] - 0.3)])
    return Rotation.from_euler("ZYX", abc, degrees=True)


def host_with(*modules: object) -> plugins.Host:
    """The installed plugins plus ``modules``, unless an entry point already loads them (once pyproject lists them)."""
    loaded = {p.module for p in plugins.load(environ={}).registry.plugins.values() if p.status == "loaded"}
    return plugins.load(environ={}, modules=[m for m in modules if m.__name__ not in loaded])


@pytest.fixture(scope="module")
def rhost() -> plugins.Host:
    return host_with(emgpost_robots)


@pytest.fixture(scope="module")
def oriented_csv(tmp_path_factory: pytest.TempPathFactory) -> Path:
    demo = experiment1_demo(duration=8.0, rate=100.0, seed=5)
    quat = known_rotation(demo.q).as_quat()
    path = tmp_path_factory.mktemp("ori") / "oriented.csv"
    data = np.column_stack([demo.t, demo.q, quat, demo.sigma])
    with path.open("w") as fh:
        fh.write("# synthetic demo with a known orientation\nt,x,y,z,qx,qy,qz,qw,sigma\n")
        np.savetxt(fh, data, fmt="%.12f", delimiter=",")
    return path


def run(
    host: plugins.Host, path: Path, out: Path, exporters: tuple[str, ...], **export_options: dict
) -> pipeline.JobResult:
    opts = pipeline.JobOptions(exporters=exporters, export_options=export_options)
    return pipeline.run(pipeline.Job(input=path, out=out, options=opts), host, progress=lambda _m: None)


@pytest.fixture(scope="module")
def oriented(
    rhost: plugins.Host, oriented_csv: Path, tmp_path_factory: pytest.TempPathFactory
) -> tuple[pipeline.JobResult, Path]:
    out = tmp_path_factory.mktemp("prog") / "out"
    return run(rhost, oriented_csv, out, ALL), out


# ------------------------------------------------------------------ parsers (exactly the emitted subset)

NUM = r"-?\d+(?:\.\d+)?"
E6POS = re.compile(rf"^\{{X ({NUM}),Y ({NUM}),Z ({NUM}),A ({NUM}),B ({NUM}),C ({NUM})(?:,S ([0-7]),T (\d+))?\}}$")


def parse_krl(src: str, dat: str) -> dict:
    """Points [mm, deg], motions [(kind, point, cdis mm)], settings."""
    points: dict[str, np.ndarray] = {}
    config: dict[str, tuple[int, int]] = {}
    dat_lines = dat.split("\r\n")
    assert dat_lines[-1] == "" and dat_lines[:3] == ["&ACCESS RVP", "&REL 1", dat_lines[2]]
    name = re.fullmatch(r"DEFDAT (\w+) PUBLIC", dat_lines[2]).group(1)
    for line in dat_lines[3:-1]:
        if line.startswith("; ") or line == "ENDDAT":
            continue
        m = re.fullmatch(r"DECL E6POS (XP\d+)=(.*)", line)
        assert m, f"unexpected .dat line {line!r}"
        v = E6POS.match(m.group(2))
        assert v, f"bad E6POS {m.group(2)!r}"
        points[m.group(1)] = np.array([float(x) for x in v.groups()[:6]])
        if v.group(7) is not None:
            assert m.group(1) == "XP1" and int(v.group(8)) <= 63  # only the first point fixes a configuration
            config["status_turn"] = (int(v.group(7)), int(v.group(8)))
    assert dat_lines[-2] == "ENDDAT"
    lines = src.split("\r\n")
    assert lines[-1] == "" and lines[-2] == "END" and lines[2] == f"DEF {name}( )"
    motions: list[tuple[str, str, float]] = []
    settings: dict[str, str] = {}
    cdis, in_spline, header, blocks = None, False, [], []
    for line in lines[3:-2]:
        if line.startswith("; "):
            header.append(line[2:])
        elif line in (";FOLD INI", "BAS (#INITMOV,0 )", ";ENDFOLD (INI)"):
            pass
        elif line == "PTP $AXIS_ACT":  # the BCO move, first, and only when XP1 fixes no configuration
            assert not motions and "status_turn" not in config
            config["bco"] = (0, 0)
        elif m := re.fullmatch(r"\$(BASE|TOOL|VEL\.CP) = (.+)", line):
            settings[m.group(1)] = m.group(2)
        elif m := re.fullmatch(rf"\$APO\.CDIS = ({NUM})", line):
            cdis = float(m.group(1))
        elif m := re.fullmatch(r"(PTP|LIN|SPL) (XP\d+)( C_DIS)?", line):
            kind, pt, approx = m.groups()
            assert (kind == "SPL") == in_spline and pt in points
            motions.append((kind, pt, cdis if approx else 0.0))
            if kind == "SPL":
                blocks[-1].append(pt)
        elif line in ("SPLINE", "ENDSPLINE"):
            assert in_spline == (line == "ENDSPLINE"), "SPLINE blocks do not nest"
            in_spline = line == "SPLINE"
            if in_spline:
                blocks.append([])
        else:
            raise AssertionError(f"unexpected .src line {line!r}")
    assert not in_spline and all(blocks), "every SPLINE block is closed and has points"
    assert motions[0][0] == "PTP" and ("bco" in config) != ("status_turn" in config), (
        "a well-defined first configuration"
    )
    return {
        "points": points,
        "motions": motions,
        "settings": settings,
        "header": header,
        "name": name,
        "blocks": blocks,
        **config,
    }


def parse_rapid(mod: str) -> dict:
    """robtargets [mm, quaternion w x y z], zones [mm], motions."""
    lines = mod.split("\n")
    name = re.fullmatch(r"MODULE (\w+)", lines[0]).group(1)
    assert lines[-2:] == ["ENDMODULE", ""]
    targets, zones, motions, header, in_proc = {}, {"fine": 0.0}, [], [], False
    for line in lines[1:-2]:
        s = line.strip()
        if not s:
            continue
        if s.startswith("! "):
            header.append(s[2:])
        elif m := re.fullmatch(rf"CONST speeddata (\w+) := \[({NUM}),500,5000,1000\];", s):
            zones["_speed"] = float(m.group(2))
        elif m := re.fullmatch(
            rf"CONST zonedata (\w+) := \[FALSE,({NUM}),({NUM}),({NUM}),({NUM}),({NUM}),({NUM})\];", s
        ):
            vals = [float(x) for x in m.groups()[1:]]
            assert vals[1] >= vals[0] and vals[2] >= vals[0]  # orientation/external zones not smaller than pzone_tcp
            zones[m.group(1)] = vals[0]
        elif m := re.fullmatch(
            rf"CONST robtarget (\w+) := \[\[({NUM}),({NUM}),({NUM})\],\[({NUM}),({NUM}),({NUM}),({NUM})\],\[0,0,0,0\],\[(?:9E\+09,){{5}}9E\+09\]\];",
            s,
        ):
            assert "-0.000000" not in s
            targets[m.group(1)] = np.array([float(x) for x in m.groups()[1:]])
        elif m := re.fullmatch(r"PROC (\w+)\(\)", s):
            assert m.group(1) != "main"  # a cell has its own main: ours is a named routine
            in_proc = True
        elif s in ("ConfL \\Off;", "ConfL \\On;", "ENDPROC"):
            assert in_proc
        elif m := re.fullmatch(r"(MoveJ|MoveL) (\w+), (\w+), (\w+), (\w+)\\WObj:=(\w+);", s):
            assert in_proc and m.group(2) in targets and m.group(4) in zones
            motions.append(m.groups())
        else:
            raise AssertionError(f"unexpected RAPID line {line!r}")
    return {"name": name, "targets": targets, "zones": zones, "motions": motions, "header": header}


UR_SIGNATURES = {  # function: (positional arity, allowed keywords) from the URScript manual
    "movej": (1, {"a", "v", "t", "r"}),
    "movep": (1, {"a", "v", "r"}),
    "set_tcp": (1, set()),
    "get_inverse_kin": (1, {"qnear"}),
    "servoj": (1, {"a", "v", "t", "lookahead_time", "gain"}),
    "stopj": (1, set()),
    "get_actual_joint_positions": (0, set()),
    "pose_trans": (2, set()),
}


def _ur_value(node: ast.expr) -> object:
    if isinstance(node, ast.Subscript) and isinstance(node.value, ast.Name) and node.value.id == "p":
        vals = [ast.literal_eval(e) for e in node.slice.elts]
        assert len(vals) == 6, "a pose has 6 numbers"
        return ("pose", np.array(vals, dtype=float))
    if isinstance(node, ast.Call):
        return _ur_call(node)
    if isinstance(node, ast.Name):
        return ("var", node.id)
    return ast.literal_eval(node)


def _ur_call(node: ast.Call) -> tuple:
    name = node.func.id
    arity, kws = UR_SIGNATURES[name]
    assert len(node.args) == arity and {k.arg for k in node.keywords} <= kws, ast.unparse(node)
    return (name, [_ur_value(a) for a in node.args], {k.arg: _ur_value(k.value) for k in node.keywords})


def parse_urscript(text: str) -> dict:
    """Statements of a def … end program, each line a Python-parsable expression or assignment."""
    lines = text.split("\n")
    assert lines[-1] == ""
    name = re.fullmatch(r"def (\w+)\(\):", lines[0]).group(1)
    assert lines[-3:-1] == ["end", f"{name}()"]
    calls, header = [], []
    for line in lines[1:-3]:
        assert line.startswith("  "), line
        s = line[2:]
        if s.startswith("# "):
            header.append(s[2:])
            continue
        tree = ast.parse(s).body[0]
        if isinstance(tree, ast.Assign):
            calls.append(("assign", tree.targets[0].id, _ur_value(tree.value)))
        else:
            calls.append(_ur_call(tree.value))
    return {"name": name, "calls": calls, "header": header}


# ------------------------------------------------------------------ path checks


def seg_dist(p: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Exact distance from each point to a polyline, chunked."""
    a, b = poly[:-1], poly[1:]
    ab = b - a
    L2 = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-300)
    out = np.empty(len(p))
    for i in range(0, len(p), 256):
        q = p[i : i + 256]
        s = np.clip(np.einsum("kij,ij->ki", q[:, None] - a[None], ab) / L2, 0, 1)
        out[i : i + 256] = np.linalg.norm(q[:, None] - (a[None] + s[..., None] * ab[None]), axis=2).min(axis=1)
    return out


def blended_path(pts: np.ndarray, r: np.ndarray, shape: str) -> np.ndarray:
    """Polyline of straight segments and corner blends of radius r (parabolic or circular), densified."""
    out = [pts[0]]
    for i in range(1, len(pts) - 1):
        a, b = pts[i - 1] - pts[i], pts[i + 1] - pts[i]
        la, lb = np.linalg.norm(a), np.linalg.norm(b)
        if r[i] <= 0 or la == 0 or lb == 0:
            out.append(pts[i])
            continue
        assert r[i] <= 0.5 * min(la, lb) + 1e-9, "blends must not overlap"
        a, b = a / la, b / lb
        E, X = pts[i] + r[i] * a, pts[i] + r[i] * b
        s = np.linspace(0, 1, 65)[:, None]
        half = 0.5 * np.arccos(np.clip(a @ b, -1, 1))
        if shape == "circular" and 1e-6 < half < np.pi / 2 - 1e-6:
            c = pts[i] + (a + b) / np.linalg.norm(a + b) * r[i] / np.cos(half)
            u0, u1 = E - c, X - c
            ang = np.arccos(np.clip(u0 @ u1 / (u0 @ u0), -1, 1))
            arc = (np.sin((1 - s) * ang) * u0 + np.sin(s * ang) * u1) / np.sin(ang)
            out.extend(c + arc)
        else:
            out.extend((1 - s) ** 2 * E + 2 * s * (1 - s) * pts[i] + s**2 * X)  # parabolic blend
    out.append(pts[-1])
    return densify(np.array(out))


def densify(poly: np.ndarray, step: float = 5e-4) -> np.ndarray:
    res = [poly[:1]]
    for a, b in zip(poly[:-1], poly[1:], strict=True):
        k = max(1, int(np.ceil(np.linalg.norm(b - a) / step)))
        res.append(a + (b - a) * (np.arange(1, k + 1) / k)[:, None])
    return np.concatenate(res)


def check_path(traj: Trajectory, path: np.ndarray, k: int = 64) -> float:
    """Every demonstrated sample has a point of the rebuilt path inside its own constraint; returns the worst best margin.

    The constraint is the job's exact rows (``traj.constraints``, against the
    demonstrated q_j), evaluated plainly with ``emgpost.engine.verify.plain_margin``
    at the ``k`` path points nearest to each sample.
    """
    q = np.asarray(traj.demo.q)
    assert traj.constraints, "the trajectory carries the job's rows"
    k = min(k, len(path))
    _, nn = cKDTree(path).query(q, k=k)
    best = np.full(len(q), -np.inf)
    for c in range(k):
        e = path[nn[:, c]] - q
        m = np.full(len(q), np.inf)
        for blk in traj.constraints:
            m[blk.samples] = np.minimum(m[blk.samples], plain_margin(blk, e))
        best = np.maximum(best, m)
    j = int(np.argmin(best))
    assert best[j] >= 0, (
        f"demonstrated sample {j} (t = {traj.demo.t[j]:.3f} s) is {-best[j] * 1e3:.4f} mm outside its tolerance"
    )
    return float(best[np.isfinite(best)].min())


def via_samples(traj: Trajectory, pts_m: np.ndarray) -> np.ndarray:
    """Demonstration sample index of each programmed point (the via points are spline samples)."""
    spline = traj.spline(traj.u)
    d = np.linalg.norm(pts_m[:, None] - spline[None], axis=2)
    assert np.all(d.min(axis=1) < 1.5e-6), "every via point is a spline sample printed to 1 µm"
    return np.argmin(d, axis=1)


def rot_error_deg(a: Rotation, b: Rotation) -> np.ndarray:
    return np.degrees((a.inv() * b).magnitude())


def expected_rotation(traj: Trajectory, idx: np.ndarray) -> Rotation:
    """What the programs must say at via samples ``idx``: the fitted orientation if there is one, else the taught one."""
    if getattr(traj, "orientation", None) is not None:
        from emgpost.orientation import quaternion_from_local

        return Rotation.from_quat(quaternion_from_local(traj.q_ref, traj.orientation(traj.u[idx])))
    return Rotation.from_quat(traj.demo.quat[idx])


def check_orientation(traj: Trajectory, idx: np.ndarray, rot: Rotation) -> None:
    """Exactly the expected rotation (to print precision), and close to the known ground truth."""
    assert rot_error_deg(rot, expected_rotation(traj, idx)).max() < 0.005  # conventions: any mix-up is degrees off
    # the fit keeps each of roll, pitch and yaw within the tolerance: the rotation angle is within √3 times it
    slack = (
        np.sqrt(3) * np.degrees(np.asarray(traj.orientation_tolerance)[idx])
        if getattr(traj, "orientation_tolerance", None) is not None
        else 0
    )
    assert np.all(rot_error_deg(rot, known_rotation(traj.demo.q[idx])) <= slack + 0.05)


# ------------------------------------------------------------------ tests


def test_viapoint_reduction_keeps_every_demonstrated_sample(oriented: tuple) -> None:
    traj = oriented[0].trajectory
    vp = viapoints.reduce(traj)
    assert 2 < vp.kept < traj.demo.n / 10
    assert vp.check.passed and vp.check.worst >= traj.safety  # the fit's safety margin, against q_j itself
    assert (
        np.all(vp.blend <= traj.tolerance.rho[vp.index]) and vp.blend[0] == vp.blend[-1] == 0
    )  # never looser than asked
    stops = viapoints.reduce(traj, blend_cap=0.0)
    assert np.all(stops.blend == 0) and stops.check.passed
    spl = viapoints.reduce(traj, model="interpolating")
    assert spl.check.passed and not spl.notes
    rep = vp.report()
    assert rep["kept"] == vp.kept and rep["samples"] == traj.demo.n
    opts = export_robot.program_options(traj, {}, "test")
    with_ori = export_robot.via_points(traj, opts, "linear")
    # orientation fitted: the controller's slerp along each chord keeps the demonstrated orientation's box too
    assert with_ori.check.worst_orientation is not None and with_ori.check.worst_orientation >= 0
    assert with_ori.kept >= vp.kept


def test_krl_spline_parses_and_stays_in_tolerance(oriented: tuple) -> None:
    res, out = oriented
    traj = res.trajectory
    prog = parse_krl((out / "oriented.src").read_bytes().decode(), (out / "oriented.dat").read_bytes().decode())
    kinds = [m[0] for m in prog["motions"]]
    assert kinds[0] == "PTP" and set(kinds[1:]) == {"SPL"}
    assert prog["settings"] == {"BASE": "$NULLFRAME", "TOOL": "TOOL_DATA[1]", "VEL.CP": "0.1000"}
    pts = np.array([prog["points"][m[1]] for m in prog["motions"]])
    assert any("emgpost" in h for h in prog["header"]) and any("oriented.csv" in h for h in prog["header"])
    assert any(h.startswith("units: positions mm, A B C degrees") for h in prog["header"])
    xyz = pts[:, :3] / 1e3  # mm -> m
    idx = via_samples(traj, xyz)
    # the interpolating model: per SPLINE block, a chord-length cubic from where the robot is through the block's points
    curves, start = [], prog["motions"][0][1]
    for block in prog["blocks"]:
        bp = np.array([prog["points"][n][:3] for n in (start, *block)]) / 1e3
        chord = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(bp, axis=0), axis=1))])
        if len(bp) > 2:
            curves.append(CubicSpline(chord, bp, bc_type="natural")(np.linspace(0, chord[-1], 40 * len(bp))))
        else:
            curves.append(bp)
        start = block[-1]
    check_path(traj, densify(np.concatenate(curves)))
    assert len(prog["blocks"]) >= 2  # the welding points' down-and-up reversals end blocks
    # A, B, C: R = Rz(A) Ry(B) Rx(C), degrees; equal to the taught orientation at the via point's sample
    check_orientation(traj, idx, Rotation.from_euler("ZYX", pts[:, 3:], degrees=True))
    assert np.abs(pts[:, 5]).max() > 170 and np.any(pts[:, 5] < 0)  # C really crosses ±180°


def test_krl_lin_cdis_from_tolerance(rhost: plugins.Host, oriented_csv: Path, tmp_path: Path) -> None:
    res = run(
        rhost, oriented_csv, tmp_path / "o", ("krl",), krl={"motion": "lin", "name": "linprog", "tool": 3, "base": 2}
    )
    traj = res.trajectory
    prog = parse_krl(
        (tmp_path / "o" / "linprog.src").read_bytes().decode(), (tmp_path / "o" / "linprog.dat").read_bytes().decode()
    )
    assert prog["settings"]["TOOL"] == "TOOL_DATA[3]" and prog["settings"]["BASE"] == "BASE_DATA[2]"
    kinds = [m[0] for m in prog["motions"]]
    assert kinds[0] == "PTP" and set(kinds[1:]) == {"LIN"} and prog["motions"][-1][2] == 0.0
    xyz = np.array([prog["points"][m[1]][:3] for m in prog["motions"]]) / 1e3
    r = np.array([m[2] for m in prog["motions"]]) / 1e3
    idx = via_samples(traj, xyz)
    assert np.all(r <= traj.tolerance.rho[idx])  # C_DIS never exceeds the operator's tolerance
    assert r.max() > 0.002
    check_path(traj, blended_path(xyz, r, "parabolic"))


def test_rapid_parses_and_stays_in_tolerance(oriented: tuple) -> None:
    res, out = oriented
    traj = res.trajectory
    prog = parse_rapid((out / "oriented.mod").read_text())
    mv = prog["motions"]
    assert mv[0][0] == "MoveJ" and {m[0] for m in mv[1:]} == {"MoveL"} and mv[-1][3] == "fine"
    assert {m[4] for m in mv} == {"tool0"} and {m[5] for m in mv} == {"wobj0"}
    assert prog["zones"]["_speed"] == 100.0  # mm/s
    tg = np.array([prog["targets"][m[1]] for m in mv])
    xyz = tg[:, :3] / 1e3
    assert np.allclose(np.linalg.norm(tg[:, 3:], axis=1), 1, atol=2e-6)
    r = np.array([0.0] + [prog["zones"][m[3]] for m in mv[1:]]) / 1e3
    idx = via_samples(traj, xyz)
    assert np.all(r <= traj.tolerance.rho[idx])
    check_path(traj, blended_path(xyz, r, "parabolic"))
    quat_wxyz = tg[:, 3:]
    rot = Rotation.from_quat(quat_wxyz[:, [1, 2, 3, 0]])  # RAPID is scalar-first
    check_orientation(traj, idx, rot)
    if getattr(traj, "orientation", None) is not None:
        # the controller slerps orientation along each segment: within the orientation tolerance of the fit
        spline = traj.spline(traj.u)
        fitted = expected_rotation(traj, np.arange(traj.demo.n))
        tol = np.degrees(traj.orientation_tolerance)
        for (a, qa), (b, qb) in zip(
            zip(idx[:-1], rot[:-1], strict=True), zip(idx[1:], rot[1:], strict=True), strict=True
        ):
            ab = spline[b] - spline[a]
            s = np.clip((spline[a : b + 1] - spline[a]) @ ab / max(ab @ ab, 1e-300), 0, 1)
            interp = Slerp([0, 1], Rotation.concatenate([qa, qb]))(s)
            assert np.all(rot_error_deg(interp, fitted[a : b + 1]) <= tol[a : b + 1] + 1e-3)
    assert any(h.startswith("units: positions mm, orientation quaternion [w, x, y, z]") for h in prog["header"])


def test_urscript_movep_parses_and_stays_in_tolerance(oriented: tuple) -> None:
    res, out = oriented
    traj = res.trajectory
    prog = parse_urscript((out / "oriented.script").read_text())
    calls = prog["calls"]
    assert calls[0][0] == "movej" and calls[0][1][0][0] == "get_inverse_kin"
    moves = [calls[0][1][0][1][0][1]] + [c[1][0][1] for c in calls[1:] if c[0] == "movep"]
    radii = np.array([0.0] + [c[2]["r"] for c in calls[1:]])
    assert radii[-1] == 0 and all(c[2]["v"] == 0.1 and c[2]["a"] == 0.5 for c in calls[1:])
    poses = np.array(moves)
    xyz = poses[:, :3]  # metres
    idx = via_samples(traj, xyz)
    assert np.all(radii <= traj.tolerance.rho[idx])
    lengths = np.linalg.norm(np.diff(xyz, axis=0), axis=1)
    # no overlapping blends, on the segments as printed
    assert np.all(radii[1:-1] <= 0.45 * np.minimum(lengths[:-1], lengths[1:]) + 1e-12)
    check_path(traj, blended_path(xyz, radii, "circular"))
    check_orientation(traj, idx, Rotation.from_rotvec(poses[:, 3:]))
    assert np.all(np.linalg.norm(np.diff(poses[:, 3:], axis=0), axis=1) < np.pi)  # continuous rotation vectors


def test_urscript_servoj_streams_the_spline_at_500_hz(oriented: tuple) -> None:
    res, out = oriented
    traj = res.trajectory
    prog = parse_urscript((out / "oriented_servoj.script").read_text())
    calls = prog["calls"]
    ik = [c[2][1][0][1] for c in calls if c[0] == "assign" and c[2][0] == "get_inverse_kin"]
    servo = [c for c in calls if c[0] == "servoj"]
    assert len(ik) == len(servo) == len(traj.times(500.0))
    assert all(c[2] == {"t": 0.002, "lookahead_time": 0.1, "gain": 300} for c in servo)
    poses = np.array(ik)
    np.testing.assert_allclose(poses[:, :3], traj.position(traj.times(500.0)), atol=6e-7)
    assert calls[-1][0] == "stopj"


def test_position_only_demo_gets_a_constant_tool_down_orientation(rhost: plugins.Host, tmp_path: Path) -> None:
    run(rhost, EXAMPLE, tmp_path / "o", ("krl", "rapid", "urscript"))
    krl = parse_krl(
        (tmp_path / "o" / "demo_small.src").read_bytes().decode(),
        (tmp_path / "o" / "demo_small.dat").read_bytes().decode(),
    )
    abc = np.array(list(krl["points"].values()))[:, 3:]
    assert np.all(abc == [0, 0, 180])
    assert any("NOT TAUGHT" in h for h in krl["header"])
    rapid = parse_rapid((tmp_path / "o" / "demo_small.mod").read_text())
    assert all(np.array_equal(t[3:], [0, 1, 0, 0]) for t in rapid["targets"].values())
    assert any("NOT TAUGHT" in h for h in rapid["header"])
    ur = parse_urscript((tmp_path / "o" / "demo_small.script").read_text())
    assert any("NOT TAUGHT" in h for h in ur["header"])


def test_no_approximation_means_exact_stops(rhost: plugins.Host, tmp_path: Path) -> None:
    run(rhost, EXAMPLE, tmp_path / "o", ("rapid", "urscript"), **{"*": {"approximation": "none", "speed": 0.05}})
    rapid = parse_rapid((tmp_path / "o" / "demo_small.mod").read_text())
    assert {m[3] for m in rapid["motions"]} == {"fine"} and rapid["zones"]["_speed"] == 50.0
    ur = parse_urscript((tmp_path / "o" / "demo_small.script").read_text())
    assert all(c[2]["r"] == 0 for c in ur["calls"] if c[0] == "movep")


# ------------------------------------------------------------------ bad input


def joint_trajectory(n_axes: int = 6) -> Trajectory:
    t = np.linspace(0.0, 2.0, 201)
    coef = np.column_stack([0.3 * np.sin(np.linspace(0, 2, 12) + k) for k in range(n_axes)])
    spline = BSpline.uniform(coef)
    q = spline(t / 2.0) + 0.002 * np.sin(40 * t)[:, None]  # the demonstration within 2 mrad of the path
    demo = Demonstration(t=t, q=q, axes=tuple(f"joint{k + 1}" for k in range(n_axes)), kind="joint")
    return Trajectory(
        spline=spline,
        t0=0.0,
        t1=2.0,
        axes=demo.axes,
        units="rad",
        kind="joint",
        demo=demo,
        tolerance=ToleranceProfile(rho=np.full(len(t), 0.01)),
        u=t / 2.0,
        info={"source": "joints.csv", "emgpost_version": "test", "job": "joints"},
    )


@pytest.mark.parametrize("name", ["krl", "rapid", "urscript"])
def test_joint_demo_to_cartesian_language_is_refused(name: str, tmp_path: Path) -> None:
    exp = {e.name: e for e in (emgpost_robots.Krl(), emgpost_robots.Rapid(), emgpost_robots.UrScript())}[name]
    with pytest.raises(UsageError, match="Cartesian tool poses.*joint demonstration"):
        exp.export(joint_trajectory(), tmp_path, {})
    assert not list(tmp_path.iterdir())


def test_servoj_takes_a_six_axis_joint_demo(tmp_path: Path) -> None:
    traj = joint_trajectory()
    path, cert = emgpost_robots.UrServoj().export(traj, tmp_path, {"servo_rate": 125})
    assert cert.name == "joints.urscript-servoj.certificate.json"
    calls = parse_urscript(path.read_text())["calls"]
    q = np.array([c[1][0] for c in calls if c[0] == "servoj"])
    np.testing.assert_allclose(q, traj.position(traj.times(125.0)), atol=6e-7)
    with pytest.raises(UsageError, match="6 joints"):
        emgpost_robots.UrServoj().export(joint_trajectory(7), tmp_path, {})


def test_orientation_required_for_a_position_only_demo(rhost: plugins.Host, tmp_path: Path) -> None:
    with pytest.raises(UsageError, match="orientation=demo.*positions only"):
        run(rhost, EXAMPLE, tmp_path / "o", ("krl",), krl={"orientation": "demo"})
    assert not (tmp_path / "o").exists() and not list(tmp_path.glob(".*"))


@pytest.mark.parametrize(
    ("options", "match"),
    [
        # refused before the read by their declarations
        ({"servo_rate": 0}, r"option servo_rate=0: must be a number in \[125, 500\]"),
        ({"servo_rate": 1000}, r"option servo_rate=1000: must be a number in \[125, 500\]"),
        ({"speed": 0}, r"option speed=0: must be demo or a number in \(0, 2\]"),
        ({"approximation": -1}, "option approximation=-1: must be tolerance|none or a number"),
        ({"orientation": [0, 0, 0, 2]}, r"option orientation=\[0, 0, 0, 2\]: must be auto\|demo\|down or 4 values"),
        ({"name": "9lives"}, 'option name="9lives": must be an identifier of at most 40 characters'),
        # what no schema states, at export: a quaternion of norm 1
        ({"orientation": [0, 0, 0, 0.5]}, "norm 1"),
    ],
)
def test_bad_options(rhost: plugins.Host, tmp_path: Path, options: dict, match: str) -> None:
    with pytest.raises(UsageError, match=match):
        run(rhost, EXAMPLE, tmp_path / "o", ("urscript-servoj",), **{"urscript-servoj": options})
    assert not (tmp_path / "o").exists()


def test_unwritable_or_missing_output(oriented: tuple, tmp_path: Path) -> None:
    traj = oriented[0].trajectory
    with pytest.raises(ExportError, match="does not exist"):
        emgpost_robots.Rapid().export(traj, tmp_path / "missing", {})
    (tmp_path / "file").write_text("x")
    with pytest.raises(ExportError, match="not a directory"):
        emgpost_robots.Krl().export(traj, tmp_path / "file", {})


def test_pipeline_unwritable_out_is_a_clear_error(rhost: plugins.Host, tmp_path: Path) -> None:
    (tmp_path / "file").write_text("x")
    from emgpost.errors import EmgpostError

    with pytest.raises(EmgpostError, match=r"cannot write the output directory .*file/out.*choose another --out"):
        run(rhost, EXAMPLE, tmp_path / "file" / "out", ("krl",))


def test_name_clash_is_an_error_and_nothing_is_overwritten(oriented: tuple, tmp_path: Path) -> None:
    traj = oriented[0].trajectory
    first = emgpost_robots.Krl().export(traj, tmp_path, {"name": "same"})
    before = {p: p.read_bytes() for p in first}
    with pytest.raises(ExportError, match="same.src, same.dat already exists"):
        emgpost_robots.Krl().export(traj, tmp_path, {"name": "same", "motion": "lin"})
    assert {p: p.read_bytes() for p in first} == before and sorted(p.name for p in tmp_path.iterdir()) == [
        "same.dat",
        "same.krl.certificate.json",
        "same.src",
    ]


def test_pipeline_name_clash_leaves_nothing(rhost: plugins.Host, tmp_path: Path) -> None:
    with pytest.raises(ExportError, match="already exists"):
        run(rhost, EXAMPLE, tmp_path / "o", ("krl", "krl"))
    assert not (tmp_path / "o").exists() and not list(tmp_path.glob(".*"))


def test_failure_on_the_second_file_removes_the_first(
    oriented: tuple, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    real = robot_files.atomic.write_text
    calls = []

    def flaky(path: Path, text: str) -> Path:
        calls.append(path)
        if len(calls) == 2:
            raise OSError(28, "No space left on device")
        return real(path, text)

    monkeypatch.setattr(robot_files.atomic, "write_text", flaky)
    with pytest.raises(ExportError, match="No space left"):
        emgpost_robots.Krl().export(oriented[0].trajectory, tmp_path, {})
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------------------------ the acceptance command

DONE_WHEN = ("krl", "rapid", "urscript", "fmu2", "fmu3", "ros2-mcap")


@pytest.mark.skipif(
    not set(DONE_WHEN) <= set(plugins.load(environ={}).registry.exporters),
    reason="the exporter plugins are not entry points yet (pyproject.toml [project.entry-points.emgpost])",
)
def test_cli_run_exports_everything_for_the_bundled_example(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """`emgpost run DEMO --export krl,rapid,urscript,fmu2,fmu3,ros2-mcap`, names listed by `emgpost backends`."""
    import json

    from emgpost.app import cli

    assert cli.main(["backends", "--json"]) == 0
    listed = {it["name"] for it in json.loads(capsys.readouterr().out)["backends"] if it["kind"] == "exporter"}
    assert set(DONE_WHEN) <= listed
    out = tmp_path / "o"
    assert cli.main(["run", str(EXAMPLE), "--out", str(out), "--export", ",".join(DONE_WHEN), "--quiet"]) == 0
    names = {str(p.relative_to(out)) for p in out.rglob("*") if p.is_file()}
    assert {
        "demo_small.src",
        "demo_small.dat",
        "demo_small.mod",
        "demo_small.script",
        "demo_small_fmi2.fmu",
        "demo_small_fmi3.fmu",
        "demo_small_ros2_mcap/metadata.yaml",
        "demo_small_ros2_mcap/demo_small_ros2_mcap.mcap",
        "manifest.json",
    } <= names


# ------------------------------------------------------------------ third-party checkers (optional test tools)


KRLLINT = shutil.which("krllint", path=os.pathsep.join([str(Path(sys.executable).parent), os.environ.get("PATH", "")]))


@pytest.mark.skipif(KRLLINT is None, reason="krllint not installed (pip install krllint)")
def test_krllint_finds_nothing(oriented: tuple, rhost: plugins.Host, oriented_csv: Path, tmp_path: Path) -> None:
    """krllint (KRL style: keyword case, indentation, whitespace) on both motion styles."""
    run(rhost, oriented_csv, tmp_path / "lin", ("krl",), krl={"motion": "lin"})
    run(rhost, oriented_csv, tmp_path / "st", ("krl",), krl={"status": 6, "turn": 27})
    run(rhost, oriented_csv, tmp_path / "demo", ("krl",), krl={"motion": "lin", "speed": "demo"})
    files = [
        oriented[1] / "oriented.src",
        oriented[1] / "oriented.dat",
        tmp_path / "lin" / "oriented.src",
        tmp_path / "st" / "oriented.src",
        tmp_path / "st" / "oriented.dat",
        tmp_path / "demo" / "oriented.src",
    ]
    res = subprocess.run([str(KRLLINT), *map(str, files)], capture_output=True, text=True, check=False)
    # krllint exits 0 even with findings: read its summary
    for what in ("violated conventions", "possible refactorings", "found warnings", "found errors", "fatal errors"):
        counts = re.findall(rf"(\d+) {what}", res.stdout)
        assert counts and set(counts) == {"0"}, res.stdout


def test_rapidchecker_accepts_the_module(
    oriented: tuple, rhost: plugins.Host, oriented_csv: Path, tmp_path: Path
) -> None:
    """rapidchecker (a pyparsing RAPID grammar; AGPL, so only run as a CLI here)."""
    if importlib.util.find_spec("rapidchecker") is None:
        pytest.skip("rapidchecker not installed (pip install rapidchecker)")
    (tmp_path / "rapidchecker.toml").write_text("indentation_size = 4\n")  # read from the working directory
    shutil.copy(oriented[1] / "oriented.mod", tmp_path / "oriented.mod")
    res = subprocess.run(
        [sys.executable, "-m", "rapidchecker", "oriented.mod"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        check=False,
    )
    assert res.returncode == 0, res.stdout + res.stderr
    run(rhost, oriented_csv, tmp_path / "demo", ("rapid",), rapid={"speed": "demo", "proc": "Weld1"})
    shutil.copy(tmp_path / "demo" / "oriented.mod", tmp_path / "speeds.mod")
    res = subprocess.run(
        [sys.executable, "-m", "rapidchecker", "speeds.mod"], cwd=tmp_path, capture_output=True, text=True, check=False
    )
    assert res.returncode == 0, res.stdout + res.stderr
    assert "    PROC orientedPath()" in (tmp_path / "oriented.mod").read_text().splitlines()  # a named routine, no main
    broken = (tmp_path / "oriented.mod").read_text().replace("MoveL pEmg3, vEmg", "MoveL pEmg3 vEmg")
    (tmp_path / "broken.mod").write_text(broken)
    res = subprocess.run(
        [sys.executable, "-m", "rapidchecker", "broken.mod"], cwd=tmp_path, capture_output=True, text=True, check=False
    )
    assert res.returncode == 1 and "Expected ';'" in res.stdout  # the checker really checks


# ------------------------------------------------------------------ programs that drop into a cell


def test_krl_first_move_is_a_well_defined_configuration(
    rhost: plugins.Host, oriented_csv: Path, tmp_path: Path
) -> None:
    """Without S/T: a BCO move to where the robot stands, then PTP XP1; with status/turn: XP1 carries them."""
    plain = run(rhost, oriented_csv, tmp_path / "a", ("krl",))
    src, dat = ((tmp_path / "a" / f"oriented.{e}").read_bytes().decode() for e in ("src", "dat"))
    prog = parse_krl(src, dat)
    assert "bco" in prog and "status_turn" not in prog and src.index("PTP $AXIS_ACT") < src.index("PTP XP1")
    assert any(h.startswith("first move: BCO run") for h in prog["header"])
    run(rhost, oriented_csv, tmp_path / "b", ("krl",), krl={"status": 6, "turn": 27})
    src, dat = ((tmp_path / "b" / f"oriented.{e}").read_bytes().decode() for e in ("src", "dat"))
    st = parse_krl(src, dat)
    assert st["status_turn"] == (6, 27) and "bco" not in st and "PTP $AXIS_ACT" not in src
    assert (
        ",S 6,T 27}"
        in dat.split("\r\n")[next(i for i, ln in enumerate(dat.split("\r\n")) if ln.startswith("DECL E6POS XP1="))]
    )
    np.testing.assert_array_equal(np.array(list(st["points"].values())), np.array(list(prog["points"].values())))
    assert plain.manifest["programs"]["certificates"]["krl"]["passed"]
    for bad, why in (
        ({"status": 6}, "together"),
        ({"status": 8, "turn": 1}, "0..7"),
        ({"status": 1, "turn": 64}, "0..63"),
    ):
        with pytest.raises(UsageError, match=why):
            run(rhost, oriented_csv, tmp_path / "c", ("krl",), krl=bad)


def test_rapid_routine_is_named_and_never_main(rhost: plugins.Host, oriented_csv: Path, tmp_path: Path) -> None:
    run(rhost, oriented_csv, tmp_path / "a", ("rapid",), rapid={"proc": "Weld1"})
    mod = (tmp_path / "a" / "oriented.mod").read_text()
    assert "    PROC Weld1()" in mod.splitlines() and "main" not in mod.replace("cell's own main", "").replace(
        "no main", ""
    )
    assert parse_rapid(mod)["motions"]
    for bad in ("oriented", "pEmg3", "vEmg", "tool0", "1abc", "PROC"):
        with pytest.raises(UsageError, match="proc"):
            run(rhost, oriented_csv, tmp_path / "b", ("rapid",), rapid={"proc": bad})


def test_speed_demo_follows_the_demonstration_segment_by_segment(
    rhost: plugins.Host, oriented_csv: Path, tmp_path: Path
) -> None:
    """speed=demo: each segment at chord / demonstrated time between its via samples (clipped to the limits), the same
    path (and certificate) as constant speed; KRL SPLINE refuses it."""
    from emgpost.export.robot import MAX_SPEED, MIN_SPEED

    res = run(
        rhost,
        oriented_csv,
        tmp_path / "d",
        ("urscript", "rapid", "krl"),
        **{"*": {"speed": "demo"}, "krl": {"motion": "lin"}},
    )
    traj = res.trajectory
    for exporter in ("urscript", "rapid", "krl"):
        assert res.manifest["programs"]["certificates"][exporter]["passed"]
    const = run(rhost, oriented_csv, tmp_path / "c", ("urscript",))
    # URScript: v of each movep
    prog = parse_urscript((tmp_path / "d" / "oriented.script").read_text())
    moves = [c for c in prog["calls"][1:] if c[0] == "movep"]
    xyz = np.array([prog["calls"][0][1][0][1][0][1]] + [c[1][0][1] for c in moves])[:, :3]
    idx = via_samples(traj, xyz)
    want = np.clip(np.linalg.norm(np.diff(xyz, axis=0), axis=1) / np.diff(traj.demo.t[idx]), MIN_SPEED, MAX_SPEED)
    got = np.array([c[2]["v"] for c in moves])
    np.testing.assert_allclose(got, want, atol=6e-5)  # printed to 0.1 mm/s
    assert np.ptp(got) > 0.02  # the operator slowed down and sped up
    same = parse_urscript((tmp_path / "c" / "oriented.script").read_text())
    # the same poses: only the timing differs
    assert repr([c[1] for c in same["calls"]]) == repr([c[1] for c in prog["calls"]])
    assert {c[2]["v"] for c in same["calls"][1:]} == {0.1} and const.manifest["programs"]["certificates"]["urscript"][
        "passed"
    ]
    # RAPID: one speeddata per distinct speed, each MoveL names its segment's
    rap = parse_rapid((tmp_path / "d" / "oriented.mod").read_text())
    speeds = dict(
        re.findall(
            r"CONST speeddata (vEmg\d+) := \[(\d+),500,5000,1000\];", (tmp_path / "d" / "oriented.mod").read_text()
        )
    )
    moved = [m for m in rap["motions"] if m[0] == "MoveL"]
    mm_s = np.array([float(speeds[m[2]]) for m in moved])
    np.testing.assert_allclose(mm_s, np.maximum(1, np.round(want * 1e3)), atol=0)
    # KRL LIN: a $VEL.CP before every LIN
    src = (tmp_path / "d" / "oriented.src").read_bytes().decode().split("\r\n")
    vel, current = [], None
    for ln in src:
        if ln.startswith("$VEL.CP = "):
            current = float(ln.split(" = ")[1])
        elif ln.startswith("LIN "):
            vel.append(current)
            current = None  # each LIN has its own
    assert len(vel) == len(moves) and np.allclose(vel, want, atol=6e-5)
    with pytest.raises(UsageError, match="speed=demo needs motion=lin"):
        run(rhost, oriented_csv, tmp_path / "s", ("krl",), krl={"speed": "demo"})


def test_urscript_feature_frame(rhost: plugins.Host, oriented_csv: Path, tmp_path: Path) -> None:
    """option feature: the poses stay in the demonstration's frame, each placed by pose_trans(emg_feature, …)."""
    res = run(
        rhost, oriented_csv, tmp_path / "f", ("urscript",), urscript={"feature": [0.5, -0.2, 0.1, 0.0, 0.0, 1.5707963]}
    )
    run(rhost, oriented_csv, tmp_path / "p", ("urscript",))  # the plain program, parsed below
    prog = parse_urscript((tmp_path / "f" / "oriented.script").read_text())
    base = parse_urscript((tmp_path / "p" / "oriented.script").read_text())
    assert prog["calls"][0] == (
        "assign",
        "emg_feature",
        ("pose", pytest.approx(np.array([0.5, -0.2, 0.1, 0.0, 0.0, 1.570796]))),
    )
    moves = [c for c in prog["calls"] if c[0] in ("movej", "movep")]
    for c, b in zip(moves, [c for c in base["calls"] if c[0] in ("movej", "movep")], strict=True):
        inner = c[1][0][1][0] if c[0] == "movej" else c[1][0]
        assert inner[0] == "pose_trans" and inner[1][0] == ("var", "emg_feature")
        want = b[1][0][1][0][1] if b[0] == "movej" else b[1][0][1]
        np.testing.assert_array_equal(inner[1][1][1], want)  # the same demonstration-frame pose
    assert any(h.startswith("frame: poses in the demonstration's frame") for h in prog["header"])
    assert res.manifest["programs"]["certificates"]["urscript"]["passed"]
    for bad in (
        [1, 2, 3],
        "p[0,0,0,0,0,0]",
        [0, 0, 0, 0, 0, float("nan")],
        [True, 0, 0, 0, 0, 0],
        [1e308, 0, 0, 0, 0, 0],
    ):
        with pytest.raises(UsageError, match=r"option feature=.*: must be 6 values"):  # before the read
            run(rhost, oriented_csv, tmp_path / "b", ("urscript",), urscript={"feature": bad})
