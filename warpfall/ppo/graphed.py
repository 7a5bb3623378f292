"""PPO's mini-batch step as one captured CUDA graph, replayed for every mini-batch.

An update is ``num_learning_epochs x num_mini_batches`` (5 x 6 = 30) steps of the same shape: the
losses of both MLPs, their backward pass, gradient clipping, Adam and the σ projection, about 150
kernel launches for ~1 ms of arithmetic at a mini-batch of 16384. Captured once, a step is one graph
replay; what changes between steps lives in device memory the graph reads:

- the mini-batch's sample indices (``index``, copied in before each replay) into the rollout
  storage's flat views (its buffers are written in place, so their addresses stay);
- the learning rate (a device tensor in Adam's param group, ``capturable=True``);
- the step's losses, the graph's output, which the update sums after each replay (it reads the
  epoch's KL once per epoch for the adaptive schedule, as without the graph).

Capture needs warm-up steps (cuBLAS handles, Adam's lazily created state). They change weights and
optimiser state, so both are restored afterwards: the first replay starts from what the default
path would start from. What differs from the default path is float rounding only (Adam's bias
corrections are computed on the device). Checkpoints are written in the default path's format
(:func:`portable_state_dict`), so a run can be continued either way.

On a CPU (``capture=False``) the same steps run uncaptured, which tests this bookkeeping against
the default path bit for bit (tests/ppo/test_graphed_update.py).
"""

from __future__ import annotations

import copy
from typing import TYPE_CHECKING, Any

import torch

if TYPE_CHECKING:
    from warpfall.ppo.algorithm import PPO

WARMUP_STEPS = 3  # before capture, on a side stream (torch's "whole network capture" recipe)


class GraphedUpdate:
    """The mini-batch step of a :class:`~warpfall.ppo.algorithm.PPO` update as replays of one
    captured graph (``PPO._run_mini_batches`` calls :meth:`step` for every mini-batch).

    Args:
        alg: the learner; its optimiser must have ``capturable=True`` and a tensor learning rate
            when ``capture`` is on (``PPO(graph_update=True)`` builds it so).
        capture: capture a CUDA graph (CUDA only); ``False`` runs the same steps uncaptured.
    """

    def __init__(self, alg: PPO, capture: bool) -> None:
        cfg = alg.cfg
        if alg.data_parallel:
            raise ValueError(
                "graph_update=True cannot average gradients over ranks (data-parallel); turn one of them off"
            )
        if cfg.schedule == "adaptive" and cfg.lr_update == "mini_batch":
            raise ValueError(
                "graph_update=True needs the learning rate fixed within an epoch: got "
                "lr_update='mini_batch'; use lr_update='epoch' (the default) or graph_update=False"
            )
        self.alg = alg
        self.capture = capture
        batch = alg.storage.num_steps * alg.storage.num_envs
        device = alg.device
        self.index = torch.zeros(batch // alg.num_mini_batches, dtype=torch.long, device=device)
        self.losses = torch.zeros(5, device=device)  # of the last step: the graph's output
        self.graph: torch.cuda.CUDAGraph | None = None

    def invalidate(self) -> None:
        """Forget the captured graph (the optimiser's state tensors were replaced, e.g. on load)."""
        self.graph = None

    def _step(self) -> None:
        """One mini-batch step on the samples ``index`` (what the graph holds); gradients must be
        unset (``None``) before it, as the captured backward writes them, not adds to them."""
        loss, self.losses = self.alg.mini_batch_losses(self.alg.storage.gather(self.index))
        self.alg.step_optimizer(loss)

    def _capture(self) -> None:
        alg = self.alg
        params = list(alg.policy.parameters())
        with torch.no_grad():
            weights = [p.detach().clone() for p in params]
            state = {
                p: {
                    k: v.clone() if isinstance(v, torch.Tensor) else v
                    for k, v in alg.optimizer.state[p].items()
                }
                for p in params
                if p in alg.optimizer.state
            }
        side = torch.cuda.Stream(device=alg.device)
        side.wait_stream(torch.cuda.current_stream(alg.device))
        with torch.cuda.stream(side):
            for _ in range(WARMUP_STEPS):
                alg.optimizer.zero_grad(set_to_none=True)
                self._step()
        torch.cuda.current_stream(alg.device).wait_stream(side)
        with torch.no_grad():  # undo the warm-up: the weights and Adam's state as before it
            for p, w in zip(params, weights, strict=True):
                p.copy_(w)
            for p in params:
                for key, value in alg.optimizer.state[p].items():
                    if not isinstance(value, torch.Tensor):
                        continue
                    if p in state:
                        value.copy_(state[p][key])
                    else:  # a state the warm-up created: a fresh Adam state is zeros (step 0)
                        value.zero_()
        alg.optimizer.zero_grad(set_to_none=True)
        self.graph = torch.cuda.CUDAGraph()
        with torch.cuda.graph(self.graph):
            self._step()

    def step(self, index: torch.Tensor) -> torch.Tensor:
        """One mini-batch step on the samples ``index`` (captured at the first step, then a replay);
        returns its detached losses ``(5,)`` (see ``PPO.mini_batch_losses``), valid until the next
        step overwrites them."""
        self.index.copy_(index)
        if not self.capture:
            self.alg.optimizer.zero_grad(set_to_none=True)
            self._step()
            return self.losses
        if self.graph is None:
            self._capture()
        self.graph.replay()
        return self.losses


def portable_state_dict(optimizer: torch.optim.Optimizer) -> dict[str, Any]:
    """``optimizer.state_dict()`` as a default (not capturable) Adam writes it: float learning
    rates, ``capturable=False`` and the step counts on the CPU."""
    sd = optimizer.state_dict()
    if not any(group.get("capturable") for group in sd["param_groups"]):
        return sd
    sd = {"state": copy.copy(sd["state"]), "param_groups": copy.deepcopy(sd["param_groups"])}
    for group in sd["param_groups"]:
        group["capturable"] = False
        if isinstance(group["lr"], torch.Tensor):
            group["lr"] = float(group["lr"].item())
    for key, entry in sd["state"].items():
        entry = dict(entry)
        if isinstance(entry.get("step"), torch.Tensor):
            entry["step"] = entry["step"].detach().to("cpu", torch.float32)
        sd["state"][key] = entry
    return sd


def load_capturable_state_dict(optimizer: torch.optim.Optimizer, sd: dict[str, Any]) -> None:
    """Load a state dict of either format into a capturable optimizer, keeping its learning-rate
    tensors (a captured graph may read them) and moving the step counts to the parameters' device."""
    lrs = [group["lr"] for group in optimizer.param_groups]
    optimizer.load_state_dict(sd)
    for group, lr in zip(optimizer.param_groups, lrs, strict=True):
        loaded = group["lr"]
        group["lr"], group["capturable"] = lr, True
        lr.fill_(float(loaded.item() if isinstance(loaded, torch.Tensor) else loaded))
        for p in group["params"]:
            entry = optimizer.state.get(p, {})
            if isinstance(entry.get("step"), torch.Tensor):
                entry["step"] = entry["step"].to(p.device, torch.float32)
