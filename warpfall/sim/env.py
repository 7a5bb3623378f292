"""The vectorised fall environment: ``world_count`` Miroki worlds on one Warp device."""

from __future__ import annotations

import ctypes
import dataclasses
import math
import os
import sys
import tempfile
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import newton
import numpy as np
import torch
import warp as wp

from kernels.control import advance_joint_targets, compute_joint_targets
from kernels.damage import accumulate_damage, compute_joint_torques, record_episode_peaks
from kernels.episode import (
    compute_com_heights,
    compute_observations,
    detect_faults,
    evaluate_episodes,
    reset_episode_buffers,
    sample_initial_states,
    select_resets,
)
from kernels.perturb import add_observation_noise
from warpfall import paths
from warpfall.sim import robot
from warpfall.sim.config import (
    END_RULES,
    EPISODE_STATS,
    NOISY_OBS,
    NUM_BASE_OBS,
    WORLD_OPTIONS,
    EnvConfig,
)
from warpfall.sim.perturbations import WorldPerturbations
from warpfall.sim.robot import ModelFileError

NO_HEIGHT_LIMIT = 1e30  # [m] the ground rule's centre-of-mass bound when EnvConfig.ground_com_height is None
NO_DRIVER_WARNING = b"Warp CUDA warning: Could not find or load the NVIDIA CUDA driver"
_warp_ready = False


def _has_cuda_driver() -> bool:
    for name in ("libcuda.so.1", "libcuda.so", "nvcuda.dll"):
        try:
            ctypes.CDLL(name)
            return True
        except OSError:
            pass
    return False


@contextmanager
def _native_stderr_without(prefix: bytes):
    """Run the block with file descriptor 2 captured; replay what it wrote, less lines starting with
    ``prefix`` (Warp's native code writes its warnings straight to the descriptor)."""
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            yield
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            kept = [line for line in tmp.read().splitlines(keepends=True) if not line.startswith(prefix)]
            if kept:
                os.write(2, b"".join(kept))


def init_warp() -> None:
    """Initialise Warp once, quietly: no line per compiled module (unless ``WARPFALL_VERBOSE=1``), and
    no native "CUDA driver not found" warning on a machine that has no NVIDIA driver (the CPU is
    then the expected device, not a fault)."""
    global _warp_ready
    if _warp_ready:
        return
    if os.environ.get("WARPFALL_VERBOSE", "0") == "0":
        wp.config.quiet = True
        wp.config.log_level = wp.LOG_WARNING
    if _has_cuda_driver():
        wp.init()
    else:
        with _native_stderr_without(NO_DRIVER_WARNING):
            wp.init()
    _warp_ready = True


def resolve_device(device: str | None) -> str:
    """``None`` -> ``cuda:0`` when CUDA is there, else ``cpu``; an unknown device is refused clearly."""
    init_warp()
    if device is None:
        return "cuda:0" if wp.is_cuda_available() else "cpu"
    names = ["cpu"] + [f"cuda:{i}" for i in range(wp.get_cuda_device_count())]
    if device == "cuda":
        device = "cuda:0"
    if device not in names:
        raise ValueError(f"device {device!r} does not exist here; available: {', '.join(names)}")
    return device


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
    names = [lbl.rsplit("/", 1)[-1] for lbl in b.body_label]
    if len(names) != len(robot.LINKS) or set(names) != {lk.name for lk in robot.LINKS}:
        raise ModelFileError(
            f"{path} holds {len(names)} bodies, not the {len(robot.LINKS)} of the warpfall robot; "
            "regenerate it with `python -m warpfall.sim.robot`"
        )
    return b


def set_ball_damping(b: newton.ModelBuilder, damping: float) -> None:
    """Set the damping [N m s/rad] of the ball's three spherical-joint DOFs in ``b``: the coupling of
    ball and body through the back-driven wheels (the model's 0.05 leaves the ball nearly free)."""
    names = [lbl.rsplit("/", 1)[-1] for lbl in b.joint_label]
    j = names.index("ball_joint")
    d0 = b.joint_qd_start[j]
    for d in range(d0, d0 + 3):
        b.joint_damping[d] = float(damping)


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


def launch_accumulate_damage(
    cfg: EnvConfig, device: str, worlds: int, contacts: list, torques: list, outputs: list
) -> None:
    """One substep of :func:`kernels.damage.accumulate_damage` with ``cfg``'s touch threshold, joint
    term and step: ``contacts`` = (force matrix, body count, damage and touch masks), ``torques`` =
    (total, drive, active), ``outputs`` its running maxima, in its order (FallEnv and MuJoCo C's
    replay, :mod:`warpfall.sim.mjc`, measure with the same launch)."""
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


