"""Trained actors for evaluation: policy files, and the multi-policy set as one batched network.

A *policy file* is what ``policies/`` holds: a small ``.pt`` with the deterministic actor (the
observation normaliser and the Gaussian mean network, no critic, no optimiser), the sizes, the
training config and where it came from. :func:`load_actor` reads policy files and full training
checkpoints (``model_<it>.pt``) alike.

:class:`MultiPolicy` stacks the M members of a clustering into batched weight tensors, so that a
batch of worlds, each routed to its own member, is evaluated by one forward pass of batched
matrix products (``torch.baddbmm``), not M separate calls.

:class:`Method` is what the protocol runs beside free fall: a name and how its actor acts (the
evaluation builds one from a policy file or a multi-policy folder,
:func:`warpfall.study.evaluation.run.load_method`).
"""

from __future__ import annotations

import os
import zipfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from warpfall.ppo import CheckpointError, DeterministicPolicy, TrainConfig
from warpfall.ppo.batched import StackedMLP
from warpfall.ppo.checkpoint import atomic_torch_save, load_policy, read_checkpoint
from warpfall.ppo.model import EmpiricalNormalization, mlp


@dataclass
class Method:
    """An evaluated method: ``act(obs, pose_ids)`` for deterministic actions, obs needs, routing."""

    name: str
    act: Callable[[torch.Tensor, torch.Tensor], torch.Tensor]
    num_clusters: int = 0  # one-hot size the actor expects (0: none)
    on_batch: Callable[[np.ndarray], None] | None = None
    sources: list[str] = field(default_factory=list)
    route: Callable[[np.ndarray], None] | None = None  # a multi-policy: cluster id per world -> members
    route_k: int = 0  # the clustering k that ``route`` takes
    # the cluster of each grid pose that the one-hot showed in training, where the policy file
    # records it (its run_config's scenario): the ids keep the meaning they were learnt with
    cluster_labels: np.ndarray | None = None


POLICY_FORMAT = "warpfall-policy"


def save_policy_file(checkpoint: str | os.PathLike[str], out: str | os.PathLike[str], **meta: Any) -> Path:
    """Reduce a training checkpoint to a policy file (actor + normaliser + config), atomically."""
    ckpt = read_checkpoint(checkpoint)
    state = ckpt["model_state_dict"]
    keep = {k: v for k, v in state.items() if k.startswith(("actor.", "obs_normalizer."))}
    out = Path(out)
    atomic_torch_save(
        {
            "format": POLICY_FORMAT,
            "actor_state_dict": keep,
            "num_obs": int(ckpt["num_obs"]),
            "num_actions": int(ckpt["num_actions"]),
            "config": ckpt["config"],
            "iteration": int(ckpt["iteration"]),
            "source": str(checkpoint),
            **meta,
        },
        out,
    )
    return out


def _exported_format(path: Path) -> str | None:
    """``"TorchScript"`` or ``"ONNX"`` for the files :mod:`warpfall.ppo.export` writes, else ``None``."""
    if path.suffix == ".onnx":
        return "ONNX"
    with open(path, "rb") as handle:  # a renamed ONNX file: ModelProto's ir_version, then producer
        head = handle.read(64)
    if head[:1] == b"\x08" and b"pytorch" in head:
        return "ONNX"
    if zipfile.is_zipfile(path):
        with zipfile.ZipFile(path) as archive:
            if any(name.endswith("/constants.pkl") or "/code/" in name for name in archive.namelist()):
                return "TorchScript"
    return None


def member_pose_mismatch(meta: dict, expected: list[int]) -> int | None:
    """The number of poses a multi-policy member was trained on, where its policy file's
    ``run_config`` records them and they are not ``expected`` (its cluster's poses in the clustering
    that is to route it); ``None`` where they match or the file records none."""
    pose_ids = (meta.get("run_config") or {}).get("scenario", {}).get("pose_ids")
    if pose_ids is None or list(pose_ids) == list(expected):
        return None
    return len(pose_ids)


