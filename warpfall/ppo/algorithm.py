"""Proximal Policy Optimisation (clipped surrogate) with an adaptive, KL-driven learning rate.

Per iteration the runner calls, in order: ``act`` + ``process_env_step`` for every env step (under
``torch.inference_mode``), ``compute_returns`` once, then ``update``.

Data-parallel training (opt-in, ``PPO(..., data_parallel=collective)``, see
:mod:`warpfall.ppo.parallel`): parameters are broadcast from rank 0 at construction, gradients are
averaged over ranks before clipping (:meth:`PPO.reduce_gradients`) and so is the KL used by the
learning-rate schedule; every rank then computes the same learning rate from the same averaged KL,
so all ranks keep identical weights and learning rates. The default (one process) exchanges
nothing, so independent trainings may also run in the processes of one group.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from warpfall.ppo.config import PPOConfig
from warpfall.ppo.graphed import GraphedUpdate, load_capturable_state_dict, portable_state_dict
from warpfall.ppo.model import ActorCritic, sample_gaussian
from warpfall.ppo.parallel import Collective, as_collective
from warpfall.ppo.storage import MiniBatch, RolloutStorage, bootstrap_timeouts


def adaptive_learning_rate(
    learning_rate: float,
    kl: float,
    desired_kl: float,
    min_learning_rate: float = 1e-5,
    max_learning_rate: float = 1e-2,
    factor: float = 1.5,
) -> float:
    """rsl_rl's adaptive schedule.

    ``lr / factor`` if ``kl > 2 desired_kl``; ``lr * factor`` if ``kl < desired_kl / 2``; else
    unchanged; the result is clamped to ``[min_learning_rate, max_learning_rate]``.
    """
    if kl > 2.0 * desired_kl:
        learning_rate /= factor
    elif kl < 0.5 * desired_kl:
        learning_rate *= factor
    return min(max(learning_rate, min_learning_rate), max_learning_rate)


def gaussian_kl(
    mu_old: torch.Tensor, sigma_old: torch.Tensor, mu: torch.Tensor, sigma: torch.Tensor
) -> torch.Tensor:
    """``KL(N_old || N_new)`` of diagonal Gaussians, summed over actions: ``(M, A) -> (M,)``.

    ``KL = Σ_i [ log(σ_i/σ_old,i) + (σ_old,i² + (μ_old,i − μ_i)²) / (2σ_i²) − ½ ]``
    """
    return (
        torch.log(sigma / sigma_old)
        + (sigma_old.square() + (mu_old - mu).square()) / (2.0 * sigma.square())
        - 0.5
    ).sum(dim=-1)


def explained_variance(values: torch.Tensor, returns: torch.Tensor) -> float:
    """``1 − Var(R − V) / Var(R)`` over all samples (1: perfect critic, 0: no better than the mean,
    negative: worse); NaN when the returns do not vary."""
    return explained_from_variances(*return_variances(values, returns).tolist())


def return_variances(values: torch.Tensor, returns: torch.Tensor) -> torch.Tensor:
    """``[Var(R), Var(R − V)]`` ``(2,)`` on the device: what :func:`explained_variance` needs,
    kept there so that it can be read later together with other scalars."""
    with torch.no_grad():
        return torch.stack([returns.var(), (returns - values).var()])


def explained_from_variances(var: float, residual_var: float) -> float:
    """:func:`explained_variance` from ``Var(R)`` and ``Var(R − V)`` read as floats."""
    if not var > 0:
        return float("nan")
    return 1.0 - residual_var / var


def bounds_loss(mu: torch.Tensor, soft_limit: float) -> torch.Tensor:
    """rl_games' bounds loss ``mean_n Σ_i [relu(μ_ni − b)² + relu(−μ_ni − b)²]``, ``mu`` ``(M, A)``."""
    return (
        ((mu - soft_limit).clamp_min(0.0).square() + (-mu - soft_limit).clamp_min(0.0).square())
        .sum(dim=-1)
        .mean()
    )


@dataclass
class _Transition:
    """Policy outputs of the current step, kept until the env's reward arrives."""

    obs: torch.Tensor
    actions: torch.Tensor
    values: torch.Tensor
    log_probs: torch.Tensor
    mu: torch.Tensor
    sigma: torch.Tensor


