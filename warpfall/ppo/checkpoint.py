"""Checkpoint files: ``run_dir/model_<it>.pt``, written by :meth:`OnPolicyRunner.save`, read back here.

A checkpoint is a ``torch.save`` dict holding at least :data:`REQUIRED_KEYS` (network, optimiser,
learning rate, RNG states, the config as a plain dict), so that ``torch.load(weights_only=True)``
reads it; the runner may add ``env_state`` and ``runner_state`` for an exact resume.
"""

from __future__ import annotations

import contextlib
import os
import re
import tempfile
from pathlib import Path
from typing import Any

import torch

from warpfall.ppo.config import TrainConfig
from warpfall.ppo.model import ActorCritic, DeterministicPolicy

CHECKPOINT_PATTERN = re.compile(r"model_(\d+)\.pt")
REQUIRED_KEYS = (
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


class CheckpointError(RuntimeError):
    """A checkpoint cannot be used: unreadable, incomplete, or made for a different env / network."""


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
    missing = [key for key in REQUIRED_KEYS if key not in ckpt]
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


def atomic_torch_save(obj: Any, path: Path) -> None:
    """``torch.save`` to a temporary file in the same folder, fsync, then ``os.replace``: a reader (or
    a resume after a crash) never sees a half-written file."""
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


def save_env_state(state: dict[str, Any], env: Any, obs: torch.Tensor | None, episode_stats: Any) -> None:
    """Add the env's own state (an env with ``state_dict``, e.g. the toy env: FallEnv keeps none)
    and the runner's carried observation and episode counters to the checkpoint ``state``, so that
    such a run resumes bit for bit."""
    if hasattr(env, "state_dict") and obs is not None:
        state["env_state"] = env.state_dict()
        state["runner_state"] = {
            "obs": obs.clone(),
            "episode_return": episode_stats.episode_return.clone(),
            "episode_length": episode_stats.episode_length.clone(),
        }


def load_env_state(ckpt: dict[str, Any], env: Any, device: Any, episode_stats: Any) -> torch.Tensor | None:
    """What :func:`save_env_state` saved, back into ``env`` and ``episode_stats`` where the env takes
    it and has the checkpoint's world count; the carried observation, or None (start new episodes)."""
    if "env_state" not in ckpt or not hasattr(env, "load_state_dict") or ckpt["num_envs"] != env.num_envs:
        return None
    env.load_state_dict(ckpt["env_state"])
    runner_state = ckpt["runner_state"]
    episode_stats.episode_return.copy_(runner_state["episode_return"])
    episode_stats.episode_length.copy_(runner_state["episode_length"])
    return runner_state["obs"].to(device)
