"""Where one world's robot sits in the Newton model: its bodies, actuated joints and their limits.

Derived from the builder itself, never from a fixed order, so that a regenerated model keeps working.
"""

from __future__ import annotations

from dataclasses import dataclass

import newton

from warpfall.sim import robot
from warpfall.sim.usd_import import short_names


@dataclass(frozen=True)
class RobotLayout:
    """Indices of one world's robot in the Newton model (stable: derived from the model itself)."""

    body_names: tuple[str, ...]  # Newton body order within a world
    body_masses: tuple[float, ...]  # [kg]
    act_coord: tuple[int, ...]  # joint_q index of each actuated joint (ACTUATED_JOINTS order)
    act_dof: tuple[int, ...]  # joint_qd index of each actuated joint
    coords_per_world: int
    dofs_per_world: int
    lower: tuple[float, ...]  # actuated joint limits [rad]
    upper: tuple[float, ...]

    @staticmethod
    def from_builder(b: newton.ModelBuilder) -> RobotLayout:
        jnames = short_names(b.joint_label)
        coord, dof, lo, hi = [], [], [], []
        for name in robot.ACTUATED_JOINTS:
            j = jnames.index(name)
            coord.append(b.joint_q_start[j])
            d = b.joint_qd_start[j]
            dof.append(d)
            lo.append(b.joint_limit_lower[d])
            hi.append(b.joint_limit_upper[d])
        return RobotLayout(
            tuple(short_names(b.body_label)),
            tuple(b.body_mass),
            tuple(coord),
            tuple(dof),
            b.joint_coord_count,
            b.joint_dof_count,
            tuple(lo),
            tuple(hi),
        )

    def body_index(self, name: str) -> int:
        return self.body_names.index(name)
