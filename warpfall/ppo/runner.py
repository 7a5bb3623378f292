"""On-policy training loop, TensorBoard logging and checkpoints.

Iterations are numbered from 0. ``model_<it>.pt`` holds the state *after* iteration ``it``; it is
written every ``save_interval`` iterations (``it % save_interval == 0``), after the last iteration
of :meth:`OnPolicyRunner.learn`, and when training is interrupted with Ctrl-C / SIGINT. A resumed
run continues with iteration ``it + 1`` and TensorBoard curves continue from there (``purge_step``
drops events a crashed run wrote past the checkpoint).

SIGINT handling: the first Ctrl-C lets the running iteration finish, writes a checkpoint and then
raises ``KeyboardInterrupt``; a second Ctrl-C aborts at once without a checkpoint.

Data-parallel (``data_parallel=True`` under ``torch.distributed``, see :mod:`warpfall.distributed`):
PPO averages gradients and KL over the ranks; only rank 0 writes TensorBoard events and checkpoints;
ranks above 0 draw their action noise from ``seed + rank * RANK_SEED_STRIDE``; ``Perf/steps_per_s``
counts the samples of all ranks; an interrupt on one rank stops every rank after the same
iteration. A resumed data-parallel run restarts every rank's episodes (no env state is restored),
so that all ranks make the same sequence of collective calls.
"""

from __future__ import annotations

import contextlib
import os
import re
import signal
import tempfile
import threading
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import torch
from torch.utils.tensorboard import SummaryWriter
from tqdm import tqdm

from warpfall import distributed  # data-parallel (issue 7)
from warpfall.ppo.algorithm import PPO
from warpfall.ppo.config import TrainConfig
from warpfall.ppo.model import ActorCritic, DeterministicPolicy
from warpfall.ppo.seeding import get_rng_state, seed_everything, set_rng_state
from warpfall.ppo.vecenv import VecEnv

CHECKPOINT_PATTERN = re.compile(r"model_(\d+)\.pt")
_REQUIRED_KEYS = (
    "iteration",
    "num_obs",
    "num_actions",
    "num_envs",
    "config",
    "model_state_dict",
    "optimizer_state_dict",
    "learning_rate",
    "rng_state",
)

ExtraLog = Callable[["OnPolicyRunner", int, "Mapping[str, float]"], "Mapping[str, float] | None"]


class CheckpointError(RuntimeError):
    """A checkpoint cannot be used: unreadable, incomplete, or made for a different env / network."""


