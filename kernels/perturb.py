"""Warp kernels of the perturbations (docs/ROBUSTNESS.md): per-episode model parameters, latency, noise, push.

Every draw comes from a stream of its own, a function of ``(seed, rng_key[world], episode_index[world])``
like the pose and tilt of :func:`kernels.episode.sample_initial_states`, but apart from it: a
perturbation never changes the pose or tilt an episode draws, and free fall and every policy meet the
same perturbed robot.
"""

import warp as wp

PERTURB_STREAM = wp.constant(1 << 24)
"""Offset of the perturbation stream's key (keys stay below 2^24: 625 poses x 26843 episodes)."""
NOISE_STREAM = wp.constant(2 << 24)
"""Offset of the observation-noise stream's key."""


@wp.func
def episode_stream(seed: int, rng_key: int, episode: int, stream: int) -> wp.uint32:
    """The random state of one world's episode in ``stream`` (the pose stream has offset 0)."""
    return wp.rand_init(seed * 1000003 + episode, rng_key + stream)


@wp.kernel
def sample_perturbations(
    reset_mask: wp.array[wp.bool],
    seed: int,
    rng_key: wp.array[wp.int32],
    episode_index: wp.array[wp.int32],
    mass_range: wp.vec2,
    timeconst_range: wp.vec2,
    dampratio_range: wp.vec2,
    friction_range: wp.vec2,
    ball_damping_range: wp.vec2,
    latency_range: wp.vec2i,
    push_range: wp.vec2,
    # outputs
    body_scale: wp.array2d[wp.float32],
    solref: wp.array[wp.vec2],
    friction: wp.array[wp.float32],
    ball_damping: wp.array[wp.float32],
    latency: wp.array[wp.int32],
    push_velocity: wp.array[wp.vec3],
):
    """Draw the perturbations of each world in ``reset_mask``, uniformly in each ``(low, high)`` range.

    ``body_scale`` ``(world_count, body_count)`` [1]: one mass factor per body. ``solref``: MuJoCo
    contact (time constant [s], damping ratio [1]). ``friction`` [1]: sliding coefficient.
    ``ball_damping`` [N m s/rad]. ``latency`` [control steps]: an integer in ``[low, high]``.
    ``push_velocity`` [m/s]: horizontal, speed in ``push_range`` towards a uniform azimuth. A range
    with ``low == high`` gives that value exactly. The draws are made in this order, always all of
    them, so that one knob's range never changes another knob's draw.
    """
    env_id = wp.tid()
    if not reset_mask[env_id]:
        return
    rng = episode_stream(seed, rng_key[env_id], episode_index[env_id], PERTURB_STREAM)
    for b in range(body_scale.shape[1]):
        body_scale[env_id, b] = wp.randf(rng, mass_range[0], mass_range[1])
    tc = wp.randf(rng, timeconst_range[0], timeconst_range[1])
    dr = wp.randf(rng, dampratio_range[0], dampratio_range[1])
    solref[env_id] = wp.vec2(tc, dr)
    friction[env_id] = wp.randf(rng, friction_range[0], friction_range[1])
    ball_damping[env_id] = wp.randf(rng, ball_damping_range[0], ball_damping_range[1])
    latency[env_id] = wp.randi(rng, latency_range[0], latency_range[1] + 1)
    speed = wp.randf(rng, push_range[0], push_range[1])
    azimuth = wp.randf(rng, 0.0, 2.0 * wp.pi)
    push_velocity[env_id] = wp.vec3(speed * wp.cos(azimuth), speed * wp.sin(azimuth), 0.0)


@wp.kernel
def scale_body_inertia(
    reset_mask: wp.array[wp.bool],
    body_scale: wp.array2d[wp.float32],
    base_mass: wp.array[wp.float32],
    base_inertia: wp.array[wp.mat33],
    # outputs
    body_mass: wp.array[wp.float32],
    body_inv_mass: wp.array[wp.float32],
    body_inertia: wp.array[wp.mat33],
    body_inv_inertia: wp.array[wp.mat33],
):
    """Newton's flat body arrays ``(world_count * body_count,)`` of the worlds in ``reset_mask``: mass
    and inertia of body ``b`` are ``body_scale[w, b]`` times the model's ``base_*[b]`` (kg, kg m^2)."""
    env_id, b = wp.tid()
    if not reset_mask[env_id]:
        return
    nb = body_scale.shape[1]
    i = env_id * nb + b
    s = body_scale[env_id, b]
    m = base_mass[b] * s
    inertia = base_inertia[b] * s
    body_mass[i] = m
    body_inertia[i] = inertia
    inv_m = float(0.0)
    inv_inertia = wp.mat33(0.0)
    if m > 0.0:
        inv_m = 1.0 / m
        inv_inertia = wp.inverse(inertia)
    body_inv_mass[i] = inv_m
    body_inv_inertia[i] = inv_inertia


