"""Warp kernels of the arm controller: speed actions to position targets (paper §III-A).

Each control step a policy outputs 14 target joint speeds. They become one final position target
per joint, clamped to the joint limits, that is reached in ``substeps`` equal increments, one per
physics substep.
"""

import warp as wp


@wp.kernel
def compute_joint_targets(
    actions: wp.array2d[wp.float32],
    action_scale: wp.array[wp.float32],
    action_clip: float,
    joint_lower: wp.array[wp.float32],
    joint_upper: wp.array[wp.float32],
    control_dt: float,
    substeps: int,
    target_q_in: wp.array2d[wp.float32],
    # outputs
    target_final: wp.array2d[wp.float32],
    target_step: wp.array2d[wp.float32],
    prev_action: wp.array2d[wp.float32],
):
    """Final target ``q* = clamp(q_t + clip(a) * v_max * dt_ctrl, lower, upper)`` and its per-substep step.

    Shapes: ``actions``, ``target_q_in``, outputs ``(world_count, 14)``; ``action_scale`` (v_max,
    rad/s), ``joint_lower``/``joint_upper`` (rad) ``(14,)``.
    """
    env_id, j = wp.tid()
    a = wp.clamp(actions[env_id, j], -action_clip, action_clip)
    q0 = target_q_in[env_id, j]
    q1 = wp.clamp(q0 + a * action_scale[j] * control_dt, joint_lower[j], joint_upper[j])
    target_final[env_id, j] = q1
    target_step[env_id, j] = (q1 - q0) / float(substeps)
    prev_action[env_id, j] = a


@wp.kernel
def advance_joint_targets(
    target_step: wp.array2d[wp.float32],
    target_final: wp.array2d[wp.float32],
    substep: int,
    substeps: int,
    act_coord: wp.array[wp.int32],
    coords_per_world: int,
    # outputs
    joint_target_q: wp.array[wp.float32],
    target_q: wp.array2d[wp.float32],
):
    """Apply one increment: ``q_target(k) = q* - (substeps - 1 - k) * step`` for substep ``k``.

    Writing the target from the final value (not by accumulation) makes the last substep land
    exactly on ``q*``. ``joint_target_q`` is Newton's flat control array ``(world_count * coords,)``;
    ``target_q`` keeps the current targets ``(world_count, 14)`` for the next control step.
    """
    env_id, j = wp.tid()
    q = target_final[env_id, j] - float(substeps - 1 - substep) * target_step[env_id, j]
    joint_target_q[env_id * coords_per_world + act_coord[j]] = q
    target_q[env_id, j] = q
