"""What the robot-program tests share: parsers for exactly the subset emgpost writes, and the path checks.

Each program is read by a small parser written here for exactly the subset emgpost writes (anything else is a
failure), the controller path it describes is rebuilt (straight segments plus an explicit corner blend of the
programmed radius, or the interpolating model for KRL SPL) and compared with the spline in both directions."""

from __future__ import annotations

import ast
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from emgpost.engine.verify import plain_margin
from emgpost.jobs import pipeline, plugins
from emgpost.spline import BSpline
from emgpost.testing.synth import SyntheticDemo
from emgpost.trajectory import Trajectory
from emgpost.types import Demonstration, ToleranceProfile

ALL = ("krl", "rapid", "urscript", "urscript-servoj")


def known_rotation(q: np.ndarray) -> Rotation:
    """Orientation as a function of position: A, B, C (ZYX, deg) linear in x, y, z; C crosses 180°."""
    abc = np.column_stack([300 * (q[:, 0] - 0.5), 150 * q[:, 1], 180 - 200 * (q[:, 2] - 0.3)])
    return Rotation.from_euler("ZYX", abc, degrees=True)


def write_oriented_csv(demo: SyntheticDemo, path: Path, comment: str | None = None) -> Path:
    """``demo`` as a CSV file whose orientation is ``known_rotation`` of its positions (quaternion columns)."""
    with path.open("w") as fh:
        if comment:
            fh.write(f"# {comment}\n")
        fh.write("t,x,y,z,qx,qy,qz,qw,sigma\n")
        data = np.column_stack([demo.t, demo.q, known_rotation(demo.q).as_quat(), demo.sigma])
        np.savetxt(fh, data, fmt="%.12f", delimiter=",")
    return path


def host_with(*modules: object) -> plugins.Host:
    """The installed plugins plus ``modules``, unless an entry point already loads them (once pyproject lists them)."""
    loaded = {p.module for p in plugins.load(environ={}).registry.plugins.values() if p.status == "loaded"}
    return plugins.load(environ={}, modules=[m for m in modules if m.__name__ not in loaded])


def run(
    host: plugins.Host, path: Path, out: Path, exporters: tuple[str, ...], **export_options: dict
) -> pipeline.JobResult:
    opts = pipeline.JobOptions(exporters=exporters, export_options=export_options)
    return pipeline.run(pipeline.Job(input=path, out=out, options=opts), host, progress=lambda _m: None)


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


# ------------------------------------------------------------------ parsers (exactly the emitted subset)

NUM = r"-?\d+(?:\.\d+)?"
E6POS = re.compile(rf"^\{{X ({NUM}),Y ({NUM}),Z ({NUM}),A ({NUM}),B ({NUM}),C ({NUM})(?:,S ([0-7]),T (\d+))?\}}$")


def _parse_krl_dat(dat: str) -> tuple[str, dict[str, np.ndarray], dict[str, tuple[int, int]]]:
    """The .dat file: the module name, the E6POS points [mm, deg] and the configuration XP1 fixes, if any."""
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
    return name, points, config


class _KrlSrc:
    """The .src file read line by line: motions [(kind, point, cdis mm)], settings, header, SPLINE blocks."""

    def __init__(self, points: dict[str, np.ndarray], config: dict[str, tuple[int, int]]) -> None:
        self.points, self.config = points, config
        self.motions: list[tuple[str, str, float]] = []
        self.settings: dict[str, str] = {}
        self.header: list[str] = []
        self.blocks: list[list[str]] = []
        self.cdis: float | None = None
        self.in_spline = False

    def line(self, line: str) -> None:
        if line.startswith("; "):
            self.header.append(line[2:])
        elif line in (";FOLD INI", "BAS (#INITMOV,0 )", ";ENDFOLD (INI)"):
            pass
        elif line == "PTP $AXIS_ACT":  # the BCO move, first, and only when XP1 fixes no configuration
            assert not self.motions and "status_turn" not in self.config
            self.config["bco"] = (0, 0)
        elif m := re.fullmatch(r"\$(BASE|TOOL|VEL\.CP) = (.+)", line):
            self.settings[m.group(1)] = m.group(2)
        elif m := re.fullmatch(rf"\$APO\.CDIS = ({NUM})", line):
            self.cdis = float(m.group(1))
        elif m := re.fullmatch(r"(PTP|LIN|SPL) (XP\d+)( C_DIS)?", line):
            self.motion(*m.groups())
        elif line in ("SPLINE", "ENDSPLINE"):
            assert self.in_spline == (line == "ENDSPLINE"), "SPLINE blocks do not nest"
            self.in_spline = line == "SPLINE"
            if self.in_spline:
                self.blocks.append([])
        else:
            raise AssertionError(f"unexpected .src line {line!r}")

    def motion(self, kind: str, pt: str, approx: str | None) -> None:
        assert (kind == "SPL") == self.in_spline and pt in self.points
        self.motions.append((kind, pt, self.cdis if approx else 0.0))
        if kind == "SPL":
            self.blocks[-1].append(pt)


def parse_krl(src: str, dat: str) -> dict:
    """Points [mm, deg], motions [(kind, point, cdis mm)], settings."""
    name, points, config = _parse_krl_dat(dat)
    lines = src.split("\r\n")
    assert lines[-1] == "" and lines[-2] == "END" and lines[2] == f"DEF {name}( )"
    body = _KrlSrc(points, config)
    for line in lines[3:-2]:
        body.line(line)
    assert not body.in_spline and all(body.blocks), "every SPLINE block is closed and has points"
    assert body.motions[0][0] == "PTP" and ("bco" in config) != ("status_turn" in config), (
        "a well-defined first configuration"
    )
    return {
        "points": points,
        "motions": body.motions,
        "settings": body.settings,
        "header": body.header,
        "name": name,
        "blocks": body.blocks,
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


def rapidchecker(folder: Path, module: str) -> subprocess.CompletedProcess[str]:
    """rapidchecker (a pyparsing RAPID grammar; AGPL, so only run as a command) on ``folder/module``, with the
    4-space indentation emgpost writes (rapidchecker reads its settings from the working directory)."""
    (folder / "rapidchecker.toml").write_text("indentation_size = 4\n")
    return subprocess.run(
        [sys.executable, "-m", "rapidchecker", module], cwd=folder, capture_output=True, text=True, check=False
    )
