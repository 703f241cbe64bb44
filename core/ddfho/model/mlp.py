"""The decoder MLP shared by DDF-HO and the SDF baseline."""

from __future__ import annotations

import torch
import torch.nn.functional as F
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

    def forward_parts(self, parts: list[torch.Tensor], skip: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """``forward(torch.cat(parts, -1), skip)`` for 2-D parts (N, d_i), the same function and parameters.

        The first layer multiplies the parts that need no gradient (together) and each part that
        does by their own columns of its weight, and the skip layer multiplies the skip input by
        its own columns, so no gradient is formed for inputs that need none (in training only the
        image features need one) and the concatenations are not differentiated.
        """
        first = self.layers[0]
        cols, start = [], 0
        for p in parts:
            cols.append(slice(start, start + p.shape[-1]))
            start += p.shape[-1]
        plain = [i for i, p in enumerate(parts) if not p.requires_grad]
        if len(plain) == len(parts) or self.skip_layer == 1:
            return self.forward(torch.cat(parts, -1), skip)
        h = None
        if plain:
            x = torch.cat([parts[i] for i in plain], -1) if len(plain) > 1 else parts[plain[0]]
            w = torch.cat([first.weight[:, cols[i]] for i in plain], 1) if len(plain) > 1 else first.weight[:, cols[plain[0]]]
            h = torch.addmm(first.bias, x, w.t())
        for i, p in enumerate(parts):
            if p.requires_grad:
                h = torch.addmm(first.bias if h is None else h, p, first.weight[:, cols[i]].t())
        h, early = self.act(h), None
        if self.early_layer == 1:
            early = h
        for i, layer in enumerate(self.layers[1:], start=2):
            if i == self.skip_layer:
                width = h.shape[-1]
                h = torch.addmm(torch.addmm(layer.bias, skip, layer.weight[:, width:].t()), h, layer.weight[:, :width].t())
            else:
                h = F.linear(h, layer.weight, layer.bias)
            h = self.act(h)
            if i == self.early_layer:
                early = h
        return h, early