def make_solver(model: newton.Model, cfg: EnvConfig, **options) -> newton.solvers.SolverMuJoCo:
    """The MuJoCo Warp solver of ``model`` with ``cfg``'s solver settings (iterations, tolerance,
    Jacobian, buffer sizes); ``options`` go to :class:`~newton.solvers.SolverMuJoCo` besides."""
    return newton.solvers.SolverMuJoCo(
        model,
        iterations=cfg.solver_iterations,
        ls_iterations=cfg.solver_ls_iterations,
        tolerance=cfg.solver_tolerance,
        jacobian=cfg.jacobian,
        njmax=cfg.njmax,
        nconmax=cfg.nconmax,
        **options,
    )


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
        names = tuple(lbl.rsplit("/", 1)[-1] for lbl in b.body_label)
        jnames = [lbl.rsplit("/", 1)[-1] for lbl in b.joint_label]
        coord, dof, lo, hi = [], [], [], []
        for name in robot.ACTUATED_JOINTS:
            j = jnames.index(name)
            coord.append(b.joint_q_start[j])
            d = b.joint_qd_start[j]
            dof.append(d)
            lo.append(b.joint_limit_lower[d])
            hi.append(b.joint_limit_upper[d])
        return RobotLayout(
            names,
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


class FallEnv:
    """``world_count`` falling Miroki ballbots, stepped at 200 Hz and controlled at 12.5 Hz.

    **Solver.** Newton's :class:`~newton.solvers.SolverMuJoCo` on MuJoCo Warp: a reduced-coordinate
    solver with soft, convex-optimised contacts (Newton solver, implicit-fast integration). At the
    paper's 200 Hz it gives stable resting contact (summed ground force = m·g to 0.1 %) and
    impact-force peaks that converge with step size, while Featherstone needs ~2 kHz and XPBD's
    contact forces are noisy (``shared/notes/newton-1.8-notes.md``); its per-contact forces are
    the solver's constraint forces, not a penalty estimate, which is what a damage measure needs.
    Contacts are detected at touching distance (``contact_gap`` 0): Newton's default 0.1 m gap
    only recorded pairs that MuJoCo never solves, and cost 80 % of the step rate (docs/SPEED.md).

    **Action** ``(world_count, 14)``: normalised target joint speeds in ``[-1, 1]`` (clipped), times
    each joint's maximum speed (:func:`warpfall.sim.robot.max_joint_speeds`, 3-4 rad/s). Each control
    step ``q* = clamp(q_target + a * v_max * 0.08 s, lower, upper)`` is reached in 16 equal target
    increments, one per substep (paper §III-A). The joint order is
    :data:`warpfall.sim.robot.ACTUATED_JOINTS` (right arm 1-7, left arm 1-7).

    **Observation** ``(world_count, 52 + num_clusters)``:

    ======  ====  ==========================================================
    index   size  quantity
    ======  ====  ==========================================================
    0       14    actuated joint positions [rad]
    14      14    actuated joint velocities [rad/s]
    28      4     root (base) orientation quaternion, world frame (x, y, z, w)
    32      3     root linear velocity in the base frame [m/s]
    35      3     root angular velocity in the base frame [rad/s]
    38      14    previous action (clipped, normalised)
    52      K     one-hot cluster id (``num_clusters`` = K > 0 only)
    ======  ====  ==========================================================

    **Reward** (Table II), terms logged apart as ``reward_terms`` ``(world_count, 3)``:

    ==========================================  ========  ===========================
    term                                        weight    when
    ==========================================  ========  ===========================
    ``r_m = ||qd||`` actuated joints [rad/s]    -0.005    every control step
    ``r_eb = max_t sum_b ||cf_b||^2`` [daN^2]   -0.005    end of episode (or dense)
    ``r_ej = max_t sum_i (df_i - df_i')^2``     -0.05     end of episode (or dense)
    ==========================================  ========  ===========================

    ``cf_b``: ground contact force on body ``b`` per substep; the ball's rolling contact is not
    damage (``damage_ball=False``: it carries m·g whenever the robot stands). ``df_i``: the torque
    actuated joint ``i`` carries about its axis [N m], drive + end stop + friction loss (the
    paper's total joint force; ``joint_torque="drive"``: the drive alone, the legacy term), whose
    per-episode peaks, with the fingers', are ``episode_joint_peak`` ``(world_count, 20)``
    (:data:`~warpfall.sim.robot.LOADED_JOINTS`). ``r_eb`` is in daN^2 in the reward (forces / 10 N),
    which makes ``w_eb r_eb`` O(10^2) as in the paper; all reported statistics are in SI units.
    ``reward_mode="end"`` pays the two damage terms as one lump on the episode's last step (the
    paper); ``"dense"`` (default) pays each control step the growth of the running maxima, so the
    undiscounted episode sum is the same, but the damage is paid when the impact happens.

    **Episodes.** A world starts upright on its ball with an arm pose drawn from its pose boxes
    (:meth:`set_pose_boxes`) and the whole robot tilted about the ball centre by 0.5-2 degrees
    towards a random azimuth (the seeded perturbation). It ends (terminated) after 2 control steps
    that pass the end rule once a non-ball body has touched the ground, or at the 5 s time limit.
    ``end_rule="rest"`` (the evaluation's): the base at rest (|v| < 0.05 m/s, |w| < 0.3 rad/s);
    ``"ground"`` (training's default): the base slow (|v| < 0.3 m/s, |w| < 1 rad/s) and the
    episode's largest force at least 1.25 s old, which moving arms cannot postpone for ever
    (docs/LEARNING.md). ``timeout`` flags the returns to bootstrap: faults, and time-limit steps
    only with ``bootstrap_time_limit``; ``info["time_limit"]`` flags every time-limit end. Only
    finished worlds reset. When a world finishes, its
    ``episode_stats`` row ``(r_eb [N^2], r_ej [(N m)^2], Mcf [N], impact body, impact time [s],
    length [s])`` holds the episode (``Mcf = max_{t,b} |cf_bz|``, over the damage bodies).
    The episode rules (:data:`WORLD_OPTIONS`) may differ between blocks of worlds
    (:meth:`set_block_options`).

    **Perturbations** (issue #22, :data:`~warpfall.sim.config.PERTURBATIONS`): body masses, contact
    solref and friction, ball damping, one step of action latency, observation noise and an initial
    push, each fixed or drawn per episode and world from a stream of its own (pose and tilt draws
    stay the same); :meth:`perturbations` returns the drawn values. None is set by default, and then
    none of their kernels runs.

    The random stream of an episode depends only on ``(seed, world, episode index)``.
    ``obs``, ``reward``, ``done``, ``timeout``, ``episode_stats`` are torch tensors aliasing the
    Warp arrays (no copies). On CUDA the 16 substeps run as one captured CUDA graph.
    """

    def __init__(self, cfg: EnvConfig | None = None, device: str | None = None):
        self.cfg = cfg = cfg or EnvConfig()
        if cfg.world_count <= 0:
            raise ValueError(f"world_count must be a positive integer, got {cfg.world_count}")
        self.wp_device = resolve_device(device)
        self.device = torch.device(self.wp_device)
        W = cfg.world_count
        if self.device.type == "cuda":
            # torch works on Warp's stream: actions written by the policy are seen by the next graph
            # launch and observations read by torch are complete, without host syncs (Warp's stream,
            # not torch's legacy default stream, because CUDA graphs cannot be captured on the latter)
            torch.cuda.set_stream(wp.stream_to_torch(wp.get_stream(self.wp_device)))

        # --- model: one robot imported from USD, replicated into separate worlds, one ground
        robot_builder = load_robot_builder(cfg.model_path, cfg.contact_gap)
        if cfg.ball_damping is not None and not isinstance(cfg.ball_damping, tuple):
            set_ball_damping(robot_builder, cfg.ball_damping)
        jnames = [lbl.rsplit("/", 1)[-1] for lbl in robot_builder.joint_label]
        self._ball_dof = robot_builder.joint_qd_start[jnames.index("ball_joint")]
        self.layout = lay = RobotLayout.from_builder(robot_builder)
        builder = newton.ModelBuilder(up_axis=newton.Axis.Z)
        newton.solvers.SolverMuJoCo.register_custom_attributes(builder)
        builder.replicate(robot_builder, W)
        builder.rigid_gap = cfg.contact_gap
        builder.add_ground_plane()
        with wp.ScopedDevice(self.wp_device):
            self.model = builder.finalize(device=self.wp_device)
            self.solver = make_solver(self.model, cfg)
            self.state_0 = self.model.state()
            self.state_1 = self.model.state()
            self.control = self.model.control()
            self.pipeline = newton.CollisionPipeline(
                self.model, rigid_contact_max=self.solver.get_max_contact_count(), soft_contact_max=0
            )
            self.contacts = self.pipeline.contacts()
            K = self.solver.ObservableKind
            self.observables = self.solver.observables(kinds={K.CONTACT_F}, contacts=self.contacts)
            ground = self.model.shape_count - 1
            self.body_count = nb = len(lay.body_names)
            self.sensor = newton.sensors.SensorContact(
                self.model,
                sensing_bodies=list(range(W * nb)),
                counterpart_shapes=[ground],
                measure_total=False,
                request_contact_attributes=False,
            )
        self.total_mass = float(sum(lay.body_masses))
        self.num_actions = len(robot.ACTUATED_JOINTS)
        self.num_obs = NUM_BASE_OBS + cfg.num_clusters
        self.root_body = lay.body_index("base")
        ball = lay.body_index("ball")
        self.world_count = self.num_envs = W

        d = self.wp_device

        def arr(shape, dtype=wp.float32, values=None):
            if values is not None:
                return wp.array(np.asarray(values), dtype=dtype, device=d)
            return wp.zeros(shape, dtype=dtype, device=d)

        n = self.num_actions
        self._act_coord = arr(None, wp.int32, lay.act_coord)
        self._act_dof = arr(None, wp.int32, lay.act_dof)
        self._lower = arr(None, wp.float32, lay.lower)
        self._upper = arr(None, wp.float32, lay.upper)
        self._action_scale = arr(None, wp.float32, robot.max_joint_speeds())
        damage = [1] * nb
        if not cfg.damage_ball:
            damage[ball] = 0
        touch = [1] * nb
        touch[ball] = 0
        self._damage_body = arr(None, wp.int32, damage)
        self._touch_body = arr(None, wp.int32, touch)

        # per-world buffers
        self.actions_wp = arr((W, n))
        self._target_q = arr((W, n))
        self._target_final = arr((W, n))
        self._target_step = arr((W, n))
        self._prev_action = arr((W, n))
        self._r_eb = arr(W)
        self._r_ej = arr(W)
        self._r_eb_paid = arr(W)
        self._r_ej_paid = arr(W)
        self._mcf = arr(W)
        self._mcf_body = arr(W, wp.int32)
        self._mcf_time = arr(W)
        self.body_max_fz_wp = arr((W, nb))
        self._touched = arr(W, wp.int32)
        self._com_height = arr(W, wp.float32)  # [m] (compute_com_heights, each control step)
        self._jf_prev = arr((W, n))
        # joint torques [N m] of the substep (compute_joint_torques) and their per-episode maxima
        nl = len(robot.LOADED_JOINTS)
        self._joint_slots = joint_slot_tables(self.solver.mj_model, d)
        self._total_torque = arr((W, nl))
        self._drive_torque = arr((W, n))
        self._joint_peak = arr((W, nl))
        self.episode_joint_peak_wp = arr((W, nl))
        self._substeps = arr(W, wp.int32)
        self._rest = arr(W, wp.int32)
        self._active = arr(W, wp.int32)
        self._episode_index = arr(W, wp.int32)
        self._cluster_id = arr(W, wp.int32)
        self.obs_wp = arr((W, self.num_obs))
        self.reward_wp = arr(W)
        self.reward_terms_wp = arr((W, 3))
        self.done_wp = arr(W, wp.bool)
        self.timeout_wp = arr(W, wp.bool)
        self.time_limit_wp = arr(W, wp.bool)
        self.fault_wp = arr(W, wp.bool)
        self.set_block_options([{}])
        self.episode_stats_wp = arr((W, len(EPISODE_STATS)))
        self._reset_mask = arr(W, wp.bool)
        self._world_mask = arr(W + 1, wp.bool)
        self._pose_box_start = arr(W, wp.int32)
        self._pose_box_count = arr(None, wp.int32, np.ones(W, np.int32))
        self._rng_key = arr(None, wp.int32, np.arange(W, dtype=np.int32))
        self._grid_values = arr((4, 5))
        self._cluster_table = arr(0, wp.int32)
        self._box_pose_id = arr(0, wp.int32)
        self._symmetric = 1
        # until set_pose_boxes: the rest pose (arms hanging, every joint at 0)
        rest = np.clip(np.zeros((1, n), np.float32), lay.lower, lay.upper).astype(np.float32)
        self._pose_lo = arr(None, wp.float32, rest)
        self._pose_hi = arr(None, wp.float32, rest)

        # zero-copy torch views
        self.obs = wp.to_torch(self.obs_wp)
        self.reward = wp.to_torch(self.reward_wp)
        self.reward_terms = wp.to_torch(self.reward_terms_wp)
        self.done = wp.to_torch(self.done_wp)
        self.timeout = wp.to_torch(self.timeout_wp)
        self.time_limit = wp.to_torch(self.time_limit_wp)
        self.fault = wp.to_torch(self.fault_wp)
        self.episode_stats = wp.to_torch(self.episode_stats_wp)
        self.episode_joint_peak = wp.to_torch(self.episode_joint_peak_wp)
        self.actions = wp.to_torch(self.actions_wp)
        self.body_max_fz = wp.to_torch(self.body_max_fz_wp)
        self.cluster_id = wp.to_torch(self._cluster_id)
        self.episode_index = wp.to_torch(self._episode_index)
        self._ball_z = robot.BALL_RADIUS
        self._root_z = next(lk.pos[2] for lk in robot.LINKS if lk.name == "base")
        self._graph = None
        self._perturbations = WorldPerturbations(
            self.cfg,
            self.model,
            self.solver,
            self.layout,
            self.world_count,
            self.body_count,
            self.num_actions,
            self._ball_dof,
            self.wp_device,
        )

    def perturbations(self) -> dict[str, np.ndarray]:
        """The perturbations drawn for each world's current episode: :meth:`WorldPerturbations.values`."""
        return self._perturbations.values()

    # ------------------------------------------------------------------ configuration

    def set_pose_boxes(
        self,
        lo: np.ndarray,
        hi: np.ndarray,
        choice: np.ndarray | None = None,
        symmetric: bool = True,
        pose_ids: np.ndarray | None = None,
    ) -> None:
        """Initial arm poses: ``P`` boxes ``lo``/``hi`` ``(P, 14)`` [rad], within the joint limits.

        Each reset draws box ``choice[w]`` for world ``w`` (``-1`` or ``None``: a uniform random box),
        then every joint uniformly inside it; ``symmetric`` draws the right arm and mirrors it.
        ``pose_ids`` ``(P,)``: the grid pose (or pose pair) each box stands for, whose cluster the
        observation shows (:meth:`set_cluster_lookup`); ``None`` or ``-1``: the grid pose nearest
        the drawn values.
        """
        lo, hi = self._checked_pose_boxes(lo, hi)
        ch = np.full(self.world_count, -1, np.int32) if choice is None else np.asarray(choice, np.int32)
        if ch.shape != (self.world_count,) or ch.max() >= lo.shape[0]:
            raise ValueError(f"pose choice must be ({self.world_count},) ints in [-1, {lo.shape[0] - 1}]")
        # choice -1: uniform over all P boxes (start 0, count P); choice c: box c, no draw
        start = np.where(ch < 0, 0, ch)
        count = np.where(ch < 0, lo.shape[0], 0)
        ids = np.zeros(0, np.int32) if pose_ids is None else np.asarray(pose_ids, np.int32)
        if pose_ids is not None and ids.shape != (lo.shape[0],):
            raise ValueError(f"pose_ids must be ({lo.shape[0]},) ints, one per box; got shape {ids.shape}")
        self._upload_pose_boxes(lo, hi, start, count, symmetric, ids)

    def set_block_pose_boxes(
        self, blocks: list[tuple[np.ndarray, np.ndarray]], symmetric: bool = True
    ) -> None:
        """One set of pose boxes per block of worlds: ``world_count`` splits into ``len(blocks)``
        equal, consecutive blocks, and block ``b`` draws uniformly among its own boxes
        ``blocks[b] = (lo, hi)``, each ``(P_b, 14)`` [rad] (all members of a clustering in one
        simulation, :mod:`warpfall.ppo.concurrent`).
        """
        B = len(blocks)
        if B == 0 or self.world_count % B:
            raise ValueError(f"{self.world_count} worlds do not split into {B} equal blocks")
        lo, hi = self._checked_pose_boxes(
            np.concatenate([np.atleast_2d(np.asarray(b[0], np.float32)) for b in blocks]),
            np.concatenate([np.atleast_2d(np.asarray(b[1], np.float32)) for b in blocks]),
        )
        sizes = np.array([np.atleast_2d(b[0]).shape[0] for b in blocks])
        starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
        per = self.world_count // B
        self._upload_pose_boxes(lo, hi, np.repeat(starts, per), np.repeat(sizes, per), symmetric)

    def _checked_pose_boxes(self, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``lo``/``hi`` as ``(P, 14)`` float32, or a ValueError naming the box and joint out of range."""
        lo = np.atleast_2d(np.asarray(lo, np.float32))
        hi = np.atleast_2d(np.asarray(hi, np.float32))
        if lo.shape != hi.shape or lo.ndim != 2 or lo.shape[1] != self.num_actions:
            raise ValueError(f"pose boxes must be (P, {self.num_actions}); got {lo.shape} and {hi.shape}")
        low = np.asarray(self.layout.lower, np.float32) - 1e-6
        up = np.asarray(self.layout.upper, np.float32) + 1e-6
        bad = np.argwhere((lo < low) | (hi > up) | (lo > hi))
        if bad.size:
            p, j = bad[0]
            raise ValueError(
                f"pose box {p}: joint {robot.ACTUATED_JOINTS[j]} = [{lo[p, j]:.4f}, {hi[p, j]:.4f}] rad "
                f"is outside its range [{low[j] + 1e-6:.4f}, {up[j] - 1e-6:.4f}] rad"
            )
        return lo, hi

    def _upload_pose_boxes(
        self,
        lo: np.ndarray,
        hi: np.ndarray,
        start: np.ndarray,
        count: np.ndarray,
        symmetric: bool,
        pose_ids: np.ndarray | None = None,
    ) -> None:
        """Checked boxes, and per world the range ``start + [0, count)`` its resets draw from."""
        d = self.wp_device
        ids = np.zeros(0, np.int32) if pose_ids is None else pose_ids
        self._box_pose_id = wp.array(ids, dtype=wp.int32, device=d)
        self._pose_lo = wp.array(lo, dtype=wp.float32, device=d)
        self._pose_hi = wp.array(hi, dtype=wp.float32, device=d)
        self._pose_box_start = wp.array(np.asarray(start, np.int32), dtype=wp.int32, device=d)
        self._pose_box_count = wp.array(np.asarray(count, np.int32), dtype=wp.int32, device=d)
        self._symmetric = int(symmetric)

    def set_block_options(self, blocks: list[dict]) -> None:
        """Per-block :data:`WORLD_OPTIONS`: ``world_count`` splits into ``len(blocks)`` equal blocks and
        block ``b`` takes ``blocks[b]`` (a dict of some of ``end_rule``, ``reward_mode``,
        ``bootstrap_time_limit``; missing keys keep ``self.cfg``'s value), so that variants of the
        episode rules train side by side in one simulation. Takes effect from the next step.
        """
        B = len(blocks)
        if B == 0 or self.world_count % B:
            raise ValueError(f"{self.world_count} worlds do not split into {B} equal blocks")
        codes = {"end_rule": [], "reward_mode": [], "bootstrap_time_limit": []}
        for b in blocks:
            unknown = set(b) - set(WORLD_OPTIONS)
            if unknown:
                raise ValueError(f"unknown world options {sorted(unknown)}; accepted: {WORLD_OPTIONS}")
            opt = dataclasses.replace(self.cfg, **b)  # validated by EnvConfig.__post_init__
            codes["end_rule"].append(END_RULES[opt.end_rule])
            codes["reward_mode"].append(int(opt.reward_mode == "dense"))
            codes["bootstrap_time_limit"].append(int(opt.bootstrap_time_limit))
        per = self.world_count // B
        d = self.wp_device
        self._end_rule, self._dense_reward, self._bootstrap_time_limit = (
            wp.array(np.repeat(np.asarray(codes[k], np.int32), per), dtype=wp.int32, device=d)
            for k in WORLD_OPTIONS
        )

    def set_rng_keys(self, keys: np.ndarray) -> None:
        """Per-world keys ``(world_count,)`` of the random streams (default: the world index).

        Episode ``e`` of a world with key ``k`` draws the same pose noise and tilt in any batch and
        for any policy: evaluation keys each (pose, episode) pair this way to pair its seeds.
        """
        k = np.asarray(keys, np.int32)
        if k.shape != (self.world_count,):
            raise ValueError(f"rng keys must be ({self.world_count},), got {k.shape}")
        self._rng_key = wp.array(k, dtype=wp.int32, device=self.wp_device)

    def set_cluster_lookup(self, grid_values: np.ndarray, table: np.ndarray) -> None:
        """Cluster id of each reset pose: ``table[pose id]`` of the nearest grid pose.

        ``grid_values`` ``(4, n)`` [rad] (equally spaced per joint), ``table`` ``(n^4,)`` cluster ids
        of the right arm's grid pose, or ``(n^8,)`` ids of the pair ``right id * n^4 + left id`` of
        the two arms' grid poses (asymmetric poses, :mod:`warpfall.study.clustering.gate`).
        """
        gv = np.asarray(grid_values, np.float32)
        tb = np.asarray(table, np.int32)
        if gv.ndim != 2 or gv.shape[0] != 4 or tb.shape not in ((gv.shape[1] ** 4,), (gv.shape[1] ** 8,)):
            raise ValueError(
                f"grid values (4, n) and table (n^4,) or (n^8,) expected; got {gv.shape}, {tb.shape}"
            )
        self._grid_values = wp.array(gv, dtype=wp.float32, device=self.wp_device)
        self._cluster_table = wp.array(tb, dtype=wp.int32, device=self.wp_device)

    # ------------------------------------------------------------------ stepping

    def reset(self, seed: int | None = None) -> torch.Tensor:
        """Reset every world (episode index 0) and return the observation ``(world_count, num_obs)``."""
        if seed is not None:
            self.cfg.seed = int(seed)
        self._episode_index.fill_(-1)
        self._reset_mask.fill_(True)
        self._world_mask.fill_(True)
        self._world_mask[-1:].fill_(False)
        self._reset_worlds()
        self._compute_observations()
        self.done_wp.zero_()
        self.timeout_wp.zero_()
        return self.obs

    def step(self, actions: torch.Tensor | None = None, on_substep=None):
        """One control step (16 substeps). Returns ``(obs, reward, done, timeout, info)``.

        ``info["episode"]`` maps each :data:`EPISODE_STATS` name to ``episode_stats[:, k]`` (valid
        where ``done`` and not ``fault``); ``info["reward_terms"]`` maps m, eb, ej to their weighted
        terms; ``info["fault"]`` flags worlds whose state went non-finite this step (ended as a
        truncation and reset, their statistics NaN).
        The returned tensors alias the environment's buffers and change with the next step.
        ``on_substep(env, k)``, when given, is called after each physics substep ``k`` (the step
        then runs eagerly, not as a graph): recorders read ``env.state_0`` and the contact forces.
        """
        if actions is not None:
            if tuple(actions.shape) != (self.world_count, self.num_actions):
                raise ValueError(
                    f"actions must be ({self.world_count}, {self.num_actions}), got {tuple(actions.shape)}"
                )
            self.actions.copy_(actions)
        if on_substep is not None:
            self._control_step(on_substep)
        else:
            if self._graph is None and self.cfg.use_graph and wp.get_device(self.wp_device).is_cuda:
                with wp.ScopedCapture(device=self.wp_device) as cap:
                    self._control_step()
                self._graph = cap.graph
            if self._graph is not None:
                wp.capture_launch(self._graph)
            else:
                self._control_step()
        self._evaluate_episodes()
        self._reset_worlds()
        self._compute_observations()
        info = {
            "episode": {k: self.episode_stats[:, i] for i, k in enumerate(EPISODE_STATS)},
            "reward_terms": {k: self.reward_terms[:, i] for i, k in enumerate(("m", "eb", "ej"))},
            "fault": self.fault,
            "time_limit": self.time_limit,
        }
        return self.obs, self.reward, self.done, self.timeout, info

    def reset_worlds(self, mask: torch.Tensor) -> None:
        """Start a new episode where ``mask`` ``(world_count,)`` is true; other worlds are untouched."""
        m = torch.as_tensor(mask, dtype=torch.bool, device=self.device)
        wp.to_torch(self._reset_mask).copy_(m)
        wp.to_torch(self._world_mask)[: self.world_count].copy_(m)
        self._reset_worlds()
        self._compute_observations()

    def _control_step(self, on_substep=None) -> None:
        cfg, W, n = self.cfg, self.world_count, self.num_actions
        lay = self.layout
        actions = self._perturbations.delay(self.actions_wp)  # one step late, where drawn so
        # speed actions -> final targets q* and the per-substep increment
        wp.launch(
            compute_joint_targets,
            dim=(W, n),
            device=self.wp_device,
            inputs=[
                actions,
                self._action_scale,
                cfg.action_clip,
                self._lower,
                self._upper,
                cfg.control_dt,
                cfg.substeps,
                self._target_q,
            ],
            outputs=[self._target_final, self._target_step, self._prev_action],
        )
        for k in range(cfg.substeps):
            # 1. one target increment
            wp.launch(
                advance_joint_targets,
                dim=(W, n),
                device=self.wp_device,
                inputs=[
                    self._target_step,
                    self._target_final,
                    k,
                    cfg.substeps,
                    self._act_coord,
                    lay.coords_per_world,
                ],
                outputs=[self.control.joint_target_q, self._target_q],
            )
            # 2. physics (MuJoCo Warp), exporting contact forces and actuator forces
            self.solver.step(
                self.state_0,
                self.state_1,
                self.control,
                self.contacts,
                cfg.physics_dt,
                observables=self.observables,
            )
            # 3. contact force on each body from the ground
            self.sensor.update(self.state_1, self.contacts, observables=self.observables)
            # 4. the torque each loaded joint carries: drive, end stop, friction loss, passive
            mjd = self.solver.mjw_data
            wp.launch(
                compute_joint_torques,
                dim=W,
                device=self.wp_device,
                inputs=[
                    mjd.nefc,
                    mjd.efc.type,
                    mjd.efc.id,
                    mjd.efc.force,
                    mjd.qfrc_actuator,
                    mjd.qfrc_passive,
                    *self._joint_slots,
                ],
                outputs=[self._total_torque, self._drive_torque],
            )
            # 5. damage maxima
            launch_accumulate_damage(
                cfg,
                self.wp_device,
                W,
                [self.sensor.force_matrix, self.body_count, self._damage_body, self._touch_body],
                [self._total_torque, self._drive_torque, self._active],
                [
                    self._r_eb,
                    self._r_ej,
                    self._mcf,
                    self._mcf_body,
                    self._mcf_time,
                    self.body_max_fz_wp,
                    self._touched,
                    self._jf_prev,
                    self._joint_peak,
                    self._substeps,
                ],
            )
            self.state_0, self.state_1 = self.state_1, self.state_0
            if on_substep is not None:
                on_substep(self, k)

    def _evaluate_episodes(self) -> None:
        cfg, lay = self.cfg, self.layout
        s = cfg.force_unit
        # the centre of mass height of every world (the ground rule: lying, not propped)
        wp.launch(
            compute_com_heights,
            dim=self.world_count,
            device=self.wp_device,
            inputs=[self.state_0.body_q, self.model.body_com, self.model.body_mass, self.body_count],
            outputs=[self._com_height],
        )
        # rewards, the end rule and the finished episodes' statistics
        wp.launch(
            evaluate_episodes,
            dim=self.world_count,
            device=self.wp_device,
            inputs=[
                self.state_0.joint_qd,
                self._act_dof,
                lay.dofs_per_world,
                self.state_0.body_qd,
                self.body_count,
                self.root_body,
                self._touched,
                self._com_height,
                self._substeps,
                cfg.max_substeps,
                self._end_rule,
                cfg.rest_lin_speed,
                cfg.rest_ang_speed,
                cfg.ground_lin_speed,
                cfg.ground_ang_speed,
                NO_HEIGHT_LIMIT if cfg.ground_com_height is None else cfg.ground_com_height,
                cfg.quiet_time,
                cfg.rest_steps,
                cfg.physics_dt,
                self._dense_reward,
                self._bootstrap_time_limit,
                cfg.w_m,
                cfg.w_eb / (s * s),
                cfg.w_ej,
                self._r_eb,
                self._r_ej,
                self._mcf,
                self._mcf_body,
                self._mcf_time,
                int(cfg.auto_reset),
            ],
            outputs=[
                self._rest,
                self._r_eb_paid,
                self._r_ej_paid,
                self._active,
                self.reward_wp,
                self.reward_terms_wp,
                self.done_wp,
                self.timeout_wp,
                self.time_limit_wp,
                self.episode_stats_wp,
            ],
        )
        wp.launch(
            detect_faults,
            dim=self.world_count,
            device=self.wp_device,
            inputs=[
                self.state_0.joint_q,
                self.state_0.joint_qd,
                lay.coords_per_world,
                lay.dofs_per_world,
                int(cfg.auto_reset),
            ],
            outputs=[
                self.fault_wp,
                self._active,
                self.reward_wp,
                self.reward_terms_wp,
                self.done_wp,
                self.timeout_wp,
                self.episode_stats_wp,
            ],
        )
        wp.launch(
            record_episode_peaks,
            dim=self.world_count,
            device=self.wp_device,
            inputs=[self.done_wp, self.fault_wp, self._joint_peak],
            outputs=[self.episode_joint_peak_wp],
        )
        wp.launch(
            select_resets,
            dim=self.world_count,
            device=self.wp_device,
            inputs=[self.done_wp, int(cfg.auto_reset)],
            outputs=[self._reset_mask, self._world_mask],
        )

    def _reset_worlds(self) -> None:
        cfg, lay = self.cfg, self.layout
        W = self.world_count
        wp.launch(
            reset_episode_buffers,
            dim=W,
            device=self.wp_device,
            inputs=[self._reset_mask],
            outputs=[
                self._r_eb,
                self._r_ej,
                self._r_eb_paid,
                self._r_ej_paid,
                self._mcf,
                self._mcf_body,
                self._mcf_time,
                self.body_max_fz_wp,
                self._touched,
                self._jf_prev,
                self._joint_peak,
                self._substeps,
                self._rest,
                self._prev_action,
                self._active,
                self._episode_index,
            ],
        )
        tmin, tmax = (math.radians(a) for a in cfg.tilt_deg)
        wp.launch(
            sample_initial_states,
            dim=W,
            device=self.wp_device,
            inputs=[
                self._reset_mask,
                int(cfg.seed),
                self._rng_key,
                self._episode_index,
                self._pose_lo,
                self._pose_hi,
                self._pose_box_start,
                self._pose_box_count,
                self._symmetric,
                tmin,
                tmax,
                self._ball_z + cfg.drop_height,
                self._root_z + cfg.drop_height,
                self._act_coord,
                lay.coords_per_world,
                lay.dofs_per_world,
                self._grid_values,
                self._cluster_table,
                self._box_pose_id,
            ],
            outputs=[
                self.state_0.joint_q,
                self.state_0.joint_qd,
                self.control.joint_target_q,
                self._target_q,
                self._cluster_id,
            ],
        )
        if self._perturbations.any:
            qd = self.state_0.joint_qd
            self._perturbations.apply(self._reset_mask, self._rng_key, self._episode_index, qd)
        newton.eval_fk(
            self.model, self.state_0.joint_q, self.state_0.joint_qd, self.state_0, mask=self._reset_mask
        )
        self.solver.reset(self.state_0, world_mask=self._world_mask, flags=0)

    def _compute_observations(self) -> None:
        lay = self.layout
        wp.launch(
            compute_observations,
            dim=self.world_count,
            device=self.wp_device,
            inputs=[
                self.state_0.joint_q,
                self.state_0.joint_qd,
                self._act_coord,
                self._act_dof,
                lay.coords_per_world,
                lay.dofs_per_world,
                self.state_0.body_q,
                self.state_0.body_qd,
                self.body_count,
                self.root_body,
                self._prev_action,
                self._cluster_id,
                self.cfg.num_clusters,
            ],
            outputs=[self.obs_wp],
        )
        if self.cfg.obs_noise_std > 0.0:
            wp.launch(
                add_observation_noise,
                dim=self.world_count,
                device=self.wp_device,
                inputs=[
                    int(self.cfg.seed),
                    self._rng_key,
                    self._episode_index,
                    self._substeps,
                    self.cfg.substeps,
                    float(self.cfg.obs_noise_std),
                    NOISY_OBS,
                ],
                outputs=[self.obs_wp],
            )

    # ------------------------------------------------------------------ inspection

    def running_stats(self) -> dict[str, np.ndarray]:
        """Statistics of the episodes still running, so far ``(world_count,)`` each: ``r_eb`` [N^2],
        ``r_ej`` [(N m)^2], ``mcf`` [N], ``impact_body`` (index, -1 before a touch-down) and
        ``impact_time`` [s]: what ``episode_stats`` will report, were the episode to end now."""
        return {
            "r_eb": self._r_eb.numpy().copy(),
            "r_ej": self._r_ej.numpy().copy(),
            "mcf": self._mcf.numpy().copy(),
            "impact_body": self._mcf_body.numpy().copy(),
            "impact_time": self._mcf_time.numpy().copy(),
        }

    def contact_forces(self) -> torch.Tensor:
        """Ground contact force on every body at the last substep ``(world_count, body_count, 3)`` [N]."""
        f = wp.to_torch(self.sensor.force_matrix)
        return f.view(self.world_count, self.body_count, 3)
