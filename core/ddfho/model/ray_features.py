"""F2D: 2-D ray-based feature aggregation (RFA), the paper's Sec. 3.2.

For a ray (P, theta) in the normalised frame, P and ``P* = P + rfa_length * theta``
are mapped to the camera with ``norm_to_cam`` and projected with ``K``
(:func:`ddfho.geometry.rays.image_ray`, which clips to the front of the camera and
flags the degenerate ray through the camera centre). ``F_p`` is the pyramid feature
at p (the projected origin), ``F_l`` those at the K_l points along the 2-D ray, and::

    F2D = F_p + MultiHead(Q = F_p, K = V = F_l)

For degenerate rays (the 2-D ray is a dot) the attention term is masked out:
F2D = F_p, the patch feature as in SDF methods. With ``rfa=False``, F2D = F_p for all rays.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import nn

from ddfho.geometry.camera import pixel_to_grid
from ddfho.geometry.frames import transform_points
from ddfho.geometry.rays import ImageRay, image_ray
from ddfho.model.encoder import sample_features


class RayProjection(NamedTuple):
    """Grid coordinates of a ray's 2-D image (``grid_sample`` coords, align_corners=False)."""

    grid_p: torch.Tensor  #: (B, R, 2) projected origin p
    grid_l: torch.Tensor  #: (B, R, K_l, 2) points along the 2-D ray
    degenerate: torch.Tensor  #: (B, R) bool, the 2-D ray is a dot
    image: ImageRay  #: the pixel-space result of image_ray


def project_rays(rays_o: torch.Tensor, rays_d: torch.Tensor, K: torch.Tensor, norm_to_cam: torch.Tensor,
                 width: int, height: int, length: float = 1.0, num_points: int = 8) -> RayProjection:
    """Project normalised-frame rays into the crop.

    Args:
        rays_o, rays_d: (B, R, 3) normalised frame (unit directions).
        K: (B, 3, 3) crop intrinsics. norm_to_cam: (B, 4, 4) normalised -> camera (similarity).
        width, height: crop size in pixels.
        length: |P* - P| in normalised units. num_points: K_l.
    """
    p_cam = transform_points(norm_to_cam, rays_o)
    q_cam = transform_points(norm_to_cam, rays_o + length * rays_d)
    ir = image_ray(p_cam, q_cam - p_cam, K[:, None], 1.0, num_samples=num_points)
    return RayProjection(pixel_to_grid(ir.start_px, width, height), pixel_to_grid(ir.samples_px, width, height),
                         ir.degenerate, ir)


class RayFeatureAggregation(nn.Module):
    """F2D per ray: ``forward(pyramid, rays_o, rays_d, K, norm_to_cam, width, height) -> (B, R, C)``.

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

    def forward(self, pyramid: list[torch.Tensor], rays_o: torch.Tensor, rays_d: torch.Tensor, K: torch.Tensor,
                norm_to_cam: torch.Tensor, width: int, height: int) -> torch.Tensor:
        b, r = rays_o.shape[:2]
        proj = project_rays(rays_o, rays_d, K, norm_to_cam, width, height, self.length,
                            self.num_points if self.rfa else 1)
        f_p = sample_features(pyramid, proj.grid_p)  # (B, R, C)
        if not self.rfa:
            return f_p
        f_l = sample_features(pyramid, proj.grid_l.reshape(b, r * self.num_points, 2))
        f_l = f_l.reshape(b * r, self.num_points, -1)
        att, _ = self.attn(f_p.reshape(b * r, 1, -1), f_l, f_l, need_weights=False)
        keep = (~proj.degenerate).to(att.dtype).reshape(b * r, 1, 1)
        return f_p + (att * keep).reshape(b, r, -1)
