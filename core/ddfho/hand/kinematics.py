"""Batched, differentiable forward kinematics and linear blend skinning (torch).

Posing follows MANO: each of the 15 non-root joints carries an axis-angle rotation
relative to its parent, expressed in the rest (hand) frame axes; the root carries
``global_orient``; a world translation ``transl`` is added last::

    G_0 = [R_0 | J_0],   G_j = G_parent(j) @ [R_j | J_j - J_parent(j)]
    world_j = [I | transl] @ G_j

so that ``x_world = R_0 (x_hand - J_0) + J_0 + transl`` for a point rigidly attached
to the wrist (the hand frame of ``docs/conventions.md``).
"""

from __future__ import annotations

import torch

from ddfho.geometry.rotations import axis_angle_to_matrix
from ddfho.hand import skeleton


def _depth_levels(parents: tuple[int, ...]) -> list[list[int]]:
    depth = [0] * len(parents)
    for j, p in enumerate(parents):
        depth[j] = 0 if p < 0 else depth[p] + 1
    return [[j for j in range(len(parents)) if depth[j] == d] for d in range(max(depth) + 1)]


_LEVELS = _depth_levels(skeleton.PARENTS)


def rigid(rot: torch.Tensor, trans: torch.Tensor) -> torch.Tensor:
    """Stack rotation (..., 3, 3) and translation (..., 3) into a 4x4 (..., 4, 4)."""
    top = torch.cat([rot, trans[..., None]], dim=-1)
    bottom = torch.zeros_like(top[..., :1, :])
    bottom[..., 0, 3] = 1.0
    return torch.cat([top, bottom], dim=-2)


def forward_kinematics(
    global_orient: torch.Tensor,
    pose: torch.Tensor,
    transl: torch.Tensor,
    rest_joints: torch.Tensor,
) -> torch.Tensor:
    """World transforms of the 16 joints.

    Args:
        global_orient: (B, 3) axis-angle of the root, radians.
        pose: (B, 45) axis-angle of joints 1..15 relative to their parents, radians.
        transl: (B, 3) world translation, metres.
        rest_joints: (B, 16, 3) or (16, 3) rest joint positions, hand frame, metres.
    Returns:
        (B, 16, 4, 4) joint-to-world transforms; the translation column is the posed
        joint position.
    """
    batch = pose.shape[0]
    rots = axis_angle_to_matrix(torch.cat([global_orient[:, None], pose.reshape(batch, 15, 3)], 1))
    rest = rest_joints.expand(batch, skeleton.NUM_JOINTS, 3)
    parents = torch.tensor(skeleton.PARENTS[1:], device=pose.device)
    rel = torch.cat([rest[:, :1], rest[:, 1:] - rest[:, parents]], 1)
    local = rigid(rots, rel)  # (B, 16, 4, 4)
    world: list[torch.Tensor | None] = [None] * skeleton.NUM_JOINTS
    world[0] = local[:, 0]
    for level in _LEVELS[1:]:  # all joints of one depth in one batched product
        par = [skeleton.PARENTS[j] for j in level]
        prod = torch.stack([world[p] for p in par], 1) @ local[:, level]
        for k, j in enumerate(level):
            world[j] = prod[:, k]
    out = torch.stack(world, 1)  # type: ignore[arg-type]
    shift = torch.zeros_like(out)
    shift[..., :3, 3] = transl[:, None, :]
    return out + shift


def skinning_transforms(world: torch.Tensor, rest_joints: torch.Tensor) -> torch.Tensor:
    """Transforms that move rest-pose points with each joint: ``world_j @ [I | -J_j]``.

    Args:
        world: (B, 16, 4, 4) from :func:`forward_kinematics`.
        rest_joints: (B, 16, 3) or (16, 3).
    Returns:
        (B, 16, 4, 4).
    """
    rest = rest_joints.expand(world.shape[0], skeleton.NUM_JOINTS, 3)
    rot = world[..., :3, :3]
    trans = world[..., :3, 3] - (rot @ rest[..., None])[..., 0]
    return rigid(rot, trans)


def linear_blend_skinning(verts: torch.Tensor, weights: torch.Tensor, transforms: torch.Tensor) -> torch.Tensor:
    """Pose rest vertices with per-vertex joint weights.

    Args:
        verts: (B, V, 3) or (V, 3) rest vertices (after shape/pose blend shapes), metres.
        weights: (V, 16) skinning weights, rows sum to 1.
        transforms: (B, 16, 4, 4) from :func:`skinning_transforms`.
    Returns:
        (B, V, 3) posed vertices.
    """
    blended = torch.einsum("vj,bjrc->bvrc", weights, transforms[..., :3, :])  # (B, V, 3, 4)
    verts = verts.expand(transforms.shape[0], *verts.shape[-2:])
    return (blended[..., :3] @ verts[..., None])[..., 0] + blended[..., 3]


def attached_points(world: torch.Tensor, rest_joints: torch.Tensor, rest_points: torch.Tensor, owners: list[int]) -> torch.Tensor:
    """Points rigidly attached to joints (e.g. fingertips on the open skeleton).

    Args:
        world: (B, 16, 4, 4); rest_joints: (16, 3); rest_points: (P, 3) rest positions;
        owners: P joint ids the points move with.
    Returns:
        (B, P, 3) posed points.
    """
    skin = skinning_transforms(world, rest_joints)[:, owners]  # (B, P, 4, 4)
    return (skin[..., :3, :3] @ rest_points[None, ..., None])[..., 0] + skin[..., :3, 3]
