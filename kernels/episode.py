"""Warp kernels of the episode: rewards and termination, resets, observations."""

import warp as wp

END_REST = wp.constant(0)
"""End rule: a non-ball body has touched the ground and the base is at rest (the evaluation's)."""
END_GROUND = wp.constant(1)
"""End rule: the robot lies on the ground (its centre of mass low), slow, with no new force peak for
a quiet time (training)."""
END_TIME = wp.constant(2)
"""End rule: none; every episode runs to the time limit (the reference of the end rules)."""


@wp.kernel
def evaluate_episodes(
    joint_qd: wp.array[wp.float32],
    act_dof: wp.array[wp.int32],
    dofs_per_world: int,
    body_qd: wp.array[wp.spatial_vector],
    body_count: int,
    root_body: int,
    touched: wp.array[wp.int32],
    com_height: wp.array[wp.float32],
    substep_count: wp.array[wp.int32],
    max_substeps: int,
    end_rule: wp.array[wp.int32],
    rest_lin_speed: float,
    rest_ang_speed: float,
    ground_lin_speed: float,
    ground_ang_speed: float,
    ground_com_height: float,
    quiet_time: float,
    rest_steps: int,
    dt: float,
    dense_reward: wp.array[wp.int32],
    bootstrap_time_limit: wp.array[wp.int32],
    w_m: float,
    w_eb: float,
    w_ej: float,
    r_eb: wp.array[wp.float32],
    r_ej: wp.array[wp.float32],
    mcf: wp.array[wp.float32],
    mcf_body: wp.array[wp.int32],
    mcf_time: wp.array[wp.float32],
    auto_reset: int,
    # outputs
    rest_count: wp.array[wp.int32],
    r_eb_paid: wp.array[wp.float32],
    r_ej_paid: wp.array[wp.float32],
    active: wp.array[wp.int32],
    reward: wp.array[wp.float32],
    reward_terms: wp.array2d[wp.float32],
    done: wp.array[wp.bool],
    timeout: wp.array[wp.bool],
    time_limit: wp.array[wp.bool],
    ep_stats: wp.array2d[wp.float32],
):
    """Reward of one control step and the end-of-episode test, one thread per world.

    ``reward = w_m * r_m`` every step with ``r_m = ||qd||`` of the 14 actuated joints [rad/s], plus
    the damage terms: with ``dense_reward[w] == 0`` the lump ``w_eb * r_eb + w_ej * r_ej`` at the end
    of the episode (the paper); with ``dense_reward[w] != 0`` each step pays the growth of the running
    maxima, ``w_eb * (r_eb - r_eb_paid) + w_ej * (r_ej - r_ej_paid)``, so that the undiscounted sum of
    an episode is the same lump. ``reward_terms`` ``(world_count, 3)`` holds the weighted terms
    (m, eb, ej).

    The episode ends (terminated) after ``rest_steps`` consecutive control steps that pass the
    world's ``end_rule[w]``: :data:`END_REST`, a non-ball body has touched the ground and the root is
    at rest (``|v| < rest_lin_speed`` m/s, ``|w| < rest_ang_speed`` rad/s); :data:`END_GROUND`, a
    non-ball body has touched, the root is slow (``ground_lin_speed``, ``ground_ang_speed``), the
    centre of mass is below ``ground_com_height`` [m] (lying, not propped on an arm: a propped robot
    can still topple onto a larger impact) and the episode's largest force (Mcf) is at least
    ``quiet_time`` [s] old; :data:`END_TIME`, never.
    Otherwise it ends at
    ``max_substeps`` (``time_limit``); ``timeout`` (return to be bootstrapped) is set there only
    where ``bootstrap_time_limit[w] != 0``, since the lump is paid on that step. ``ep_stats``
    ``(world_count, 6)`` receives the finished episode's (r_eb, r_ej, Mcf, impact body, impact time
    [s], length [s]). With ``auto_reset == 0`` a finished world becomes inactive (its stats stay
    frozen) instead of being reset.
    """
    env_id = wp.tid()
    if active[env_id] == 0:
        reward[env_id] = 0.0
        reward_terms[env_id, 0] = 0.0
        reward_terms[env_id, 1] = 0.0
        reward_terms[env_id, 2] = 0.0
        done[env_id] = False
        timeout[env_id] = False
        time_limit[env_id] = False
        return
    sq = float(0.0)
    for i in range(act_dof.shape[0]):
        v = joint_qd[env_id * dofs_per_world + act_dof[i]]
        sq += v * v
    r_m = wp.sqrt(sq)

    twist = body_qd[env_id * body_count + root_body]
    lin = wp.length(wp.spatial_top(twist))
    ang = wp.length(wp.spatial_bottom(twist))
    passes = bool(False)
    if end_rule[env_id] == END_GROUND:
        quiet = float(substep_count[env_id]) * dt - mcf_time[env_id] >= quiet_time
        low = com_height[env_id] < ground_com_height
        passes = quiet and low and lin < ground_lin_speed and ang < ground_ang_speed
    elif end_rule[env_id] == END_REST:
        passes = lin < rest_lin_speed and ang < rest_ang_speed
    rc = int(0)
    if touched[env_id] != 0 and passes:
        rc = rest_count[env_id] + 1
    rest_count[env_id] = rc

    terminated = rc >= rest_steps
    timed_out = (not terminated) and substep_count[env_id] >= max_substeps
    finished = terminated or timed_out
    t_m = w_m * r_m
    t_eb = float(0.0)
    t_ej = float(0.0)
    if dense_reward[env_id] != 0:
        t_eb = w_eb * (r_eb[env_id] - r_eb_paid[env_id])
        t_ej = w_ej * (r_ej[env_id] - r_ej_paid[env_id])
        r_eb_paid[env_id] = r_eb[env_id]
        r_ej_paid[env_id] = r_ej[env_id]
    elif finished:
        t_eb = w_eb * r_eb[env_id]
        t_ej = w_ej * r_ej[env_id]
    if finished:
        ep_stats[env_id, 0] = r_eb[env_id]
        ep_stats[env_id, 1] = r_ej[env_id]
        ep_stats[env_id, 2] = mcf[env_id]
        ep_stats[env_id, 3] = float(mcf_body[env_id])
        ep_stats[env_id, 4] = mcf_time[env_id]
        ep_stats[env_id, 5] = float(substep_count[env_id]) * dt
        if auto_reset == 0:
            active[env_id] = 0
    reward[env_id] = t_m + t_eb + t_ej
    reward_terms[env_id, 0] = t_m
    reward_terms[env_id, 1] = t_eb
    reward_terms[env_id, 2] = t_ej
    done[env_id] = finished
    timeout[env_id] = timed_out and bootstrap_time_limit[env_id] != 0
    time_limit[env_id] = timed_out


