"""M MLPs of one architecture evaluated as one batched network (``torch.baddbmm``).

Shapes: ``M`` networks, ``N`` rows per network, ``in``/``out`` the first layer's input and the last
layer's output size.
"""

from __future__ import annotations

import torch
from torch import nn


class StackedMLP(nn.Module):
    """A snapshot of ``M`` ``nn.Sequential`` MLPs (``Linear -> act -> ... -> Linear``) as stacked buffers.

    ``forward(x)`` maps ``(M, N, in)`` to ``(M, N, out)``: row block ``m`` goes through network ``m``,
    one ``baddbmm`` per layer for all networks: ``h_{l+1} = act(b_l + h_l W_l)``, ``W_l`` ``(M, in_l,
    out_l)``. The weights are copied at construction (no gradients): rebuild it after an update.
    """

    def __init__(self, networks: list[nn.Sequential]) -> None:
        super().__init__()
        if not networks:
            raise ValueError("a stacked MLP needs at least one network")
        layers = [[mod for mod in net if isinstance(mod, nn.Linear)] for net in networks]
        acts = [type(mod) for mod in networks[0] if not isinstance(mod, nn.Linear)]
        shapes = [tuple(tuple(lin.weight.shape) for lin in ls) for ls in layers]
        if any(s != shapes[0] for s in shapes):
            raise ValueError(f"stacked networks must share one architecture, got layer shapes {set(shapes)}")
        if any([type(mod) for mod in net if not isinstance(mod, nn.Linear)] != acts for net in networks):
            raise ValueError("stacked networks must share one activation")
        self.num_networks = len(networks)
        self.num_layers = len(layers[0])
        with torch.no_grad():
            for i in range(self.num_layers):
                self.register_buffer(f"w{i}", torch.stack([ls[i].weight.T for ls in layers]).contiguous())
                self.register_buffer(f"b{i}", torch.stack([ls[i].bias for ls in layers])[:, None, :].clone())
        self.activation = acts[0]() if acts else nn.Identity()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        for i in range(self.num_layers):
            x = torch.baddbmm(getattr(self, f"b{i}"), x, getattr(self, f"w{i}"))
            if i < self.num_layers - 1:
                x = self.activation(x)
        return x
