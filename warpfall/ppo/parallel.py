"""Data-parallel training: what PPO and the runner need from the other ranks.

Every rank simulates its own worlds and keeps a copy of one network. PPO and the runner reach the
other ranks only through a :class:`Collective` that the caller passes in (``data_parallel=`` of
:class:`~warpfall.ppo.runner.OnPolicyRunner` and :class:`~warpfall.ppo.algorithm.PPO`): the rank
and world size, rank 0's initial weights, the mean of a tensor over the ranks (gradients, KL) and
"does any rank want to stop". :class:`SingleProcess` (all no-ops) is the default;
:class:`TorchDistributed` uses the default ``torch.distributed`` process group, which the caller
creates (``torchrun`` + ``init_process_group``), as rsl_rl averages gradients over GPUs.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Protocol, runtime_checkable

import torch
import torch.distributed as dist

RANK_SEED_STRIDE = 1_000_003
"""Seed offset between data-parallel ranks: rank ``r`` draws its action noise from
``seed + r * RANK_SEED_STRIDE`` (far from the ``seed + iteration`` of a resumed run)."""


@runtime_checkable
class Collective(Protocol):
    """The ranks of one data-parallel training."""

    rank: int
    world_size: int

    def broadcast_(self, tensors: Iterable[torch.Tensor]) -> None:
        """Overwrite every tensor, in place, with rank 0's."""
        ...

    def mean_(self, tensor: torch.Tensor) -> torch.Tensor:
        """Replace ``tensor``, in place, by its mean over the ranks; returns it."""
        ...

    def any(self, flag: bool, device: torch.device) -> bool:
        """``True`` on every rank if ``flag`` is true on one of them (``device``: of the message)."""
        ...


class SingleProcess:
    """One rank: nothing to exchange."""

    rank = 0
    world_size = 1

    def broadcast_(self, tensors: Iterable[torch.Tensor]) -> None:
        pass

    def mean_(self, tensor: torch.Tensor) -> torch.Tensor:
        return tensor

    def any(self, flag: bool, device: torch.device) -> bool:
        return flag


class TorchDistributed:
    """The ranks of the default ``torch.distributed`` process group (it must exist already)."""

    def __init__(self) -> None:
        if not (dist.is_available() and dist.is_initialized()):
            raise RuntimeError("no torch.distributed process group: create it (init_process_group) first")
        self.rank = dist.get_rank()
        self.world_size = dist.get_world_size()

    def broadcast_(self, tensors: Iterable[torch.Tensor]) -> None:
        for tensor in tensors:
            dist.broadcast(tensor, src=0)

    def mean_(self, tensor: torch.Tensor) -> torch.Tensor:
        # x ← (Σ_r x_r) / W
        dist.all_reduce(tensor)
        tensor /= self.world_size
        return tensor

    def any(self, flag: bool, device: torch.device) -> bool:
        t = torch.tensor([1.0 if flag else 0.0], device=device)
        dist.all_reduce(t, op=dist.ReduceOp.MAX)
        return bool(t.item() > 0.0)


def as_collective(data_parallel: bool | Collective | None) -> Collective:
    """What a ``data_parallel`` argument means: a :class:`Collective` as it is; ``True``: the
    :class:`TorchDistributed` group if one exists; else (or ``False`` / ``None``) :class:`SingleProcess`."""
    if data_parallel is None or isinstance(data_parallel, bool):
        if data_parallel and dist.is_available() and dist.is_initialized():
            return TorchDistributed()
        return SingleProcess()
    return data_parallel
