"""The decoder MLP shared by DDF-HO and the SDF baseline."""

from __future__ import annotations

import torch
from torch import nn

from ddfho.errors import DdfhoError


class SkipMLP(nn.Module):
    """``depth`` Linear+ReLU layers of width ``width`` with a skip input and an optional early head.

    Layer i (1-based) maps the previous activation to ``width``; layer ``skip_layer``
    takes ``cat[h, skip]`` (the encoded ray / point). ``forward(x (..., in_dim),
    skip (..., skip_dim)) -> (h_last (..., width), h_early (..., width) or None)``
    where ``h_early`` is the output of layer ``early_layer`` (the visibility head's input).
    """

    def __init__(self, in_dim: int, skip_dim: int, width: int = 512, depth: int = 8, skip_layer: int = 4,
                 early_layer: int | None = 3) -> None:
        super().__init__()
        if not 1 <= skip_layer <= depth or (early_layer is not None and not 1 <= early_layer <= depth):
            raise DdfhoError(f"skip_layer {skip_layer} / head layer {early_layer} must lie in 1..{depth}")
        self.skip_layer, self.early_layer = int(skip_layer), early_layer
        dims = [int(in_dim)] + [int(width)] * int(depth)
        self.layers = nn.ModuleList(
            nn.Linear(dims[i] + (int(skip_dim) if i + 1 == self.skip_layer else 0), dims[i + 1]) for i in range(int(depth))
        )
        self.act = nn.ReLU(inplace=True)

    def forward(self, x: torch.Tensor, skip: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        h, early = x, None
        for i, layer in enumerate(self.layers, start=1):
            if i == self.skip_layer:
                h = torch.cat((h, skip), -1)
            h = self.act(layer(h))
            if i == self.early_layer:
                early = h
        return h, early
