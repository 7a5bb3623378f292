"""Several processes / GPUs through ``torchrun`` and ``torch.distributed``.

``torchrun --nproc-per-node N train.py ...`` starts ``N`` copies of ``train.py`` with the
environment variables ``RANK``, ``WORLD_SIZE`` and ``LOCAL_RANK`` (and ``MASTER_ADDR`` /
``MASTER_PORT`` for the rendezvous). :func:`dist_info` reads them; without them (a plain
``python train.py``) everything here is a single-process no-op.

Two ways of using the processes, chosen by the training mode (see :mod:`warpfall.study.training`):

* ``--all-clusters``: the members are split over the ranks (:func:`split_members`, round-robin);
  every rank trains its members one after the other exactly as a sequential run would (seed
  ``seed + K``, same config), as independent single-process trainings: no collective runs inside
  PPO. The process group is created only after the members are trained (the observation
  normaliser of :mod:`warpfall.ppo.model` all-reduces whenever a group exists), then a barrier and
  a gather let rank 0 write the manifest once every member is finished.
* ``--mode single / single-cluster-info / curriculum``: data-parallel PPO (as rsl_rl does). Every
  rank simulates its own ``num_envs`` worlds with the env seed ``seed + rank * RANK_SEED_STRIDE``
  and the same network seed; the runner gets the group as a :class:`warpfall.ppo.TorchDistributed`
  collective: parameters are broadcast from rank 0, gradients and the KL of the adaptive learning
  rate are averaged over ranks, the normaliser statistics summed, so every rank keeps bit-identical
  weights and learning rates. Only rank 0 writes files.

Device: under ``torchrun`` with more than one process, a CUDA device (``--device`` left out,
``cuda`` or ``cuda:N``) becomes ``cuda:LOCAL_RANK`` (one GPU per process, backend NCCL); ``cpu``
stays ``cpu`` (backend gloo, used by the tests).
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import timedelta
from typing import Any, TypeVar

import torch
import torch.distributed as dist

MEMBERS_TIMEOUT = timedelta(days=7)
"""How long a rank of ``--all-clusters`` waits at the final barrier for the slowest rank."""

T = TypeVar("T")


@dataclass(frozen=True)
class DistInfo:
    """This process's place among the ``torchrun`` processes.

    ``device`` is the device this rank trains on (``None`` when not resolved by :func:`dist_info`).
    """

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    device: str | None = None

    @property
    def distributed(self) -> bool:
        """More than one process."""
        return self.world_size > 1

    @property
    def is_main(self) -> bool:
        """Rank 0: the process that writes files and logs."""
        return self.rank == 0

    @property
    def backend(self) -> str:
        """``nccl`` for a CUDA device (when CUDA is available), else ``gloo``."""
        on_cuda = self.device is not None and self.device.startswith("cuda")
        return "nccl" if on_cuda and torch.cuda.is_available() else "gloo"


def _env_int(name: str, default: int) -> int:
    value = os.environ.get(name)
    if value in (None, ""):
        return default
    try:
        return int(value)
    except ValueError:
        raise ValueError(f"environment variable {name}={value!r} is not an integer") from None


def dist_info(device: str | None = None) -> DistInfo:
    """:class:`DistInfo` from ``RANK`` / ``WORLD_SIZE`` / ``LOCAL_RANK``; creates no process group.

    ``device`` is the requested device (``None``, ``cpu``, ``cuda``, ``cuda:N``); with more than one
    process a CUDA request becomes ``cuda:LOCAL_RANK``. Single-process, it is returned unchanged.
    """
    world_size = _env_int("WORLD_SIZE", 1)
    rank = _env_int("RANK", 0)
    local_rank = _env_int("LOCAL_RANK", rank)
    if world_size < 1 or not 0 <= rank < world_size:
        raise ValueError(f"RANK={rank} and WORLD_SIZE={world_size} are inconsistent")
    if world_size > 1 and device != "cpu":
        wants_cuda = (device is None and torch.cuda.is_available()) or (device or "").startswith("cuda")
        if wants_cuda:
            count = torch.cuda.device_count()
            if local_rank >= count:
                raise ValueError(
                    f"LOCAL_RANK={local_rank} but only {count} CUDA device(s): start at most "
                    f"{count} processes per node (torchrun --nproc-per-node {count})"
                )
            device = f"cuda:{local_rank}"
        elif device is None:
            device = "cpu"
    return DistInfo(rank=rank, world_size=world_size, local_rank=local_rank, device=device)


def init_distributed(device: str | None = None, timeout: timedelta | None = None) -> DistInfo:
    """:func:`dist_info`, and the default process group when ``WORLD_SIZE > 1`` (else a no-op).

    Backend ``nccl`` on CUDA (after ``torch.cuda.set_device(cuda:LOCAL_RANK)``), ``gloo`` on the CPU;
    the rendezvous reads ``MASTER_ADDR`` / ``MASTER_PORT`` (``env://``). Calling it again is harmless.
    """
    info = dist_info(device)
    if info.distributed and not dist.is_initialized():
        select_device(info)
        kwargs: dict[str, Any] = {} if timeout is None else {"timeout": timeout}
        dist.init_process_group(
            backend=info.backend, init_method="env://", rank=info.rank, world_size=info.world_size, **kwargs
        )
    return info


def select_device(info: DistInfo) -> None:
    """Make ``info.device`` torch's current CUDA device (a no-op for the CPU or a single process)."""
    if info.distributed and info.device is not None and info.device.startswith("cuda"):
        torch.cuda.set_device(torch.device(info.device))


def shutdown(wait: bool = False) -> None:
    """Destroy the default process group if one exists; ``wait``: after a barrier.

    Pass ``wait=True`` on a normal exit: a rank that tears its group down while another still
    works (rank 0 exporting the policy) can abort at exit inside gloo's threads
    ("terminate called without an active exception"). After an error, do not wait: the other
    ranks may never arrive.
    """
    if dist.is_available() and dist.is_initialized():
        if wait and dist.get_world_size() > 1:
            dist.barrier()
        dist.destroy_process_group()


@contextmanager
def owned_group(owns: bool) -> Iterator[None]:
    """A block at whose end the default process group is destroyed when ``owns`` (the caller made
    it): after a barrier when the block succeeded (:func:`shutdown` ``wait``), at once after an error."""
    try:
        yield
    except BaseException:
        if owns:
            shutdown()
        raise
    if owns:
        shutdown(wait=True)


def active() -> bool:
    """A process group with more than one rank exists."""
    return dist.is_available() and dist.is_initialized() and dist.get_world_size() > 1


def split_members(k: int, world_size: int, rank: int) -> list[int]:
    """The members of ``k`` that rank ``rank`` of ``world_size`` trains: ``rank, rank + W, ...``.

    Round-robin, so the ranks' loads differ by at most one member and every member ``0..k-1`` is
    assigned to exactly one rank (ranks beyond ``k - 1`` get none). Pure function.
    """
    if k < 0 or world_size < 1 or not 0 <= rank < world_size:
        raise ValueError(
            f"need k >= 0, world_size >= 1 and 0 <= rank < world_size; got {k}, {world_size}, {rank}"
        )
    return list(range(rank, k, world_size))


def _object_device() -> torch.device | None:
    """Device for object collectives: NCCL needs the current CUDA device, gloo the CPU."""
    if dist.get_backend() == "nccl":
        return torch.device("cuda", torch.cuda.current_device())
    return None


def gather_to_main(value: T) -> list[T] | None:
    """Barrier, then every rank's ``value`` (picklable) on rank 0, in rank order; ``None`` elsewhere.

    Single-process: ``[value]``.
    """
    if not active():
        return [value]
    dist.barrier()
    rank = dist.get_rank()
    out: list[Any] | None = [None] * dist.get_world_size() if rank == 0 else None
    dist.gather_object(value, out, dst=0)
    return out


def broadcast_from_main(value: T) -> T:
    """Rank 0's ``value`` (picklable) on every rank; single-process: ``value``."""
    if not active():
        return value
    box = [value]
    dist.broadcast_object_list(box, src=0, device=_object_device())
    return box[0]


def run_on_main(fn: Any, *args: Any, **kwargs: Any) -> Any:
    """``fn(*args, **kwargs)`` on rank 0 only; its result, or its exception, reaches every rank.

    A user error found by rank 0 (a run directory that holds a run, ...) is thus raised by every rank,
    which then all exit cleanly instead of waiting for rank 0 in the next collective.
    """
    if not active():
        return fn(*args, **kwargs)
    result: tuple[bool, Any] = (True, None)
    if dist.get_rank() == 0:
        try:
            result = (True, fn(*args, **kwargs))
        except Exception as exc:  # noqa: BLE001 - re-raised on every rank just below
            result = (False, exc)
    ok, value = broadcast_from_main(result)
    if not ok:
        raise value
    return value
