"""Robot models: what a ``register_robots`` plugin gives, and what a job's robot stage leaves on the trajectory.

A robot model is a URDF file plus what the URDF does not say: which frame is
the tool, which the base, the joint accelerations where the maker publishes
them, and a home pose to start the inverse kinematics from. The kinematics
(FK, Jacobians) are Pinocchio's, loaded lazily by the host only when a job
names a robot (the ``emgpost[robots]`` extra), so nothing here imports it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from emgpost import errors
from emgpost.types import FloatArray

SERIES_POINTS = 4000  # rows of JointPath.series

#: The one line a job without the extra prints (exit 2): the kinematics need Pinocchio.
MISSING_EXTRA = "robot models need Pinocchio: pip install 'emgpost[robots]'"

#: What the refusal of a Cartesian program on a joint demonstration without a robot adds: how to make it possible.
ROBOT_HINT = (
    "--robot NAME (or --robot-urdf FILE) makes it possible: FK of the certified joint path gives the tool poses"
)


@dataclass(frozen=True, slots=True, kw_only=True)
class RobotCapabilities:
    """What a robot model's plugin declares, read by ``emgpost backends``."""

    joints: int  # degrees of freedom of the arm's chain (base to tool)
    description: str = ""
    accel_limits: bool = False  # the maker publishes joint acceleration limits (the URDF has none)


@dataclass(frozen=True, slots=True, kw_only=True)
class RobotDescription:
    """One robot model: its URDF and what a URDF does not carry.

    Limits come from the URDF (position and velocity); ``amax`` adds the
    maker's published joint accelerations [rad/s², or m/s² for a prismatic
    joint], one per joint of the chain in order, or None where none are
    published. ``home`` is the seed of the inverse kinematics [rad or m].
    """

    name: str
    urdf: Path
    tool_frame: str
    base_frame: str | None = None  # None: the URDF's root (universe)
    home: tuple[float, ...] | None = None
    amax: tuple[float, ...] | None = None
    source: str = ""  # where the file and the figures come from, for the manifest
    notes: tuple[str, ...] = ()


@dataclass(frozen=True, slots=True, kw_only=True)
class JointPath:
    """The certified joint path a job's robot stage leaves on its trajectory (``Trajectory.robot``).

    ``at(t)`` gives the joint positions at robot times ``t`` [s, the
    trajectory's clock], one column per joint of ``joints``, solved on the
    same branch as the certificate; ``units`` is "rad" or "m" per joint.
    """

    robot: str
    joints: tuple[str, ...]
    units: tuple[str, ...]
    at: Callable[[FloatArray], FloatArray]
    certificate: dict[str, Any] = field(default_factory=dict)
    # a program's check (emgpost.export.program.certify): IK at each demonstrated sample's image on the program's
    # path (positions (n, 3), printed orientations (n, 4) or None, the exporter's name) -> that program's figures;
    # raises InputError naming the first failing sample unless the job allows an uncertified output
    check_points: Callable[[FloatArray, FloatArray | None, str], dict[str, Any]] | None = None
    # for plots (the report's robot panel), at most SERIES_POINTS rows of the certified 1 kHz grid: "t" [s],
    # "q" (n, k), "speed_ratio" (n, k) |q̇| / limit, "manipulability" (n,), "sigma_min" (n,), "lower", "upper" (k,)
    series: dict[str, FloatArray] = field(default_factory=dict)
    # FK of joint positions (m, k) -> tool positions (m, 3) [m] and orientations (m, 4) (x, y, z, w) in the
    # demonstration's frame: how a joint-space program is certified from the joint values it prints
    fk: Callable[[FloatArray], tuple[FloatArray, FloatArray]] | None = None
    # on a joint demonstration: the trajectory of its tool poses (an emgpost.trajectory.Trajectory of kind
    # "cartesian"), FK of this joint path against FK of the demonstrated joints, made on first call, for the
    # Cartesian programs (emgpost.export.robot.tool_path); InputError naming the sample where FK of the fitted
    # joints already leaves the Cartesian tolerance
    cartesian: Callable[[], Any] | None = None

    @property
    def passed(self) -> bool:
        """Whether the spline's certificate passed."""
        return bool(self.certificate.get("passed"))

    def header_line(self) -> str:
        """What a program header says of the robot certificate."""
        c = self.certificate
        if c.get("passed"):
            return (
                f"robot certificate: certified on {self.robot} ({c.get('path', '')}; joint limits, speeds under the "
                "time law at 1 kHz, singularities: see the manifest)"
            )
        what = (c.get("first_failure") or {}).get("what", "see the manifest")
        return f"robot certificate: NOT CERTIFIED on {self.robot}: {what}; written anyway with --allow-uncertified"


def did_you_mean(name: str, choices: list[str]) -> str:
    """`` (did you mean 'panda'?)`` for the closest of ``choices``, or an empty string."""
    return errors.did_you_mean(name, choices, cutoff=0.5)
