"""Checks of the batch dict (``ddfho.data.batch``) the models consume."""

from __future__ import annotations

import torch

from ddfho.data import batch as B
from ddfho.errors import DdfhoError


def require(batch: dict, *keys: str) -> None:
    """Raise DdfhoError naming the first missing key of ``batch``."""
    for k in keys:
        if k not in batch:
            raise DdfhoError(f"batch has no {k!r}; the model needs keys {', '.join(keys)} (see ddfho.data.batch)")


def rays(batch: dict, rays_o: torch.Tensor | None, rays_d: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor]:
    """The rays to query: the given ones or the batch's, checked to be (B, R, 3) each."""
    if (rays_o is None) != (rays_d is None):
        raise DdfhoError("pass both rays_o and rays_d, or neither (to use the batch's rays)")
    if rays_o is None:
        require(batch, B.RAYS_O, B.RAYS_D)
        rays_o, rays_d = batch[B.RAYS_O], batch[B.RAYS_D]
    nb = batch[B.IMAGE].shape[0] if B.IMAGE in batch else rays_o.shape[0]
    for t, n in ((rays_o, "rays_o"), (rays_d, "rays_d")):
        if t.dim() != 3 or t.shape[-1] != 3 or t.shape[0] != nb:
            raise DdfhoError(f"{n} has shape {tuple(t.shape)}, expected (B={nb}, R, 3) in the normalised frame")
    if rays_o.shape != rays_d.shape:
        raise DdfhoError(f"rays_o {tuple(rays_o.shape)} and rays_d {tuple(rays_d.shape)} differ in shape")
    return rays_o, rays_d


def image_size(batch: dict) -> tuple[int, int]:
    """(width, height) of the batch's image crop."""
    require(batch, B.IMAGE)
    return int(batch[B.IMAGE].shape[-1]), int(batch[B.IMAGE].shape[-2])
