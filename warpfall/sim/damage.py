"""The damage measure's launches, one substep at a time: the torque every loaded joint carries, then
the running maxima of contact force and joint-torque change (kernels in :mod:`kernels.damage`).

:class:`~warpfall.sim.env.FallEnv` and MuJoCo C's replay (:mod:`warpfall.sim.mjc`) both measure
through these functions, so that the two simulators count the damage the same way.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from kernels.damage import accumulate_damage, compute_joint_torques
from warpfall.sim import robot
from warpfall.sim.config import EnvConfig
from warpfall.sim.robot import ModelFileError


def body_masks(layout, damage_ball: bool) -> tuple[np.ndarray, np.ndarray]:
    """``(damage, touch)`` ``(bodies,)`` int32 masks over ``layout``'s bodies: whose ground force counts
    as damage (the ball only with ``damage_ball``) and whose contact is a touch-down (never the ball,
    which rolls on the ground whenever the robot stands)."""
    touch = np.ones(len(layout.body_names), np.int32)
    touch[layout.body_index("ball")] = 0
    damage = np.ones_like(touch) if damage_ball else touch.copy()
    return damage, touch


def damage_maxima(worlds: int, bodies: int, device: str) -> dict[str, wp.array]:
    """The running maxima and counters :func:`launch_accumulate_damage` writes, zeroed, in its output
    order: ``r_eb``, ``r_ej``, ``mcf`` [N] with its body and time, per-body ``body_max_fz``,
    ``touched``, the last joint torques ``jf_prev``, per-joint ``joint_peak`` and ``substeps``."""
    n, nl = len(robot.ACTUATED_JOINTS), len(robot.LOADED_JOINTS)
    f32, i32 = wp.float32, wp.int32
    spec = {
        "r_eb": (worlds, f32),
        "r_ej": (worlds, f32),
        "mcf": (worlds, f32),
        "mcf_body": (worlds, i32),
        "mcf_time": (worlds, f32),
        "body_max_fz": ((worlds, bodies), f32),
        "touched": (worlds, i32),
        "jf_prev": ((worlds, n), f32),
        "joint_peak": ((worlds, nl), f32),
        "substeps": (worlds, i32),
    }
    return {k: wp.zeros(shape, dtype=dt, device=device) for k, (shape, dt) in spec.items()}


def joint_slot_tables(mj_model, device: str) -> tuple[wp.array, wp.array, wp.array]:
    """The slot tables of :func:`kernels.damage.compute_joint_torques`: ``joint_slot (njnt,)`` and
    ``dof_slot (nv,)``, the :data:`~warpfall.sim.robot.LOADED_JOINTS` slot of each MuJoCo joint and
    DOF (-1: none), and ``slot_dof (slots,)``, each slot's MuJoCo DOF; found by joint name in the
    solver's MuJoCo model (one world's)."""
    import mujoco

    names = [mujoco.mj_id2name(mj_model, mujoco.mjtObj.mjOBJ_JOINT, j) or "" for j in range(mj_model.njnt)]
    joint_slot = np.full(mj_model.njnt, -1, np.int32)
    dof_slot = np.full(mj_model.nv, -1, np.int32)
    slot_dof = np.zeros(len(robot.LOADED_JOINTS), np.int32)
    for s, jn in enumerate(robot.LOADED_JOINTS):
        found = [j for j, name in enumerate(names) if name == jn or name.endswith("_joints_" + jn)]
        if len(found) != 1:
            raise ModelFileError(
                f"joint {jn!r} is not once in the solver's MuJoCo model ({len(found)} matches)"
            )
        j = found[0]
        joint_slot[j] = s
        dof_slot[mj_model.jnt_dofadr[j]] = s
        slot_dof[s] = mj_model.jnt_dofadr[j]
    return tuple(wp.array(a, dtype=wp.int32, device=device) for a in (joint_slot, dof_slot, slot_dof))


def launch_joint_torques(
    device: str, worlds: int, nefc, efc: list, qfrc: list, slots: tuple, outputs: list
) -> None:
    """One substep of :func:`kernels.damage.compute_joint_torques`: ``nefc`` the constraint rows per
    world, ``efc`` = (row type, row id, row force), ``qfrc`` = (actuator, passive) generalised
    forces, ``slots`` the tables of :func:`joint_slot_tables`, ``outputs`` = (total, drive)."""
    wp.launch(
        compute_joint_torques,
        dim=worlds,
        device=device,
        inputs=[nefc, *efc, *qfrc, *slots],
        outputs=outputs,
    )


def launch_accumulate_damage(
    cfg: EnvConfig, device: str, worlds: int, contacts: list, torques: list, outputs: list
) -> None:
    """One substep of :func:`kernels.damage.accumulate_damage` with ``cfg``'s touch threshold, joint
    term and step: ``contacts`` = (force matrix, body count, damage and touch masks), ``torques`` =
    (total, drive, active), ``outputs`` its running maxima, in its order."""
    force, bodies, damage, touch = contacts
    total, drive, active = torques
    wp.launch(
        accumulate_damage,
        dim=worlds,
        device=device,
        inputs=[
            force,
            bodies,
            damage,
            touch,
            cfg.touch_threshold,
            total,
            drive,
            int(cfg.joint_torque == "total"),
            active,
            cfg.physics_dt,
        ],
        outputs=outputs,
    )