@wp.kernel
def compute_com_heights(
    body_q: wp.array[wp.transform],
    body_com: wp.array[wp.vec3],
    body_mass: wp.array[wp.float32],
    body_count: int,
    # outputs
    com_height: wp.array[wp.float32],
):
    """Height [m] of each world's centre of mass, ``sum m_b z_b / sum m_b`` over its ``body_count``
    bodies (world-major), ``z_b`` that of body ``b``'s centre of mass (``body_com``, body frame);
    ``com_height`` ``(world_count,)``."""
    env_id = wp.tid()
    mz = float(0.0)
    m = float(0.0)
    for b in range(body_count):
        i = env_id * body_count + b
        mz += body_mass[i] * wp.transform_point(body_q[i], body_com[i])[2]
        m += body_mass[i]
    com_height[env_id] = mz / m


@wp.kernel
def detect_faults(
    joint_q: wp.array[wp.float32],
    joint_qd: wp.array[wp.float32],
    coords_per_world: int,
    dofs_per_world: int,
    auto_reset: int,
    # outputs
    fault: wp.array[wp.bool],
    active: wp.array[wp.int32],
    reward: wp.array[wp.float32],
    reward_terms: wp.array2d[wp.float32],
    done: wp.array[wp.bool],
    timeout: wp.array[wp.bool],
    ep_stats: wp.array2d[wp.float32],
):
    """Worlds whose state is no longer finite (NaN or inf) end their episode as a truncation.

    Runs after :func:`evaluate_episodes` and overrides its outputs for such a world: ``done`` and
    ``timeout`` (so PPO bootstraps instead of learning from garbage), zero reward, and a NaN
    ``ep_stats`` row (so no statistic silently averages it in). With ``auto_reset == 0`` the world
    becomes inactive. Inactive worlds are not examined. ``fault`` ``(world_count,)`` flags them.
    """
    env_id = wp.tid()
    bad = bool(False)
    if active[env_id] != 0:
        for c in range(coords_per_world):
            if not wp.isfinite(joint_q[env_id * coords_per_world + c]):
                bad = True
        for d in range(dofs_per_world):
            if not wp.isfinite(joint_qd[env_id * dofs_per_world + d]):
                bad = True
    fault[env_id] = bad
    if not bad:
        return
    nan = wp.nan
    for k in range(ep_stats.shape[1]):
        ep_stats[env_id, k] = nan
    for k in range(reward_terms.shape[1]):
        reward_terms[env_id, k] = 0.0
    reward[env_id] = 0.0
    done[env_id] = True
    timeout[env_id] = True
    if auto_reset == 0:
        active[env_id] = 0


