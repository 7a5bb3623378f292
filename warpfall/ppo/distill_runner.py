"""The DAgger training loop: rollouts, :class:`~warpfall.ppo.distill.Distillation` updates, logging
and checkpoints, as :class:`~warpfall.ppo.runner.OnPolicyRunner` does for PPO.

Checkpoints ``run_dir/model_<it>.pt`` hold :data:`~warpfall.ppo.checkpoint.REQUIRED_KEYS` (the
student as an :class:`ActorCritic`, so :func:`~warpfall.ppo.checkpoint.load_policy`, the exports
and the policy files read it like a PPO checkpoint) plus ``kind = "distill"``, the
``distill_config`` and, where the env has a state, the env's and the rollout's state. The DAgger
buffer, up to ``buffer_rollouts`` rollouts of observations, would make every checkpoint that much
larger; it goes to ``run_dir/dagger_buffer_<it>.pt`` instead, written before the checkpoint, and
the older buffer files are deleted once the checkpoint is there: only the latest one is kept. A
resume from the latest checkpoint then continues exactly (weights, optimiser, normaliser, RNG
states, env, buffer); one from an older checkpoint starts with an empty buffer
(:attr:`DistillRunner.buffer_restored` says which). One process only (no data-parallel).
"""

from __future__ import annotations

import contextlib
import os
import re
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from torch.utils.tensorboard import SummaryWriter

from warpfall.ppo.checkpoint import (
    CheckpointError,
    atomic_torch_save,
    find_latest_checkpoint,
    load_env_state,
    read_checkpoint,
    save_env_state,
)
from warpfall.ppo.config import DistillConfig, TrainConfig
from warpfall.ppo.distill import Distillation, Teacher
from warpfall.ppo.loop import IterationLoop, synchronize
from warpfall.ppo.model import ActorCritic
from warpfall.ppo.runner import EpisodeStats
from warpfall.ppo.seeding import get_rng_state, seed_everything, set_rng_state
from warpfall.ppo.vecenv import VecEnv

KIND = "distill"
BUFFER_PATTERN = re.compile(r"dagger_buffer_(\d+)\.pt")


