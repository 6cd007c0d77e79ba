"""Built-in robot models: ``panda``, ``ur3``, ``ur5``, ``ur10`` from example-robot-data, and ``irb120`` of its own.

example-robot-data 6 ships no Python loader, only its files (under the
``cmeel.prefix/share/example-robot-data/robots`` folder of its wheel), so
they are found through the distribution's own file list
(``importlib.metadata``), which names every installed file. The URDFs give
the kinematics, position and velocity limits; what they lack is added here
with its source:

- Panda: the joint acceleration limits and the ready pose are Franka's
  published ones ("Robot and interface specifications", Franka Control
  Interface documentation, frankaemika.github.io/docs/control_parameters.html:
  q̈_max = 15, 7.5, 10, 12.5, 15, 20, 20 rad/s²). The tool frame is
  ``panda_hand_tcp``, the Franka Hand's TCP (0.1034 m past the flange), the
  frame the robot reports as its end effector.
- UR3, UR5, UR10 (CB series): Universal Robots publishes no per-joint
  acceleration limit, so none is set; the tool frame is ``tool0`` (the
  flange), the home the URDF's zero pose bent at the elbow and wrist so it
  is away from the shoulder and wrist singularities.
- ABB IRB 120 (``irb120``), which example-robot-data lacks: ``urdf/abb_irb120.urdf``
  in this package, written here from ABB's published dimensions, working
  ranges and axis speeds (the file's header cites each figure); it needs
  example-robot-data for nothing, Pinocchio only. ABB publishes no joint
  accelerations. The home bends the elbow and the wrist (joint 5 at 30°).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import emgpost
from emgpost.errors import InputError
from emgpost.robots import MISSING_EXTRA, RobotCapabilities, RobotDescription

if TYPE_CHECKING:
    from collections.abc import Callable

    from emgpost.contracts import RobotModel

DISTRIBUTION = "example-robot-data"
ROBOTS_DIR = "share/example-robot-data/robots/"

PANDA_AMAX = (15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0)
PANDA_READY = (0.0, -math.pi / 4, 0.0, -3 * math.pi / 4, 0.0, math.pi / 2, math.pi / 4)
UR_HOME = (0.0, -math.pi / 2, math.pi / 2, -math.pi / 2, -math.pi / 2, 0.0)


def data_file(relative: str) -> Path:
    """An installed file of example-robot-data, e.g. ``panda_description/urdf/panda.urdf``."""
    import importlib.metadata as md  # when a job names a robot: 10-20 ms of every start-up otherwise

    try:
        dist = md.distribution(DISTRIBUTION)
    except md.PackageNotFoundError:
        raise InputError(MISSING_EXTRA) from None
    for f in dist.files or ():
        name = str(f).replace("\\", "/")
        if name.endswith(ROBOTS_DIR + relative):
            path = Path(str(dist.locate_file(f)))
            if path.is_file():
                return path
    raise InputError(
        f"{DISTRIBUTION} {dist.version} has no {relative}; reinstall it: pip install --force-reinstall 'emgpost[robots]'"
    )


@dataclass(frozen=True, slots=True, kw_only=True)
class Model:
    """One arm: its URDF, an installed file of example-robot-data or (``packaged``) one of this package's."""

    name: str
    relative: str  # under example-robot-data's robots folder, or under this package's urdf/ when packaged
    tool: str
    home: tuple[float, ...]
    capabilities: RobotCapabilities
    source: str
    amax: tuple[float, ...] | None = None
    packaged: bool = False

    def describe(self) -> RobotDescription:
        """The URDF as installed, with the figures the URDF lacks."""
        return RobotDescription(
            name=self.name,
            urdf=self.urdf(),
            tool_frame=self.tool,
            home=self.home,
            amax=self.amax,
            source=self.source,
        )

    def urdf(self) -> Path:
        """The URDF file."""
        if not self.packaged:
            return data_file(self.relative)
        import importlib.resources

        path = Path(str(importlib.resources.files(__name__).joinpath("urdf", self.relative)))
        if not path.is_file():
            raise InputError(f"{self.name}: {path} is missing from the emgpost installation; reinstall emgpost")
        return path


def _ur(size: str) -> Model:
    return Model(
        name=f"ur{size}",
        relative=f"ur_description/urdf/ur{size}_robot.urdf",
        tool="tool0",
        home=UR_HOME,
        amax=None,
        capabilities=RobotCapabilities(joints=6, description=f"Universal Robots UR{size} (CB), tool0 = flange"),
        source=f"example-robot-data ur_description/urdf/ur{size}_robot.urdf; no published joint accelerations",
    )


IRB120 = Model(
    name="irb120",
    relative="abb_irb120.urdf",
    packaged=True,
    tool="tool0",
    home=(0.0, 0.0, 0.0, 0.0, math.pi / 6, 0.0),
    capabilities=RobotCapabilities(
        joints=6, description="ABB IRB 120-3/0.6, tool0 = flange (URDF written from ABB's figures)"
    ),
    source="emgpost_robotmodels/urdf/abb_irb120.urdf, from ABB's IRB 120 product specification 3HAC035960-001 "
    "(dimensions, working range, axis speeds); no published joint accelerations",
)

MODELS: tuple[Model, ...] = (
    Model(
        name="panda",
        relative="panda_description/urdf/panda.urdf",
        tool="panda_hand_tcp",
        home=PANDA_READY,
        amax=PANDA_AMAX,
        capabilities=RobotCapabilities(
            joints=7, description="Franka Emika Panda with the Franka Hand, tool = hand TCP", accel_limits=True
        ),
        source="example-robot-data panda_description/urdf/panda.urdf; accelerations and ready pose: Franka FCI "
        "docs, Robot and interface specifications",
    ),
    _ur("3"),
    _ur("5"),
    _ur("10"),
    IRB120,
)


@emgpost.hookimpl
def register_robots(register: Callable[[RobotModel], None]) -> None:
    """Register panda, ur3, ur5, ur10 and irb120."""
    for m in MODELS:
        register(m)
