"""Robot programs (KRL, RAPID, URScript) parsed back and checked against the fitted spline, and ready for a cell.

Units and angle conventions are checked on a demonstration whose orientation is a known function of position, with
C crossing ±180°. A program drops into a cell: a well-defined first configuration, a named routine, the speeds of
the demonstration, a feature frame."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation, Slerp

from emgpost.errors import UsageError
from emgpost.export import robot as export_robot
from emgpost.jobs import plugins
from emgpost_robots import viapoints

from ...conftest import EXAMPLE
from .programs import (
    blended_path,
    check_orientation,
    check_path,
    densify,
    expected_rotation,
    parse_krl,
    parse_rapid,
    parse_urscript,
    rot_error_deg,
    run,
    via_samples,
)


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
