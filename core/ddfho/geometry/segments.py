"""Shortest segment between rays (half-lines) and line segments, e.g. hand bones.

Ray: ``P(s) = o + s d`` with ``s >= 0``. Segment: ``Q(u) = a + u (b - a)`` with
``u in [0, 1]``. :func:`closest_points_ray_segment` returns the exact minimiser of
``|P(s) - Q(u)|`` over that domain; :func:`closest_bone` applies it to every bone
of the hand skeleton (``ddfho.hand.skeleton.BONES``) and keeps the nearest bone,
giving the paper's ``P^S`` (on the ray) and ``P^D`` (on the skeleton).
"""

from __future__ import annotations

from typing import NamedTuple, Sequence

import torch

from ddfho.errors import DdfhoError
from ddfho.geometry._checks import broadcast_batch, check_last
from ddfho.hand.skeleton import BONES


class RaySegmentClosest(NamedTuple):
    """Closest points between rays and segments (all shapes are the broadcast batch ``...``)."""

    s: torch.Tensor  #: (...) ray parameter, >= 0 (metres for unit directions)
    u: torch.Tensor  #: (...) segment parameter in [0, 1] (0 at ``seg_a``, 1 at ``seg_b``)
    p_ray: torch.Tensor  #: (..., 3) closest point on the ray
    p_seg: torch.Tensor  #: (..., 3) closest point on the segment
    dist: torch.Tensor  #: (...) distance between them


