"""Typed configuration for the PPO trainer.

Defaults follow the paper (Table I) and the rl_games PPO of IsaacGymEnvs, the stack whose words
Table I uses (docs/LEARNING.md says which setting was measured how):

* policy: actor and critic MLPs ``[512, 256, 128]`` with ELU, Gaussian noise std 1.0 at start and
  at most (the env clips actions to ±1, see :class:`PolicyConfig`), empirical observation
  normalisation, and running normalisation of the value targets;
* PPO: 24 steps per env per iteration, 5 learning epochs, mini-batches of 16384 samples, clip 0.2,
  gamma 0.99, lambda 0.95, value-loss coefficient 1.0 with clipped value loss, no entropy bonus, a
  bounds loss on the mean action, Adam lr 1e-3 with the adaptive KL schedule (KL threshold 8e-3,
  Table I "KL threshold") updated once per epoch, gradient-norm clip 1.0.

``TrainConfig.to_dict()`` / ``TrainConfig.from_dict()`` give a plain-dict form stored in checkpoints.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

ACTIVATIONS = ("elu", "relu", "tanh", "leaky_relu")
SCHEDULES = ("adaptive", "fixed")
LR_UPDATES = ("mini_batch", "epoch")


LEGACY_DEFAULTS: dict[str, dict[str, Any]] = {
    "policy": {"max_noise_std": None, "value_normalization": False},
    "ppo": {"bounds_loss_coef": 0.0, "lr_update": "mini_batch"},
}
"""Keys added after configs were first saved, with the value that reproduces a run saved without
them (:meth:`TrainConfig.from_dict`)."""


@dataclass
class PolicyConfig:
    """Actor-critic network settings.

    ``max_noise_std`` bounds the action noise σ (normalised action units): after each optimiser step
    ``log σ ← min(log σ, log σ_max)``, since the env clips actions to ±1 and a larger σ only
    saturates them. ``None``: no bound.

    ``value_normalization``: the critic predicts value targets normalised by their running mean and
    standard deviation (rl_games' ``normalize_value``), so that it can follow returns of O(10²).

    docs/LEARNING.md ("The fixes") tells how both came in.
    """

    hidden_dims: tuple[int, ...] = (512, 256, 128)
    activation: str = "elu"
    init_noise_std: float = 1.0
    max_noise_std: float | None = 1.0
    obs_normalization: bool = True
    value_normalization: bool = True

    def __post_init__(self) -> None:
        self.hidden_dims = tuple(int(d) for d in self.hidden_dims)
        if self.activation not in ACTIVATIONS:
            raise ValueError(f"activation={self.activation!r} is not one of {ACTIVATIONS}")
        if self.init_noise_std <= 0.0:
            raise ValueError(f"init_noise_std={self.init_noise_std} must be > 0")
        if self.max_noise_std is not None and self.max_noise_std < self.init_noise_std:
            raise ValueError(
                f"max_noise_std={self.max_noise_std} must be >= init_noise_std={self.init_noise_std}"
            )


@dataclass
class PPOConfig:
    """PPO hyper-parameters.

    ``mini_batch_size`` is given in samples; the number of mini-batches is derived from the rollout
    size with :meth:`num_mini_batches` and must divide it exactly (no silent clipping).

    ``bounds_loss_coef`` weighs rl_games' bounds loss ``Σ_i relu(|μ_i| − bounds_soft_limit)²``, which
    keeps the mean action inside the range the env does not clip. ``lr_update`` is when the adaptive
    schedule acts on the KL: after every ``"mini_batch"`` (rsl_rl) or once per ``"epoch"`` on its mean
    KL (rl_games' standard schedule).
    """

    num_steps_per_env: int = 24
    num_learning_epochs: int = 5
    mini_batch_size: int = 16384
    clip_param: float = 0.2
    gamma: float = 0.99
    lam: float = 0.95
    value_loss_coef: float = 1.0
    use_clipped_value_loss: bool = True
    entropy_coef: float = 0.0
    bounds_loss_coef: float = 0.001
    bounds_soft_limit: float = 1.1
    learning_rate: float = 1e-3
    schedule: str = "adaptive"
    lr_update: str = "epoch"
    desired_kl: float = 8e-3
    min_learning_rate: float = 1e-5
    max_learning_rate: float = 1e-2
    max_grad_norm: float = 1.0

    def __post_init__(self) -> None:
        if self.schedule not in SCHEDULES:
            raise ValueError(f"schedule={self.schedule!r} is not one of {SCHEDULES}")
        if self.lr_update not in LR_UPDATES:
            raise ValueError(f"lr_update={self.lr_update!r} is not one of {LR_UPDATES}")
        if self.bounds_loss_coef < 0.0 or self.entropy_coef < 0.0:
            raise ValueError(
                f"bounds_loss_coef={self.bounds_loss_coef} and entropy_coef={self.entropy_coef} must be >= 0"
            )
        if not 0.0 < self.min_learning_rate <= self.max_learning_rate:
            raise ValueError(
                f"need 0 < min_learning_rate <= max_learning_rate, got "
                f"{self.min_learning_rate} and {self.max_learning_rate}"
            )

    def batch_size(self, num_envs: int) -> int:
        """Samples per rollout: ``num_envs * num_steps_per_env``."""
        return num_envs * self.num_steps_per_env

    def num_mini_batches(self, num_envs: int) -> int:
        """Mini-batches per epoch, ``num_envs * num_steps_per_env / mini_batch_size``.

        Raises:
            ValueError: if ``mini_batch_size`` does not divide the rollout batch.
        """
        batch = self.batch_size(num_envs)
        if self.mini_batch_size <= 0 or batch % self.mini_batch_size != 0:
            raise ValueError(
                f"mini_batch_size={self.mini_batch_size} does not divide the rollout batch "
                f"num_envs * num_steps_per_env = {num_envs} * {self.num_steps_per_env} = {batch}; "
                f"set PPOConfig.mini_batch_size to a divisor of {batch} or change num_envs"
            )
        return batch // self.mini_batch_size


@dataclass
class RunnerConfig:
    """Training-loop settings.

    ``log_dir`` is the parent folder of runs; the runner writes TensorBoard events and checkpoints
    into its ``run_dir`` (``log_dir/<timestamp>`` unless given explicitly). ``fused_adam`` and
    ``graph_update`` only change how the update is computed (its state and checkpoints are the same).
    """

    max_iterations: int = 1500
    save_interval: int = 50
    log_dir: str = "runs"
    seed: int = 1
    device: str = "cpu"
    # Adam as one fused kernel per step (torch's fused=True) instead of torch's default (foreach on
    # CUDA): the same update up to float rounding, fewer launches (docs/SPEED.md); off by default
    fused_adam: bool = False
    # each mini-batch step (losses, backward, clipping, Adam) as the replay of one captured CUDA graph
    # (warpfall/ppo/graphed.py): the same update up to float rounding, ~150 launches fewer per step;
    # on a CPU the same steps run uncaptured; off by default
    graph_update: bool = False


@dataclass
class DistillConfig:
    """Settings of the distillation of teachers into one student (:mod:`warpfall.ppo.distill`).

    The rollout length, epochs, mini-batch size, γ, λ, value-loss weight and gradient clip are
    the ``PPOConfig``'s; these are what only the distillation has:

    * ``learning_rate``: Adam's, fixed (a regression on labels, no KL to steer it);
    * ``beta_start``, ``beta_iterations``: DAgger's mixture, ``β_i = beta_start (1 - i / beta_iterations)``
      until ``beta_iterations``, then 0: each world and step acts with the teacher with probability
      ``β_i``, else with the student, so the first rollouts visit the teacher's states;
    * ``buffer_rollouts``: how many of the latest rollouts the aggregated DAgger buffer keeps;
    * ``action_noise_std``: Gaussian noise on the student's acted mean (DART-like), 0: none;
    * ``train_critic``: fit the critic to the student's returns on the same rollouts, so that a
      PPO fine-tuning starts with a critic of the student's policy.
    """

    learning_rate: float = 1e-3
    beta_start: float = 1.0
    beta_iterations: int = 10
    buffer_rollouts: int = 4
    action_noise_std: float = 0.0
    train_critic: bool = True

    def __post_init__(self) -> None:
        if not self.learning_rate > 0.0:
            raise ValueError(f"learning_rate={self.learning_rate} must be > 0")
        if not 0.0 <= self.beta_start <= 1.0:
            raise ValueError(f"beta_start={self.beta_start} must be in [0, 1]")
        if self.beta_iterations < 0 or self.buffer_rollouts < 1:
            raise ValueError(
                f"need beta_iterations >= 0 and buffer_rollouts >= 1, got "
                f"{self.beta_iterations} and {self.buffer_rollouts}"
            )
        if not self.action_noise_std >= 0.0:
            raise ValueError(f"action_noise_std={self.action_noise_std} must be >= 0")

    def beta(self, iteration: int) -> float:
        """``β_i``: the teacher's share of the actions in iteration ``iteration`` (from 0)."""
        if iteration >= self.beta_iterations:
            return 0.0
        return self.beta_start * (1.0 - iteration / self.beta_iterations)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> DistillConfig:
        """Inverse of :meth:`to_dict`; unknown keys raise ``ValueError``."""
        known = {f.name for f in dataclasses.fields(cls)}
        extra = set(data) - known
        if extra:
            raise ValueError(f"unknown keys {sorted(extra)} in the distillation config")
        return cls(**data)


@dataclass
class TrainConfig:
    """Everything a run needs besides the env."""

    policy: PolicyConfig = field(default_factory=PolicyConfig)
    ppo: PPOConfig = field(default_factory=PPOConfig)
    runner: RunnerConfig = field(default_factory=RunnerConfig)

    def to_dict(self) -> dict[str, dict[str, Any]]:
        """Plain nested dict (tuples become lists) suitable for ``torch.save`` and JSON."""
        out = dataclasses.asdict(self)
        out["policy"]["hidden_dims"] = list(self.policy.hidden_dims)
        return out

    @classmethod
    def from_dict(cls, data: dict[str, dict[str, Any]]) -> TrainConfig:
        """Inverse of :meth:`to_dict`; unknown sections or keys raise ``ValueError``."""
        sections = {"policy": PolicyConfig, "ppo": PPOConfig, "runner": RunnerConfig}
        unknown = set(data) - set(sections)
        if unknown:
            raise ValueError(f"unknown config sections {sorted(unknown)}; expected {sorted(sections)}")
        kwargs = {}
        for name, section_cls in sections.items():
            values = {**LEGACY_DEFAULTS.get(name, {}), **data.get(name, {})}
            known = {f.name for f in dataclasses.fields(section_cls)}
            extra = set(values) - known
            if extra:
                raise ValueError(f"unknown keys {sorted(extra)} in config section {name!r}")
            kwargs[name] = section_cls(**values)
        return cls(**kwargs)
