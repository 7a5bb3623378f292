"""Actor-critic networks and the running observation normaliser.

Shapes: ``N`` samples, ``num_obs`` observation size, ``num_actions`` action size.

The actor and the critic are separate MLPs that read the same (normalised) observations. The policy
is a diagonal Gaussian whose mean is the actor's output and whose standard deviation is a learnable,
state-independent vector (parametrised by its log so it stays positive). With value normalisation the
critic's output is in units of the value targets' running standard deviation about their running
mean (:attr:`ActorCritic.value_normalizer`); :meth:`ActorCritic.evaluate` returns values in reward
units either way.

:class:`ActorCritic` methods ``act``, ``act_inference`` and ``evaluate`` take *already normalised*
observations: during training the runner calls ``policy.obs_normalizer(obs)`` once per observation
(which also updates the statistics) and stores the result. :class:`DeterministicPolicy` bundles the
normaliser and the actor mean for evaluation and export, taking raw observations.
"""

from __future__ import annotations

import copy
import math

import torch
import torch.distributed as dist
from torch import nn
from torch.distributions import Normal

from warpfall.ppo.config import PolicyConfig

_ACTIVATIONS: dict[str, type[nn.Module]] = {
    "elu": nn.ELU,
    "relu": nn.ReLU,
    "tanh": nn.Tanh,
    "leaky_relu": nn.LeakyReLU,
}


def sample_gaussian(mean: torch.Tensor, std: torch.Tensor) -> torch.Tensor:
    """One draw of ``N(mean, std²)``, ``std`` broadcastable to ``mean``'s shape: ``torch.normal(mean,
    std)``'s arithmetic (a standard normal draw ``z`` from the same generator, then ``z * std +
    mean``), so the same numbers bit for bit. Unlike ``torch.normal`` it does not check ``std >= 0``
    by reading ``std.min()`` back to the host (twice per call, each a wait for the GPU);
    ``σ = exp(log σ)`` is positive by construction."""
    with torch.no_grad():
        z = torch.empty_like(mean, memory_format=torch.contiguous_format)  # as torch.normal's output
        return z.normal_().mul_(std).add_(mean)


def mlp(in_dim: int, hidden_dims: tuple[int, ...], out_dim: int, activation: str) -> nn.Sequential:
    """``Linear -> act -> ... -> Linear``: hidden layers use ``activation``, the output is linear."""
    layers: list[nn.Module] = []
    last = in_dim
    for width in hidden_dims:
        layers += [nn.Linear(last, width), _ACTIVATIONS[activation]()]
        last = width
    layers.append(nn.Linear(last, out_dim))
    return nn.Sequential(*layers)


