"""The perturbations of a :class:`~warpfall.sim.env.FallEnv` (docs/ROBUSTNESS.md): their per-world buffers
and the launches that draw and apply them when worlds reset (kernels in :mod:`kernels.perturb`).

:class:`WorldPerturbations` owns what the env needs only when a knob of
:data:`~warpfall.sim.config.PERTURBATIONS` is set; with none set, :meth:`apply` is never called and
:meth:`delay` returns the policy's actions unchanged.
"""

from __future__ import annotations

import newton
import numpy as np
import warp as wp

from kernels.perturb import (
    apply_initial_push,
    clear_held_actions,
    delay_actions,
    sample_perturbations,
    scale_body_inertia,
    set_contact_parameters,
)
from kernels.perturb import set_ball_damping as set_world_ball_damping
from warpfall.sim.config import EnvConfig


class WorldPerturbations:
    """The drawn perturbations of ``world_count`` worlds (``layout``: a ``FallEnv``'s RobotLayout)."""

    def __init__(
        self,
        cfg: EnvConfig,
        model: newton.Model,
        solver,
        layout,
        world_count: int,
        body_count: int,
        num_actions: int,
        ball_dof: int,
        wp_device: str,
    ):
        """Buffers and ranges of the :data:`~warpfall.sim.config.PERTURBATIONS`.

        Model parameters live in per-world arrays: masses and inertias in Newton's model (published
        to MuJoCo Warp by ``notify_model_changed``), contact solref and friction in MuJoCo Warp's
        batched geom arrays (written directly: Newton's shape arrays hold one ground plane for all
        worlds; ``notify_model_changed(SHAPE_PROPERTIES)`` would restore the model's values, and
        FallEnv never calls it), the ball damping in Newton's joint damping. Each is drawn when a
        world resets; nothing of this runs when no perturbation is set.
        """
        self.cfg, self.model, self.solver, self.layout = cfg, model, solver, layout
        self.body_count, self._ball_dof, self.wp_device = body_count, ball_dof, wp_device
        W, d, nb, n = world_count, wp_device, body_count, num_actions
        self.world_count, self.num_actions = W, n
        on = set(cfg.perturbed())
        mjw = self.solver.mjw_model
        g0 = mjw.geom_solref.numpy()[0, 0]
        mu0 = float(mjw.geom_friction.numpy()[0, 0][0])
        bd0 = float(self.model.joint_damping.numpy()[self._ball_dof])

        def rng(name, default):
            r = cfg.perturbation_range(name)
            return wp.vec2(*(r if r is not None else (default, default)))

        self._ranges = {
            "mass": rng("mass_scale", 1.0),
            "timeconst": rng("contact_timeconst", float(g0[0])),
            "dampratio": rng("contact_dampratio", float(g0[1])),
            "friction": rng("friction", mu0),
            "ball_damping": rng("ball_damping", bd0) if "ball_damping" in on else wp.vec2(bd0, bd0),
            "latency": wp.vec2i(*(int(v) for v in cfg.perturbation_range("action_latency"))),
            "push": rng("push_speed", 0.0),
        }
        self.mass = "mass_scale" in on
        self.contact = bool(on & {"contact_timeconst", "contact_dampratio", "friction"})
        self.ball = "ball_damping" in on
        self.latency = "action_latency" in on
        self.push = "push_speed" in on
        self.any = bool(on - {"obs_noise_std"})
        mass = self._ranges["mass"]
        self._mass_random = self.mass and float(mass[0]) < float(mass[1])
        self._mass_published = False
        self.body_scale_wp = wp.ones((W, nb), dtype=wp.float32, device=d)
        self.solref_wp = wp.zeros(W, dtype=wp.vec2, device=d)
        self.friction_wp = wp.zeros(W, dtype=wp.float32, device=d)
        self.ball_damping_wp = wp.zeros(W, dtype=wp.float32, device=d)
        self.latency_wp = wp.zeros(W, dtype=wp.int32, device=d)
        self.push_wp = wp.zeros(W, dtype=wp.vec3, device=d)
        self._held_actions = wp.zeros((W, n), dtype=wp.float32, device=d)
        self._applied_actions = wp.zeros((W, n), dtype=wp.float32, device=d)
        self._base_mass = wp.array(self.model.body_mass.numpy()[:nb], dtype=wp.float32, device=d)
        self._base_inertia = wp.array(self.model.body_inertia.numpy()[:nb], dtype=wp.mat33, device=d)

    def apply(
        self,
        reset_mask: wp.array,
        rng_key: wp.array,
        episode_index: wp.array,
        joint_qd: wp.array,
    ) -> None:
        """Draw and apply the perturbations of the worlds in ``reset_mask`` (before forward kinematics):
        episode ``episode_index`` of the world keyed ``rng_key``; the push goes into ``joint_qd``."""
        cfg, W, d, r = self.cfg, self.world_count, self.wp_device, self._ranges
        wp.launch(
            sample_perturbations,
            dim=W,
            device=d,
            inputs=[reset_mask, int(cfg.seed), rng_key, episode_index]
            + [
                r[k]
                for k in ("mass", "timeconst", "dampratio", "friction", "ball_damping", "latency", "push")
            ],
            outputs=[
                self.body_scale_wp,
                self.solref_wp,
                self.friction_wp,
                self.ball_damping_wp,
                self.latency_wp,
                self.push_wp,
            ],
        )
        flags = 0
        if self.mass and (self._mass_random or not self._mass_published):
            m = self.model
            wp.launch(
                scale_body_inertia,
                dim=(W, self.body_count),
                device=d,
                inputs=[reset_mask, self.body_scale_wp, self._base_mass, self._base_inertia],
                outputs=[m.body_mass, m.body_inv_mass, m.body_inertia, m.body_inv_inertia],
            )
            flags |= newton.ModelFlags.BODY_INERTIAL_PROPERTIES
            self._mass_published = True
        if self.ball:
            wp.launch(
                set_world_ball_damping,
                dim=W,
                device=d,
                inputs=[reset_mask, self.ball_damping_wp, self._ball_dof, self.layout.dofs_per_world],
                outputs=[self.model.joint_damping],
            )
            flags |= newton.ModelFlags.JOINT_DOF_FORCE_PROPERTIES
        if flags:
            self.solver.notify_model_changed(flags)
        if self.contact:
            mjw = self.solver.mjw_model
            wp.launch(
                set_contact_parameters,
                dim=(W, mjw.geom_solref.shape[1]),
                device=d,
                inputs=[reset_mask, self.solref_wp, self.friction_wp],
                outputs=[mjw.geom_solref, mjw.geom_friction],
            )
        if self.latency:
            wp.launch(
                clear_held_actions,
                dim=(W, self.num_actions),
                device=d,
                inputs=[reset_mask],
                outputs=[self._held_actions],
            )
        if self.push:
            wp.launch(
                apply_initial_push,
                dim=W,
                device=d,
                inputs=[reset_mask, self.push_wp, self.layout.dofs_per_world],
                outputs=[joint_qd],
            )

    def delay(self, actions: wp.array) -> wp.array:
        """The actions to apply this control step: ``actions`` itself, or, where a world drew one step
        of latency, its previous step's actions (``(world_count, 14)``; the held ones start at zero)."""
        if not self.latency:
            return actions
        wp.launch(
            delay_actions,
            dim=(self.world_count, self.num_actions),
            device=self.wp_device,
            inputs=[actions, self.latency_wp],
            outputs=[self._held_actions, self._applied_actions],
        )
        return self._applied_actions

    def values(self) -> dict[str, np.ndarray]:
        """The perturbations drawn for each world's current episode (SI units): ``body_scale``
        ``(world_count, body_count)``, ``contact_timeconst`` [s], ``contact_dampratio``, ``friction``,
        ``ball_damping`` [N m s/rad], ``action_latency`` [steps], ``push_velocity`` ``(world_count, 3)``
        [m/s]. Meaningful only for the knobs that are set (the others hold the model's values)."""
        solref = self.solref_wp.numpy()
        return {
            "body_scale": self.body_scale_wp.numpy().copy(),
            "contact_timeconst": solref[:, 0].copy(),
            "contact_dampratio": solref[:, 1].copy(),
            "friction": self.friction_wp.numpy().copy(),
            "ball_damping": self.ball_damping_wp.numpy().copy(),
            "action_latency": self.latency_wp.numpy().copy(),
            "push_velocity": self.push_wp.numpy().copy(),
        }
