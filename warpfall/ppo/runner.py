"""On-policy training of one policy: the steps of the loop (:mod:`warpfall.ppo.loop`), TensorBoard
logging and checkpoints.

Iterations are numbered from 0. ``model_<it>.pt`` holds the state *after* iteration ``it``; it is
written every ``save_interval`` iterations (``it % save_interval == 0``), after the last iteration
of :meth:`OnPolicyRunner.learn`, and when training is interrupted with Ctrl-C / SIGINT. A resumed
run continues with iteration ``it + 1`` and TensorBoard curves continue from there (``purge_step``
drops events a crashed run wrote past the checkpoint). A fresh run may start from another run's
network instead of a random one (:meth:`OnPolicyRunner.init_from`: PPO fine-tuning a distilled
student); from its first checkpoint on it resumes like any run.

Data-parallel (``data_parallel=`` a :class:`~warpfall.ppo.parallel.Collective`): PPO averages
gradients and KL over the ranks; only rank 0 writes TensorBoard events and checkpoints; ranks above
0 draw their action noise from ``seed + rank * RANK_SEED_STRIDE``; ``Perf/steps_per_s`` counts the
samples of all ranks; an interrupt on one rank stops every rank after the same iteration. A resumed
data-parallel run restarts every rank's episodes (no env state is restored), so that all ranks make
the same sequence of collective calls.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import torch
from torch.utils.tensorboard import SummaryWriter

from warpfall.ppo.algorithm import PPO
from warpfall.ppo.checkpoint import (
    CheckpointError,
    atomic_torch_save,
    find_latest_checkpoint,
    load_env_state,
    read_checkpoint,
    save_env_state,
)
from warpfall.ppo.config import TrainConfig
from warpfall.ppo.loop import IterationLoop, synchronize
from warpfall.ppo.model import ActorCritic
from warpfall.ppo.parallel import RANK_SEED_STRIDE, Collective, as_collective
from warpfall.ppo.seeding import get_rng_state, seed_everything, set_rng_state
from warpfall.ppo.vecenv import VecEnv

ExtraLog = Callable[["OnPolicyRunner", int, "Mapping[str, float]"], "Mapping[str, float] | None"]


class OnPolicyRunner(IterationLoop):
    """Trains an :class:`ActorCritic` with :class:`PPO` on a :class:`VecEnv`.

    Args:
        env: the vectorised env (see :class:`warpfall.ppo.vecenv.VecEnv`); its sizes fix the network.
        cfg: configuration; ``cfg.runner.seed`` seeds all RNGs here, before the network is built.
        run_dir: folder for TensorBoard events and checkpoints; default ``cfg.runner.log_dir/<time>``.
        device: device of the policy and of the rollout storage; default ``cfg.runner.device``.
            Env tensors are moved to it (a no-op when the env lives there too).
        extra_log: optional ``callback(runner, iteration, scalars) -> {name: value}`` called after
            each iteration with that iteration's scalars (losses, ``Episode/*``, ...); the scalars
            it returns are written to TensorBoard and the returned history too.
        data_parallel: train as one rank of a data-parallel group (see the module docstring): a
            :class:`~warpfall.ppo.parallel.Collective`, or ``True`` for the ``torch.distributed``
            group (ignored without one). Default: a single process.
    """

    def __init__(
        self,
        env: VecEnv,
        cfg: TrainConfig | None = None,
        run_dir: str | os.PathLike[str] | None = None,
        device: str | torch.device | None = None,
        extra_log: ExtraLog | None = None,
        data_parallel: bool | Collective = False,
    ) -> None:
        self.env = env
        self.cfg = cfg or TrainConfig()
        self.device = torch.device(device if device is not None else self.cfg.runner.device)
        self.run_dir = (
            Path(run_dir)
            if run_dir is not None
            else (Path(self.cfg.runner.log_dir) / time.strftime("%Y-%m-%d_%H-%M-%S"))
        )
        self.extra_log = extra_log
        seed_everything(self.cfg.runner.seed)
        self.policy = ActorCritic(env.num_obs, env.num_actions, self.cfg.policy).to(self.device)
        self.collective = as_collective(data_parallel)
        self.alg = PPO(
            self.policy,
            self.cfg.ppo,
            env.num_envs,
            self.device,
            data_parallel=self.collective,
            fused_adam=self.cfg.runner.fused_adam,
            graph_update=self.cfg.runner.graph_update,
        )
        self.rank, self.world_size = self.collective.rank, self.collective.world_size
        self.is_main = self.rank == 0  # writes the events and checkpoints
        self._decorrelate_rng(self.cfg.runner.seed)
        self.iteration = 0  # index of the next iteration to run
        self._obs: torch.Tensor | None = None  # normalised observation carried across iterations
        self.episode_stats = EpisodeStats(env.num_envs, self.device)
        self._writer: SummaryWriter | NullWriter | None = None
        self._purge_step: int | None = None

    @property
    def save_interval(self) -> int:
        return self.cfg.runner.save_interval

    @property
    def max_iterations(self) -> int:
        return self.cfg.runner.max_iterations

    # ------------------------------------------------------------------ the steps of an iteration
    def start_learning(self) -> None:
        self.policy.train()
        self.get_writer()
        if self._obs is None:
            with torch.inference_mode():
                self._obs = self.policy.obs_normalizer(self.env.reset().to(self.device))

    def collect(self) -> None:
        """``num_steps_per_env`` transitions from every env with the current policy, then GAE returns."""
        self.episode_stats.reset_iteration()
        obs = self._obs
        with torch.inference_mode():
            for _ in range(self.cfg.ppo.num_steps_per_env):
                actions = self.alg.act(obs)
                next_obs, rewards, dones, timeouts, info = self.env.step(actions.to(self.env.device))
                obs = self.record_step(next_obs, rewards, dones, timeouts, info)
            # returns bootstrapped with V(obs after the last step)
            self.alg.compute_returns(obs)
        self._obs = obs

    def record_step(
        self,
        next_obs: torch.Tensor,
        rewards: torch.Tensor,
        dones: torch.Tensor,
        timeouts: torch.Tensor,
        info: Mapping[str, Any],
    ) -> torch.Tensor:
        """Store the env's answer to the last :meth:`PPO.act` (``(N, ...)`` tensors, ``info`` as in
        :class:`VecEnv`) and return the normalised next observation."""
        rewards, dones, timeouts = (x.to(self.device) for x in (rewards, dones, timeouts))
        self.alg.process_env_step(rewards, dones, timeouts)
        self.episode_stats.add(rewards, dones, info)
        return self.policy.obs_normalizer(next_obs.to(self.device))

    def update(
        self, it: int, collection_s: float, extra_scalars: Mapping[str, float] | None = None
    ) -> dict[str, float]:
        """The PPO update; logs iteration ``it`` (with ``extra_scalars``) and returns the logged
        scalars with ``iteration``."""
        t0 = time.perf_counter()
        losses = self.alg.update()
        synchronize(self.device)
        self.iteration = it + 1
        scalars = self.log(it, losses, collection_s, time.perf_counter() - t0, extra_scalars)
        return {"iteration": float(it), **scalars}

    def progress_postfix(self, record: Mapping[str, float]) -> dict[str, str]:
        return {
            "ret": f"{record.get('Train/mean_episode_return', float('nan')):.3g}",
            "kl": f"{record['Policy/kl']:.2g}",
        }

    def should_stop(self, interrupted: bool) -> bool:
        return self.collective.any(interrupted, self.device)  # every rank stops after the same iteration

    def flush(self) -> None:
        self.get_writer().flush()

    # ------------------------------------------------------------------ logging
    def log(
        self,
        it: int,
        losses: Mapping[str, float],
        collection_s: float,
        learning_s: float,
        extra_scalars: Mapping[str, float] | None = None,
    ) -> dict[str, float]:
        """Write this iteration's scalars to TensorBoard and return them (one sync for the
        statistics and σ together)."""
        num_samples = self.cfg.ppo.batch_size(self.env.num_envs) * self.world_size  # all ranks' samples
        episode = self.episode_stats.summary({"Policy/mean_std": self.policy.std.detach().mean()})
        scalars = {
            "Loss/value": losses["value_loss"],
            "Loss/surrogate": losses["surrogate_loss"],
            "Loss/entropy": losses["entropy"],
            "Loss/bounds": losses["bounds_loss"],
            "Policy/lr": losses["learning_rate"],
            "Policy/lr_mean": losses["learning_rate_mean"],
            "Policy/kl": losses["kl"],
            "Policy/mean_std": episode.pop("Policy/mean_std"),
            "Policy/mean_abs_mu": losses["mean_abs_mu"],
            "Critic/explained_variance": losses["explained_variance"],
            **episode,
            "Perf/steps_per_s": num_samples / (collection_s + learning_s),
            "Perf/collection_s": collection_s,
            "Perf/learning_s": learning_s,
        }
        if self.extra_log is not None:
            scalars.update(self.extra_log(self, it, scalars) or {})
        scalars.update(extra_scalars or {})
        writer = self.get_writer()
        for name, value in scalars.items():
            writer.add_scalar(name, value, it)
        return scalars

    def get_writer(self) -> SummaryWriter | NullWriter:
        """The TensorBoard writer of ``run_dir``, opened on first use (data-parallel: rank 0 only)."""
        if self._writer is None and not self.is_main:
            self._writer = NullWriter()
        if self._writer is None:
            self.run_dir.mkdir(parents=True, exist_ok=True)
            self._writer = SummaryWriter(log_dir=str(self.run_dir), purge_step=self._purge_step)
        return self._writer

    def close(self) -> None:
        """Flush and close the TensorBoard writer."""
        if self._writer is not None:
            self._writer.close()
            self._writer = None

    # ------------------------------------------------------------------ checkpoints
    def _checkpoint_path(self, it: int) -> Path:
        return self.run_dir / f"model_{it}.pt"

    def save(self) -> Path:
        """Atomically write ``run_dir/model_<it>.pt`` for the last completed iteration ``it``."""
        if self.iteration == 0:
            raise RuntimeError("nothing to save: no iteration has been run yet")
        if not self.is_main:  # data-parallel: rank 0 writes the (identical) network and optimiser
            return self._checkpoint_path(self.iteration - 1)
        state: dict[str, Any] = {
            "iteration": self.iteration - 1,
            "num_obs": self.env.num_obs,
            "num_actions": self.env.num_actions,
            "num_envs": self.env.num_envs,
            "config": self.cfg.to_dict(),
            "model_state_dict": self.policy.state_dict(),
            "optimizer_state_dict": self.alg.optimizer_state_dict(),
            "learning_rate": self.alg.learning_rate,
            "rng_state": get_rng_state(),
        }
        save_env_state(state, self.env, self._obs, self.episode_stats)
        path = self._checkpoint_path(self.iteration - 1)
        atomic_torch_save(state, path)
        return path

    def load(self, path: str | os.PathLike[str]) -> None:
        """Restore network, optimiser, learning rate, RNGs (and env state if saved) from ``path``;
        training continues with the iteration after the checkpoint's.

        Raises:
            CheckpointError: unreadable file, missing keys, or sizes that do not match the env.
        """
        path = Path(path)
        ckpt = read_checkpoint(path)
        for key in ("num_obs", "num_actions"):
            found, expected = ckpt[key], getattr(self.env, key)
            if found != expected:
                raise CheckpointError(
                    f"{path}: checkpoint has {key}={found} but the env has {key}={expected}; resume with "
                    f"an env of the same observation/action layout, or start a new run in another run_dir"
                )
        try:
            self.policy.load_state_dict(ckpt["model_state_dict"])
            self.alg.load_optimizer_state_dict(ckpt["optimizer_state_dict"])
        except (RuntimeError, ValueError, KeyError) as e:
            raise CheckpointError(
                f"{path}: network does not match the current PolicyConfig (checkpoint policy config: "
                f"{ckpt['config'].get('policy')}, current: {self.cfg.to_dict()['policy']}); "
                f"use the checkpoint's config to resume. Details: {e}"
            ) from e
        self.alg.learning_rate = float(ckpt["learning_rate"])
        set_rng_state(ckpt["rng_state"])
        self.iteration = int(ckpt["iteration"]) + 1
        self._decorrelate_rng(self.cfg.runner.seed + self.iteration)  # data-parallel ranks > 0
        self.episode_stats = EpisodeStats(self.env.num_envs, self.device)
        self._obs = None
        if not self.alg.data_parallel:  # rank 0's worlds are not the others'
            self._obs = load_env_state(ckpt, self.env, self.device, self.episode_stats)
        self.close()
        self._purge_step = self.iteration

    def init_from(self, model_state_dict: Mapping[str, torch.Tensor], noise_std: float) -> None:
        """Start this fresh run from another run's network: actor, critic, observation and value
        normalisers from ``model_state_dict`` (an :class:`ActorCritic`'s, e.g. a distilled student's
        checkpoint), the action noise ``σ = noise_std`` on every action. The optimiser, learning
        rate, RNGs and iteration stay a fresh run's: the first update is PPO's from these weights.

        Raises:
            RuntimeError: the runner has run or loaded an iteration already.
            ValueError: ``noise_std`` not positive or above ``PolicyConfig.max_noise_std``.
            CheckpointError: the weights do not fit this runner's network (sizes or layers).
        """
        if self.iteration != 0:
            raise RuntimeError(f"init_from starts a fresh run; this one is at iteration {self.iteration}")
        bound = self.policy.max_log_std
        if not (noise_std > 0.0 and math.isfinite(noise_std)) or (
            bound is not None and math.log(noise_std) > bound
        ):
            raise ValueError(
                f"noise_std={noise_std} must be positive and at most PolicyConfig.max_noise_std="
                f"{self.cfg.policy.max_noise_std}"
            )
        try:
            self.policy.load_state_dict(model_state_dict)  # copies in place: the optimiser's tensors
        except RuntimeError as e:
            raise CheckpointError(
                f"the weights do not fit this network (policy config {self.cfg.to_dict()['policy']}, "
                f"num_obs={self.env.num_obs}, num_actions={self.env.num_actions}): {e}"
            ) from e
        with torch.no_grad():
            self.policy.log_std.fill_(math.log(noise_std))  # log σ_i = log noise_std for every i

    def _decorrelate_rng(self, seed: int) -> None:
        """Data-parallel ranks > 0: reseed the global RNGs (action noise) with a rank-specific seed."""
        if self.rank > 0:
            seed_everything(seed + self.rank * RANK_SEED_STRIDE)

    def resume(self, run_dir: str | os.PathLike[str] | None = None) -> Path:
        """Load the latest ``model_<it>.pt`` of ``run_dir`` (default: this runner's) and return its path."""
        path = find_latest_checkpoint(run_dir if run_dir is not None else self.run_dir)
        self.load(path)
        return path


# ---------------------------------------------------------------------- helpers
class NullWriter:
    """Stands in for the ``SummaryWriter`` on data-parallel ranks other than 0."""

    def add_scalar(self, *args: Any, **kwargs: Any) -> None:
        pass

    def flush(self) -> None:
        pass

    def close(self) -> None:
        pass


class EpisodeStats:
    """Per-iteration sums kept on the device; :meth:`summary` syncs once.

    ``episode_return`` / ``episode_length`` ``(N,)`` run across iterations (per world).
    """

    def __init__(self, num_envs: int, device: torch.device) -> None:
        self.num_envs = num_envs
        self.device = device
        self.episode_return = torch.zeros(num_envs, device=device)
        self.episode_length = torch.zeros(num_envs, device=device)
        self.reset_iteration()

    def reset_iteration(self) -> None:
        self._steps = 0
        self._reward_sum = torch.zeros((), device=self.device)
        # episodes, sum of returns, sum of lengths, faulted episodes, episodes ended by the time limit
        self._finished = torch.zeros(5, device=self.device)
        self._episode_sums: dict[str, torch.Tensor] = {}
        self._term_sums: dict[str, torch.Tensor] = {}

    def add(self, rewards: torch.Tensor, dones: torch.Tensor, info: Mapping[str, Any]) -> None:
        self._steps += 1
        self._reward_sum += rewards.sum()
        self.episode_return += rewards
        self.episode_length += 1.0
        done = dones.to(self.episode_return.dtype)
        # an episode cut by a simulation fault (info["fault"], (N,) bool) is reset but not counted
        fault = info.get("fault")
        fault = torch.zeros_like(done) if fault is None else fault.to(self.device, done.dtype)
        valid = done * (1.0 - fault)
        limit = info.get("time_limit")  # (N,) bool: the episode ran to the time limit
        limit = torch.zeros_like(done) if limit is None else limit.to(self.device, done.dtype)
        self._finished += torch.stack(
            [
                valid.sum(),
                (self.episode_return * valid).sum(),
                (self.episode_length * valid).sum(),
                fault.sum(),
                (limit * valid).sum(),
            ]
        )
        self.episode_return *= 1.0 - done
        self.episode_length *= 1.0 - done
        # info["episode"] columns are (N,), valid where done and not faulted: masked sums, no sync
        for name, values in (info.get("episode") or {}).items():
            v = torch.nan_to_num(values.to(self.device, torch.float32), nan=0.0, posinf=0.0, neginf=0.0)
            self._episode_sums[name] = self._episode_sums.get(name, 0.0) + (v * valid).sum()
        for name, term in (info.get("reward_terms") or {}).items():
            total = term.to(self.device, torch.float32).sum()
            self._term_sums[name] = self._term_sums.get(name, 0.0) + total

    def summary(self, extra: Mapping[str, torch.Tensor] | None = None) -> dict[str, float]:
        """The iteration's statistics as floats, read from the device in one transfer; ``extra``:
        more 0-dim float32 tensors read in the same transfer, returned first under their names."""
        extra = dict(extra or {})
        scalars = [
            *extra.values(),
            self._reward_sum,
            *self._finished.unbind(),
            *self._episode_sums.values(),
            *self._term_sums.values(),
        ]
        values = torch.stack(scalars).tolist()
        out = dict(zip(extra, values[: len(extra)], strict=True))
        values = values[len(extra) :]
        reward_sum, episodes, return_sum, length_sum, faults, limits = values[:6]
        episode_values = values[6 : 6 + len(self._episode_sums)]
        term_values = values[6 + len(self._episode_sums) :]
        num_samples = max(self._steps, 1) * self.num_envs
        out.update({"Train/mean_reward": reward_sum / num_samples, "Faults/worlds_reset": faults})
        if episodes > 0:
            out["Train/mean_episode_return"] = return_sum / episodes
            out["Train/mean_episode_length"] = length_sum / episodes
            out["Train/time_limit_fraction"] = limits / episodes
        if episodes > 0:
            for name, total in zip(self._episode_sums, episode_values, strict=True):
                out[f"Episode/{name}"] = total / episodes
        for name, total in zip(self._term_sums, term_values, strict=True):
            out[f"Reward/{name}"] = total / num_samples
        return out