class OnPolicyRunner:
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
        data_parallel: train as one rank of a data-parallel ``torch.distributed`` group (see the
            module docstring); ignored without a process group.
    """

    def __init__(
        self,
        env: VecEnv,
        cfg: TrainConfig | None = None,
        run_dir: str | os.PathLike[str] | None = None,
        device: str | torch.device | None = None,
        extra_log: ExtraLog | None = None,
        data_parallel: bool = False,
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
        self.alg = PPO(self.policy, self.cfg.ppo, env.num_envs, self.device, data_parallel=data_parallel)
        # --- data-parallel (issue 7): rank, world size, per-rank action noise
        self.rank = torch.distributed.get_rank() if self.alg.data_parallel else 0
        self.world_size = torch.distributed.get_world_size() if self.alg.data_parallel else 1
        self.is_main = self.rank == 0
        self._decorrelate_rng(self.cfg.runner.seed)
        # --- end data-parallel
        self.iteration = 0  # index of the next iteration to run
        self._obs: torch.Tensor | None = None  # normalised observation carried across iterations
        self._stats = _EpisodeStats(env.num_envs, self.device)
        self._writer: SummaryWriter | None = None
        self._purge_step: int | None = None

    # ------------------------------------------------------------------ training loop
    def learn(self, num_iterations: int | None = None) -> list[dict[str, float]]:
        """Run ``num_iterations`` more iterations (default: up to ``cfg.runner.max_iterations``).

        Returns:
            One dict of logged scalars per iteration (the TensorBoard values, plus ``iteration``).
        """
        start = self.iteration
        stop = start + num_iterations if num_iterations is not None else self.cfg.runner.max_iterations
        num_steps = self.cfg.ppo.num_steps_per_env
        writer = self._get_writer()
        history: list[dict[str, float]] = []
        self.policy.train()
        if self._obs is None:
            with torch.inference_mode():
                self._obs = self.policy.obs_normalizer(self.env.reset().to(self.device))
        obs = self._obs

        with _DeferredInterrupt() as interrupt, tqdm(range(start, stop), desc="PPO", unit="it",
                                                      disable=not self.is_main) as progress:
            for it in progress:
                t0 = time.perf_counter()
                self._stats.reset_iteration()

                # 1. collect num_steps transitions from every env with the current policy
                with torch.inference_mode():
                    for _ in range(num_steps):
                        actions = self.alg.act(obs)
                        next_obs, rewards, dones, timeouts, info = self.env.step(actions.to(self.env.device))
                        rewards, dones, timeouts = (x.to(self.device) for x in (rewards, dones, timeouts))
                        self.alg.process_env_step(rewards, dones, timeouts)
                        self._stats.add(rewards, dones, info)
                        obs = self.policy.obs_normalizer(next_obs.to(self.device))
                    # 2. GAE returns, bootstrapped with V(obs after the last step)
                    self.alg.compute_returns(obs)
                self._obs = obs
                _synchronize(self.device)
                t1 = time.perf_counter()

                # 3. PPO update
                losses = self.alg.update()
                _synchronize(self.device)
                t2 = time.perf_counter()
                self.iteration = it + 1

                scalars = self._log(it, losses, collection_s=t1 - t0, learning_s=t2 - t1)
                history.append({"iteration": float(it), **scalars})
                progress.set_postfix(
                    ret=f"{scalars.get('Train/mean_episode_return', float('nan')):.3g}",
                    kl=f"{losses['kl']:.2g}",
                )
                requested = interrupt.requested
                if self.alg.data_parallel:  # every rank stops after the same iteration
                    requested = distributed.any_rank(requested, self.device)
                if it % self.cfg.runner.save_interval == 0 or it == stop - 1 or requested:
                    self.save()
                if requested:
                    writer.flush()
                    tqdm.write(f"interrupted: saved {self._checkpoint_path(it)}")
                    raise KeyboardInterrupt
        writer.flush()
        return history

    def _log(
        self, it: int, losses: Mapping[str, float], collection_s: float, learning_s: float
    ) -> dict[str, float]:
        """Write this iteration's scalars to TensorBoard and return them (one sync for the stats)."""
        num_samples = self.cfg.ppo.batch_size(self.env.num_envs) * self.world_size  # all ranks' samples
        scalars = {
            "Loss/value": losses["value_loss"],
            "Loss/surrogate": losses["surrogate_loss"],
            "Loss/entropy": losses["entropy"],
            "Loss/bounds": losses["bounds_loss"],
            "Policy/lr": losses["learning_rate"],
            "Policy/lr_mean": losses["learning_rate_mean"],
            "Policy/kl": losses["kl"],
            "Policy/mean_std": self.policy.std.mean().item(),
            "Policy/mean_abs_mu": losses["mean_abs_mu"],
            "Critic/explained_variance": losses["explained_variance"],
            **self._stats.summary(),
            "Perf/steps_per_s": num_samples / (collection_s + learning_s),
            "Perf/collection_s": collection_s,
            "Perf/learning_s": learning_s,
        }
        if self.extra_log is not None:
            scalars.update(self.extra_log(self, it, scalars) or {})
        writer = self._get_writer()
        for name, value in scalars.items():
            writer.add_scalar(name, value, it)
        return scalars

    def _get_writer(self) -> SummaryWriter:
        if self._writer is None and not self.is_main:  # data-parallel: only rank 0 writes events
            self._writer = _NullWriter()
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
            "optimizer_state_dict": self.alg.optimizer.state_dict(),
            "learning_rate": self.alg.learning_rate,
            "rng_state": get_rng_state(),
        }
        if hasattr(self.env, "state_dict") and self._obs is not None:
            state["env_state"] = self.env.state_dict()
            state["runner_state"] = {
                "obs": self._obs.clone(),
                "episode_return": self._stats.episode_return.clone(),
                "episode_length": self._stats.episode_length.clone(),
            }
        path = self._checkpoint_path(self.iteration - 1)
        _atomic_torch_save(state, path)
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
            self.alg.optimizer.load_state_dict(ckpt["optimizer_state_dict"])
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
        self._stats = _EpisodeStats(self.env.num_envs, self.device)
        self._obs = None
        if (
            "env_state" in ckpt
            and hasattr(self.env, "load_state_dict")
            and ckpt["num_envs"] == self.env.num_envs
            and not self.alg.data_parallel  # rank 0's worlds are not the others'
        ):
            self.env.load_state_dict(ckpt["env_state"])
            runner_state = ckpt["runner_state"]
            self._obs = runner_state["obs"].to(self.device)
            self._stats.episode_return.copy_(runner_state["episode_return"])
            self._stats.episode_length.copy_(runner_state["episode_length"])
        self.close()
        self._purge_step = self.iteration

    def _decorrelate_rng(self, seed: int) -> None:
        """Data-parallel ranks > 0: reseed the global RNGs (action noise) with a rank-specific seed."""
        if self.rank > 0:
            seed_everything(seed + self.rank * distributed.RANK_SEED_STRIDE)

    def resume(self, run_dir: str | os.PathLike[str] | None = None) -> Path:
        """Load the latest ``model_<it>.pt`` of ``run_dir`` (default: this runner's) and return its path."""
        path = find_latest_checkpoint(run_dir if run_dir is not None else self.run_dir)
        self.load(path)
        return path