class DistillRunner(IterationLoop):
    """Distils ``teacher`` into a student :class:`ActorCritic` on ``env`` with DAgger.

    Args:
        env: the vectorised env; its sizes fix the student.
        teacher: see :data:`~warpfall.ppo.distill.Teacher`.
        cfg: the student's network (``cfg.policy``), rollout and mini-batch settings
            (``cfg.ppo``), seed, save interval, length and device (``cfg.runner``); stored in the
            checkpoints as a PPO run's is.
        distill: the distillation's own settings.
        run_dir: folder of TensorBoard events and checkpoints.
        device: of the student and the buffer; default ``cfg.runner.device``.
    """

    progress_label = "DAgger"

    def __init__(
        self,
        env: VecEnv,
        teacher: Teacher,
        cfg: TrainConfig,
        distill: DistillConfig,
        run_dir: str | os.PathLike[str],
        device: str | torch.device | None = None,
    ) -> None:
        self.env, self.cfg, self.distill_cfg = env, cfg, distill
        self.device = torch.device(device if device is not None else cfg.runner.device)
        self.run_dir = Path(run_dir)
        seed_everything(cfg.runner.seed)
        self.student = ActorCritic(env.num_obs, env.num_actions, cfg.policy).to(self.device)
        self.alg = Distillation(self.student, teacher, distill, cfg.ppo, env.num_envs, self.device)
        self.iteration = 0  # index of the next iteration
        self.buffer_restored = True  # False: resumed from a checkpoint without its buffer
        self._obs: torch.Tensor | None = None  # raw observation carried across iterations
        self.episode_stats = EpisodeStats(env.num_envs, self.device)
        self._writer: SummaryWriter | None = None
        self._purge_step: int | None = None
        self._beta = 0.0  # of the iteration being run

    @property
    def save_interval(self) -> int:
        return self.cfg.runner.save_interval

    @property
    def max_iterations(self) -> int:
        return self.cfg.runner.max_iterations

    # ------------------------------------------------------------------ the steps of an iteration
    def start_learning(self) -> None:
        self.student.train()
        self.get_writer()
        if self._obs is None:
            self._obs = self.env.reset().to(self.device)

    def collect(self) -> None:
        """``num_steps_per_env`` steps of every world, each labelled by the teacher, then the returns."""
        self.episode_stats.reset_iteration()
        beta = self.distill_cfg.beta(self.iteration)
        obs = self._obs
        with torch.inference_mode():
            for _ in range(self.cfg.ppo.num_steps_per_env):
                actions = self.alg.act(obs, beta)
                obs, rewards, dones, timeouts, info = self.env.step(actions.to(self.env.device))
                rewards, dones, timeouts = (x.to(self.device) for x in (rewards, dones, timeouts))
                self.alg.process_env_step(rewards, dones, timeouts)
                self.episode_stats.add(rewards, dones, info)
                obs = obs.to(self.device)
            self.alg.compute_returns(obs)
        self._obs = obs
        self._beta = beta

    def update(self, it: int, collection_s: float) -> dict[str, float]:
        t0 = time.perf_counter()
        losses = self.alg.update()
        synchronize(self.device)
        learning_s = time.perf_counter() - t0
        self.iteration = it + 1
        samples = self.cfg.ppo.batch_size(self.env.num_envs)
        scalars = {
            "Loss/distillation": losses["distillation_loss"],
            "Loss/distillation_rollout": losses["rollout_error"],
            "Loss/value": losses["value_loss"],
            "Distill/beta": self._beta,
            "Distill/teacher_fraction": losses["teacher_fraction"],
            "Distill/buffer_samples": losses["buffer_samples"],
            "Policy/lr": losses["learning_rate"],
            "Critic/explained_variance": losses["explained_variance"],
            **self.episode_stats.summary(),
            "Perf/steps_per_s": samples / (collection_s + learning_s),
            "Perf/collection_s": collection_s,
            "Perf/learning_s": learning_s,
        }
        writer = self.get_writer()
        for name, value in scalars.items():
            writer.add_scalar(name, value, it)
        return {"iteration": float(it), **scalars}

    def progress_postfix(self, record: Mapping[str, float]) -> dict[str, str]:
        return {"mse": f"{record['Loss/distillation_rollout']:.3g}", "beta": f"{record['Distill/beta']:.2g}"}

    def flush(self) -> None:
        self.get_writer().flush()

    def get_writer(self) -> SummaryWriter:
        if self._writer is None:
            self.run_dir.mkdir(parents=True, exist_ok=True)
            self._writer = SummaryWriter(log_dir=str(self.run_dir), purge_step=self._purge_step)
        return self._writer

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None

    # ------------------------------------------------------------------ checkpoints
    def save(self) -> Path:
        """``dagger_buffer_<it>.pt``, then ``model_<it>.pt`` (both atomic), then older buffers go."""
        if self.iteration == 0:
            raise RuntimeError("nothing to save: no iteration has been run yet")
        it = self.iteration - 1
        buffer_path = self.run_dir / f"dagger_buffer_{it}.pt"
        atomic_torch_save({"iteration": it, **self.alg.buffer.state_dict()}, buffer_path)
        state: dict[str, Any] = {
            "iteration": it,
            "kind": KIND,
            "num_obs": self.env.num_obs,
            "num_actions": self.env.num_actions,
            "num_envs": self.env.num_envs,
            "config": self.cfg.to_dict(),
            "distill_config": self.distill_cfg.to_dict(),
            "model_state_dict": self.student.state_dict(),
            "optimizer_state_dict": self.alg.optimizer.state_dict(),
            "learning_rate": self.alg.learning_rate,
            "rng_state": get_rng_state(),
        }
        save_env_state(state, self.env, self._obs, self.episode_stats)
        path = self.run_dir / f"model_{it}.pt"
        atomic_torch_save(state, path)
        for old in self.run_dir.iterdir():
            m = BUFFER_PATTERN.fullmatch(old.name)
            if m and int(m.group(1)) != it:
                with contextlib.suppress(FileNotFoundError):
                    old.unlink()
        return path

    def load(self, path: str | os.PathLike[str]) -> None:
        """Restore student, optimiser, RNGs, env state and (if its file is there) the buffer."""
        path = Path(path)
        ckpt = read_checkpoint(path)
        if ckpt.get("kind") != KIND:
            raise CheckpointError(
                f"{path} is not a distillation checkpoint (kind {ckpt.get('kind', 'ppo')!r}); "
                "resume it with the runner that wrote it"
            )
        for key in ("num_obs", "num_actions"):
            if ckpt[key] != getattr(self.env, key):
                raise CheckpointError(
                    f"{path}: checkpoint has {key}={ckpt[key]} but the env has "
                    f"{key}={getattr(self.env, key)}; resume with the same observation/action layout"
                )
        try:
            self.student.load_state_dict(ckpt["model_state_dict"])
            self.alg.optimizer.load_state_dict(ckpt["optimizer_state_dict"])
        except (RuntimeError, ValueError, KeyError) as e:
            raise CheckpointError(f"{path}: the student does not match the current config: {e}") from e
        self.alg.learning_rate = float(ckpt["learning_rate"])
        set_rng_state(ckpt["rng_state"])
        self.iteration = int(ckpt["iteration"]) + 1
        self.episode_stats = EpisodeStats(self.env.num_envs, self.device)
        self._obs = load_env_state(ckpt, self.env, self.device, self.episode_stats)
        buffer_path = path.parent / f"dagger_buffer_{ckpt['iteration']}.pt"
        self.buffer_restored = buffer_path.is_file()
        if self.buffer_restored:
            try:
                buffer = torch.load(buffer_path, map_location=self.device, weights_only=True)
                self.alg.buffer.load_state_dict(buffer)
            except Exception as e:
                raise CheckpointError(
                    f"{buffer_path}: cannot be read as the DAgger buffer of {path.name} "
                    f"({type(e).__name__}: {e}); delete it to resume with an empty buffer"
                ) from e
        self.close()
        self._purge_step = self.iteration

    def resume(self, run_dir: str | os.PathLike[str] | None = None) -> Path:
        """Load the latest ``model_<it>.pt`` of ``run_dir`` (default: this runner's); its path."""
        path = find_latest_checkpoint(run_dir if run_dir is not None else self.run_dir)
        self.load(path)
        return path
