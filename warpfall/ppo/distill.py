"""Policy distillation with DAgger: one student imitates teachers on the states it visits itself.

Shapes: ``N`` worlds, ``T = num_steps_per_env``, ``num_obs`` / ``num_actions`` the env's sizes.

Per env step (:meth:`Distillation.act`) the teacher labels the raw observation with its mean
action, the pair goes into the aggregated :class:`DAggerBuffer` (Ross et al., 2011), and the world
acts with the student's mean action, or with the teacher's with probability β (DAgger's mixture,
:class:`~warpfall.ppo.config.DistillConfig`). :meth:`Distillation.update` then regresses the
student's mean action on the labels of mini-batches drawn from the buffer
(:func:`distillation_loss`), and, with ``train_critic``, fits the critic to the GAE returns of the
rollout just collected, as PPO's value loss does, so that a PPO fine-tuning can start from a critic
of the student's own policy rather than a random one (a random critic's advantages would first
push the distilled actor about).

The buffer keeps *raw* observations: they are normalised with the student's current running
statistics at every update, as the student will see them when it acts. The teacher is any
callable ``raw obs (N, num_obs) -> mean actions (N, num_actions)``; it may read more than the
observation (a gate routing each world to its own member). Self-contained like the rest of
``warpfall.ppo``: torch only.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator

import torch
from torch import nn

from warpfall.ppo.algorithm import explained_variance
from warpfall.ppo.config import DistillConfig, PPOConfig
from warpfall.ppo.model import ActorCritic
from warpfall.ppo.storage import RolloutStorage, bootstrap_timeouts

Teacher = Callable[[torch.Tensor], torch.Tensor]
"""Raw observations ``(N, num_obs)`` -> the teacher's deterministic mean actions ``(N, num_actions)``."""


def distillation_loss(student_mean: torch.Tensor, teacher_mean: torch.Tensor) -> torch.Tensor:
    """Mean squared error of the mean actions ``(M, A)``, a scalar.

    ``L = 1 / (M A) Σ_n Σ_i (μ_s,ni − μ_t,ni)²``
    """
    return (student_mean - teacher_mean).square().mean()


class DAggerBuffer:
    """Ring buffer of ``capacity`` (raw observation, teacher action) pairs: DAgger's aggregated data
    set, the oldest samples overwritten first once it is full.

    Args:
        capacity: samples kept (``buffer_rollouts x T x N``).
        num_obs: observation size.
        num_actions: action size.
        device: where the samples live.
    """

    def __init__(self, capacity: int, num_obs: int, num_actions: int, device: torch.device | str) -> None:
        if capacity <= 0:
            raise ValueError(f"capacity={capacity} must be positive")
        self.capacity = capacity
        self.obs = torch.zeros(capacity, num_obs, device=device)
        self.labels = torch.zeros(capacity, num_actions, device=device)
        self.size = 0  # samples held
        self.next = 0  # where the next sample goes

    def __len__(self) -> int:
        return self.size

    def add(self, obs: torch.Tensor, labels: torch.Tensor) -> None:
        """Copy in ``obs`` ``(n, num_obs)`` and ``labels`` ``(n, num_actions)`` (n <= capacity)."""
        n = obs.shape[0]
        if n > self.capacity:
            raise ValueError(f"{n} samples do not fit a buffer of {self.capacity}")
        first = min(n, self.capacity - self.next)  # up to the end, the rest from the start
        self.obs[self.next : self.next + first].copy_(obs[:first])
        self.labels[self.next : self.next + first].copy_(labels[:first])
        if first < n:
            self.obs[: n - first].copy_(obs[first:])
            self.labels[: n - first].copy_(labels[first:])
        self.next = (self.next + n) % self.capacity
        self.size = min(self.size + n, self.capacity)

    def sample(self, batch_size: int) -> tuple[torch.Tensor, torch.Tensor]:
        """``batch_size`` samples drawn uniformly with replacement (torch's global RNG): copies."""
        if self.size == 0:
            raise RuntimeError("the DAgger buffer is empty; collect a rollout first")
        index = torch.randint(0, self.size, (batch_size,), device=self.obs.device)
        return self.obs[index], self.labels[index]

    def state_dict(self) -> dict[str, torch.Tensor | int]:
        return {
            "obs": self.obs[: self.size].clone(),
            "labels": self.labels[: self.size].clone(),
            "next": self.next,
            "capacity": self.capacity,
        }

    def load_state_dict(self, state: dict) -> None:
        if int(state["capacity"]) != self.capacity or state["obs"].shape[1:] != self.obs.shape[1:]:
            raise ValueError(
                f"a buffer of {state['capacity']} x {tuple(state['obs'].shape[1:])} does not fit "
                f"one of {self.capacity} x {tuple(self.obs.shape[1:])}"
            )
        self.size = state["obs"].shape[0]
        self.obs[: self.size].copy_(state["obs"])
        self.labels[: self.size].copy_(state["labels"])
        self.next = int(state["next"])


