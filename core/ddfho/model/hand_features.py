"""3-D hand features of a ray: global F3D^G (IHOI) and intersection-aware local F3D^L (IHF).

Inputs are in the normalised frame: rays (B, R, 3), ``joints_n`` (B, 21, 3) extended
joints, ``joint_frames_n`` (B, 16, 4, 4) joint -> normalised rigid transforms.
Everything is vectorised over (B, R). :meth:`HandFeatures.flat` computes the same
features for a flat list of rays (N, 3) of several hands, each per-hand quantity
(inverse joint frames, bones, geodesic distances) once per hand.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import nn

from ddfho.geometry.camera import invert_transform
from ddfho.geometry.frames import transform_directions, transform_points
from ddfho.geometry.geodesic import bone_lengths, joint_geodesic_matrix, nearest_joints_geodesic
from ddfho.geometry.segments import ClosestBone, bone_endpoints, closest_bone, ray_segment_candidates
from ddfho.hand.skeleton import BONES, NUM_JOINTS
from ddfho.model.compiled import compiled

#: Size of F3D^G: origin and direction in each of the 16 joint frames.
GLOBAL_HAND_DIM = NUM_JOINTS * 6


def points_in_joint_frames(points: torch.Tensor, joint_frames_n: torch.Tensor) -> torch.Tensor:
    """Points (B, N, 3) in each joint frame -> (B, N, 16, 3) (``joint_frames_n`` inverted)."""
    inv = invert_transform(joint_frames_n)  # (B, 16, 4, 4): normalised -> joint
    return transform_points(inv, points[:, None]).transpose(1, 2)


def global_hand_feature(rays_o: torch.Tensor, rays_d: torch.Tensor, joint_frames_n: torch.Tensor) -> torch.Tensor:
    """F3D^G: the ray in each of the 16 joint frames.

    Args:
        rays_o, rays_d: (B, R, 3). joint_frames_n: (B, 16, 4, 4).

    Returns:
        (B, R, 96): per joint j (in order 0..15) ``[o_j (3), d_j (3)]``.
    """
    inv = invert_transform(joint_frames_n)
    o = transform_points(inv, rays_o[:, None])  # (B, 16, R, 3)
    d = transform_directions(inv, rays_d[:, None])
    return torch.cat((o, d), -1).transpose(1, 2).flatten(-2)


class LocalHandFeature(NamedTuple):
    """F3D^L and the intermediate quantities it was built from."""

    feature: torch.Tensor  #: (B, R, 3 k [+ 1]) P^S in the k nearest joints' frames, nearest first [, ray-bone distance]
    closest: ClosestBone  #: ray-skeleton shortest segment (P^S = closest.p_ray, P^D = closest.p_skel)
    joints: torch.Tensor  #: (B, R, k) long, the k nearest MANO joints to P^D (geodesic), nearest first
    joint_dist: torch.Tensor  #: (B, R, k) their geodesic distances, ascending


def local_hand_feature(rays_o: torch.Tensor, rays_d: torch.Tensor, joints_n: torch.Tensor,
                       joint_frames_n: torch.Tensor, k: int = 8, with_distance: bool = True) -> LocalHandFeature:
    """F3D^L (IHF): P^S expressed in the frames of the K_3D joints geodesically nearest to P^D.

    Args:
        rays_o, rays_d: (B, R, 3) rays, unit directions.
        joints_n: (B, 21, 3) extended joints. joint_frames_n: (B, 16, 4, 4).
        k: K_3D, among the 16 MANO joints.
        with_distance: append |P^S - P^D|.

    Returns:
        :class:`LocalHandFeature`; ``feature`` is (B, R, 3k + with_distance), the
        local coordinates concatenated nearest-first.
    """
    cb = closest_bone(rays_o, rays_d, joints_n)
    nj = nearest_joints_geodesic(cb.bone, cb.u, joints_n, k=int(k))
    local = points_in_joint_frames(cb.p_ray, joint_frames_n)  # (B, R, 16, 3)
    idx = nj.indices[..., None].expand(nj.indices.shape + (3,))
    feat = torch.gather(local, -2, idx).flatten(-2)  # (B, R, 3k)
    if with_distance:
        feat = torch.cat((feat, cb.dist[..., None]), -1)
    return LocalHandFeature(feat, cb, nj.indices, nj.distances)


def local_hand_dim(k: int, with_distance: bool = True) -> int:
    """Size of F3D^L."""
    return 3 * int(k) + int(with_distance)


def in_joint_frames(points: torch.Tensor, image: torch.Tensor, inv_frames: torch.Tensor,
                    translate: bool = True, per_ray: bool = False) -> torch.Tensor:
    """Points (or, with ``translate`` False, directions) (N, 3) of hands ``image`` (N,) in each of
    their hand's joint frames -> (N, 16, 3); ``inv_frames`` (B, 16, 4, 4) normalised -> joint.

    One (n_b, 3) x (3, 48) product per hand (the rays of a hand need not be contiguous), or with
    ``per_ray`` one (1, 3) x (3, 48) product per ray of its hand's gathered matrix (no loop, no
    data-dependent sizes: the form ``torch.compile`` traces).
    """
    rot = inv_frames[..., :3, :3].transpose(-1, -2).permute(0, 2, 1, 3).reshape(-1, 3, 3 * NUM_JOINTS)  # (B, 3, 48)
    shift = inv_frames[..., :3, 3].reshape(-1, 3 * NUM_JOINTS)  # (B, 48)
    if per_ray:
        mine = torch.bmm(points[:, None, :], rot[image])[:, 0]
        return (mine + shift[image] if translate else mine).reshape(-1, NUM_JOINTS, 3)
    if inv_frames.shape[0] == 1:  # one hand (reconstruction): no gather
        mine = points @ rot[0]
        return (mine + shift[0] if translate else mine).reshape(-1, NUM_JOINTS, 3)
    out = points.new_empty(points.shape[0], 3 * NUM_JOINTS)
    for b in range(inv_frames.shape[0]):
        sel = (image == b).nonzero()[:, 0]
        if sel.numel():
            mine = points[sel] @ rot[b]
            out[sel] = mine + shift[b] if translate else mine
    return out.reshape(-1, NUM_JOINTS, 3)


def flat_global_hand_feature(rays_o: torch.Tensor, rays_d: torch.Tensor, image: torch.Tensor,
                             inv_frames: torch.Tensor, per_ray: bool = False) -> torch.Tensor:
    """F3D^G of rays (N, 3) of hands ``image`` (N,): as :func:`global_hand_feature`, (N, 96).

    ``inv_frames`` (B, 16, 4, 4): normalised -> joint transforms of each hand; ``per_ray`` as
    :func:`in_joint_frames`.
    """
    o = in_joint_frames(rays_o, image, inv_frames, per_ray=per_ray)
    d = in_joint_frames(rays_d, image, inv_frames, translate=False, per_ray=per_ray)
    return torch.cat((o, d), -1).flatten(-2)


def _dot(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    return (x * y).sum(-1)


def flat_closest_bone(rays_o: torch.Tensor, rays_d: torch.Tensor, bone_a: torch.Tensor,
                      bone_b: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """The nearest bone of each ray: :func:`ddfho.geometry.segments.closest_bone` for rays (N, 3) with
    bones (N, nb, 3) of their own hand.

    The same four candidates per bone as :func:`~ddfho.geometry.segments.closest_points_ray_segment`
    (interior, s = 0, u = 0, u = 1), but their squared distances come from the dot products already
    at hand, ``|r + s d - u e|^2 = r.r + s (s d.d + 2 d.r) + u (u e.e - 2 e.r) - 2 s u d.e``, instead of
    forming 4 nb points per ray; the first minimum over (bone, candidate) wins, as there. Only the chosen
    pair's points and distance are formed, exactly.

    Returns:
        ``(bone (N,) long, u (N,), p_ray (N, 3) P^S, dist (N,) |P^S - P^D|, s (N,))``.
    """
    o, d = rays_o[:, None], rays_d[:, None]
    e = bone_b - bone_a
    r = o - bone_a
    s_all, u_all, (dd, ee, de, dr, er) = ray_segment_candidates(d, e, r)  # (N, nb, 4)
    rr = _dot(r, r)
    dd4, ee4, de4, dr4, er4 = (t[..., None] for t in (dd.expand_as(ee), ee, de, dr, er))
    d2 = rr[..., None] + s_all * (s_all * dd4 + 2.0 * dr4) + u_all * (u_all * ee4 - 2.0 * er4) - 2.0 * s_all * u_all * de4
    n, nb = ee.shape
    pick = d2.reshape(n, nb * 4).argmin(-1)  # bone-major: the lower bone, then the earlier candidate wins ties
    bone = torch.div(pick, 4, rounding_mode="floor")
    rows = torch.arange(n, device=rays_o.device)
    s = s_all.reshape(n, -1)[rows, pick]
    u = u_all.reshape(n, -1)[rows, pick]
    p_ray = rays_o + s[:, None] * rays_d
    p_skel = bone_a[rows, bone] + u[:, None] * e[rows, bone]
    return bone, u, p_ray, (p_ray - p_skel).norm(dim=-1), s


class HandTables(NamedTuple):
    """The per-hand quantities the flat hand features use, computed once per hand (:func:`hand_tables`)."""

    bone_a: torch.Tensor  #: (B, nb, 3) bone start joints
    bone_b: torch.Tensor  #: (B, nb, 3) bone end joints
    geodesic: torch.Tensor  #: (B, 21, 21) tree-path distances between joints
    lengths: torch.Tensor  #: (B, nb) bone lengths


def hand_tables(joints_n: torch.Tensor) -> HandTables:
    """:class:`HandTables` of extended joints (B, 21, 3)."""
    bone_a, bone_b = bone_endpoints(joints_n)
    return HandTables(bone_a, bone_b, joint_geodesic_matrix(joints_n), bone_lengths(joints_n))


def flat_local_hand_feature(rays_o: torch.Tensor, rays_d: torch.Tensor, image: torch.Tensor, joints_n: torch.Tensor,
                            inv_frames: torch.Tensor, k: int = 8, with_distance: bool = True,
                            tables: HandTables | None = None, per_ray: bool = False) -> torch.Tensor:
    """F3D^L of rays (N, 3) of hands ``image`` (N,): as :func:`local_hand_feature`'s ``feature``, (N, 3k [+ 1]).

    ``joints_n`` (B, 21, 3); ``inv_frames`` (B, 16, 4, 4) normalised -> joint; ``tables``:
    :func:`hand_tables` of ``joints_n`` if already at hand; ``per_ray`` as :func:`in_joint_frames`.
    """
    bone_a, bone_b, D, lengths = hand_tables(joints_n) if tables is None else tables
    best, u, p_ray, dist, _ = flat_closest_bone(rays_o, rays_d, bone_a[image], bone_b[image])
    # geodesic distance from P^D on bone (a, b) to each joint n: min(u L + D[a, n], (1 - u) L + D[b, n])
    ends = torch.as_tensor(BONES, dtype=torch.long, device=rays_o.device)[best]  # (N, 2)
    length = lengths[image, best][:, None]
    uu = u[:, None]
    geo = torch.minimum(uu * length + D[image, ends[:, 0], :NUM_JOINTS],
                        (1.0 - uu) * length + D[image, ends[:, 1], :NUM_JOINTS])  # (N, 16)
    nearest = torch.sort(geo, dim=-1, stable=True)[1][:, : int(k)]  # (N, k), ties to the lower joint
    local = in_joint_frames(p_ray, image, inv_frames, per_ray=per_ray)  # (N, 16, 3)
    feat = torch.gather(local, 1, nearest[..., None].expand(-1, -1, 3)).flatten(-2)  # (N, 3 k)
    return torch.cat((feat, dist[:, None]), -1) if with_distance else feat


def per_ray_hand_features(rays_o: torch.Tensor, rays_d: torch.Tensor, image: torch.Tensor, inv_frames: torch.Tensor,
                          tables: HandTables | None, global_hand: bool, ihf: bool, k: int, with_distance: bool,
                          per_ray: bool) -> torch.Tensor:
    """F3D (N, out_dim) of :meth:`HandFeatures.flat` from the per-hand quantities (at least one of
    ``global_hand``, ``ihf``; ``tables`` needed with ``ihf``); ``per_ray`` as :func:`in_joint_frames`."""
    parts = []
    if global_hand:
        parts.append(flat_global_hand_feature(rays_o, rays_d, image, inv_frames, per_ray))
    if ihf:
        parts.append(flat_local_hand_feature(rays_o, rays_d, image, None, inv_frames, k, with_distance, tables, per_ray))
    return torch.cat(parts, -1) if len(parts) > 1 else parts[0]


class HandFeatures(nn.Module):
    """F3D = [F3D^G (if global_hand), F3D^L (if ihf)]: ``forward(rays_o, rays_d, joints_n, joint_frames_n) -> (B, R, out_dim)``.

    Parameter-free; a module so the model's structure lists it.
    """

    def __init__(self, global_hand: bool = True, ihf: bool = True, ihf_joints: int = 8, with_distance: bool = True) -> None:
        super().__init__()
        self.global_hand, self.ihf, self.k, self.with_distance = bool(global_hand), bool(ihf), int(ihf_joints), bool(with_distance)
        self.use_compiled = False  #: use the torch.compile'd per-ray features (training only; ddfho.model.compiled)

    @property
    def out_dim(self) -> int:
        return GLOBAL_HAND_DIM * self.global_hand + local_hand_dim(self.k, self.with_distance) * self.ihf

    @torch.no_grad()
    def flat(self, rays_o: torch.Tensor, rays_d: torch.Tensor, image: torch.Tensor, joints_n: torch.Tensor,
             joint_frames_n: torch.Tensor) -> torch.Tensor | None:
        """F3D (N, out_dim) of rays (N, 3) of hands ``image`` (N,) long; joints (B, 21, 3), frames (B, 16, 4, 4).

        No gradient flows (the features are functions of the inputs only).
        """
        if not (self.global_hand or self.ihf):
            return None
        with torch.autocast(rays_o.device.type, enabled=False):  # geometry in the inputs' precision
            inv = invert_transform(joint_frames_n)
            tables = hand_tables(joints_n) if self.ihf else None
            if self.use_compiled:
                return compiled(per_ray_hand_features)(rays_o, rays_d, image, inv, tables, self.global_hand, self.ihf,
                                                       self.k, self.with_distance, True)
            return per_ray_hand_features(rays_o, rays_d, image, inv, tables, self.global_hand, self.ihf, self.k,
                                         self.with_distance, False)

    def forward(self, rays_o: torch.Tensor, rays_d: torch.Tensor, joints_n: torch.Tensor,
                joint_frames_n: torch.Tensor) -> torch.Tensor | None:
        parts = []
        if self.global_hand:
            parts.append(global_hand_feature(rays_o, rays_d, joint_frames_n))
        if self.ihf:
            parts.append(local_hand_feature(rays_o, rays_d, joints_n, joint_frames_n, self.k, self.with_distance).feature)
        if not parts:
            return None
        return torch.cat(parts, -1) if len(parts) > 1 else parts[0]
