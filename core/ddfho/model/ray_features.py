"""F2D: 2-D ray-based feature aggregation (RFA), the paper's Sec. 3.2.

For a ray (P, theta) in the normalised frame, P and ``P* = P + rfa_length * theta``
are mapped to the camera with ``norm_to_cam`` and projected with ``K``
(:func:`ddfho.geometry.rays.image_ray`, which clips to the front of the camera and
flags the degenerate ray through the camera centre). ``F_p`` is the pyramid feature
at p (the projected origin), ``F_l`` those at the K_l points along the 2-D ray (the
first of them is p itself), and::

    F2D = F_p + MultiHead(Q = F_p, K = V = F_l)

For degenerate rays (the 2-D ray is a dot) the attention term is masked out:
F2D = F_p, the patch feature as in SDF methods. With ``rfa=False``, F2D = F_p for all rays.

The attention is evaluated with the parameters of an ``nn.MultiheadAttention`` but
reassociated for its single query: ``q_h . (W_k,h f + b_k,h)`` is
``(W_k,h^T q_h) . f`` plus a term constant over the keys (which the softmax removes),
and ``sum_j a_j (W_v,h f_j + b_v,h) = W_v,h (sum_j a_j f_j) + b_v,h``; so the K_l
keys and values are never projected one by one. The same function, about K_l times
fewer multiplications.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch
from torch import nn

from ddfho.geometry.camera import pixel_to_grid
from ddfho.geometry.frames import transform_points
from ddfho.geometry.rays import ImageRay, image_ray
from ddfho.model.feature_table import FeatureTable, feature_table, sample_table


class RayProjection(NamedTuple):
    """Grid coordinates of a ray's 2-D image (``grid_sample`` coords, align_corners=False)."""

    grid_p: torch.Tensor  #: (..., 2) projected origin p
    grid_l: torch.Tensor  #: (..., K_l, 2) points along the 2-D ray (grid_l[..., 0, :] == grid_p)
    degenerate: torch.Tensor  #: (...) bool, the 2-D ray is a dot
    image: ImageRay  #: the pixel-space result of image_ray


def project_flat_rays(rays_o: torch.Tensor, rays_d: torch.Tensor, K: torch.Tensor, norm_to_cam: torch.Tensor,
                      width: int, height: int, length: float = 1.0, num_points: int = 8) -> RayProjection:
    """Project rays with one camera each into the crop.

    Args:
        rays_o, rays_d: (N, 3) normalised frame (unit directions).
        K: (N, 3, 3) crop intrinsics of each ray's image. norm_to_cam: (N, 4, 4) normalised -> camera.
        width, height: crop size in pixels.
        length: |P* - P| in normalised units. num_points: K_l.
    """
    p_cam = transform_points(norm_to_cam, rays_o[:, None])[:, 0]
    q_cam = transform_points(norm_to_cam, (rays_o + length * rays_d)[:, None])[:, 0]
    ir = image_ray(p_cam, q_cam - p_cam, K, 1.0, num_samples=num_points)
    return RayProjection(pixel_to_grid(ir.start_px, width, height), pixel_to_grid(ir.samples_px, width, height),
                         ir.degenerate, ir)


def project_rays(rays_o: torch.Tensor, rays_d: torch.Tensor, K: torch.Tensor, norm_to_cam: torch.Tensor,
                 width: int, height: int, length: float = 1.0, num_points: int = 8) -> RayProjection:
    """Project normalised-frame rays (B, R, 3) of images with K (B, 3, 3), norm_to_cam (B, 4, 4) into the crop.

    As :func:`project_flat_rays`, fields shaped (B, R, ...).
    """
    b, r = rays_o.shape[:2]
    per_ray = lambda t: t[:, None].expand(b, r, *t.shape[1:]).reshape(b * r, *t.shape[1:])  # noqa: E731
    proj = project_flat_rays(rays_o.reshape(b * r, 3), rays_d.reshape(b * r, 3), per_ray(K), per_ray(norm_to_cam),
                             width, height, length, num_points)
    shape = lambda t: t.reshape(b, r, *t.shape[1:])  # noqa: E731
    return RayProjection(shape(proj.grid_p), shape(proj.grid_l), shape(proj.degenerate),
                         ImageRay(*(shape(t) for t in proj.image)))