@wp.func
def nearest_grid_index(grid_values: wp.array2d[wp.float32], j: int, q: float) -> int:
    """Index of the grid value of joint ``j`` nearest to ``q``; a value on a midpoint goes up."""
    best = int(0)
    best_d = wp.abs(q - grid_values[j, 0])
    for v in range(1, grid_values.shape[1]):
        dist = wp.abs(q - grid_values[j, v])
        if dist <= best_d:
            best_d = dist
            best = v
    return best


@wp.kernel
def sample_initial_states(
    reset_mask: wp.array[wp.bool],
    seed: int,
    rng_key: wp.array[wp.int32],
    episode_index: wp.array[wp.int32],
    pose_lo: wp.array2d[wp.float32],
    pose_hi: wp.array2d[wp.float32],
    pose_box_start: wp.array[wp.int32],
    pose_box_count: wp.array[wp.int32],
    symmetric: int,
    tilt_min: float,
    tilt_max: float,
    ball_center_z: float,
    root_z: float,
    act_coord: wp.array[wp.int32],
    coords_per_world: int,
    dofs_per_world: int,
    grid_values: wp.array2d[wp.float32],
    cluster_table: wp.array[wp.int32],
    box_pose_id: wp.array[wp.int32],
    # outputs
    joint_q: wp.array[wp.float32],
    joint_qd: wp.array[wp.float32],
    joint_target_q: wp.array[wp.float32],
    target_q: wp.array2d[wp.float32],
    cluster_id: wp.array[wp.int32],
):
    """Draw the initial state of each world in ``reset_mask``.

    Arm pose: box ``k`` of ``pose_lo``/``pose_hi`` ``(P, 14)`` [rad], uniform over
    ``pose_box_start[w] + [0, pose_box_count[w])`` (a count of 0: box ``pose_box_start[w]``
    itself, with no draw), then each joint uniform in its box; with
    ``symmetric`` the right arm (first 7) is drawn and the left arm copies it (mirror). Other
    joints at 0. Perturbation: the whole robot tilted about the ball centre by an angle uniform in
    ``[tilt_min, tilt_max]`` [rad] towards a uniform azimuth, at rest. The random stream is a
    function of ``(seed, rng_key[world], episode_index[world])`` only (the key defaults to the
    world index): other worlds never change it, and an episode can be replayed in any batch.
    Draw order: box, right arm, tilt, then (``symmetric == 0``) the left arm, so that a box whose
    left arm equals its right gives the same pose and tilt on both paths.
    ``cluster_id`` gets ``cluster_table[pose id]`` of the grid pose nearest to the drawn right-arm
    4 joints (``grid_values`` ``(4, n)``: equally spaced values, so nearest = inside its midpoint
    interval), or -1 when the table is empty. A table of ``n^8`` entries is indexed by the pair
    ``right id * n^4 + left id`` of the two arms' nearest grid poses (asymmetric poses).
    ``box_pose_id`` ``(P,)``, when not empty, names the table entry of each box instead (its pose id
    or pair id, ``-1``: the nearest grid pose as above): a start moved out of its grid pose's
    interval keeps its pose's cluster.
    """
    env_id = wp.tid()
    if not reset_mask[env_id]:
        return
    rng = wp.rand_init(seed * 1000003 + episode_index[env_id], rng_key[env_id])
    k = pose_box_start[env_id]
    n_box = pose_box_count[env_id]
    if n_box > 0:
        k = k + wp.randi(rng, 0, n_box)
    n_act = act_coord.shape[0]
    half = n_act // 2
    base_q = env_id * coords_per_world
    # the right arm, and its mirror (a copy) when symmetric
    for i in range(half):
        q = wp.randf(rng, pose_lo[k, i], pose_hi[k, i])
        target_q[env_id, i] = q
        if symmetric != 0:
            target_q[env_id, half + i] = q
    # the tilt next, so that it does not depend on ``symmetric``
    angle = wp.randf(rng, tilt_min, tilt_max)
    azimuth = wp.randf(rng, 0.0, 2.0 * wp.pi)
    if symmetric == 0:
        for i in range(half, n_act):
            target_q[env_id, i] = wp.randf(rng, pose_lo[k, i], pose_hi[k, i])
    # all coordinates to rest, then the arm pose
    for c in range(coords_per_world):
        joint_q[base_q + c] = 0.0
    for dof in range(dofs_per_world):
        joint_qd[env_id * dofs_per_world + dof] = 0.0
    for i in range(n_act):
        q = target_q[env_id, i]
        joint_q[base_q + act_coord[i]] = q
        joint_target_q[base_q + act_coord[i]] = q

    # tilt about the ball centre c: p = c + R (p0 - c), orientation R
    axis = wp.vec3(-wp.sin(azimuth), wp.cos(azimuth), 0.0)
    rot = wp.quat_from_axis_angle(axis, angle)
    centre = wp.vec3(0.0, 0.0, ball_center_z)
    p = centre + wp.quat_rotate(rot, wp.vec3(0.0, 0.0, root_z - ball_center_z))
    joint_q[base_q + 0] = p[0]
    joint_q[base_q + 1] = p[1]
    joint_q[base_q + 2] = p[2]
    joint_q[base_q + 3] = rot[0]
    joint_q[base_q + 4] = rot[1]
    joint_q[base_q + 5] = rot[2]
    joint_q[base_q + 6] = rot[3]
    # the ball joint (coordinates 7..10): identity quaternion (x, y, z, w)
    joint_q[base_q + 10] = 1.0

    cid = int(-1)
    n_table = cluster_table.shape[0]
    if n_table > 0:
        n_val = grid_values.shape[1]
        n_joint = grid_values.shape[0]
        pose_id = int(0)
        for j in range(n_joint):
            pose_id = pose_id * n_val + nearest_grid_index(grid_values, j, target_q[env_id, j])
        n_pose = int(1)
        for _j in range(n_joint):
            n_pose = n_pose * n_val
        if n_table > n_pose:  # a table of (right, left) grid-pose pairs
            left_id = int(0)
            for j in range(n_joint):
                left_id = left_id * n_val + nearest_grid_index(grid_values, j, target_q[env_id, half + j])
            pose_id = pose_id * n_pose + left_id
        if box_pose_id.shape[0] > 0:
            if box_pose_id[k] >= 0:
                pose_id = box_pose_id[k]
        cid = cluster_table[pose_id]
    cluster_id[env_id] = cid


