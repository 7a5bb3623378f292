"""The vectorised-environment protocol the PPO runner trains on."""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import torch


@runtime_checkable
class VecEnv(Protocol):
    """``num_envs`` worlds stepped together on torch tensors.

    ``step(actions)`` with ``actions`` ``(num_envs, num_actions)`` returns
    ``(obs, reward, done, timeout, info)``:

    * ``obs`` ``(num_envs, num_obs)`` float32, already auto-reset: for a world that finished this
      step it is the first observation of its new episode;
    * ``reward`` ``(num_envs,)`` float32;
    * ``done`` ``(num_envs,)`` bool, terminated *or* timed out;
    * ``timeout`` ``(num_envs,)`` bool, the subset of ``done`` cut by the time limit;
    * ``info`` dict; optional ``info["episode"]``: name -> ``(num_envs,)`` tensor of the statistics
      of the episode each world just finished, valid where ``done`` (other entries are ignored);
      optional ``info["reward_terms"]``: name -> ``(num_envs,)`` tensor of this step's reward terms.

    Returned tensors may alias simulator memory and be overwritten by the next ``step``; consumers
    must copy what they keep.

    Optionally an env may also provide ``state_dict() -> dict`` and ``load_state_dict(dict)``
    (tensors and plain Python values only). The runner then stores the env state in checkpoints,
    which makes a resumed run continue exactly like an uninterrupted one; otherwise a resumed run
    starts from ``reset()``.
    """

    num_envs: int
    num_obs: int
    num_actions: int
    device: torch.device

    def reset(self) -> torch.Tensor:
        """Reset all worlds; returns ``obs`` ``(num_envs, num_obs)``."""
        ...

    def step(
        self, actions: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, dict[str, Any]]:
        """Advance all worlds by one control step."""
        ...