class Distillation:
    """The DAgger learner: labels, buffer, Adam on the student's actor (and critic).

    Per iteration the runner calls ``act`` + ``process_env_step`` for every env step (under
    ``torch.inference_mode``), ``compute_returns`` once, then ``update``.

    Args:
        student: the actor-critic to train (on ``device``); its action noise σ is not used.
        teacher: see :data:`Teacher`; called on raw observations under inference mode.
        cfg: the distillation's settings.
        ppo: rollout length, epochs, mini-batch size, γ, λ, value-loss weight and gradient clip.
        num_envs: worlds ``N``.
        device: of the student, the buffer and the rollout.
    """

    def __init__(
        self,
        student: ActorCritic,
        teacher: Teacher,
        cfg: DistillConfig,
        ppo: PPOConfig,
        num_envs: int,
        device: torch.device | str,
    ) -> None:
        self.student, self.teacher, self.cfg, self.ppo = student, teacher, cfg, ppo
        self.device = torch.device(device)
        self.num_mini_batches = ppo.num_mini_batches(num_envs)  # validates the mini-batch size
        self.learning_rate = cfg.learning_rate
        params = list(student.actor.parameters())
        if cfg.train_critic:
            params += list(student.critic.parameters())
        self.optimizer = torch.optim.Adam(params, lr=cfg.learning_rate)
        capacity = cfg.buffer_rollouts * ppo.batch_size(num_envs)
        self.buffer = DAggerBuffer(capacity, student.num_obs, student.num_actions, self.device)
        self.storage = (
            RolloutStorage(ppo.num_steps_per_env, num_envs, student.num_obs, student.num_actions, self.device)
            if cfg.train_critic
            else None
        )
        self._pending: tuple[torch.Tensor, torch.Tensor, torch.Tensor] | None = None
        self._zeros = torch.zeros(num_envs, device=self.device)
        self._rollout_sums = torch.zeros(2, device=self.device)  # imitation error, teacher-acted steps
        self._rollout_steps = 0
        self.explained_variance = float("nan")

    def act(self, obs: torch.Tensor, beta: float = 0.0) -> torch.Tensor:
        """The actions ``(N, num_actions)`` for raw ``obs`` ``(N, num_obs)``: the student's mean
        (plus ``action_noise_std`` noise), the teacher's where a world draws ``u < beta``.

        Updates the student's observation statistics (training mode) and stores ``(obs, label)``.
        """
        obs_n = self.student.obs_normalizer(obs)
        mu_s = self.student.actor(obs_n)
        mu_t = self.teacher(obs)
        self.buffer.add(obs, mu_t)
        actions = mu_s
        if self.cfg.action_noise_std > 0.0:
            actions = mu_s + self.cfg.action_noise_std * torch.randn_like(mu_s)
        use_teacher = torch.rand(obs.shape[0], 1, device=obs.device) < beta  # DAgger: π_i = β π* + (1-β) π̂
        actions = torch.where(use_teacher, mu_t, actions)
        # the imitation error on the states visited, before this iteration's update
        self._rollout_sums += torch.stack([distillation_loss(mu_s, mu_t), use_teacher.float().mean()])
        self._rollout_steps += 1
        if self.storage is not None:
            self._pending = (obs_n, actions, self.student.evaluate(obs_n))
        return actions

    def process_env_step(self, rewards: torch.Tensor, dones: torch.Tensor, timeouts: torch.Tensor) -> None:
        """Store the step begun by :meth:`act` for the critic (no-op without ``train_critic``)."""
        if self.storage is None:
            return
        if self._pending is None:
            raise RuntimeError("process_env_step() called without a preceding act()")
        obs_n, actions, values = self._pending
        z = self._zeros
        self.storage.add_transition(
            obs=obs_n,
            actions=actions,
            # r_t ← r_t + γ V(s_t) on time-limit steps, as PPO does (storage.py)
            rewards=bootstrap_timeouts(rewards, values, timeouts, self.ppo.gamma),
            dones=dones,
            values=values,
            log_probs=z,
            mu=actions,
            sigma=actions,
        )
        self._pending = None

    def compute_returns(self, last_obs: torch.Tensor) -> None:
        """GAE returns of the rollout from the raw observation after its last step (critic only)."""
        if self.storage is None:
            return
        last_values = self.student.evaluate(self.student.obs_normalizer.normalize(last_obs))
        self.storage.compute_returns(last_values, self.ppo.gamma, self.ppo.lam)
        self.explained_variance = explained_variance(self.storage.values, self.storage.returns)
        if self.student.value_normalizer is not None:
            self.student.value_normalizer.update(self.storage.returns.reshape(-1, 1))

    def _critic_batches(self) -> Iterator[torch.Tensor | None]:
        if self.storage is None:
            while True:
                yield None
        yield from self.storage.mini_batch_indices(self.num_mini_batches, self.ppo.num_learning_epochs)

    def update(self) -> dict[str, float]:
        """``num_learning_epochs x num_mini_batches`` Adam steps, each on a buffer mini-batch of
        ``mini_batch_size`` (and a rollout mini-batch for the critic); clears the rollout.

        Returns:
            ``distillation_loss`` and ``value_loss`` (means over the steps), ``rollout_error`` (the
            imitation error on the rollout, before the update), ``teacher_fraction`` (of the
            rollout's actions), ``buffer_samples``, ``learning_rate``, ``explained_variance``.
        """
        student, ppo = self.student, self.ppo
        sums = torch.zeros(2, device=self.device)
        steps = self.num_mini_batches * ppo.num_learning_epochs
        critic_batches = self._critic_batches()
        for _ in range(steps):
            obs, labels = self.buffer.sample(ppo.mini_batch_size)
            loss = distillation_loss(student.actor(student.obs_normalizer.normalize(obs)), labels)
            value_loss = torch.zeros((), device=self.device)
            index = next(critic_batches)
            if index is not None:
                batch = self.storage.gather(index)
                # L_V = E[(V(o) − R)²] in the critic's (normalised) units
                returns = student.normalize_values(batch.returns)
                value_loss = (student.evaluate_normalized(batch.obs) - returns).square().mean()
            # L = L_distill + c_V L_V
            total = loss + ppo.value_loss_coef * value_loss
            self.optimizer.zero_grad(set_to_none=True)
            total.backward()
            nn.utils.clip_grad_norm_(self.optimizer.param_groups[0]["params"], ppo.max_grad_norm)
            self.optimizer.step()
            sums += torch.stack([loss.detach(), value_loss.detach()])
        distill, value = (sums / steps).tolist()
        rollout_error, teacher_fraction = (self._rollout_sums / max(self._rollout_steps, 1)).tolist()
        self._rollout_sums.zero_()
        self._rollout_steps = 0
        if self.storage is not None:
            self.storage.clear()
        return {
            "distillation_loss": distill,
            "value_loss": value,
            "rollout_error": rollout_error,
            "teacher_fraction": teacher_fraction,
            "buffer_samples": float(len(self.buffer)),
            "learning_rate": self.learning_rate,
            "explained_variance": self.explained_variance,
        }
