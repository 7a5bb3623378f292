"""The vectorised fall environment: ``world_count`` Miroki worlds on one Warp device (:class:`FallEnv`).

Its parts live beside it, one job each: Warp start-up (:mod:`~warpfall.sim.device`), the robot from
USD (:mod:`~warpfall.sim.usd_import`), its indices (:mod:`~warpfall.sim.layout`), the replicated
worlds and their solver (:mod:`~warpfall.sim.worlds`), the damage launches
(:mod:`~warpfall.sim.damage`), the start-pose boxes (:mod:`~warpfall.sim.pose_boxes`) and the
kernel launches of a step (:mod:`~warpfall.sim.env_launches`). Their names are re-exported here,
where callers have always imported them from.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import torch
import warp as wp

from warpfall.sim import robot
from warpfall.sim.config import (
    END_RULES,
    EPISODE_STATS,
    NUM_BASE_OBS,
    WORLD_OPTIONS,
    EnvConfig,
)
from warpfall.sim.damage import body_masks, damage_maxima, joint_slot_tables, launch_accumulate_damage
from warpfall.sim.device import init_warp, resolve_device
from warpfall.sim.env_launches import FallEnvLaunches
from warpfall.sim.layout import RobotLayout
from warpfall.sim.pair_classes import exclude_pair_classes
from warpfall.sim.perturbations import WorldPerturbations
from warpfall.sim.pose_boxes import PoseBoxes
from warpfall.sim.robot import ModelFileError
from warpfall.sim.usd_import import (
    friction_as_damping,
    joint_dof,
    load_robot_builder,
    scale_arm_efforts,
    set_ball_damping,
)
from warpfall.sim.worlds import build_worlds, make_solver

__all__ = [
    "EnvConfig",
    "FallEnv",
    "ModelFileError",
    "RobotLayout",
    "init_warp",
    "joint_slot_tables",
    "launch_accumulate_damage",
    "load_robot_builder",
    "make_solver",
    "resolve_device",
    "set_ball_damping",
]


class FallEnv(FallEnvLaunches):
    """``world_count`` falling Miroki ballbots, stepped at 200 Hz and controlled at 12.5 Hz.

    **Solver.** Newton's :class:`~newton.solvers.SolverMuJoCo` on MuJoCo Warp: a reduced-coordinate
    solver with soft, convex-optimised contacts (Newton solver, implicit-fast integration). At the
    paper's 200 Hz it gives stable resting contact (summed ground force = m·g to 0.1 %) and
    impact-force peaks that converge with step size, while Featherstone needs ~2 kHz and XPBD's
    contact forces are noisy; its per-contact forces are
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

    **Perturbations** (:data:`~warpfall.sim.config.PERTURBATIONS`, docs/ROBUSTNESS.md): body masses, contact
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
        if cfg.effort_scale != 1.0:  # weaker arm motors (the default leaves the model untouched)
            scale_arm_efforts(robot_builder, cfg.effort_scale)
        exclude_pair_classes(robot_builder, cfg.exclude_pairs)  # speed options: none by default
        if cfg.joint_friction == "damping":
            friction_as_damping(robot_builder, cfg.friction_ref_speed)
        self._ball_dof = joint_dof(robot_builder, "ball_joint")
        self.layout = lay = RobotLayout.from_builder(robot_builder)
        worlds = build_worlds(robot_builder, cfg, self.wp_device)
        self.model, self.solver = worlds.model, worlds.solver
        self.state_0, self.state_1, self.control = worlds.state_0, worlds.state_1, worlds.control
        self.pipeline, self.contacts = worlds.pipeline, worlds.contacts
        self.observables, self.sensor = worlds.observables, worlds.sensor
        self.body_count = nb = len(lay.body_names)
        self.total_mass = float(sum(lay.body_masses))
        self.num_actions = len(robot.ACTUATED_JOINTS)
        self.num_obs = NUM_BASE_OBS + cfg.num_clusters
        self.root_body = lay.body_index("base")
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
        damage, touch = body_masks(lay, cfg.damage_ball)
        self._damage_body = arr(None, wp.int32, damage)
        self._touch_body = arr(None, wp.int32, touch)

        # per-world buffers
        self.actions_wp = arr((W, n))
        self._target_q = arr((W, n))
        self._target_final = arr((W, n))
        self._target_step = arr((W, n))
        self._prev_action = arr((W, n))
        # the damage measure's running maxima (kernels/damage.py), in its output order
        self._maxima = damage_maxima(W, nb, d)
        (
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
        ) = self._maxima.values()
        self._r_eb_paid = arr(W)
        self._r_ej_paid = arr(W)
        self._com_height = arr(W, wp.float32)  # [m] (compute_com_heights, each control step)
        # joint torques [N m] of the substep (compute_joint_torques) and their per-episode maxima
        nl = len(robot.LOADED_JOINTS)
        self._joint_slots = joint_slot_tables(self.solver.mj_model, d)
        self._total_torque = arr((W, nl))
        self._drive_torque = arr((W, n))
        self.episode_joint_peak_wp = arr((W, nl))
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
        self._rng_key = arr(None, wp.int32, np.arange(W, dtype=np.int32))
        self._grid_values = arr((4, 5))
        self._cluster_table = arr(0, wp.int32)
        # until set_pose_boxes: the rest pose (arms hanging, every joint at 0)
        rest = np.clip(np.zeros((1, n), np.float32), lay.lower, lay.upper).astype(np.float32)
        self.set_pose_boxes(rest, rest)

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
        self._boxes = PoseBoxes.per_world(
            self.layout, self.world_count, lo, hi, choice, symmetric, pose_ids, self.wp_device
        )

    def set_block_pose_boxes(
        self, blocks: list[tuple[np.ndarray, np.ndarray]], symmetric: bool = True
    ) -> None:
        """One set of pose boxes per block of worlds: ``world_count`` splits into ``len(blocks)``
        equal, consecutive blocks, and block ``b`` draws uniformly among its own boxes
        ``blocks[b] = (lo, hi)``, each ``(P_b, 14)`` [rad] (all members of a clustering in one
        simulation, :mod:`warpfall.ppo.concurrent`).
        """
        self._boxes = PoseBoxes.per_block(self.layout, self.world_count, blocks, symmetric, self.wp_device)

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

    def set_episode_keys(self, poses: np.ndarray, episode_ids: np.ndarray, episodes: int) -> None:
        """World ``w`` draws the perturbations of episode ``episode_ids[w]`` of pose ``poses[w]``
        (its key ``poses[w] * episodes + episode_ids[w]``, :meth:`set_rng_keys`): the same falls
        whatever the batch, so free fall and every method meet the same perturbations."""
        keys = np.asarray(poses, np.int64) * episodes + np.asarray(episode_ids, np.int64)
        self.set_rng_keys(keys.astype(np.int32))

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