@wp.kernel
def reset_episode_buffers(
    reset_mask: wp.array[wp.bool],
    # outputs
    r_eb: wp.array[wp.float32],
    r_ej: wp.array[wp.float32],
    r_eb_paid: wp.array[wp.float32],
    r_ej_paid: wp.array[wp.float32],
    mcf: wp.array[wp.float32],
    mcf_body: wp.array[wp.int32],
    mcf_time: wp.array[wp.float32],
    body_max_fz: wp.array2d[wp.float32],
    touched: wp.array[wp.int32],
    joint_force_prev: wp.array2d[wp.float32],
    joint_peak: wp.array2d[wp.float32],
    substep_count: wp.array[wp.int32],
    rest_count: wp.array[wp.int32],
    prev_action: wp.array2d[wp.float32],
    active: wp.array[wp.int32],
    episode_index: wp.array[wp.int32],
):
    """Clear the per-episode accumulators of the worlds in ``reset_mask`` and count the episode."""
    env_id = wp.tid()
    if not reset_mask[env_id]:
        return
    r_eb[env_id] = 0.0
    r_ej[env_id] = 0.0
    r_eb_paid[env_id] = 0.0
    r_ej_paid[env_id] = 0.0
    mcf[env_id] = 0.0
    mcf_body[env_id] = -1
    mcf_time[env_id] = 0.0
    for b in range(body_max_fz.shape[1]):
        body_max_fz[env_id, b] = 0.0
    for i in range(joint_force_prev.shape[1]):
        joint_force_prev[env_id, i] = 0.0
        prev_action[env_id, i] = 0.0
    for i in range(joint_peak.shape[1]):
        joint_peak[env_id, i] = 0.0
    touched[env_id] = 0
    substep_count[env_id] = 0
    rest_count[env_id] = 0
    active[env_id] = 1
    episode_index[env_id] = episode_index[env_id] + 1