def single_query_attention(attn: nn.MultiheadAttention, query: torch.Tensor, keys: torch.Tensor) -> torch.Tensor:
    """``attn(query[:, None], keys, keys)[0][:, 0]`` for one query per row, reassociated (module docstring).

    Args:
        attn: the (batch_first) module whose parameters are used.
        query: (N, C). keys: (N, K, C), also the values.

    Returns:
        (N, C).
    """
    n, c = query.shape
    h = attn.num_heads
    hd = c // h
    w_q, w_k, w_v = attn.in_proj_weight.chunk(3)
    b_q, _, b_v = attn.in_proj_bias.chunk(3)
    q = nn.functional.linear(query, w_q, b_q) * (1.0 / math.sqrt(hd))  # (N, C)
    u = torch.bmm(q.reshape(n, h, hd).transpose(0, 1), w_k.reshape(h, hd, c))  # (H, N, C) = W_k,h^T q_h
    scores = torch.bmm(u.transpose(0, 1), keys.transpose(1, 2))  # (N, H, K)
    g = torch.bmm(torch.softmax(scores, -1), keys)  # (N, H, C) = sum_j a_hj f_j
    o = torch.bmm(g.transpose(0, 1), w_v.reshape(h, hd, c).transpose(1, 2))  # (H, N, hd)
    o = o.transpose(0, 1).reshape(n, c) + b_v
    return attn.out_proj(o)


class RayFeatureAggregation(nn.Module):
    """F2D per ray: ``forward(pyramid, rays_o, rays_d, K, norm_to_cam, width, height) -> (B, R, C)``
    for rays (B, R, 3); :meth:`flat` for rays of several images in one list.

    Args:
        feature_dim: C, the pyramid's channels.
        rfa: aggregate along the 2-D ray (else F2D = F_p).
        num_points: K_l. num_heads: attention heads (C must be divisible by it).
        length: rfa_length, normalised units.
    """

    def __init__(self, feature_dim: int, rfa: bool = True, num_points: int = 8, num_heads: int = 2,
                 length: float = 1.0) -> None:
        super().__init__()
        self.feature_dim, self.rfa, self.num_points, self.length = int(feature_dim), bool(rfa), int(num_points), float(length)
        self.attn = nn.MultiheadAttention(self.feature_dim, int(num_heads), batch_first=True) if self.rfa else None

    @property
    def out_dim(self) -> int:
        return self.feature_dim

    def flat(self, table: FeatureTable, rays_o: torch.Tensor, rays_d: torch.Tensor, image: torch.Tensor,
             K: torch.Tensor, norm_to_cam: torch.Tensor, width: int, height: int) -> torch.Tensor:
        """F2D (N, C) of rays (N, 3) of images ``image`` (N,) long; K (B, 3, 3), norm_to_cam (B, 4, 4)
        per image, ``table`` the images' :func:`~ddfho.model.feature_table.feature_table`."""
        n = rays_o.shape[0]
        kl = self.num_points if self.rfa else 1
        with torch.no_grad(), torch.autocast(rays_o.device.type, enabled=False):
            proj = project_flat_rays(rays_o, rays_d, K[image], norm_to_cam[image], width, height, self.length, kl)
            grid = proj.grid_l.reshape(n * kl, 2)
            img = image[:, None].expand(n, kl).reshape(n * kl)
        f_l = sample_table(table, grid, img).reshape(n, kl, -1)  # (N, K_l, C)
        f_p = f_l[:, 0]
        if not self.rfa:
            return f_p
        att = single_query_attention(self.attn, f_p, f_l)
        keep = (~proj.degenerate).to(att.dtype)[:, None]
        return f_p + att * keep

    def forward(self, pyramid: list[torch.Tensor], rays_o: torch.Tensor, rays_d: torch.Tensor, K: torch.Tensor,
                norm_to_cam: torch.Tensor, width: int, height: int) -> torch.Tensor:
        b, r = rays_o.shape[:2]
        image = torch.arange(b, device=rays_o.device).repeat_interleave(r)
        out = self.flat(feature_table(pyramid), rays_o.reshape(b * r, 3), rays_d.reshape(b * r, 3), image, K,
                        norm_to_cam, width, height)
        return out.reshape(b, r, -1)
