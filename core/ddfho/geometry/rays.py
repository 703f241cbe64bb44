"""Rays and their 2-D images.

A ray is an origin ``P`` (..., 3) and a unit direction ``theta`` (..., 3); its
points are ``P + s theta`` for ``s >= 0`` (metres when ``theta`` is unit). Rays live
in whichever frame their tensors are given in; :func:`image_ray` wants the OpenCV
camera frame (x right, y down, z forward).
"""

from __future__ import annotations

from typing import NamedTuple

import torch

from ddfho.errors import DdfhoError
from ddfho.geometry._checks import as_tensor, check_last


def normalize(v: torch.Tensor, eps: float = 1e-12) -> torch.Tensor:
    """``v / |v|`` along the last dim (..., D) -> (..., D); zero vectors stay zero."""
    return v / v.norm(dim=-1, keepdim=True).clamp_min(eps)


def points_at(origins: torch.Tensor, dirs: torch.Tensor, t) -> torch.Tensor:
    """Points ``origins + t * dirs``: origins, dirs (..., 3), t (...) -> (..., 3).

    ``t`` broadcasts against ``origins[..., 0]``; for K samples per ray pass
    ``origins[..., None, :]``, ``dirs[..., None, :]`` and ``t`` (..., K).
    """
    check_last(origins, "origins", 3)
    check_last(dirs, "dirs", 3)
    t = as_tensor(t, "t", like=origins)
    return origins + t[..., None] * dirs


class FrontSegment(NamedTuple):
    """Part of a ray segment in front of the plane z = z_near (see :func:`clip_segment_to_front`)."""

    s_start: torch.Tensor  #: (...) ray parameter of the first kept point
    s_end: torch.Tensor  #: (...) ray parameter of the last kept point
    visible: torch.Tensor  #: (...) bool: some of the segment has z >= z_near


def clip_segment_to_front(origins: torch.Tensor, dirs: torch.Tensor, length, z_near: float = 1e-3) -> FrontSegment:
    """Clip the segment ``origins + s dirs``, ``s in [0, length]``, to ``z >= z_near``.

    Args:
        origins, dirs: (..., 3) in the OpenCV camera frame.
        length: (...) or float, segment length in units of ``|dirs|``.
        z_near: near plane (metres).

    Returns:
        :class:`FrontSegment`. Where no part is in front (``visible`` False) the
        unclipped ``[0, length]`` is returned.
    """
    check_last(origins, "origins", 3)
    check_last(dirs, "dirs", 3)
    length = as_tensor(length, "length", like=origins)
    oz, dz, length = torch.broadcast_tensors(origins[..., 2], dirs[..., 2], length)
    zero = torch.zeros_like(oz)
    cross = (z_near - oz) / torch.where(dz == 0, torch.ones_like(dz), dz)
    s0 = torch.where(dz > 0, torch.clamp(cross, min=0.0), zero)
    s1 = torch.where(dz < 0, torch.minimum(length, cross), length)
    visible = torch.where(dz > 0, s0 <= length, oz >= z_near)
    s0 = torch.where(visible, s0, zero)
    s1 = torch.where(visible, s1, length)
    return FrontSegment(s0, s1, visible)


class ImageRay(NamedTuple):
    """The 2-D image of a 3-D ray segment (see :func:`image_ray`). Pixels, pixel-centre convention."""

    start_px: torch.Tensor  #: (..., 2) projection of the (clipped) ray origin P
    end_px: torch.Tensor  #: (..., 2) projection of the (clipped) second point P*
    samples_px: torch.Tensor  #: (..., num_samples, 2) evenly spaced, start to end inclusive
    degenerate: torch.Tensor  #: (...) bool: the 2-D ray is a single point (ray through the camera centre)


def _project_clamped(p: torch.Tensor, K: torch.Tensor, z_near: float) -> torch.Tensor:
    z = torch.clamp(p[..., 2:3], min=z_near)
    q = torch.cat((p[..., :2] / z, torch.ones_like(z)), -1)
    return (K @ q[..., None])[..., :2, 0]


def image_ray(
    origins_cam: torch.Tensor,
    dirs_cam: torch.Tensor,
    K: torch.Tensor,
    length,
    num_samples: int = 8,
    z_near: float = 1e-3,
    eps_px: float = 1e-3,
) -> ImageRay:
    """Project a 3-D ray segment into the image and sample points along its 2-D image.

    The segment from ``P = origins_cam`` to ``P* = P + length * dirs_cam`` is first
    clipped to ``z >= z_near`` (:func:`clip_segment_to_front`), so a ray heading
    behind the camera still has a finite image (its far end goes to the image of
    the point where it crosses the near plane, possibly far outside the image).
    Both ends are projected with ``K``; ``num_samples`` points are spaced evenly
    *in the image* from start to end, both included.

    Degenerate rays: when the ray passes through the camera centre its image is a
    single point; any ray whose projected length is below ``eps_px`` is flagged
    ``degenerate`` and all its samples equal ``start_px`` (the projection of P).
    Segments entirely behind ``z_near`` are projected with depth clamped to
    ``z_near``: finite but meaningless (check ``origins_cam[..., 2] >= z_near``).

    Args:
        origins_cam: (..., 3) ray origins P, OpenCV camera frame, metres.
        dirs_cam: (..., 3) ray directions (unit, so ``length`` is in metres).
        K: (..., 3, 3) intrinsics, broadcast against the rays' leading dims (for
            rays (B, R, 3) and one K per image (B, 3, 3) pass ``K[:, None]``).
        length: float or (...) distance from P to P* along the ray.
        num_samples: number of 2-D samples K_l (paper: 8), >= 1.
        z_near: near plane in metres (> 0).
        eps_px: projected length (pixels) below which the ray is degenerate.

    Returns:
        :class:`ImageRay` ``(start_px, end_px, samples_px, degenerate)``.
    """
    check_last(origins_cam, "origins_cam", 3)
    check_last(dirs_cam, "dirs_cam", 3)
    check_last(K, "K", 3, 3)
    if int(num_samples) < 1:
        raise DdfhoError(f"num_samples = {num_samples} must be >= 1; pass the number of 2-D samples per ray")
    if not z_near > 0:
        raise DdfhoError(f"z_near = {z_near} must be > 0; pass a small positive near plane in metres")
    seg = clip_segment_to_front(origins_cam, dirs_cam, length, z_near)
    a = points_at(origins_cam, dirs_cam, seg.s_start)
    b = points_at(origins_cam, dirs_cam, seg.s_end)
    start = _project_clamped(a, K, z_near)
    end = _project_clamped(b, K, z_near)
    start, end = torch.broadcast_tensors(start, end)
    degenerate = (end - start).norm(dim=-1) < eps_px
    w = torch.linspace(0.0, 1.0, int(num_samples), dtype=start.dtype, device=start.device)
    if int(num_samples) == 1:
        w = torch.zeros_like(w)
    samples = start[..., None, :] + w[:, None] * (end - start)[..., None, :]
    samples = torch.where(degenerate[..., None, None], start[..., None, :].expand_as(samples), samples)
    return ImageRay(start, end, samples, degenerate)
