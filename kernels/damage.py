"""Warp kernels of the damage measure (paper §III-B, §III-C), updated every physics substep.

Per world and episode they keep:

* ``r_eb = max_t sum_b ||cf_b(t)||^2``  [N^2]: contact forces on the damage bodies,
* ``r_ej = max_t sum_i ||df_i(t) - df_i(t-1)||^2``  [(N m)^2]: joint-force change per substep,
* ``Mcf = max_{t,b} |cf_bz(t)|``  [N], with the body index and the time where it occurred,
* the per-body maximum of ``|cf_bz|`` [N] and whether a non-ball body has touched the ground.

``cf_b`` is the force on body ``b`` from the ground (world frame, N); ``df_i`` is the torque the
drive of actuated joint ``i`` applies (N m). ``t`` indexes physics substeps (dt = 1/200 s).
"""

import warp as wp


@wp.kernel
def accumulate_damage(
    contact_force: wp.array2d[wp.vec3],
    body_count: int,
    damage_body: wp.array[wp.int32],
    touch_body: wp.array[wp.int32],
    touch_threshold: float,
    joint_force: wp.array[wp.float32],
    act_dof: wp.array[wp.int32],
    dofs_per_world: int,
    active: wp.array[wp.int32],
    dt: float,
    # outputs
    r_eb: wp.array[wp.float32],
    r_ej: wp.array[wp.float32],
    mcf: wp.array[wp.float32],
    mcf_body: wp.array[wp.int32],
    mcf_time: wp.array[wp.float32],
    body_max_fz: wp.array2d[wp.float32],
    touched: wp.array[wp.int32],
    joint_force_prev: wp.array2d[wp.float32],
    substep_count: wp.array[wp.int32],
):
    """One substep of the damage maxima, one thread per world.

    Shapes: ``contact_force`` ``(world_count * body_count, 1)`` (SensorContact.force_matrix, ground
    column); ``damage_body``/``touch_body`` ``(body_count,)`` 0/1 masks; ``joint_force`` Newton's
    flat ``qfrc_actuator`` ``(world_count * dofs,)``; ``body_max_fz`` ``(world_count, body_count)``.
    The outputs are running maxima (read, then updated); ``joint_force_prev`` ``(world_count, 14)``
    keeps ``df(t-1)``; ``substep_count`` is the episode clock in substeps, advanced here (this
    substep ends at ``(substep_count + 1) * dt``). Worlds with ``active == 0`` are left untouched.
    """
    env_id = wp.tid()
    if active[env_id] == 0:
        return
    t = float(substep_count[env_id] + 1) * dt
    sum_f2 = float(0.0)
    best = mcf[env_id]
    best_body = mcf_body[env_id]
    best_time = mcf_time[env_id]
    hit = touched[env_id]
    for b in range(body_count):
        f = contact_force[env_id * body_count + b, 0]
        fz = wp.abs(f[2])
        if fz > body_max_fz[env_id, b]:
            body_max_fz[env_id, b] = fz
        if touch_body[b] != 0 and fz > touch_threshold:
            hit = 1
        if damage_body[b] != 0:
            sum_f2 += wp.dot(f, f)
            if fz > best:
                best = fz
                best_body = b
                best_time = t
    n = joint_force_prev.shape[1]
    yank = float(0.0)
    for i in range(n):
        df = joint_force[env_id * dofs_per_world + act_dof[i]]
        d = df - joint_force_prev[env_id, i]
        yank += d * d
        joint_force_prev[env_id, i] = df
    # the first substep of an episode has no previous joint force: no yank
    if substep_count[env_id] == 0:
        yank = 0.0
    r_eb[env_id] = wp.max(r_eb[env_id], sum_f2)
    r_ej[env_id] = wp.max(r_ej[env_id], yank)
    mcf[env_id] = best
    mcf_body[env_id] = best_body
    mcf_time[env_id] = best_time
    touched[env_id] = hit
    substep_count[env_id] = substep_count[env_id] + 1
