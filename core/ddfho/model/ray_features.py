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

Which 3-D segment is projected (``rfa_segment``):

* ``"fixed"`` (the paper's, and every checkpoint trained before the option): P to
  ``P + rfa_length * theta``.
* ``"chord"``: the part of the ray inside the domain ball (radius
  :data:`DOMAIN_RADIUS`, the ball training rays and reconstruction grids live in),
  from ``max(0, t_in)`` to ``t_out``; its 2-D image is then clipped to the crop
  (:func:`clip_to_crop`), so the K_l samples and p (the first of them, the
  attention's query) lie where the image is. A ray that misses the ball keeps the
  fixed segment; a 2-D chord wholly outside the crop is left unclipped. Training
  and reconstruction use the same rule (it lives here, in the model).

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

from ddfho.errors import DdfhoError
from ddfho.geometry.camera import pixel_to_grid
from ddfho.geometry.frames import transform_points
from ddfho.geometry.rays import ImageRay, image_ray
from ddfho.model.compiled import compiled
from ddfho.model.feature_table import FeatureTable, bilinear_taps, feature_table, sample_rows


class RayProjection(NamedTuple):
    """Grid coordinates of a ray's 2-D image (``grid_sample`` coords, align_corners=False)."""

    grid_p: torch.Tensor  #: (..., 2) projected origin p
    grid_l: torch.Tensor  #: (..., K_l, 2) points along the 2-D ray (grid_l[..., 0, :] == grid_p)
    degenerate: torch.Tensor  #: (...) bool, the 2-D ray is a dot
    image: ImageRay  #: the pixel-space result of image_ray


#: Radius of the domain ball (normalised units) whose chord ``rfa_segment: chord`` projects.
DOMAIN_RADIUS = 1.0
SEGMENTS = ("fixed", "chord")


def ball_chord(rays_o: torch.Tensor, rays_d: torch.Tensor, length: float,
               radius: float = DOMAIN_RADIUS) -> tuple[torch.Tensor, torch.Tensor]:
    """Ray parameters ``(s0, s1)`` (N,) of the part of each ray (s >= 0) inside the ball of ``radius``
    around the origin; rays (N, 3) with unit directions. Rays that miss the ball (or leave it behind
    them) get the fixed segment ``(0, length)``."""
    pd = (rays_o * rays_d).sum(-1)
    disc = pd * pd - ((rays_o * rays_o).sum(-1) - radius * radius)
    root = disc.clamp_min(0.0).sqrt()
    s_in, s_out = -pd - root, -pd + root
    hits = (disc > 0) & (s_out > 0)
    return torch.where(hits, s_in.clamp_min(0.0), torch.zeros_like(pd)), torch.where(hits, s_out, torch.full_like(pd, length))


def clip_to_crop(start: torch.Tensor, end: torch.Tensor, width: int, height: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Clip 2-D segments (N, 2) pixels to the crop ``[-0.5, W - 0.5] x [-0.5, H - 0.5]`` (Liang-Barsky).

    Segments wholly outside the crop come back unchanged.
    """
    delta = end - start
    lo = start.new_tensor([-0.5, -0.5])
    hi = start.new_tensor([width - 0.5, height - 0.5])
    safe = torch.where(delta.abs() > 1e-12, delta, torch.ones_like(delta))
    a, b = (lo - start) / safe, (hi - start) / safe  # crossings of the two bounds, per axis
    moving = delta.abs() > 1e-12
    t_enter = torch.where(moving, torch.minimum(a, b), torch.full_like(a, -torch.inf)).amax(-1).clamp_min(0.0)
    t_leave = torch.where(moving, torch.maximum(a, b), torch.full_like(a, torch.inf)).amin(-1).clamp_max(1.0)
    still_inside = ((start >= lo) & (start <= hi)) | moving  # a fixed coordinate must lie in the crop
    ok = (t_enter <= t_leave) & still_inside.all(-1)
    t0 = torch.where(ok, t_enter, torch.zeros_like(t_enter))[:, None]
    t1 = torch.where(ok, t_leave, torch.ones_like(t_leave))[:, None]
    return start + t0 * delta, start + t1 * delta


def project_flat_rays(rays_o: torch.Tensor, rays_d: torch.Tensor, K: torch.Tensor, norm_to_cam: torch.Tensor,
                      width: int, height: int, length: float = 1.0, num_points: int = 8,
                      segment: str = "fixed") -> RayProjection:
    """Project rays with one camera each into the crop.

    Args:
        rays_o, rays_d: (N, 3) normalised frame (unit directions).
        K: (N, 3, 3) crop intrinsics of each ray's image. norm_to_cam: (N, 4, 4) normalised -> camera.
        width, height: crop size in pixels.
        length: |P* - P| in normalised units (the fixed segment). num_points: K_l.
        segment: "fixed" or "chord" (module docstring).
    """
    if segment not in SEGMENTS:
        raise DdfhoError(f"rfa_segment must be one of {', '.join(SEGMENTS)}, got {segment!r}")
    if segment == "fixed":
        p_cam = transform_points(norm_to_cam, rays_o[:, None])[:, 0]
        q_cam = transform_points(norm_to_cam, (rays_o + length * rays_d)[:, None])[:, 0]
        ir = image_ray(p_cam, q_cam - p_cam, K, 1.0, num_samples=num_points)
    else:
        s0, s1 = ball_chord(rays_o, rays_d, length)
        p_cam = transform_points(norm_to_cam, (rays_o + s0[:, None] * rays_d)[:, None])[:, 0]
        q_cam = transform_points(norm_to_cam, (rays_o + s1[:, None] * rays_d)[:, None])[:, 0]
        ends = image_ray(p_cam, q_cam - p_cam, K, 1.0, num_samples=1)
        start, end = clip_to_crop(ends.start_px, ends.end_px, width, height)
        degenerate = ends.degenerate | ((end - start).norm(dim=-1) < 1e-3)
        w = torch.linspace(0.0, 1.0, int(num_points), dtype=start.dtype, device=start.device)
        if int(num_points) == 1:
            w = torch.zeros_like(w)
        samples = start[:, None, :] + w[:, None] * (end - start)[:, None, :]
        samples = torch.where(degenerate[:, None, None], start[:, None, :].expand_as(samples), samples)
        ir = ImageRay(start, end, samples, degenerate)
    return RayProjection(pixel_to_grid(ir.start_px, width, height), pixel_to_grid(ir.samples_px, width, height),
                         ir.degenerate, ir)


def project_rays(rays_o: torch.Tensor, rays_d: torch.Tensor, K: torch.Tensor, norm_to_cam: torch.Tensor,
                 width: int, height: int, length: float = 1.0, num_points: int = 8,
                 segment: str = "fixed") -> RayProjection:
    """Project normalised-frame rays (B, R, 3) of images with K (B, 3, 3), norm_to_cam (B, 4, 4) into the crop.

    As :func:`project_flat_rays`, fields shaped (B, R, ...).
    """
    b, r = rays_o.shape[:2]
    per_ray = lambda t: t[:, None].expand(b, r, *t.shape[1:]).reshape(b * r, *t.shape[1:])  # noqa: E731
    proj = project_flat_rays(rays_o.reshape(b * r, 3), rays_d.reshape(b * r, 3), per_ray(K), per_ray(norm_to_cam),
                             width, height, length, num_points, segment)
    shape = lambda t: t.reshape(b, r, *t.shape[1:])  # noqa: E731
    return RayProjection(shape(proj.grid_p), shape(proj.grid_l), shape(proj.degenerate),
                         ImageRay(*(shape(t) for t in proj.image)))


def ray_taps(table: FeatureTable, rays_o: torch.Tensor, rays_d: torch.Tensor, image: torch.Tensor, K: torch.Tensor,
             norm_to_cam: torch.Tensor, width: int, height: int, length: float, num_points: int,
             segment: str) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The feature-table taps of the K_l samples along each ray's 2-D image (no gradient).

    Rays (N, 3) of images ``image`` (N,) long; K (B, 3, 3), norm_to_cam (B, 4, 4) per image; the
    rest as :func:`project_flat_rays`. Returns ``(rows (N K_l, 4 L) long, weights (N K_l, 4 L),
    degenerate (N,) bool)``: :func:`~ddfho.model.feature_table.bilinear_taps` of the samples,
    sample-major within each ray (the first of a ray's K_l samples is p).
    """
    n, kl = rays_o.shape[0], int(num_points)
    proj = project_flat_rays(rays_o, rays_d, K[image], norm_to_cam[image], width, height, length, kl, segment)
    rows, weights = bilinear_taps(table, proj.grid_l.reshape(n * kl, 2), image[:, None].expand(n, kl).reshape(n * kl))
    return rows, weights, proj.degenerate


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


def ray_attention(attn: nn.MultiheadAttention, keys: torch.Tensor, keep: torch.Tensor) -> torch.Tensor:
    """F2D = ``F_p + keep * single_query_attention(attn, F_p, keys)`` with ``F_p = keys[:, 0]``.

    Args:
        attn: the (batch_first) module whose parameters are used.
        keys: (N, K_l, C) the samples along each 2-D ray, the first of them p.
        keep: (N,) 1 where the attention term counts, 0 for degenerate rays.

    Returns:
        (N, C). Outside autocast this is one autograd node (:class:`_RayAttention`) with a
        hand-written backward: the same products as autograd's, without the (N, K_l, C) zero
        fill and sum autograd spends on the gradient of ``keys[:, 0]`` and with the keys' two
        gradient terms formed by one product.
    """
    if torch.is_autocast_enabled(keys.device.type):
        f_p = keys[:, 0]
        return f_p + single_query_attention(attn, f_p, keys) * keep[:, None]
    return _RayAttention.apply(keys, keep, attn.in_proj_weight, attn.in_proj_bias, attn.out_proj.weight,
                               attn.out_proj.bias, attn.num_heads)


class _RayAttention(torch.autograd.Function):
    """:func:`ray_attention`, forward and backward written out (shapes: N rays, K keys, C channels,
    H heads of hd = C / H channels)."""

    @staticmethod
    def forward(ctx, keys, keep, w_in, b_in, w_out, b_out, heads: int):
        n, _, c = keys.shape
        h = int(heads)
        hd = c // h
        w_q, w_k, w_v = w_in.chunk(3)
        b_q, _, b_v = b_in.chunk(3)
        f_p = keys[:, 0]
        q = torch.addmm(b_q, f_p, w_q.t()).mul_(1.0 / math.sqrt(hd))  # (N, C)
        u = torch.bmm(q.view(n, h, hd).transpose(0, 1), w_k.view(h, hd, c)).transpose(0, 1)  # (N, H, C)
        a = torch.softmax(torch.bmm(u, keys.transpose(1, 2)), -1)  # (N, H, K)
        g = torch.bmm(a, keys)  # (N, H, C)
        o = torch.bmm(g.transpose(0, 1), w_v.view(h, hd, c).transpose(1, 2)).transpose(0, 1).reshape(n, c) + b_v
        out = torch.addcmul(f_p, torch.addmm(b_out, o, w_out.t()), keep[:, None])
        ctx.save_for_backward(keys, keep, w_in, w_out, q, u, a, g, o)
        ctx.heads = h
        return out

    @staticmethod
    def backward(ctx, grad):
        keys, keep, w_in, w_out, q, u, a, g, o = ctx.saved_tensors
        n, _, c = keys.shape
        h = ctx.heads
        hd = c // h
        w_q, w_k, w_v = w_in.chunk(3)
        grad = grad.contiguous()
        g_att = grad * keep[:, None]  # (N, C)
        g_w_out, g_b_out = g_att.t() @ o, g_att.sum(0)
        g_o = (g_att @ w_out).view(n, h, hd).transpose(0, 1)  # (H, N, hd)
        g_w_v = torch.bmm(g_o.transpose(1, 2), g.transpose(0, 1))  # (H, hd, C)
        g_g = torch.bmm(g_o, w_v.view(h, hd, c)).transpose(0, 1)  # (N, H, C)
        g_a = torch.bmm(g_g, keys.transpose(1, 2))  # (N, H, K)
        g_s = a * (g_a - (g_a * a).sum(-1, keepdim=True))  # through the softmax
        # the keys' gradient a^T g_g + g_s^T u as one product of inner size 2H
        g_keys = torch.bmm(torch.cat((a, g_s), 1).transpose(1, 2), torch.cat((g_g, u), 1))  # (N, K, C)
        g_u = torch.bmm(g_s, keys).transpose(0, 1)  # (H, N, C)
        q_h = q.view(n, h, hd).transpose(0, 1)  # (H, N, hd)
        g_w_k = torch.bmm(q_h.transpose(1, 2), g_u)  # (H, hd, C)
        g_q = torch.bmm(g_u, w_k.view(h, hd, c).transpose(1, 2)).transpose(0, 1).reshape(n, c) * (1.0 / math.sqrt(hd))
        f_p = keys[:, 0]
        g_keys[:, 0] += torch.addmm(grad, g_q, w_q)  # F_p: the residual and the query
        g_w_in = torch.cat((g_q.t() @ f_p, g_w_k.reshape(c, c), g_w_v.reshape(c, c)))
        g_b_in = torch.cat((g_q.sum(0), torch.zeros_like(g_b_out), g_o.sum(1).reshape(c)))
        return g_keys, None, g_w_in, g_b_in, g_w_out, g_b_out, None


class RayFeatureAggregation(nn.Module):
    """F2D per ray: ``forward(pyramid, rays_o, rays_d, K, norm_to_cam, width, height) -> (B, R, C)``
    for rays (B, R, 3); :meth:`flat` for rays of several images in one list.

    Args:
        feature_dim: C, the pyramid's channels.
        rfa: aggregate along the 2-D ray (else F2D = F_p).
        num_points: K_l. num_heads: attention heads (C must be divisible by it).
        length: rfa_length, normalised units. segment: rfa_segment, "fixed" or "chord" (module docstring).
    """

    def __init__(self, feature_dim: int, rfa: bool = True, num_points: int = 8, num_heads: int = 2,
                 length: float = 1.0, segment: str = "fixed") -> None:
        super().__init__()
        if segment not in SEGMENTS:
            raise DdfhoError(f"rfa_segment must be one of {', '.join(SEGMENTS)}, got {segment!r}")
        self.feature_dim, self.rfa, self.num_points, self.length = int(feature_dim), bool(rfa), int(num_points), float(length)
        self.segment = segment
        self.attn = nn.MultiheadAttention(self.feature_dim, int(num_heads), batch_first=True) if self.rfa else None
        self.use_compiled = False  #: use the torch.compile'd ray_taps (training only; ddfho.model.compiled)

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
            taps = compiled(ray_taps) if self.use_compiled else ray_taps
            rows, weights, degenerate = taps(table, rays_o, rays_d, image, K, norm_to_cam, width, height, self.length,
                                             kl, self.segment)
        f_l = sample_rows(table, rows, weights).reshape(n, kl, -1)  # (N, K_l, C)
        if not self.rfa:
            return f_l[:, 0]
        return ray_attention(self.attn, f_l, (~degenerate).to(f_l.dtype))

    def forward(self, pyramid: list[torch.Tensor], rays_o: torch.Tensor, rays_d: torch.Tensor, K: torch.Tensor,
                norm_to_cam: torch.Tensor, width: int, height: int) -> torch.Tensor:
        b, r = rays_o.shape[:2]
        image = torch.arange(b, device=rays_o.device).repeat_interleave(r)
        out = self.flat(feature_table(pyramid), rays_o.reshape(b * r, 3), rays_d.reshape(b * r, 3), image, K,
                        norm_to_cam, width, height)
        return out.reshape(b, r, -1)
