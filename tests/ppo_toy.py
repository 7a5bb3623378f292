"""A small vectorised continuous-control task for the PPO tests (CPU, no simulator).

:class:`PointMassEnv`: ``num_envs`` independent 2-D point masses, each to be driven to its own
random target. It implements :class:`warpfall.ppo.vecenv.VecEnv` (and the optional
``state_dict`` / ``load_state_dict``), and like a real simulator it returns its observation buffer
itself, which the next ``step`` overwrites.

Per world:

* state: position ``p`` and velocity ``v`` in the plane, target ``g``; ``p, g ~ U([-1, 1]²)``, ``v = 0``
  at reset;
* observation ``(6,)``: ``[p, v, g]``;
* action ``(2,)``: force command, clipped to ``[-1, 1]``; ``v ← (1 − c dt) v + a_max dt a``,
  ``p ← p + dt v``;
* reward: ``−|g − p| − action_cost |a|²`` (terms logged as ``distance`` and ``action``);
* termination ("reached"): ``|g − p| < reach_radius`` and ``|v| < reach_speed``; timeout after
  ``episode_length`` steps.

A random policy scores about ``-50`` per episode with the defaults; a good one about ``-10``.
"""

from __future__ import annotations

from typing import Any

import torch


class PointMassEnv:
    """Vectorised 2-D point-mass reaching task.

    Args:
        num_envs: number of worlds.
        episode_length: steps before a timeout.
        dt: control period in seconds.
        max_accel: acceleration at full action.
        damping: linear velocity damping ``c`` (1/s).
        action_cost: weight of the ``|a|²`` penalty.
        reach_radius: distance below which (with low speed) the episode terminates.
        reach_speed: speed below which (with small distance) the episode terminates.
        seed: seed of the env's own ``torch.Generator``.
        device: device of all tensors.
    """

    num_obs = 6
    num_actions = 2

    def __init__(
        self,
        num_envs: int = 64,
        episode_length: int = 50,
        dt: float = 0.1,
        max_accel: float = 2.0,
        damping: float = 1.0,
        action_cost: float = 0.01,
        reach_radius: float = 0.1,
        reach_speed: float = 0.2,
        seed: int = 0,
        device: str | torch.device = "cpu",
    ) -> None:
        self.num_envs = num_envs
        self.episode_length = episode_length
        self.dt = dt
        self.max_accel = max_accel
        self.damping = damping
        self.action_cost = action_cost
        self.reach_radius = reach_radius
        self.reach_speed = reach_speed
        self.device = torch.device(device)
        self.generator = torch.Generator(device=self.device)
        self.generator.manual_seed(seed)
        self.pos = torch.zeros(num_envs, 2, device=self.device)
        self.vel = torch.zeros(num_envs, 2, device=self.device)
        self.target = torch.zeros(num_envs, 2, device=self.device)
        self.steps = torch.zeros(num_envs, dtype=torch.long, device=self.device)
        self._obs = torch.zeros(num_envs, self.num_obs, device=self.device)
        self.reset()

    def _uniform(self) -> torch.Tensor:
        """``U([-1, 1]²)`` samples ``(num_envs, 2)``."""
        return torch.rand(self.num_envs, 2, generator=self.generator, device=self.device) * 2.0 - 1.0

    def _reset_where(self, mask: torch.Tensor) -> None:
        """Start new episodes in the worlds where ``mask`` ``(num_envs,)`` is true (no host sync)."""
        m = mask.unsqueeze(-1)
        self.pos = torch.where(m, self._uniform(), self.pos)
        self.target = torch.where(m, self._uniform(), self.target)
        self.vel = torch.where(m, torch.zeros_like(self.vel), self.vel)
        self.steps = torch.where(mask, torch.zeros_like(self.steps), self.steps)

    def _write_obs(self) -> torch.Tensor:
        torch.cat([self.pos, self.vel, self.target], dim=-1, out=self._obs)
        return self._obs

    def reset(self) -> torch.Tensor:
        """Reset all worlds; returns the observation buffer ``(num_envs, 6)``."""
        self._reset_where(torch.ones(self.num_envs, dtype=torch.bool, device=self.device))
        return self._write_obs()

    def step(
        self, actions: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, dict[str, Any]]:
        """Apply ``actions`` ``(num_envs, 2)``; see :class:`warpfall.ppo.vecenv.VecEnv` for the outputs."""
        a = actions.clamp(-1.0, 1.0)
        self.vel = (1.0 - self.damping * self.dt) * self.vel + self.max_accel * self.dt * a
        self.pos = self.pos + self.dt * self.vel
        self.steps += 1

        distance = (self.target - self.pos).norm(dim=-1)
        speed = self.vel.norm(dim=-1)
        terms = {"distance": -distance, "action": -self.action_cost * a.square().sum(dim=-1)}
        reward = terms["distance"] + terms["action"]

        reached = (distance < self.reach_radius) & (speed < self.reach_speed)
        timeout = (self.steps >= self.episode_length) & ~reached
        done = reached | timeout
        info = {
            "episode": {"final_distance": distance, "reached": reached.float()},
            "reward_terms": terms,
        }
        self._reset_where(done)
        return self._write_obs(), reward, done, timeout, info

    def state_dict(self) -> dict[str, torch.Tensor]:
        """Full simulator state, including the RNG."""
        return {
            "pos": self.pos.clone(),
            "vel": self.vel.clone(),
            "target": self.target.clone(),
            "steps": self.steps.clone(),
            "generator": self.generator.get_state(),
        }

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> None:
        """Restore a :meth:`state_dict`; observations are recomputed from it."""
        self.pos = state["pos"].to(self.device).clone()
        self.vel = state["vel"].to(self.device).clone()
        self.target = state["target"].to(self.device).clone()
        self.steps = state["steps"].to(self.device).clone()
        self.generator.set_state(state["generator"])
        self._write_obs()
