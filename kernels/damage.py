"""Warp kernels of the damage measure (paper §III-B, §III-C), updated every physics substep.

Per world and episode they keep:

* ``r_eb = max_t sum_b ||cf_b(t)||^2``  [N^2]: contact forces on the damage bodies,
* ``r_ej = max_t sum_i ||df_i(t) - df_i(t-1)||^2``  [(N m)^2]: joint-torque change per substep,
* ``Mcf = max_{t,b} |cf_bz(t)|``  [N], with the body index and the time where it occurred,
* the per-body maximum of ``|cf_bz|`` [N] and whether a non-ball body has touched the ground,
* the per-joint maximum of ``|df_j|`` [N m] over the loaded joints (the 14 actuated joints, then
  the passive fingers): what a joint's rating is compared with (joint overload).

``cf_b`` is the force on body ``b`` from the ground (world frame, N). ``df_i`` is the torque that
joint ``i`` carries about its axis [N m]: by default the total one (the paper's "total force acting
on the i-th actuated joint"): drive + end stop (joint-limit constraint) + friction loss + passive
spring and damper, all read from MuJoCo Warp's solution of the substep; the legacy measure counts
the drive alone. ``t`` indexes physics substeps (dt = 1/200 s).
"""

import warp as wp

LIMIT_JOINT = wp.constant(3)
"""``mjtConstraint.mjCNSTR_LIMIT_JOINT``: an end-stop row; its ``efc.id`` is the MuJoCo joint."""
FRICTION_DOF = wp.constant(1)
"""``mjtConstraint.mjCNSTR_FRICTION_DOF``: a friction-loss row; its ``efc.id`` is the MuJoCo DOF."""


@wp.kernel
def compute_joint_torques(
    nefc: wp.array[wp.int32],
    efc_type: wp.array2d[wp.int32],
    efc_id: wp.array2d[wp.int32],
    efc_force: wp.array2d[wp.float32],
    qfrc_actuator: wp.array2d[wp.float32],
    qfrc_passive: wp.array2d[wp.float32],
    joint_slot: wp.array[wp.int32],
    dof_slot: wp.array[wp.int32],
    slot_dof: wp.array[wp.int32],
    # outputs
    total_torque: wp.array2d[wp.float32],
    drive_torque: wp.array2d[wp.float32],
):
    """The torque each loaded joint carries about its axis in this substep, one thread per world.

    Inputs are MuJoCo Warp's ``Data`` of the substep just solved, in MuJoCo order: ``nefc``
    ``(world_count,)`` rows in use, ``efc_*`` ``(world_count, njmax)``, ``qfrc_*`` ``(world_count,
    nv)`` [N m]. ``joint_slot`` ``(njnt,)`` / ``dof_slot`` ``(nv,)`` map a MuJoCo joint / DOF to
    its loaded-joint slot (-1: not loaded); ``slot_dof`` ``(slots,)`` is each slot's DOF.
    Outputs: ``total_torque`` ``(world_count, slots)`` = drive + passive + end stop + friction
    loss; ``drive_torque`` ``(world_count, actuated)`` = ``qfrc_actuator`` alone (the legacy r_ej).
    A hinge's limit and friction rows have a unit Jacobian on its DOF, so their ``efc.force`` is
    the generalized force on that DOF.
    """
    w = wp.tid()
    for s in range(total_torque.shape[1]):
        d = slot_dof[s]
        total_torque[w, s] = qfrc_actuator[w, d] + qfrc_passive[w, d]
    for s in range(drive_torque.shape[1]):
        drive_torque[w, s] = qfrc_actuator[w, slot_dof[s]]
    for r in range(nefc[w]):
        kind = efc_type[w, r]
        s = int(-1)
        if kind == LIMIT_JOINT:
            s = joint_slot[efc_id[w, r]]
        elif kind == FRICTION_DOF:
            s = dof_slot[efc_id[w, r]]
        if s >= 0:
            total_torque[w, s] = total_torque[w, s] + efc_force[w, r]


@wp.kernel
def accumulate_damage(
    contact_force: wp.array2d[wp.vec3],
    body_count: int,
    damage_body: wp.array[wp.int32],
    touch_body: wp.array[wp.int32],
    touch_threshold: float,
    total_torque: wp.array2d[wp.float32],
    drive_torque: wp.array2d[wp.float32],
    yank_total: int,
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
    joint_peak: wp.array2d[wp.float32],
    substep_count: wp.array[wp.int32],
):
    """One substep of the damage maxima, one thread per world.

    Shapes: ``contact_force`` ``(world_count * body_count, 1)`` (SensorContact.force_matrix, ground
    column); ``damage_body``/``touch_body`` ``(body_count,)`` 0/1 masks; ``total_torque``
    ``(world_count, slots)`` and ``drive_torque`` ``(world_count, 14)`` from
    :func:`compute_joint_torques` [N m]; ``yank_total`` 1: ``r_ej`` from the total torque of the 14
    actuated joints, 0: from the drive alone (legacy); ``body_max_fz`` ``(world_count,
    body_count)``. The outputs are running maxima (read, then updated); ``joint_force_prev``
    ``(world_count, 14)`` keeps ``df(t-1)``; ``joint_peak`` ``(world_count, slots)`` is the running
    max of the total ``|df|``; ``substep_count`` is the episode clock in substeps, advanced here
    (this substep ends at ``(substep_count + 1) * dt``). Worlds with ``active == 0`` are left
    untouched.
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
        df = drive_torque[env_id, i]
        if yank_total != 0:
            df = total_torque[env_id, i]
        d = df - joint_force_prev[env_id, i]
        yank += d * d
        joint_force_prev[env_id, i] = df
    for s in range(joint_peak.shape[1]):
        joint_peak[env_id, s] = wp.max(joint_peak[env_id, s], wp.abs(total_torque[env_id, s]))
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


@wp.kernel
def record_episode_peaks(
    done: wp.array[wp.bool],
    fault: wp.array[wp.bool],
    joint_peak: wp.array2d[wp.float32],
    # outputs
    episode_joint_peak: wp.array2d[wp.float32],
):
    """Where an episode ended this step, copy its per-joint torque peaks ``(world_count, slots)``
    [N m] into ``episode_joint_peak`` before the reset clears them (NaN after a fault), one thread
    per world; other rows keep the last finished episode's."""
    w = wp.tid()
    if not done[w]:
        return
    for s in range(joint_peak.shape[1]):
        if fault[w]:
            episode_joint_peak[w, s] = wp.nan
        else:
            episode_joint_peak[w, s] = joint_peak[w, s]