# ---------------------------------------------------------------------- checkpoint files
def find_latest_checkpoint(run_dir: str | os.PathLike[str]) -> Path:
    """The ``model_<it>.pt`` with the largest ``it`` in ``run_dir`` (temporary files are ignored)."""
    run_dir = Path(run_dir)
    found = [
        (int(m.group(1)), p)
        for p in (run_dir.iterdir() if run_dir.is_dir() else [])
        if (m := CHECKPOINT_PATTERN.fullmatch(p.name))
    ]
    if not found:
        raise CheckpointError(
            f"no model_<iteration>.pt in {run_dir}; start a fresh run or pass the run folder"
        )
    return max(found)[1]


def read_checkpoint(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Load a checkpoint dict on the CPU and check that it has every required key."""
    path = Path(path)
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:
        raise CheckpointError(
            f"{path}: cannot be read as a checkpoint ({type(e).__name__}); the file is truncated or corrupt. "
            f"Delete it to resume from the previous checkpoint."
        ) from e
    if not isinstance(ckpt, dict):
        raise CheckpointError(f"{path}: expected a checkpoint dict, found {type(ckpt).__name__}")
    missing = [key for key in _REQUIRED_KEYS if key not in ckpt]
    if missing:
        raise CheckpointError(
            f"{path}: missing keys {missing} (found {sorted(ckpt)}); it was not written by "
            f"OnPolicyRunner.save(). Delete it or pass another checkpoint."
        )
    return ckpt


def load_policy(path: str | os.PathLike[str], device: str | torch.device = "cpu") -> DeterministicPolicy:
    """Deterministic actor (normaliser + Gaussian mean) from a checkpoint, in eval mode on ``device``."""
    ckpt = read_checkpoint(path)
    try:
        cfg = TrainConfig.from_dict(ckpt["config"])
        policy = ActorCritic(ckpt["num_obs"], ckpt["num_actions"], cfg.policy)
        policy.load_state_dict(ckpt["model_state_dict"])
    except (RuntimeError, ValueError, TypeError) as e:
        raise CheckpointError(f"{path}: config and weights do not fit together: {e}") from e
    return policy.deterministic().to(device)


def _atomic_torch_save(obj: Any, path: Path) -> None:
    """``torch.save`` to a temporary file in the same folder, fsync, then ``os.replace``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            torch.save(obj, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    if hasattr(os, "O_DIRECTORY"):
        dir_fd = os.open(path.parent, os.O_RDONLY | os.O_DIRECTORY)
        try:
            os.fsync(dir_fd)
        finally:
            os.close(dir_fd)


# ---------------------------------------------------------------------- helpers
class _NullWriter:
    """Stands in for the ``SummaryWriter`` on data-parallel ranks other than 0."""

    def add_scalar(self, *args: Any, **kwargs: Any) -> None:
        pass

    def flush(self) -> None:
        pass

    def close(self) -> None:
        pass


def _synchronize(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


class _EpisodeStats:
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
            [valid.sum(), (self.episode_return * valid).sum(), (self.episode_length * valid).sum(),
             fault.sum(), (limit * valid).sum()]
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

    def summary(self) -> dict[str, float]:
        scalars = [
            self._reward_sum,
            *self._finished.unbind(),
            *self._episode_sums.values(),
            *self._term_sums.values(),
        ]
        values = torch.stack(scalars).tolist()
        reward_sum, episodes, return_sum, length_sum, faults, limits = values[:6]
        episode_values = values[6 : 6 + len(self._episode_sums)]
        term_values = values[6 + len(self._episode_sums) :]
        num_samples = max(self._steps, 1) * self.num_envs
        out = {"Train/mean_reward": reward_sum / num_samples, "Faults/worlds_reset": faults}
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


class _DeferredInterrupt:
    """Within the block, the first SIGINT sets ``requested``; a second one raises ``KeyboardInterrupt``.

    Only active in the main thread (the only one that receives signals).
    """

    def __enter__(self) -> _DeferredInterrupt:
        self.requested = False
        self._previous = None
        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGINT, self._handle)
        return self

    def _handle(self, signum: int, frame: object) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True
        tqdm.write("SIGINT: finishing this iteration and saving a checkpoint (Ctrl-C again to abort)")

    def __exit__(self, *exc_info: object) -> None:
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)
