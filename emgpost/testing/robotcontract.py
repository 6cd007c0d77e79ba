"""The contract test class of robot models (``register_robots``): subclass it and set ``robot``.

Re-exported by ``emgpost.testing`` (``from emgpost.testing import RobotModelContract``), like the other
contract classes of :mod:`emgpost.testing.contracts`. It needs the ``emgpost[robots]`` extra (Pinocchio).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from emgpost.testing.contracts import check_registered

__all__ = ["RobotModelContract"]


class RobotModelContract:
    """Set ``robot`` (a ``register_robots`` object). Needs the ``emgpost[robots]`` extra (Pinocchio)."""

    robot: ClassVar[Any]

    def _chain(self) -> Any:
        from emgpost.engine import kinematics

        return kinematics.load(self.robot.describe())

    def test_declares_itself(self) -> None:
        check_registered(self.robot, "robot")
        desc = self.robot.describe()
        assert desc.name == self.robot.name and Path(desc.urdf).is_file(), f"{desc.urdf}: the URDF must exist"

    def test_chain_loads_with_its_limits(self) -> None:
        chain = self._chain()
        assert chain.dof == self.robot.capabilities.joints, "capabilities.joints must be the chain's joint count"
        assert np.all(chain.lower < chain.upper) and np.all(chain.vmax > 0), (
            "every joint needs position and speed limits"
        )
        assert np.all((chain.home >= chain.lower) & (chain.home <= chain.upper)), "the home must be within the limits"
        if self.robot.capabilities.accel_limits:
            assert chain.amax is not None and np.all(chain.amax > 0), "accel_limits declared, none given"

    def test_fk_and_jacobian_agree_with_pinocchio(self) -> None:
        from emgpost.engine import kinematics

        chain = self._chain()
        q = np.random.default_rng(0).uniform(chain.lower, chain.upper, (64, chain.dof))
        p, r, j = kinematics.fk(chain, q)
        pp, rr, jj = kinematics.fk_pinocchio(chain, q)
        assert j is not None
        assert np.abs(p - pp).max() < 1e-12 and np.abs(r - rr).max() < 1e-12 and np.abs(j - jj).max() < 1e-12

    def test_home_is_not_singular_and_ik_returns_to_it(self) -> None:
        from emgpost.engine import kinematics, robot

        chain = self._chain()
        p, r, _ = kinematics.fk(chain, chain.home[None, :])
        nudged = chain.home + 0.05 * np.sign(np.arange(chain.dof) % 2 - 0.5)
        at = robot.converge(chain, nudged[None, :], robot.Targets(p, r), iterations=30)
        assert at.residual_m[0] < 1e-9 and at.residual_rad is not None and at.residual_rad[0] < 1e-9
        assert at.sigma_min[0] > robot.SINGULAR_MIN, "the home must be away from singularities: the IK starts there"
