"""Rollout storage with generalised advantage estimation (GAE).

Shapes: ``T = num_steps`` (steps per env per iteration), ``N = num_envs``, ``B = T * N``.

All buffers are preallocated on the device. :meth:`RolloutStorage.add_transition` *copies* its
inputs in, because simulators may hand out tensors that alias their own memory and overwrite them on
the next step.

Timeouts: a world cut by the time limit did not terminate, so its return should be bootstrapped with
``γ V(s_{t+1})``. The env has already replaced ``s_{t+1}`` by the first state of the next episode, so
(like rsl_rl) we approximate ``V(s_{t+1}) ≈ V(s_t)``, the critic's value of the observation the
action was taken from, and add ``γ V(s_t)`` to the reward of timed-out steps before storing it
(:func:`bootstrap_timeouts`). GAE then treats every ``done`` (terminated or timed out) as an episode
end.

Advantages are normalised over the whole rollout batch (not per mini-batch), once, after
:meth:`RolloutStorage.compute_returns`.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import NamedTuple

import torch


def bootstrap_timeouts(
    rewards: torch.Tensor, values: torch.Tensor, timeouts: torch.Tensor, gamma: float
) -> torch.Tensor:
    """``r_t + γ V(s_t)`` where the step timed out, ``r_t`` elsewhere; all ``(N,)``."""
    return rewards + gamma * values * timeouts.to(rewards.dtype)


class MiniBatch(NamedTuple):
    """One mini-batch, each field ``(M, ...)`` with ``M = B / num_mini_batches``."""

    obs: torch.Tensor
    actions: torch.Tensor
    values: torch.Tensor
    returns: torch.Tensor
    advantages: torch.Tensor
    log_probs: torch.Tensor
    mu: torch.Tensor
    sigma: torch.Tensor


class RolloutStorage:
    """Fixed-size ``(T, N, ...)`` buffers for one on-policy rollout.

    Args:
        num_steps: ``T``, transitions per env per rollout.
        num_envs: ``N``.
        num_obs: observation size.
        num_actions: action size.
        device: where the buffers live.
    """

    def __init__(
        self, num_steps: int, num_envs: int, num_obs: int, num_actions: int, device: torch.device | str
    ) -> None:
        self.num_steps = num_steps
        self.num_envs = num_envs
        self.device = torch.device(device)

        def zeros(*shape: int) -> torch.Tensor:
            return torch.zeros(num_steps, num_envs, *shape, device=self.device)

        self.obs = zeros(num_obs)
        self.actions = zeros(num_actions)
        self.mu = zeros(num_actions)
        self.sigma = zeros(num_actions)
        self.rewards = zeros()
        self.dones = zeros()
        self.values = zeros()
        self.log_probs = zeros()
        self.returns = zeros()
        self.advantages = zeros()
        self.step = 0

    def add_transition(
        self,
        obs: torch.Tensor,
        actions: torch.Tensor,
        rewards: torch.Tensor,
        dones: torch.Tensor,
        values: torch.Tensor,
        log_probs: torch.Tensor,
        mu: torch.Tensor,
        sigma: torch.Tensor,
    ) -> None:
        """Copy one step in: ``obs (N, num_obs)``, ``actions/mu/sigma (N, num_actions)``,
        ``rewards/dones/values/log_probs (N,)``. ``rewards`` already include timeout bootstrapping."""
        if self.step >= self.num_steps:
            raise RuntimeError(f"rollout storage is full ({self.num_steps} steps); call clear() first")
        t = self.step
        self.obs[t].copy_(obs)
        self.actions[t].copy_(actions)
        self.rewards[t].copy_(rewards)
        self.dones[t].copy_(dones)
        self.values[t].copy_(values)
        self.log_probs[t].copy_(log_probs)
        self.mu[t].copy_(mu)
        self.sigma[t].copy_(sigma)
        self.step += 1

    def clear(self) -> None:
        """Start a new rollout (buffers are overwritten, not freed)."""
        self.step = 0

    def compute_returns(self, last_values: torch.Tensor, gamma: float, lam: float) -> None:
        """GAE(γ, λ) advantages and value targets, backwards over the rollout.

        Args:
            last_values: ``V(s_T)`` ``(N,)`` for the observation after the last stored step.
        """
        advantage = torch.zeros_like(last_values)
        for t in reversed(range(self.num_steps)):
            next_values = last_values if t == self.num_steps - 1 else self.values[t + 1]
            not_done = 1.0 - self.dones[t]
            # δ_t = r_t + γ V(s_{t+1})(1-d_t) − V(s_t)
            delta = self.rewards[t] + gamma * next_values * not_done - self.values[t]
            # A_t = δ_t + γλ(1-d_t) A_{t+1}
            advantage = delta + gamma * lam * not_done * advantage
            # R_t = A_t + V(s_t)   (value target)
            self.returns[t] = advantage + self.values[t]
        self.advantages.copy_(self.returns - self.values)

    def normalize_advantages(self, eps: float = 1e-8) -> None:
        """``A ← (A − mean(A)) / (std(A) + eps)`` over the whole ``(T, N)`` batch."""
        self.advantages.sub_(self.advantages.mean()).div_(self.advantages.std() + eps)

    def flat(self) -> MiniBatch:
        """The whole rollout as one batch of ``(B, ...)`` views of the buffers (no copies)."""
        return MiniBatch(
            obs=self.obs.flatten(0, 1),
            actions=self.actions.flatten(0, 1),
            values=self.values.flatten(0, 1),
            returns=self.returns.flatten(0, 1),
            advantages=self.advantages.flatten(0, 1),
            log_probs=self.log_probs.flatten(0, 1),
            mu=self.mu.flatten(0, 1),
            sigma=self.sigma.flatten(0, 1),
        )

    def mini_batch_indices(self, num_mini_batches: int, num_epochs: int) -> Iterator[torch.Tensor]:
        """Yield ``num_epochs * num_mini_batches`` index sets ``(B / num_mini_batches,)`` into
        :meth:`flat`.

        Each epoch draws a fresh random permutation of the ``B`` samples and cuts it into
        ``num_mini_batches`` equal slices, so every sample is used exactly once per epoch.
        """
        batch_size = self.num_steps * self.num_envs
        if batch_size % num_mini_batches != 0:
            raise ValueError(
                f"num_mini_batches={num_mini_batches} does not divide the batch of "
                f"{self.num_steps} * {self.num_envs} = {batch_size} samples"
            )
        size = batch_size // num_mini_batches
        for _ in range(num_epochs):
            permutation = torch.randperm(batch_size, device=self.device)
            for i in range(num_mini_batches):
                yield permutation[i * size : (i + 1) * size]

    def gather(self, index: torch.Tensor) -> MiniBatch:
        """The samples ``index`` ``(M,)`` of :meth:`flat` as one mini-batch (copies)."""
        return MiniBatch(*(field[index] for field in self.flat()))
