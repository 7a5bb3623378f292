"""The robot from ``models/miroki.usda`` into a Newton builder, as every simulation of it starts.

One importer (Newton's, MuJoCo attributes registered) for the env, the self-collision check, the
renderer and the robot's docs, so that they all see the same bodies, joints and shapes.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import newton

from warpfall import paths
from warpfall.sim import robot
from warpfall.sim.config import EnvConfig
from warpfall.sim.device import init_warp
from warpfall.sim.robot import ModelFileError


def short_names(labels: Iterable[str]) -> list[str]:
    """Body or joint names without their USD prim path (``/miroki/joints/r_elbow`` -> ``r_elbow``)."""
    return [lbl.rsplit("/", 1)[-1] for lbl in labels]


def joint_dof(b: newton.ModelBuilder, name: str) -> int:
    """The first ``joint_qd`` index of joint ``name`` of ``b`` (a ValueError if it has none)."""
    return b.joint_qd_start[short_names(b.joint_label).index(name)]


def load_robot_builder(
    path: Path = paths.USD_PATH, contact_gap: float = EnvConfig.contact_gap
) -> newton.ModelBuilder:
    """One Miroki imported from USD with Newton's importer (MuJoCo attributes registered).

    ``contact_gap`` [m] is the detection distance of its collision shapes (see :class:`EnvConfig`).
    """
    from newton.usd import SchemaResolverMjc, SchemaResolverNewton

    robot.check_model_file(path)
    init_warp()
    b = newton.ModelBuilder(up_axis=newton.Axis.Z)
    b.rigid_gap = contact_gap
    newton.solvers.SolverMuJoCo.register_custom_attributes(b)
    try:
        b.add_usd(
            str(path),
            collapse_fixed_joints=False,
            enable_self_collisions=True,
            schema_resolvers=[SchemaResolverNewton(), SchemaResolverMjc()],
        )
    except Exception as exc:  # pxr raises its own error types for malformed layers
        raise ModelFileError(
            f"cannot load robot model {path}: {exc}; regenerate it with `python -m warpfall.sim.robot`"
        ) from exc
    names = short_names(b.body_label)
    if len(names) != len(robot.LINKS) or set(names) != {lk.name for lk in robot.LINKS}:
        raise ModelFileError(
            f"{path} holds {len(names)} bodies, not the {len(robot.LINKS)} of the warpfall robot; "
            "regenerate it with `python -m warpfall.sim.robot`"
        )
    return b


def set_ball_damping(b: newton.ModelBuilder, damping: float) -> None:
    """Set the damping [N m s/rad] of the ball's three spherical-joint DOFs in ``b``: the coupling of
    ball and body through the back-driven wheels (the model's 0.05 leaves the ball nearly free)."""
    d0 = joint_dof(b, "ball_joint")
    for d in range(d0, d0 + 3):
        b.joint_damping[d] = float(damping)


def scale_arm_efforts(b: newton.ModelBuilder, scale: float) -> None:
    """Multiply the drive effort limit [N m] of every actuated arm joint of ``b`` by ``scale``:
    Newton passes it to MuJoCo as the joint's actuator force range, the clamp on the drive torque
    (``qfrc_actuator``). The ratings of the damage measure (:func:`robot.joint_ratings`) stay."""
    actuated = set(robot.ACTUATED_JOINTS)
    for j, name in enumerate(short_names(b.joint_label)):
        if name not in actuated:
            continue
        d0, d1 = b.joint_qd_start[j], b.joint_qd_start[j + 1] if j + 1 < b.joint_count else b.joint_dof_count
        for d in range(d0, d1):
            b.joint_effort_limit[d] = float(b.joint_effort_limit[d]) * float(scale)


def friction_as_damping(b: newton.ModelBuilder, ref_speed: float | None = None) -> dict[str, float]:
    """Replace the dry friction (MuJoCo ``frictionloss``) of every actuated joint of ``b`` with a
    viscous damping of the same torque at ``ref_speed`` [rad/s] (None: the joint's maximum speed):
    ``damping += friction / ref_speed`` [N m s/rad], ``friction = 0``.

    Dry friction costs MuJoCo one constraint row per DOF and world at every step; a damping is a
    passive force, no row. At the joint's maximum speed (the fastest the policy drives it) both
    resist alike; slower, the damping resists less. Returns the added damping per joint name.
    A friction on a joint that is not actuated is refused (it has no maximum speed)."""
    speeds = dict(zip(robot.ACTUATED_JOINTS, robot.max_joint_speeds(), strict=True))
    added = {}
    for j, name in enumerate(short_names(b.joint_label)):
        d0, d1 = b.joint_qd_start[j], b.joint_qd_start[j + 1] if j + 1 < b.joint_count else b.joint_dof_count
        for d in range(d0, d1):
            f = float(b.joint_friction[d])
            if f == 0.0:
                continue
            if name not in speeds:
                raise ValueError(f"joint {name} has a friction of {f} N m but no maximum speed")
            c = f / float(ref_speed if ref_speed is not None else speeds[name])
            b.joint_damping[d] = float(b.joint_damping[d]) + c
            b.joint_friction[d] = 0.0
            added[name] = c
    return added