class EmpiricalNormalization(nn.Module):
    """Running mean / variance normaliser: ``y = (x - mean) / (sqrt(var) + eps)``.

    Statistics are buffers (saved in ``state_dict``). Calling the module in training mode first folds
    the batch into the statistics with the parallel-variance (Chan et al.) update, then normalises;
    in eval mode the statistics are frozen. Under ``torch.distributed`` the batch statistics are
    summed over all ranks so every rank keeps identical statistics.

    Args:
        num_obs: feature size; inputs are ``(N, num_obs)``.
        eps: added to the standard deviation (rsl_rl's choice), which keeps near-constant features
            from being blown up.
    """

    def __init__(self, num_obs: int, eps: float = 1e-2) -> None:
        super().__init__()
        self.eps = eps
        self.register_buffer("mean", torch.zeros(num_obs))
        self.register_buffer("var", torch.ones(num_obs))
        self.register_buffer("count", torch.zeros((), dtype=torch.long))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Normalise ``x`` ``(N, num_obs)``; updates the statistics first when ``self.training``."""
        if self.training:
            self.update(x)
        return self.normalize(x)

    def normalize(self, x: torch.Tensor) -> torch.Tensor:
        """``(x - mean) / (sqrt(var) + eps)`` with the current statistics (no update)."""
        return (x - self.mean) / (self.var.sqrt() + self.eps)

    def denormalize(self, y: torch.Tensor) -> torch.Tensor:
        """The inverse of :meth:`normalize`: ``y (sqrt(var) + eps) + mean``."""
        return y * (self.var.sqrt() + self.eps) + self.mean

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        """Fold the batch ``x`` ``(N, num_obs)`` into the running statistics."""
        x = x.to(torch.float64)
        # a fill, not torch.tensor(): copying a host scalar to the GPU makes the host wait for it
        n = torch.full((), float(x.shape[0]), dtype=torch.float64, device=x.device)
        total_sum, total_sq = x.sum(dim=0), (x * x).sum(dim=0)
        if dist.is_available() and dist.is_initialized():
            packed = torch.cat([n.view(1), total_sum, total_sq])
            dist.all_reduce(packed)
            n, total_sum, total_sq = packed[0], packed[1 : 1 + x.shape[1]], packed[1 + x.shape[1] :]
        batch_mean = total_sum / n
        batch_var = (total_sq / n - batch_mean * batch_mean).clamp_min(0.0)
        # r = n_b / (n_a + n_b);  μ = μ_a + r δ;  σ² = (1 - r) σ_a² + r σ_b² + r (1 - r) δ²,  δ = μ_b − μ_a
        new_count = self.count + n.round().long()
        rate = n / new_count.to(torch.float64)
        delta = batch_mean - self.mean.to(torch.float64)
        new_var = (1.0 - rate) * self.var + rate * batch_var + rate * (1.0 - rate) * delta * delta
        self.mean.add_((rate * delta).to(self.mean.dtype))
        self.var.copy_(new_var)
        self.count.copy_(new_count)


class ActorCritic(nn.Module):
    """Gaussian actor and value critic on the same observations.

    Args:
        num_obs: observation size.
        num_actions: action size.
        cfg: network settings (defaults: ``[512, 256, 128]`` ELU, std 1.0, obs normalisation on).
    """

    def __init__(self, num_obs: int, num_actions: int, cfg: PolicyConfig | None = None) -> None:
        super().__init__()
        cfg = cfg or PolicyConfig()
        self.num_obs = num_obs
        self.num_actions = num_actions
        self.obs_normalizer: nn.Module = (
            EmpiricalNormalization(num_obs) if cfg.obs_normalization else nn.Identity()
        )
        self.actor = mlp(num_obs, cfg.hidden_dims, num_actions, cfg.activation)
        self.critic = mlp(num_obs, cfg.hidden_dims, 1, cfg.activation)
        self.log_std = nn.Parameter(torch.full((num_actions,), math.log(cfg.init_noise_std)))
        self.max_log_std = None if cfg.max_noise_std is None else math.log(cfg.max_noise_std)
        # statistics of the value targets (returns); updated by PPO once per rollout, not here
        self.value_normalizer = EmpiricalNormalization(1) if cfg.value_normalization else None

    @property
    def std(self) -> torch.Tensor:
        """Action noise standard deviation ``(num_actions,)``."""
        return self.log_std.exp()

    @torch.no_grad()
    def project_noise_std(self) -> None:
        """``log σ ← min(log σ, log σ_max)`` (after an optimiser step; see ``PolicyConfig.max_noise_std``)."""
        if self.max_log_std is not None:
            self.log_std.clamp_(max=self.max_log_std)

    def distribution(self, obs: torch.Tensor) -> Normal:
        """Diagonal Gaussian ``N(actor(obs), std²)`` for normalised ``obs`` ``(N, num_obs)``."""
        return self.distribution_from_mean(self.actor(obs))

    def distribution_from_mean(self, mean: torch.Tensor) -> Normal:
        """``N(mean, std²)`` for an actor output ``mean`` ``(N, num_actions)`` computed elsewhere."""
        return Normal(mean, self.std.expand_as(mean), validate_args=False)

    def act(self, obs: torch.Tensor) -> torch.Tensor:
        """Sampled actions ``(N, num_actions)``."""
        distribution = self.distribution(obs)
        return sample_gaussian(distribution.mean, distribution.stddev)

    def act_inference(self, obs: torch.Tensor) -> torch.Tensor:
        """Mean actions ``(N, num_actions)``."""
        return self.actor(obs)

    def evaluate(self, obs: torch.Tensor) -> torch.Tensor:
        """State values ``(N,)`` in reward units."""
        return self.denormalize_values(self.critic(obs).squeeze(-1))

    def evaluate_normalized(self, obs: torch.Tensor) -> torch.Tensor:
        """The critic's raw output ``(N,)``: values in normalised units (reward units without
        value normalisation)."""
        return self.critic(obs).squeeze(-1)

    def normalize_values(self, values: torch.Tensor) -> torch.Tensor:
        """Values or returns ``(N,)`` in reward units -> the critic's units."""
        if self.value_normalizer is None:
            return values
        return self.value_normalizer.normalize(values.unsqueeze(-1)).squeeze(-1)

    def denormalize_values(self, values: torch.Tensor) -> torch.Tensor:
        """The critic's units -> reward units ``(N,)``."""
        if self.value_normalizer is None:
            return values
        return self.value_normalizer.denormalize(values.unsqueeze(-1)).squeeze(-1)

    @staticmethod
    def get_actions_log_prob(distribution: Normal, actions: torch.Tensor) -> torch.Tensor:
        """``log π(a|s) = Σ_i log N(a_i; μ_i, σ_i²)``, shape ``(N,)``."""
        return distribution.log_prob(actions).sum(dim=-1)

    @staticmethod
    def entropy(distribution: Normal) -> torch.Tensor:
        """``H = Σ_i (½ log(2πe σ_i²))``, shape ``(N,)``."""
        return distribution.entropy().sum(dim=-1)

    def deterministic(self) -> DeterministicPolicy:
        """Frozen copy of normaliser + actor mean, taking raw observations."""
        return DeterministicPolicy(self.obs_normalizer, self.actor)


class DeterministicPolicy(nn.Module):
    """``actions = actor(normalizer(obs))`` for raw ``obs`` ``(N, num_obs)``; eval mode, no grads.

    Holds deep copies, so later training does not change it.
    """

    def __init__(self, obs_normalizer: nn.Module, actor: nn.Module) -> None:
        super().__init__()
        self.obs_normalizer = copy.deepcopy(obs_normalizer)
        self.actor = copy.deepcopy(actor)
        self.requires_grad_(False)
        self.eval()

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.actor(self.obs_normalizer(obs))
