"""3-D hand features of a ray: global F3D^G (IHOI) and intersection-aware local F3D^L (IHF).

Inputs are in the normalised frame: rays (B, R, 3), ``joints_n`` (B, 21, 3) extended
joints, ``joint_frames_n`` (B, 16, 4, 4) joint -> normalised rigid transforms.
Everything is vectorised over (B, R).
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import nn

from ddfho.geometry.camera import invert_transform
from ddfho.geometry.frames import transform_directions, transform_points
from ddfho.geometry.geodesic import nearest_joints_geodesic
from ddfho.geometry.segments import ClosestBone, closest_bone
from ddfho.hand.skeleton import NUM_JOINTS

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


class HandFeatures(nn.Module):
    """F3D = [F3D^G (if global_hand), F3D^L (if ihf)]: ``forward(rays_o, rays_d, joints_n, joint_frames_n) -> (B, R, out_dim)``.

    Parameter-free; a module so the model's structure lists it.
    """

    def __init__(self, global_hand: bool = True, ihf: bool = True, ihf_joints: int = 8, with_distance: bool = True) -> None:
        super().__init__()
        self.global_hand, self.ihf, self.k, self.with_distance = bool(global_hand), bool(ihf), int(ihf_joints), bool(with_distance)

    @property
    def out_dim(self) -> int:
        return GLOBAL_HAND_DIM * self.global_hand + local_hand_dim(self.k, self.with_distance) * self.ihf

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