def _dot(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    return (x * y).sum(-1)


def ray_segment_candidates(d: torch.Tensor, e: torch.Tensor, r: torch.Tensor):
    """The four candidate minimisers of ``|r + s d - u e|^2`` over ``s >= 0, 0 <= u <= 1``
    (see :func:`closest_points_ray_segment`), in the order interior, s = 0, u = 0, u = 1.

    d: (..., 3) ray directions; e: (..., 3) segment vectors ``b - a``; r: (..., 3) ray
    origins minus ``a``; all three broadcast.  Returns ``(s_all, u_all, dots)``: s_all,
    u_all (..., 4) and dots = (d.d, e.e, d.e, d.r, e.r), each of its own broadcast shape.
    """
    dd, ee, de, dr, er = _dot(d, d), _dot(e, e), _dot(d, e), _dot(d, r), _dot(e, r)
    tiny = torch.finfo(dd.dtype).tiny
    dd_safe = dd.clamp_min(tiny)
    ee_pos = ee > tiny
    ee_safe = torch.where(ee_pos, ee, torch.ones_like(ee))
    zero = torch.zeros_like(de)
    # 1. interior stationary point (non-parallel lines only).  An infeasible one becomes
    # (0, 0), a feasible point whose distance is exact, so it can never win wrongly.
    denom = dd * ee - de * de
    ok = denom > 1e-12 * dd * ee
    denom_safe = torch.where(ok, denom, torch.ones_like(denom))
    s_in = (de * er - ee * dr) / denom_safe
    u_in = (dd * er - de * dr) / denom_safe
    ok = ok & (s_in >= 0) & (u_in >= 0) & (u_in <= 1)
    s_in = torch.where(ok, s_in, zero)
    u_in = torch.where(ok, u_in, zero)
    # 2. s = 0: closest segment point to the origin; 3. u = 0: closest ray point to a;
    # 4. u = 1: closest ray point to b
    u_0 = torch.where(ee_pos, (er / ee_safe).clamp(0.0, 1.0), zero)
    s_a = ((-dr / dd_safe).clamp_min(0.0)).expand_as(zero)
    s_b = (((de - dr) / dd_safe).clamp_min(0.0)).expand_as(zero)
    s_all = torch.stack((s_in, zero, s_a, s_b), -1)
    u_all = torch.stack((u_in, u_0, zero, torch.ones_like(zero)), -1)
    return s_all, u_all, (dd, ee, de, dr, er)


def closest_points_ray_segment(
    origins: torch.Tensor, dirs: torch.Tensor, seg_a: torch.Tensor, seg_b: torch.Tensor
) -> RaySegmentClosest:
    """Exact closest points between half-lines and segments, batched with broadcasting.

    ``|o + s d - a - u e|^2`` (``e = b - a``) is a convex quadratic over the domain
    ``s >= 0, 0 <= u <= 1``. Its minimum is either the unconstrained stationary
    point (when inside the domain and the lines are not parallel) or the minimum
    along one of the three boundary edges ``s = 0``, ``u = 0``, ``u = 1``, each
    found in closed form (clamped projections, as in Ericson's segment-segment
    routine). All four candidates are evaluated and the nearest is kept, which is
    exact and robust for parallel rays and zero-length segments (ties go to the
    first candidate in that order: interior, s = 0, u = 0, u = 1).

    Args:
        origins: (..., 3) ray origins.
        dirs: (..., 3) ray directions, non-zero (unit for ``s`` in metres).
        seg_a, seg_b: (..., 3) segment end points.
        All four broadcast: e.g. rays (R, 1, 3) against segments (1, S, 3).

    Returns:
        :class:`RaySegmentClosest` ``(s, u, p_ray, p_seg, dist)``; differentiable
        (through the chosen candidate).
    """
    for t, n in ((origins, "origins"), (dirs, "dirs"), (seg_a, "seg_a"), (seg_b, "seg_b")):
        check_last(t, n, 3)
    try:
        o, d, a, b = torch.broadcast_tensors(origins, dirs, seg_a, seg_b)
    except RuntimeError:
        raise DdfhoError(
            f"shapes of origins {tuple(origins.shape)}, dirs {tuple(dirs.shape)}, seg_a {tuple(seg_a.shape)}, "
            f"seg_b {tuple(seg_b.shape)} do not broadcast; e.g. use rays (R, 1, 3) and segments (1, S, 3)"
        ) from None
    e = b - a
    r = o - a
    s_all, u_all, _ = ray_segment_candidates(d, e, r)
    diff = r[..., None, :] + s_all[..., None] * d[..., None, :] - u_all[..., None] * e[..., None, :]
    d2 = (diff * diff).sum(-1)
    best = d2.argmin(-1, keepdim=True)
    s = torch.gather(s_all, -1, best)[..., 0]
    u = torch.gather(u_all, -1, best)[..., 0]
    p_ray = o + s[..., None] * d
    p_seg = a + u[..., None] * e
    dist = (p_ray - p_seg).norm(dim=-1)
    return RaySegmentClosest(s, u, p_ray, p_seg, dist)


class ClosestBone(NamedTuple):
    """Nearest skeleton bone of each ray (shapes ``(..., R)`` / ``(..., R, 3)``)."""

    bone: torch.Tensor  #: (..., R) long, index into ``bones``
    s: torch.Tensor  #: (..., R) ray parameter of P^S (>= 0)
    u: torch.Tensor  #: (..., R) fraction along the bone (0 at parent joint, 1 at child)
    p_ray: torch.Tensor  #: (..., R, 3) P^S, the closest point on the ray
    p_skel: torch.Tensor  #: (..., R, 3) P^D, the closest point on the skeleton
    dist: torch.Tensor  #: (..., R) |P^S - P^D|


def bone_endpoints(joints: torch.Tensor, bones: Sequence[tuple[int, int]] = BONES):
    """``(a, b)`` (..., n_bones, 3) end points of each bone from joints (..., J, 3)."""
    check_last(joints, "joints", 3)
    idx = torch.as_tensor(bones, dtype=torch.long, device=joints.device)
    if idx.dim() != 2 or idx.shape[-1] != 2:
        raise DdfhoError("bones must be a sequence of (parent, child) joint-index pairs; pass skeleton.BONES")
    if joints.dim() < 2 or int(idx.max()) >= joints.shape[-2] or int(idx.min()) < 0:
        raise DdfhoError(
            f"joints has shape {tuple(joints.shape)} but the bones index joints up to {int(idx.max())}; "
            "pass the 21 extended joints (..., 21, 3)"
        )
    return joints[..., idx[:, 0], :], joints[..., idx[:, 1], :]


def closest_bone(
    origins: torch.Tensor,
    dirs: torch.Tensor,
    joints: torch.Tensor,
    bones: Sequence[tuple[int, int]] = BONES,
) -> ClosestBone:
    """For each ray, the nearest bone of the skeleton and the shortest segment to it.

    Args:
        origins, dirs: (..., R, 3) rays (unit directions), same frame as ``joints``.
        joints: (..., 21, 3) extended joints (16 MANO joints then 5 tips); its leading
            dims broadcast against the rays' leading dims (before ``R``), so rays
            (R, 3) with joints (21, 3) or per-sample (B, R, 3) with (B, 21, 3).
        bones: (parent, child) pairs, default ``skeleton.BONES`` (20 bones).

    Returns:
        :class:`ClosestBone` ``(bone, s, u, p_ray (P^S), p_skel (P^D), dist)``;
        ties go to the lower bone index.
    """
    check_last(origins, "origins", 3)
    check_last(dirs, "dirs", 3)
    if origins.dim() < 2 or dirs.dim() < 2:
        raise DdfhoError("origins and dirs must be (..., R, 3); add a rays axis with origins[None]")
    a, b = bone_endpoints(joints, bones)  # (..., nb, 3)
    broadcast_batch("rays", origins.shape[:-2], "joints", joints.shape[:-2])
    res = closest_points_ray_segment(origins[..., :, None, :], dirs[..., :, None, :], a[..., None, :, :], b[..., None, :, :])
    best = res.dist.argmin(-1, keepdim=True)  # (..., R, 1)

    def pick(x: torch.Tensor) -> torch.Tensor:
        return torch.gather(x, -1, best)[..., 0]

    def pick3(x: torch.Tensor) -> torch.Tensor:
        return torch.gather(x, -2, best[..., None].expand(best.shape + (3,)))[..., 0, :]

    return ClosestBone(best[..., 0], pick(res.s), pick(res.u), pick3(res.p_ray), pick3(res.p_seg), pick(res.dist))