@wp.kernel
def set_contact_parameters(
    reset_mask: wp.array[wp.bool],
    solref: wp.array[wp.vec2],
    friction: wp.array[wp.float32],
    # outputs
    geom_solref: wp.array2d[wp.vec2],
    geom_friction: wp.array2d[wp.vec3],
):
    """MuJoCo Warp's per-world geom arrays ``(world_count, geom_count)`` of the worlds in ``reset_mask``:
    every geom of the world (its ground plane included) gets the world's ``solref`` and sliding
    ``friction``, so that every contact has them (MuJoCo mixes two geoms' solref by solmix and takes
    the larger friction; equal values make both rules exact). Torsional and rolling friction stay."""
    env_id, g = wp.tid()
    if not reset_mask[env_id]:
        return
    geom_solref[env_id, g] = solref[env_id]
    f = geom_friction[env_id, g]
    geom_friction[env_id, g] = wp.vec3(friction[env_id], f[1], f[2])


@wp.kernel
def set_ball_damping(
    reset_mask: wp.array[wp.bool],
    damping: wp.array[wp.float32],
    ball_dof: int,
    dofs_per_world: int,
    # outputs
    joint_damping: wp.array[wp.float32],
):
    """Damping [N m s/rad] of the ball's three spherical-joint DOFs (``ball_dof`` ..+2) per world."""
    env_id = wp.tid()
    if not reset_mask[env_id]:
        return
    for k in range(3):
        joint_damping[env_id * dofs_per_world + ball_dof + k] = damping[env_id]


@wp.kernel
def apply_initial_push(
    reset_mask: wp.array[wp.bool],
    push_velocity: wp.array[wp.vec3],
    dofs_per_world: int,
    # outputs
    joint_qd: wp.array[wp.float32],
):
    """Give the free joint of each world in ``reset_mask`` the linear velocity ``push_velocity`` [m/s]
    (world frame; its DOFs 0..2), so that the whole robot starts moving (the arms held)."""
    env_id = wp.tid()
    if not reset_mask[env_id]:
        return
    v = push_velocity[env_id]
    for k in range(3):
        joint_qd[env_id * dofs_per_world + k] = v[k]


@wp.kernel
def delay_actions(
    actions: wp.array2d[wp.float32],
    latency: wp.array[wp.int32],
    # outputs
    held: wp.array2d[wp.float32],
    applied: wp.array2d[wp.float32],
):
    """One control step of action latency: where ``latency[w] == 1`` the ``applied`` action is the
    ``held`` one (the policy's previous action), and the policy's new action is held for the next
    step; elsewhere the action applies at once. Shapes ``(world_count, 14)``."""
    env_id, j = wp.tid()
    a = actions[env_id, j]
    if latency[env_id] != 0:
        applied[env_id, j] = held[env_id, j]
    else:
        applied[env_id, j] = a
    held[env_id, j] = a


@wp.kernel
def clear_held_actions(
    reset_mask: wp.array[wp.bool],
    # outputs
    held: wp.array2d[wp.float32],
):
    """A new episode starts with no action in flight: its first delayed step holds the targets."""
    env_id, j = wp.tid()
    if reset_mask[env_id]:
        held[env_id, j] = 0.0


@wp.kernel
def add_observation_noise(
    seed: int,
    rng_key: wp.array[wp.int32],
    episode_index: wp.array[wp.int32],
    substep_count: wp.array[wp.int32],
    substeps: int,
    std: float,
    count: int,
    # outputs
    obs: wp.array2d[wp.float32],
):
    """Add zero-mean Gaussian noise of standard deviation ``std`` to ``obs[w, 0:count]``.

    The draw is a function of ``(seed, rng_key[w], episode_index[w], control step)`` (the control step
    is ``substep_count[w] / substeps``, 0 at the reset): every step draws anew, reproducibly.
    """
    env_id = wp.tid()
    base = episode_stream(seed, rng_key[env_id], episode_index[env_id], NOISE_STREAM)
    rng = wp.rand_init(wp.int32(wp.randi(base)), substep_count[env_id] / substeps)
    for i in range(count):
        obs[env_id, i] = obs[env_id, i] + std * wp.randn(rng)
