"""Bilinear sampling of the whole feature pyramid as one embedding-bag lookup.

The projected pyramid levels (B, C, H_l, W_l) are laid out channel-last in one table
(T, C), ``T = sum_l B H_l W_l``. A query point (``grid_sample`` coordinates,
``align_corners=False``) of image b has on each level four neighbouring pixels with
bilinear weights (zero for a neighbour outside the map: zero padding), so the sum over
levels of its bilinear samples is one ``F.embedding_bag(mode="sum")`` over 4 L
(row, weight) pairs. Its gradient with respect to the table is the transposed sparse
matrix (T x N, 4 L entries per point) times the incoming gradient, one
``torch.sparse.mm`` (several times faster on CPU than ``embedding_bag``'s own backward,
which sorts the rows first). This equals ``grid_sample`` per level summed over levels
(:func:`ddfho.model.encoder.sample_features`) up to float rounding, without
``grid_sample``'s slow CPU backward and without a channel-first (C, N) result to
transpose. Points of different images go into one call (the image index picks the rows).
"""

from __future__ import annotations

from typing import NamedTuple

import torch
import torch.nn.functional as F

from ddfho.errors import DdfhoError


class FeatureTable(NamedTuple):
    """A pyramid as one channel-last table (see the module docstring)."""

    table: torch.Tensor  #: (T, C) rows: level-major, then image, then pixel row-major
    sizes: torch.Tensor  #: (L, 2) float (W_l, H_l) of each level
    offsets: torch.Tensor  #: (L,) long, first row of each level
    batch: int  #: B, images per level


def feature_table(pyramid: list[torch.Tensor]) -> FeatureTable:
    """Lay out a pyramid (list of (B, C, H_l, W_l)) as a :class:`FeatureTable`."""
    if not pyramid or any(f.dim() != 4 for f in pyramid):
        raise DdfhoError("feature_table needs a list of (B, C, H, W) feature maps (ImageEncoder output)")
    b, c = pyramid[0].shape[:2]
    rows = [f.permute(0, 2, 3, 1).reshape(-1, c) for f in pyramid]
    counts = [r.shape[0] for r in rows]
    offsets = torch.tensor([sum(counts[:i]) for i in range(len(counts))], dtype=torch.long, device=rows[0].device)
    sizes = torch.tensor([[f.shape[3], f.shape[2]] for f in pyramid], dtype=pyramid[0].dtype, device=rows[0].device)
    return FeatureTable(torch.cat(rows) if len(rows) > 1 else rows[0], sizes, offsets, int(b))


def bilinear_taps(ft: FeatureTable, grid: torch.Tensor, image: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Table rows (N, 4 L) long and weights (N, 4 L) of points ``grid`` (N, 2) of images ``image`` (N,).

    The weights are ``grid_sample``'s (bilinear, zero padding, align_corners=False);
    a neighbour outside its level gets weight 0 (and the row of the nearest pixel inside).
    """
    size = ft.sizes.to(grid.dtype)  # (L, 2) (W, H)
    lim = size - 1.0
    # grid_sample's unnormalisation for align_corners=False: ((g + 1) * size - 1) / 2
    xy = ((grid[:, None, :] + 1.0) * size - 1.0) / 2.0  # (N, L, 2)
    # far-outside (or non-finite) points: every neighbour is outside, keep them there
    xy = torch.maximum(torch.minimum(torch.nan_to_num(xy, nan=-2.0), lim + 2.0), torch.full_like(lim, -2.0))
    lo = torch.floor(xy)
    corner = torch.stack((lo, lo + 1.0), -1)  # (N, L, 2 axes, 2 neighbours)
    weight = torch.stack((lo + 1.0 - xy, xy - lo), -1)  # grid_sample's (x_se - x), (x - x_nw)
    inside = (corner >= 0) & (corner <= lim[:, :, None])
    weight = weight * inside
    corner = torch.minimum(corner.clamp_min(0.0), lim[:, :, None])
    # rows of level l, image b, pixel (y, x): offset_l + (b H_l + y) W_l + x, in float (exact below 2^24)
    exact = grid.dtype if ft.table.shape[0] < 2**24 else torch.float64
    corner, size = corner.to(exact), size.to(exact)
    width = size[:, 0]
    base = ft.offsets.to(exact) + image[:, None].to(exact) * (width * size[:, 1])  # (N, L)
    rows = (base[..., None, None] + corner[:, :, 1, :, None] * width[:, None, None]) + corner[:, :, 0, None, :]
    w = weight[:, :, 1, :, None] * weight[:, :, 0, None, :]  # (N, L, 2 y, 2 x)
    n = grid.shape[0]
    return rows.reshape(n, -1).long(), w.reshape(n, -1)


class _WeightedRows(torch.autograd.Function):
    """``out[i] = sum_k weights[i, k] * table[rows[i, k]]``, differentiable in ``table`` only."""

    @staticmethod
    def forward(ctx, table: torch.Tensor, rows: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
        ctx.save_for_backward(rows, weights)
        ctx.num_rows = table.shape[0]
        return F.embedding_bag(rows, table, mode="sum", per_sample_weights=weights)

    @staticmethod
    def backward(ctx, grad: torch.Tensor):
        rows, weights = ctx.saved_tensors
        n, taps = rows.shape
        points = torch.arange(n, device=rows.device).repeat_interleave(taps)
        transposed = torch.sparse_coo_tensor(torch.stack((rows.reshape(-1), points)), weights.reshape(-1),
                                             (ctx.num_rows, n), check_invariants=False)
        return torch.sparse.mm(transposed, grad.contiguous()), None, None


def sample_table(ft: FeatureTable, grid: torch.Tensor, image: torch.Tensor) -> torch.Tensor:
    """Features (N, C) at points ``grid`` (N, 2) of images ``image`` (N,) long, summed over levels."""
    if grid.dim() != 2 or grid.shape[-1] != 2 or image.shape != grid.shape[:1]:
        raise DdfhoError(f"grid {tuple(grid.shape)} / image {tuple(image.shape)}: expected (N, 2) and (N,)")
    with torch.no_grad():
        rows, weights = bilinear_taps(ft, grid.detach(), image)
    return sample_rows(ft, rows, weights)


def sample_rows(ft: FeatureTable, rows: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """``sum_k weights[i, k] * table[rows[i, k]]`` (N, C) of :func:`bilinear_taps`' rows and weights (N, 4 L),
    differentiable in the table."""
    return _WeightedRows.apply(ft.table, rows, weights.to(ft.table.dtype))
