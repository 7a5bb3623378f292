"""The kernel launches of :class:`~warpfall.sim.env.FallEnv`: a control step's 16 substeps (targets,
physics, contact sensor, joint torques, damage maxima), the episode end (rewards, end rule, faults,
peaks, which worlds reset), a reset (episode buffers, start states, perturbations) and the
observation.

A base class of FallEnv, on the buffers its constructor allocates: the env's file says what the env
holds and offers, this one in which order the device computes it.
"""

from __future__ import annotations

import math

import newton
import warp as wp

from kernels.control import advance_joint_targets, compute_joint_targets
from kernels.damage import record_episode_peaks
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
from warpfall.sim.config import NOISY_OBS
from warpfall.sim.damage import launch_accumulate_damage, launch_joint_torques

NO_HEIGHT_LIMIT = 1e30  # [m] the ground rule's centre-of-mass bound when EnvConfig.ground_com_height is None


class FallEnvLaunches:
    """The launch sequence of :class:`~warpfall.sim.env.FallEnv` (its attributes, its device)."""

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
            launch_joint_torques(
                self.wp_device,
                W,
                mjd.nefc,
                [mjd.efc.type, mjd.efc.id, mjd.efc.force],
                [mjd.qfrc_actuator, mjd.qfrc_passive],
                self._joint_slots,
                [self._total_torque, self._drive_torque],
            )
            # 5. damage maxima
            launch_accumulate_damage(
                cfg,
                self.wp_device,
                W,
                [self.sensor.force_matrix, self.body_count, self._damage_body, self._touch_body],
                [self._total_torque, self._drive_torque, self._active],
                list(self._maxima.values()),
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
        boxes = self._boxes
        wp.launch(
            sample_initial_states,
            dim=W,
            device=self.wp_device,
            inputs=[
                self._reset_mask,
                int(cfg.seed),
                self._rng_key,
                self._episode_index,
                boxes.lo,
                boxes.hi,
                boxes.start,
                boxes.count,
                boxes.symmetric,
                tmin,
                tmax,
                self._ball_z + cfg.drop_height,
                self._root_z + cfg.drop_height,
                self._act_coord,
                lay.coords_per_world,
                lay.dofs_per_world,
                self._grid_values,
                self._cluster_table,
                boxes.pose_id,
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
