"""Universal Robots URScript: ``<name>.script`` (movep) and ``<name>_servoj.script`` (500 Hz stream).

Poses are ``p[x, y, z, rx, ry, rz]`` in metres and a rotation vector
(axis·angle, rad) in the base frame; the rotation vector is kept continuous
along the path (near 180° it has two equivalent forms). Blend radii are
metres, rounded down to 1 µm, at most the tolerance and at most 0.45 of the
shorter adjacent segment (UR's overlapping-blends rule), 0 at the last point.

``urscript`` (movep, constant tool speed with circular blends): options
``acceleration`` (m/s², default 0.5), ``tcp`` ([x, y, z, rx, ry, rz]; default:
the installation's TCP is kept), ``feature`` ([x, y, z, rx, ry, rz], m and rad:
where the demonstration's frame sits in the robot base; every pose is then
``pose_trans(emg_feature, p[…])``, the printed poses staying in the
demonstration's frame; default: the poses are base-frame poses) and the common ones.

``urscript-servoj``: one ``servoj`` per control cycle at ``servo_rate`` Hz
(default 500, e-Series; 125 for CB3), poses from the fitted spline at each
cycle through ``get_inverse_kin`` with the previous solution as ``qnear``;
for a 6-axis joint demonstration the joint positions (rad) go to servoj
directly. ``lookahead_time`` (0.03..0.2 s, default 0.1) and ``gain``
(100..2000, default 300). The CLI's ``rate`` is not used here: UR controllers
servo at 125 or 500 Hz whatever the other exports are sampled at.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from emgpost import lazy
from emgpost import options as face
from emgpost.errors import ExportError, UsageError
from emgpost.export import robot as common
from emgpost.export.exporter import Program, ProgramExporter, program_capabilities
from emgpost.export.language import URSCRIPT
from emgpost.export.robot import floor_to, fmt
from emgpost.orientation import make_continuous
from emgpost.types import ExportOption, FloatArray

if TYPE_CHECKING:  # annotations only: the trajectory machinery is imported by the job, not when exporters register
    import numpy as np

    from emgpost.export.paths import ProgramPath
    from emgpost.trajectory import Trajectory
else:  # on first use: registration (`emgpost plugins`, `emgpost backends`) imports no numpy
    np = lazy.module("numpy")


def rotvecs(quat: FloatArray) -> FloatArray:
    """Rotation vectors, continuous along the path.

    Near 180° a rotation has two rotation vectors (θ n and (θ - 2π) n); taken
    from quaternions kept in one hemisphere, without folding w >= 0, the
    vector 2 atan2(|v|, w) v/|v| varies continuously (its angle may pass π),
    which is the form closest to the previous one that URScript interpolates.
    """
    q, _ = make_continuous(np.asarray(quat, dtype=np.float64))
    if len(q) and q[0, 3] < 0:
        q = -q
    v = q[:, :3]
    s = np.linalg.norm(v, axis=1)
    ang = 2.0 * np.arctan2(s, q[:, 3])
    scale = np.where(s > 1e-12, ang / np.where(s > 1e-12, s, 1.0), 2.0 / np.where(np.abs(q[:, 3]) > 0, q[:, 3], 1.0))
    return v * scale[:, None]


def poses(p_m: FloatArray, rv: FloatArray) -> list[str]:
    """``p[x,y,z,rx,ry,rz]`` for every row, 6 decimals, no negative zero."""
    return ["p[" + r + "]" for r in common.fmt_rows(np.column_stack([p_m, rv]), 6)]


def pose(p_m: FloatArray, rv: FloatArray) -> str:
    """``p[x,y,z,rx,ry,rz]``."""
    return "p[" + ",".join(fmt(v, 6) for v in (*p_m, *rv)) + "]"


# the bounds of the options, declared (ExporterCapabilities.options) and checked at export from these
ACCELERATION = (1e-3, 5.0)  # m/s^2
SERVO_RATE = (125.0, 500.0)  # Hz: a UR controller's own cycle, 125 (CB3) to 500 (e-Series); slower is no servo stream
LOOKAHEAD = (0.03, 0.2)  # s: URScript's range for servoj
GAIN = (100.0, 2000.0)  # URScript's range for servoj
POSE_REACH = 100.0  # m: |x|, |y|, |z| of a tcp or feature pose, far beyond any UR arm's cell
POSE_TURN = 6.2832  # rad: |rx|, |ry|, |rz| of a rotation vector, 2 pi and a hair (a longer one turns again)
POSE = face.numbers(
    *[face.number(-POSE_REACH, POSE_REACH)] * 3,
    *[face.number(-POSE_TURN, POSE_TURN)] * 3,
)


def _pose_ok(values: object) -> bool:
    """6 finite numbers, positions within POSE_REACH m and rotation-vector parts within 2 pi rad (as declared)."""
    return (
        isinstance(values, list | tuple)
        and len(values) == 6
        and all(isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in values)
        and all(abs(v) <= POSE_REACH for v in values[:3])
        and all(abs(v) <= POSE_TURN for v in values[3:])
    )


def _num(options: Mapping[str, Any], key: str, default: float, lo: float, hi: float, who: str, unit: str) -> float:
    v = options.get(key, default)
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or not lo <= v <= hi:
        raise UsageError(f"{who}: option {key} must be a number in [{lo:g}, {hi:g}] {unit}, got {v!r}")
    return float(v)


def _tcp_line(options: Mapping[str, Any], who: str) -> list[str]:
    tcp = options.get("tcp")
    if tcp is None:
        return []
    if not _pose_ok(tcp):
        raise UsageError(
            f"{who}: option tcp must be 6 numbers [x, y, z, rx, ry, rz] (m within ±{POSE_REACH:g}, rad within "
            f"±{POSE_TURN:g}), got {tcp!r}"
        )
    return [f"  set_tcp(p[{','.join(fmt(float(v), 6) for v in tcp)}])"]


def _feature(options: Mapping[str, Any], who: str) -> str | None:
    """``p[…]`` of the demonstration frame in the robot base (option ``feature``), or None."""
    f = options.get("feature")
    if f is None:
        return None
    if not _pose_ok(f):
        raise UsageError(
            f"{who}: option feature must be 6 numbers [x, y, z, rx, ry, rz] (m within ±{POSE_REACH:g}, rad within "
            f"±{POSE_TURN:g}): the demonstration frame in the robot base, got {f!r}"
        )
    return "p[" + ",".join(fmt(float(v), 6) for v in f) + "]"


def _lines(text: list[str]) -> str:
    return "\n".join(text) + "\n"


MOVEP_ASSUMPTIONS = (
    "movep runs straight segments at constant tool speed; a blend of radius r is a circular arc tangent to both "
    "segments, from r before the point to r after it, inside the triangle of those two points and the corner"
)
SERVOJ_ASSUMPTIONS = (
    "servoj targets are reached one per control cycle; between two targets the tool moves along the straight line "
    "joining them (in joint space for a joint demonstration)"
)
_MOTION = lazy.pattern(r"(movej\(get_inverse_kin\(|movep\()(pose_trans\(emg_feature, )?p\[")
_P = lazy.pattern(r"p\[(-?[\d.]+),(-?[\d.]+),(-?[\d.]+),(-?[\d.]+),(-?[\d.]+),(-?[\d.]+)\]")


def _pose_of(m: re.Match[str]) -> tuple[FloatArray, FloatArray]:
    from scipy.spatial.transform import Rotation  # at export (read-back), not when the plugin registers

    v = np.array([float(x) for x in m.groups()])
    return v[:3], Rotation.from_rotvec(v[3:]).as_quat()


def parse_movep(texts: Mapping[str, str], index: Any) -> ProgramPath:
    """The path of an emgpost movep program, from the numbers as printed (m, quaternions x y z w)."""
    from emgpost.export.paths import ProgramPath  # at export (read-back), not when the plugin registers

    text = next(iter(texts.values()))
    pts, quats, blend = [], [], []
    for line in text.split("\n"):
        line = line.strip()
        # poses as printed, in the demonstration's frame (a feature frame is rigid: distances, hence margins, are kept)
        if _MOTION.match(line):
            m = _P.search(line)
            r = re.search(r", r=(-?[\d.]+)\)$", line)
            if m is None:
                raise ExportError("urscript: the written program could not be read back")
            p, q = _pose_of(m)
            pts.append(p)
            quats.append(q)
            blend.append(float(r.group(1)) if r else 0.0)
    if not pts:
        raise ExportError("urscript: the written program has no motion")
    return ProgramPath(
        model="blended-lines",
        points=np.array(pts),
        index=np.asarray(index),
        blend=np.array(blend),
        quat=np.array(quats),
    )


def parse_servoj_joints(texts: Mapping[str, str], u: FloatArray, fk: Any) -> ProgramPath:
    """A joint-space stream of a Cartesian demonstration: FK of the joint values as printed (``space=joint``)."""
    from emgpost.export.paths import ProgramPath  # at export (read-back), not when the plugin registers

    joints = parse_servoj(texts, u, True).points
    pos, quat = fk(joints)
    return ProgramPath(
        model="polyline", points=np.asarray(pos), index=np.zeros(0, np.int64), u=np.asarray(u), quat=quat
    )


def parse_servoj(texts: Mapping[str, str], u: FloatArray, joint: bool) -> ProgramPath:
    """The targets of an emgpost servoj stream, in order, at the path parameters they were sampled at."""
    from emgpost.export.paths import ProgramPath  # at export (read-back), not when the plugin registers

    text = next(iter(texts.values()))
    # a joint stream's targets are the servoj arguments; a Cartesian one's, the poses handed to the inverse kinematics
    pattern = r"^  servoj\(\[([^\]]*)\]" if joint else r"^  q = get_inverse_kin\(p\[([^\]]*)\]"
    rows = re.findall(pattern, text, flags=re.M)
    if len(rows) != len(u):
        raise ExportError(f"urscript-servoj: the written program holds {len(rows)} targets, {len(u)} were written")
    vals = np.fromstring(",".join(rows), dtype=np.float64, sep=",").reshape(len(rows), -1) if rows else np.zeros((0, 6))
    if joint:
        return ProgramPath(model="polyline", points=vals, index=np.zeros(0, np.int64), u=np.asarray(u))
    from scipy.spatial.transform import Rotation

    return ProgramPath(
        model="polyline",
        points=vals[:, :3],
        index=np.zeros(0, np.int64),
        u=np.asarray(u),
        quat=Rotation.from_rotvec(vals[:, 3:]).as_quat(),
    )


class UrScript(ProgramExporter):
    """``movep`` program with blends from the tolerance."""

    name = "urscript"
    language = URSCRIPT
    assumptions = MOVEP_ASSUMPTIONS
    cartesian_hint = "use urscript-servoj for a 6-axis joint demonstration"
    capabilities = program_capabilities(
        "urscript",
        "<name>.script",
        options=(
            *common.program_declarations(40),
            ExportOption("acceleration", face.number(*ACCELERATION), "tool acceleration a [m/s^2] (default 0.5)"),
            ExportOption("tcp", POSE, "set_tcp [x, y, z (m), rx, ry, rz (rad)] (default: the installation's)"),
            ExportOption("feature", POSE, "the demonstration frame in the base [x, y, z (m), rx, ry, rz (rad)]"),
        ),
        description="Universal Robots URScript, movep with blend radius from the tolerance (m, rotation vectors)",
    )

    def read_options(self, trajectory: Trajectory, options: Mapping[str, Any], opts: common.ProgramOptions) -> Any:
        acc = _num(options, "acceleration", 0.5, *ACCELERATION, self.name, "m/s^2")
        return acc, _tcp_line(options, self.name), _feature(options, self.name)

    def parse(self, texts: Mapping[str, str], program: Program) -> ProgramPath:
        return parse_movep(texts, program.index)

    def write(self, program: Program) -> dict[str, str]:
        """``<name>.script``."""
        from emgpost.export.viapoints import BLEND_SHARE  # at export: the via-point machinery is not needed to register

        acc, tcp, feature = program.settings
        vp, name = program.via(), program.name
        assert program.quat is not None
        rv = rotvecs(program.quat)
        head = program.header(
            title="Universal Robots URScript (movep)",
            units="poses m and rotation vector rad (base frame), a m/s^2, v m/s, blend r m",
            model="movep: straight segments at constant tool speed, circular blends of radius r (rounded down to 1 um)",
            lines=(
                "tcp: " + ("set by this program" if tcp else "the installation's TCP (option tcp not given)"),
                "frame: poses in the demonstration's frame, placed in the base by emg_feature (option feature)"
                if feature
                else "frame: the poses are base-frame poses (option feature places a demonstration frame)",
            ),
        )
        body = [f"def {name}():", *program.comments(head, "  "), *tcp]
        if feature:
            body.append(f"  emg_feature = {feature}")

        def placed(p: str) -> str:
            return f"pose_trans(emg_feature, {p})" if feature else p

        points = program.points
        body.append(f"  movej(get_inverse_kin({placed(pose(points[0], rv[0]))}), a=0.5, v=0.25)")
        # UR's overlap rule holds for the segments as printed (1 µm rounding), not only for the unrounded chords
        printed = np.array([[float(fmt(float(v), 6)) for v in p] for p in points])
        seg = np.linalg.norm(np.diff(printed, axis=0), axis=1)
        speeds = program.speeds()
        for i in range(1, vp.kept):
            r = (
                0.0
                if i == vp.kept - 1
                else min(floor_to(float(vp.blend[i]), 6), floor_to(BLEND_SHARE * min(seg[i - 1], seg[i]), 6))
            )
            body.append(
                f"  movep({placed(pose(points[i], rv[i]))}, a={fmt(acc, 3)}, v={fmt(float(speeds[i]), 4)}, r={fmt(r, 6)})"
            )
        body += ["end", f"{name}()"]
        return {f"{name}.script": _lines(body)}


class UrServoj(ProgramExporter):
    """``servoj`` stream at the controller rate."""

    name = "urscript-servoj"
    language = URSCRIPT
    assumptions = SERVOJ_ASSUMPTIONS
    capabilities = program_capabilities(
        "urscript-servoj",
        "<name>_servoj.script",
        options=(
            *common.program_declarations(40),
            ExportOption("servo_rate", face.number(*SERVO_RATE), "control rate [Hz] (500 e-Series, 125 CB3)"),
            ExportOption("lookahead_time", face.number(*LOOKAHEAD), "servoj lookahead_time [s] (default 0.1)"),
            ExportOption("gain", face.number(*GAIN), "servoj gain (default 300)"),
            ExportOption("tcp", POSE, "set_tcp [x, y, z (m), rx, ry, rz (rad)] (default: the installation's)"),
            ExportOption("space", face.choice("pose", "joint"), "pose (default) or joint: the robot's joint path"),
        ),
        description="Universal Robots URScript, servoj stream at 500 Hz (poses via get_inverse_kin, or 6 joints)",
        kinds=("cartesian", "joint"),
    )

    def tool_path(self, trajectory: Trajectory, options: Mapping[str, Any]) -> Trajectory:
        """A joint demonstration streams its joints, or with space=pose and a robot the tool poses FK of them gives."""
        if trajectory.kind == "joint" and options.get("space") == "pose":
            return common.tool_path(trajectory, self.name)
        return trajectory

    def common_options(self, trajectory: Trajectory, options: Mapping[str, Any]) -> common.ProgramOptions:
        s = _servo_settings(trajectory, options, self.name)
        if not s.joint:
            common.require_cartesian(trajectory, self.name)
        return common.program_options(trajectory, options, self.name, max_name=40, language=self.language)

    def plan(self, trajectory: Trajectory, options: Mapping[str, Any], opts: common.ProgramOptions) -> Program:
        """One target per control cycle of the fitted spline (no via points: a stream)."""
        s = _servo_settings(trajectory, options, self.name)
        t = trajectory.times(s.rate)
        quat, note = (None, "") if s.joint or s.joint_targets else common.orientations_at_times(trajectory, t, opts)
        return self.program(trajectory, options, opts, (s, t), trajectory.position(t), quat, note)

    def parse(self, texts: Mapping[str, str], program: Program) -> ProgramPath:
        s, t = program.settings
        u = common.u_of_t(program.trajectory, t)
        if s.joint_targets:
            return parse_servoj_joints(texts, u, s.robot.fk)
        return parse_servoj(texts, u, s.joint)

    def check_orientation(self, program: Program) -> bool:
        s, t = program.settings
        u = common.u_of_t(program.trajectory, t)
        return (
            not s.joint
            and common.fitted_orientation(program.trajectory, u[:1]) is not None
            and program.opts.orientation in ("auto", "demo")
        )

    def extra(self, program: Program) -> dict[str, Any]:
        s, _ = program.settings
        return {"servo_rate_hz": s.rate, "space": "joint" if s.joint or s.joint_targets else "pose"}

    def write(self, program: Program) -> dict[str, str]:
        """``<name>_servoj.script``."""
        s, t = program.settings
        trajectory, opts, name = program.trajectory, program.opts, program.name
        servo = f"t={fmt(1.0 / s.rate, 6)}, lookahead_time={fmt(s.look, 3)}, gain={fmt(s.gain, 0)}"
        head = [
            f"Universal Robots URScript (servoj stream) written by emgpost {trajectory.info.get('emgpost_version', 'unknown')}",
            f"demonstration: {trajectory.info.get('source', '?')} ({trajectory.demo.n} samples, {trajectory.duration:.3f} s, kind {trajectory.kind})",
            f"stream: {len(t)} cycles at {s.rate:g} Hz of the fitted spline, time law "
            f"{getattr(getattr(trajectory, 'time_law', None), 'name', 'demo')!r} ({trajectory.duration:.3f} s)",
        ]
        if opts.name_from is not None:
            head.append(common.name_note(opts))
        head += common.tool_path_lines(trajectory)
        if s.joint_targets or s.joint:
            rows = common.fmt_rows(s.robot.at(t) if s.joint_targets else program.points, 6)
            if s.joint_targets:
                robot = s.robot
                head.append(f"units: joint positions rad ({robot.robot}: {', '.join(robot.joints)}), t s")
                head.append(
                    "joint targets: the certified joint path of the robot certificate; each is checked by FK of the "
                    "printed values against its demonstrated sample's tolerance"
                )
                head.append(robot.header_line())
            else:
                head.append("units: joint positions rad, t s")
            body = [f"def {name}_servoj():", *program.comments(head, "  ")]
            body.append(f"  movej([{rows[0]}], a=0.5, v=0.25)")
            body += [f"  servoj([{r}], {servo})" for r in rows]
        else:
            assert program.quat is not None
            head += ["units: poses m and rotation vector rad (base frame), t s", program.orientation_note]
            body = [f"def {name}_servoj():", *program.comments(head, "  "), *_tcp_line(program.options, self.name)]
            vals = np.column_stack([program.points, rotvecs(program.quat)])
            body.append(f"  movej(get_inverse_kin(p[{common.fmt_rows(vals[:1], 6)[0]}]), a=0.5, v=0.25)")
            body.append("  q = get_actual_joint_positions()")
            # one formatting call for the whole stream (30 000 cycles a minute at 500 Hz)
            cycle = "  q = get_inverse_kin(p[" + ",".join(["%.6f"] * 6) + f"], qnear=q)\n  servoj(q, {servo})"
            body.append("\n".join([cycle] * len(vals)) % tuple((np.round(vals, 6) + 0.0).ravel().tolist()))
        body += ["  stopj(2.0)", "end", f"{name}_servoj()"]
        return {f"{name}_servoj.script": _lines(body)}


@dataclass(frozen=True, slots=True)
class ServoSettings:
    """The servoj options of one stream, checked against the trajectory and the robot."""

    rate: float
    look: float
    gain: float
    joint: bool  # a joint demonstration: its joints stream as they are
    joint_targets: bool  # space=joint of a Cartesian one: the certified joint path of the robot
    robot: Any


def _servo_settings(trajectory: Trajectory, options: Mapping[str, Any], who: str) -> ServoSettings:
    rate = _num(options, "servo_rate", 500.0, *SERVO_RATE, who, "Hz (125 on CB3, 500 on e-Series)")
    look = _num(options, "lookahead_time", 0.1, *LOOKAHEAD, who, "s")
    gain = _num(options, "gain", 300.0, *GAIN, who, "")
    joint = trajectory.kind == "joint"
    space = str(options.get("space", "pose"))
    if space not in ("pose", "joint"):
        raise UsageError(f"{who}: option space must be pose or joint, got {space!r}")
    robot: Any = getattr(trajectory, "robot", None)
    joint_targets = space == "joint" and not joint
    if joint_targets and (robot is None or robot.fk is None or len(robot.joints) != 6):
        raise UsageError(
            f"{who}: space=joint streams the certified joint path of a 6-axis robot: give one with --robot "
            "(ur3, ur5, ur10) or --robot-urdf"
            + ("" if robot is None else f" ({robot.robot} has {len(robot.joints)} joints)")
        )
    if joint and len(trajectory.axes) != 6:
        raise UsageError(
            f"{who}: a UR arm has 6 joints, this joint demonstration has {len(trajectory.axes)} ({', '.join(trajectory.axes)}); "
            "with --robot NAME, space=pose streams the tool poses FK of its joint path gives"
        )
    return ServoSettings(rate=rate, look=look, gain=gain, joint=joint, joint_targets=joint_targets, robot=robot)
