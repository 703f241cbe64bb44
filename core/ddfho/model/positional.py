"""NeRF positional encoding ``gamma(x) = (x, sin(2^0 pi x), cos(2^0 pi x), ..., sin(2^(F-1) pi x), cos(2^(F-1) pi x))``."""

from __future__ import annotations

import math

import torch
from torch import nn

from ddfho.errors import DdfhoError


def positional_dim(in_dim: int, num_freqs: int, include_input: bool = True) -> int:
    """Output size of :class:`PositionalEncoding`: ``in_dim * (include_input + 2 * num_freqs)``."""
    return int(in_dim) * (int(include_input) + 2 * int(num_freqs))


class PositionalEncoding(nn.Module):
    """Encode (..., in_dim) -> (..., positional_dim(in_dim, num_freqs)).

    Frequencies ``2^k * pi`` for ``k = 0 .. num_freqs - 1`` (the paper's formula);
    the input itself comes first when ``include_input``. The layout is
    ``[x, sin(f0 x), cos(f0 x), sin(f1 x), cos(f1 x), ...]``, each block ``in_dim`` wide.
    """

    def __init__(self, num_freqs: int, in_dim: int = 3, include_input: bool = True) -> None:
        super().__init__()
        if int(num_freqs) < 0:
            raise DdfhoError(f"positional encoding frequencies = {num_freqs} must be >= 0")
        self.num_freqs, self.in_dim, self.include_input = int(num_freqs), int(in_dim), bool(include_input)
        self.register_buffer("freqs", math.pi * 2.0 ** torch.arange(self.num_freqs, dtype=torch.float32), persistent=False)

    @property
    def out_dim(self) -> int:
        return positional_dim(self.in_dim, self.num_freqs, self.include_input)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.shape[-1] != self.in_dim:
            raise DdfhoError(f"positional encoding expects (..., {self.in_dim}) inputs, got {tuple(x.shape)}")
        parts = [x] if self.include_input else []
        if self.num_freqs:
            xf = x[..., None, :] * self.freqs.to(x.dtype)[:, None]  # (..., F, D)
            sc = torch.stack((torch.sin(xf), torch.cos(xf)), -2)  # (..., F, 2, D)
            parts.append(sc.flatten(-3))
        return torch.cat(parts, -1) if len(parts) > 1 else parts[0]