@wp.kernel
def select_resets(
    done: wp.array[wp.bool],
    auto_reset: int,
    # outputs
    reset_mask: wp.array[wp.bool],
    world_mask: wp.array[wp.bool],
):
    """``reset_mask = done and auto_reset``; ``world_mask`` is the same with the extra global-world slot."""
    env_id = wp.tid()
    m = done[env_id] and auto_reset != 0
    reset_mask[env_id] = m
    world_mask[env_id] = m


@wp.kernel
def compute_observations(
    joint_q: wp.array[wp.float32],
    joint_qd: wp.array[wp.float32],
    act_coord: wp.array[wp.int32],
    act_dof: wp.array[wp.int32],
    coords_per_world: int,
    dofs_per_world: int,
    body_q: wp.array[wp.transform],
    body_qd: wp.array[wp.spatial_vector],
    body_count: int,
    root_body: int,
    prev_action: wp.array2d[wp.float32],
    cluster_id: wp.array[wp.int32],
    num_clusters: int,
    # outputs
    obs: wp.array2d[wp.float32],
):
    """Observation vector ``(world_count, 52 + num_clusters)``; layout: :class:`warpfall.sim.env.FallEnv`."""
    env_id = wp.tid()
    n = act_coord.shape[0]
    for i in range(n):
        obs[env_id, i] = joint_q[env_id * coords_per_world + act_coord[i]]
        obs[env_id, n + i] = joint_qd[env_id * dofs_per_world + act_dof[i]]
    x = body_q[env_id * body_count + root_body]
    rot = wp.transform_get_rotation(x)
    twist = body_qd[env_id * body_count + root_body]
    lin = wp.quat_rotate_inv(rot, wp.spatial_top(twist))
    ang = wp.quat_rotate_inv(rot, wp.spatial_bottom(twist))
    o = 2 * n
    obs[env_id, o + 0] = rot[0]
    obs[env_id, o + 1] = rot[1]
    obs[env_id, o + 2] = rot[2]
    obs[env_id, o + 3] = rot[3]
    for k in range(3):
        obs[env_id, o + 4 + k] = lin[k]
        obs[env_id, o + 7 + k] = ang[k]
    o = o + 10
    for i in range(n):
        obs[env_id, o + i] = prev_action[env_id, i]
    o = o + n
    for c in range(num_clusters):
        obs[env_id, o + c] = 0.0
    cid = cluster_id[env_id]
    if cid >= 0 and cid < num_clusters:
        obs[env_id, o + cid] = 1.0