class PPO:
    """PPO learner owning the optimiser and the rollout storage.

    Args:
        policy: the actor-critic (already on ``device``).
        cfg: hyper-parameters.
        num_envs: parallel worlds; with ``cfg.num_steps_per_env`` it fixes the rollout batch.
        device: device of the policy and of the storage.
        data_parallel: the ranks to average gradients and KL over (a :class:`Collective`), or
            ``True`` for the ``torch.distributed`` group (ignored when there is none).
        fused_adam: Adam as torch's fused kernel (``fused=True``) instead of torch's default
            implementation: the same update up to float rounding, and the same optimiser state.
        graph_update: each mini-batch step as the replay of one captured CUDA graph
            (:mod:`warpfall.ppo.graphed`; on a CPU the same steps run uncaptured): the same update
            up to float rounding, and checkpoints as without it.

    Raises:
        ValueError: if ``cfg.mini_batch_size`` does not divide ``num_envs * cfg.num_steps_per_env``,
            or ``graph_update`` is asked for with data-parallel training or a learning rate set
            per mini-batch.
    """

    def __init__(
        self,
        policy: ActorCritic,
        cfg: PPOConfig,
        num_envs: int,
        device: torch.device | str,
        data_parallel: bool | Collective = False,
        fused_adam: bool = False,
        graph_update: bool = False,
    ) -> None:
        self.cfg = cfg
        self.policy = policy
        self.device = torch.device(device)
        self.num_mini_batches = cfg.num_mini_batches(num_envs)
        self.learning_rate = cfg.learning_rate
        self.collective = as_collective(data_parallel)
        self.data_parallel = self.collective.world_size > 1
        captured = graph_update and self.device.type == "cuda"
        self.optimizer = torch.optim.Adam(
            policy.parameters(),
            # a captured step reads the learning rate from device memory (set by _set_learning_rate)
            lr=torch.tensor(cfg.learning_rate, device=self.device) if captured else cfg.learning_rate,
            **({"fused": True} if fused_adam else {}),
            **({"capturable": True} if captured else {}),
        )
        self.storage = RolloutStorage(
            cfg.num_steps_per_env, num_envs, policy.num_obs, policy.num_actions, self.device
        )
        self._transition: _Transition | None = None
        # [Var(R), Var(R − V)] of the last rollout (compute_returns), read by update with its losses
        self._return_variances = torch.full((2,), float("nan"), device=self.device)
        self.graphed: GraphedUpdate | None = GraphedUpdate(self, capture=captured) if graph_update else None
        if self.data_parallel:  # every rank starts from rank 0's weights
            self.collective.broadcast_(tensor.data for tensor in [*policy.parameters(), *policy.buffers()])

    @property
    def explained_variance(self) -> float:
        """:func:`explained_variance` of the last rollout (NaN before the first); reading it waits
        for the device, so :meth:`update` reads it with its losses instead."""
        return explained_from_variances(*self._return_variances.tolist())

    def act(self, obs: torch.Tensor) -> torch.Tensor:
        """Sample actions ``(N, num_actions)`` for normalised ``obs`` ``(N, num_obs)``.

        ``obs`` is cloned: it may alias env memory that ``env.step`` overwrites before
        :meth:`process_env_step` stores it.
        """
        return self.act_from(obs, self.policy.actor(obs), self.policy.evaluate(obs))

    def act_from(self, obs: torch.Tensor, mean: torch.Tensor, values: torch.Tensor) -> torch.Tensor:
        """:meth:`act` with the actor's ``mean`` ``(N, num_actions)`` and the critic's ``values``
        ``(N,)`` for ``obs`` computed by the caller (one batched pass for several learners,
        :mod:`warpfall.ppo.concurrent`)."""
        distribution = self.policy.distribution_from_mean(mean)
        actions = sample_gaussian(distribution.mean, distribution.stddev)  # no host sync
        self._transition = _Transition(
            obs=obs.clone(),
            actions=actions,
            values=values,
            log_probs=self.policy.get_actions_log_prob(distribution, actions),
            mu=distribution.mean,
            sigma=distribution.stddev,
        )
        return actions

    def process_env_step(self, rewards: torch.Tensor, dones: torch.Tensor, timeouts: torch.Tensor) -> None:
        """Store the step begun by :meth:`act` with the env's ``(N,)`` rewards / dones / timeouts."""
        if self._transition is None:
            raise RuntimeError("process_env_step() called without a preceding act()")
        tr = self._transition
        self.storage.add_transition(
            obs=tr.obs,
            actions=tr.actions,
            # r_t ← r_t + γ V(s_t) on time-limit steps (bootstrap the cut-off return, see storage.py)
            rewards=bootstrap_timeouts(rewards, tr.values, timeouts, self.cfg.gamma),
            dones=dones,
            values=tr.values,
            log_probs=tr.log_probs,
            mu=tr.mu,
            sigma=tr.sigma,
        )
        self._transition = None

    def compute_returns(self, last_obs: torch.Tensor) -> None:
        """GAE returns from the normalised observation after the last step ``(N, num_obs)``;
        advantages are then normalised over the whole batch, and the value targets' statistics
        (value normalisation) take in this rollout's returns."""
        last_values = self.policy.evaluate(last_obs)
        self.storage.compute_returns(last_values, self.cfg.gamma, self.cfg.lam)
        # EV = 1 − Var(R − V) / Var(R): the share of the return variance the critic explains; its
        # variances stay on the device until update() reads them (no host sync in the collection)
        self._return_variances = return_variances(self.storage.values, self.storage.returns)
        self.storage.normalize_advantages()
        if self.policy.value_normalizer is not None:
            self.policy.value_normalizer.update(self.storage.returns.reshape(-1, 1))

    def reduce_gradients(self) -> None:
        """Average gradients over ranks (one flat ``all_reduce``); no-op unless :attr:`data_parallel`."""
        if not self.data_parallel:
            return
        params = [p for p in self.policy.parameters() if p.requires_grad]
        grads = [p.grad if p.grad is not None else torch.zeros_like(p) for p in params]
        flat = self.collective.mean_(torch.cat([g.reshape(-1) for g in grads]))  # g ← mean_r g_r
        offset = 0
        for p in params:
            n = p.numel()
            p.grad = flat[offset : offset + n].view_as(p).clone()
            offset += n

    def update(self) -> dict[str, float]:
        """``num_learning_epochs`` passes over the rollout in mini-batches; clears the storage.

        Returns:
            Means over all mini-batches of ``value_loss``, ``surrogate_loss``, ``entropy``, ``kl``,
            ``bounds_loss``; the final ``learning_rate`` and its mean over the steps
            (``learning_rate_mean``); the rollout's ``explained_variance`` and ``mean_abs_mu``.
        """
        mean_abs_mu = self.storage.mu.abs().mean()  # of the rollout, before the update
        sums, lr_sum, num_updates = self._run_mini_batches()
        self.storage.clear()
        # one read for the losses, |μ| and the explained variance's two variances
        read = torch.cat([sums / num_updates, mean_abs_mu.view(1), self._return_variances]).tolist()
        value_loss, surrogate_loss, entropy, kl, b_loss, mean_abs_mu, var, residual_var = read
        return {
            "value_loss": value_loss,
            "surrogate_loss": surrogate_loss,
            "entropy": entropy,
            "kl": kl,
            "bounds_loss": b_loss,
            "learning_rate": self.learning_rate,
            "learning_rate_mean": lr_sum / num_updates,
            "explained_variance": explained_from_variances(var, residual_var),
            "mean_abs_mu": mean_abs_mu,
        }

    def _run_mini_batches(self) -> tuple[torch.Tensor, float, int]:
        """The update's mini-batch steps, one after another (with ``graph_update``, each a replay of
        :class:`GraphedUpdate`'s step); returns the sums of the five losses ``(5,)`` (value,
        surrogate, entropy, kl, bounds), the sum of the learning rates, the count."""
        cfg = self.cfg
        sums = torch.zeros(5, device=self.device)
        lr_sum = 0.0
        num_updates = 0
        per_batch = cfg.schedule == "adaptive" and cfg.lr_update == "mini_batch"
        epoch_kl = torch.zeros((), device=self.device)
        for i, index in enumerate(
            self.storage.mini_batch_indices(self.num_mini_batches, cfg.num_learning_epochs)
        ):
            if self.graphed is not None:
                losses = self.graphed.step(index)
            else:
                loss, losses = self.mini_batch_losses(self.storage.gather(index))
                if per_batch:
                    self._set_learning_rate(losses[3].item())
                self.optimizer.zero_grad(set_to_none=True)
                self.step_optimizer(loss)
            kl = losses[3]
            sums += losses
            lr_sum += self.learning_rate
            num_updates += 1
            epoch_kl = epoch_kl + kl
            if cfg.schedule == "adaptive" and not per_batch and (i + 1) % self.num_mini_batches == 0:
                # one step of the schedule per epoch, on the epoch's mean KL
                self._set_learning_rate(epoch_kl.item() / self.num_mini_batches)
                epoch_kl = torch.zeros((), device=self.device)
        return sums, lr_sum, num_updates

    def mini_batch_losses(self, batch: MiniBatch) -> tuple[torch.Tensor, torch.Tensor]:
        """The loss of one mini-batch (with its graph) and, detached, ``(5,)``: the value loss,
        surrogate loss, entropy, KL(old || new) and bounds loss."""
        cfg = self.cfg
        distribution = self.policy.distribution(batch.obs)
        log_probs = self.policy.get_actions_log_prob(distribution, batch.actions)
        values = self.policy.evaluate_normalized(batch.obs)  # the critic's units
        entropy = self.policy.entropy(distribution).mean()

        with torch.no_grad():
            # KL averaged over the samples, then over the ranks (data-parallel)
            kl = self.collective.mean_(
                gaussian_kl(batch.mu, batch.sigma, distribution.mean, distribution.stddev).mean()
            )

        # ρ = π(a|s) / π_old(a|s);  L_clip = −E[min(ρ A, clip(ρ, 1−ε, 1+ε) A)]
        ratio = torch.exp(log_probs - batch.log_probs)
        surrogate = -batch.advantages * ratio
        surrogate_clipped = -batch.advantages * ratio.clamp(1.0 - cfg.clip_param, 1.0 + cfg.clip_param)
        surrogate_loss = torch.max(surrogate, surrogate_clipped).mean()

        # value targets and old values in the critic's units (normalised by the running statistics)
        returns = self.policy.normalize_values(batch.returns)
        old_values = self.policy.normalize_values(batch.values)
        if cfg.use_clipped_value_loss:
            # V_clip = V_old + clip(V − V_old, −ε, ε);  L_V = E[max((V − R)², (V_clip − R)²)]
            values_clipped = old_values + (values - old_values).clamp(-cfg.clip_param, cfg.clip_param)
            value_loss = torch.max((values - returns).square(), (values_clipped - returns).square()).mean()
        else:
            # L_V = E[(V − R)²]
            value_loss = (values - returns).square().mean()

        # L_b = E[Σ_i relu(|μ_i| − b)²]
        b_loss = bounds_loss(distribution.mean, cfg.bounds_soft_limit)
        # L = L_clip + c_V L_V − c_H H + c_b L_b
        loss = (
            surrogate_loss
            + cfg.value_loss_coef * value_loss
            - cfg.entropy_coef * entropy
            + cfg.bounds_loss_coef * b_loss
        )
        losses = torch.stack(
            [value_loss.detach(), surrogate_loss.detach(), entropy.detach(), kl, b_loss.detach()]
        )
        return loss, losses

    def step_optimizer(self, loss: torch.Tensor) -> None:
        """Back-propagate ``loss`` into gradients that are unset (``None``), clip them, take one Adam
        step and project σ."""
        loss.backward()
        self.reduce_gradients()
        nn.utils.clip_grad_norm_(self.policy.parameters(), self.cfg.max_grad_norm)
        self.optimizer.step()
        # projected step: σ ≤ σ_max (clipped actions give the entropy bonus nothing to oppose above it)
        self.policy.project_noise_std()

    def optimizer_state_dict(self) -> dict:
        """The optimiser's state for a checkpoint, in the default Adam's format whatever the
        options (``graph_update``'s capturable Adam included)."""
        return portable_state_dict(self.optimizer)

    def load_optimizer_state_dict(self, state: dict) -> None:
        """Restore :meth:`optimizer_state_dict` (from a run with or without ``graph_update``)."""
        if self.graphed is not None and self.graphed.capture:
            load_capturable_state_dict(self.optimizer, state)
            self.graphed.invalidate()  # the graph read the old state tensors
        else:
            self.optimizer.load_state_dict(state)

    def _set_learning_rate(self, kl: float) -> None:
        """One step of the adaptive schedule on ``kl``, applied to the optimiser."""
        cfg = self.cfg
        self.learning_rate = adaptive_learning_rate(
            self.learning_rate, kl, cfg.desired_kl, cfg.min_learning_rate, cfg.max_learning_rate
        )
        for group in self.optimizer.param_groups:
            if isinstance(group["lr"], torch.Tensor):  # graph_update: the captured step reads it
                group["lr"].fill_(self.learning_rate)
            else:
                group["lr"] = self.learning_rate