def load_actor(
    path: str | os.PathLike[str], device: str | torch.device = "cpu", num_obs: int | None = None
) -> tuple[DeterministicPolicy, dict]:
    """The deterministic actor of a policy file or checkpoint, and the file's metadata.

    ``num_obs``, when given, must match the file's observation size (an actor trained with a
    cluster one-hot cannot act on observations without it, and the reverse).
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"policy file {path} not found")
    exported = _exported_format(path)
    if exported is not None:
        sibling = path.parent / "policy_file.pt"
        instead = (
            f"pass {sibling}, the policy file of the same run"
            if sibling.is_file()
            else "pass the run's policy file (policy_file.pt) or one of its checkpoints (model_<it>.pt)"
        )
        raise CheckpointError(
            f"{path} is an exported {exported} actor, made for deployment, without the "
            f"config the evaluation needs; {instead}"
        )
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:
        raise CheckpointError(
            f"{path}: cannot be read as a policy file or checkpoint ({type(e).__name__}); "
            "the file is truncated or corrupt"
        ) from e
    if not isinstance(data, dict):
        raise CheckpointError(f"{path}: expected a policy dict, found {type(data).__name__}")
    if data.get("format") == POLICY_FORMAT:
        try:
            cfg = TrainConfig.from_dict(data["config"])
            normalizer = (
                EmpiricalNormalization(data["num_obs"]) if cfg.policy.obs_normalization else nn.Identity()
            )
            actor = mlp(
                data["num_obs"], tuple(cfg.policy.hidden_dims), data["num_actions"], cfg.policy.activation
            )
            holder = nn.Module()
            holder.obs_normalizer, holder.actor = normalizer, actor
            holder.load_state_dict(data["actor_state_dict"])
        except (KeyError, RuntimeError, ValueError, TypeError) as e:
            raise CheckpointError(f"{path}: not a valid warpfall policy file: {e}") from e
        policy = DeterministicPolicy(normalizer, actor)
    else:  # a full training checkpoint
        policy = load_policy(path)
    if num_obs is not None and data["num_obs"] != num_obs:
        raise CheckpointError(
            f"{path}: the actor takes {data['num_obs']} observations but this environment gives {num_obs}; "
            "a policy trained with a one-hot cluster id needs the same clustering k (and the reverse)"
        )
    meta = {
        k: v
        for k, v in data.items()
        if k not in ("actor_state_dict", "model_state_dict", "optimizer_state_dict")
    }
    return policy.to(device), meta


class MultiPolicy(nn.Module):
    """M deterministic actors with the same architecture, evaluated as one batched network.

    ``route(member)`` fixes which member acts for each of the N worlds (``(N,)`` ints); then
    ``forward(obs)`` gathers the worlds into an ``(M, n_max, num_obs)`` block (padded), normalises
    with each member's statistics, applies the stacked layers with ``torch.baddbmm`` and scatters
    the actions back to ``(N, num_actions)``. Routing is set once per batch of episodes, so a step
    needs no host synchronisation.
    """

    def __init__(self, members: list[DeterministicPolicy]) -> None:
        super().__init__()
        if not members:
            raise ValueError("a multi-policy needs at least one member")
        self.num_members = len(members)
        means, denoms = [], []
        for m in members:
            norm = m.obs_normalizer
            if isinstance(norm, EmpiricalNormalization):
                means.append(norm.mean.float())
                denoms.append(norm.var.sqrt().float() + norm.eps)
            else:
                n_in = next(iter(m.actor.parameters())).shape[1]
                means.append(torch.zeros(n_in))
                denoms.append(torch.ones(n_in))
        self.register_buffer("mean", torch.stack(means)[:, None, :])
        self.register_buffer("denom", torch.stack(denoms)[:, None, :])
        try:
            self.actor = StackedMLP([m.actor for m in members])
        except ValueError as exc:
            raise ValueError(f"multi-policy members: {exc}") from None
        self._gather: torch.Tensor | None = None
        self._scatter: torch.Tensor | None = None

    def route(self, member: np.ndarray | torch.Tensor) -> None:
        """Assign member ``member[i]`` ``(N,)`` to world ``i`` (host-side, once per batch)."""
        member = np.asarray(torch.as_tensor(member).cpu(), np.int64)
        if member.min() < 0 or member.max() >= self.num_members:
            raise ValueError(
                f"member ids must be in [0, {self.num_members - 1}], got {member.min()}..{member.max()}"
            )
        counts = np.bincount(member, minlength=self.num_members)
        n_max = max(int(counts.max()), 1)
        gather = np.zeros((self.num_members, n_max), np.int64)
        scatter = np.zeros(len(member), np.int64)
        fill = np.zeros(self.num_members, np.int64)
        for i, m in enumerate(member):
            gather[m, fill[m]] = i
            scatter[i] = m * n_max + fill[m]
            fill[m] += 1
        dev = self.mean.device
        self._gather = torch.as_tensor(gather, device=dev)
        self._scatter = torch.as_tensor(scatter, device=dev)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        if self._gather is None:
            raise RuntimeError("call route(member) before evaluating a MultiPolicy")
        x = obs[self._gather]  # (M, n_max, num_obs)
        x = self.actor((x - self.mean) / self.denom)
        return x.reshape(-1, x.shape[-1])[self._scatter]
