"""Distances along the hand skeleton tree (geodesic distances).

The skeleton is a tree: nodes are the extended joints (16 MANO joints then 5 tips,
``ddfho.hand.skeleton.EXTENDED_PARENTS``), edges are the bones
(``skeleton.BONES``), and an edge's length is the Euclidean distance between its two
joints (metres, from the given joint positions, so the distances follow the posed or
shaped hand). The geodesic distance between two nodes is the length of the unique
tree path between them.

A point on bone ``(a, b)`` at fraction ``u`` (``P^D = a + u (b - a)``) is at
``min(u L + D[a, n], (1 - u) L + D[b, n])`` from node ``n`` (``L`` the bone length),
which is exact on a tree. The paper's local hand feature uses the ``K_3D = 8``
MANO joints nearest to ``P^D`` in this sense (:func:`nearest_joints_geodesic`).
"""

from __future__ import annotations

from functools import lru_cache
from typing import NamedTuple, Sequence

import torch

from ddfho.errors import DdfhoError
from ddfho.geometry._checks import broadcast_batch, check_last
from ddfho.hand.skeleton import BONES, EXTENDED_PARENTS, NUM_JOINTS


@lru_cache(maxsize=32)
def _tree(parents: tuple[int, ...]) -> tuple[list[int], list[list[bool]]]:
    """Non-root nodes, and ``path[i][j][k]``: edge (parent(nr[k]), nr[k]) lies on the i-j path."""
    n = len(parents)
    roots = [j for j, p in enumerate(parents) if p < 0]
    if len(roots) != 1 or any(p >= n for p in parents):
        raise DdfhoError(f"parents {parents} is not a single tree (one -1 root, indices < {n}); pass skeleton.EXTENDED_PARENTS")
    anc: list[set[int]] = []  # ancestors-or-self of each node, root excluded (edges by child id)
    for j in range(n):
        seen, k = set(), j
        while parents[k] >= 0:
            if k in seen:
                raise DdfhoError(f"parents {parents} has a cycle through joint {k}; pass a tree")
            seen.add(k)
            k = parents[k]
        anc.append(seen)
    nonroot = [j for j in range(n) if parents[j] >= 0]
    path = [[[(c in anc[i]) != (c in anc[j]) for c in nonroot] for j in range(n)] for i in range(n)]
    return nonroot, path


@lru_cache(maxsize=32)
def _path_tensors(parents: tuple[int, ...], device: torch.device, dtype: torch.dtype):
    """(non-root ids, their parents, path indicator (J, J, J-1)) as tensors, cached per device/dtype."""
    key = (parents, str(device), dtype)
    hit = _PATH_CACHE.get(key)
    if hit is None:
        nonroot, path = _tree(parents)
        hit = (
            torch.as_tensor(nonroot, dtype=torch.long, device=device),
            torch.as_tensor([parents[j] for j in nonroot], dtype=torch.long, device=device),
            torch.as_tensor(path, dtype=dtype, device=device),
        )
        if len(_PATH_CACHE) > 32:
            _PATH_CACHE.clear()
        _PATH_CACHE[key] = hit
    return hit


_PATH_CACHE: dict = {}


@lru_cache(maxsize=32)
def _check_bones(bones: tuple[tuple[int, int], ...], parents: tuple[int, ...]) -> None:
    for a, b in bones:
        if not (0 <= a < len(parents) and 0 <= b < len(parents)) or not (parents[b] == a or parents[a] == b):
            raise DdfhoError(f"bone ({a}, {b}) is not an edge of the skeleton tree; pass bones from skeleton.BONES")


def _as_tuples(bones: Sequence[Sequence[int]]) -> tuple[tuple[int, int], ...]:
    return tuple((int(a), int(b)) for a, b in bones)


def _check_joints(joints: torch.Tensor, parents: tuple[int, ...]) -> None:
    check_last(joints, "joints", 3)
    if joints.dim() < 2 or joints.shape[-2] != len(parents):
        raise DdfhoError(
            f"joints has shape {tuple(joints.shape)}, expected (..., {len(parents)}, 3) for this tree; "
            "pass the 21 extended joints (16 MANO joints then 5 tips)"
        )


def joint_geodesic_matrix(joints: torch.Tensor, parents: Sequence[int] = EXTENDED_PARENTS) -> torch.Tensor:
    """Tree-path distances between all joints.

    Args:
        joints: (..., J, 3) joint positions, metres (J = len(parents), 21 by default).
        parents: parent of each joint (-1 for the root).

    Returns:
        (..., J, J) symmetric, zero diagonal, metres. Computed as a sum of positive
        bone lengths over each path (no cancellation); differentiable.
    """
    parents = tuple(int(p) for p in parents)
    _check_joints(joints, parents)
    nr, par, p = _path_tensors(parents, joints.device, joints.dtype)  # p: (J, J, J-1)
    lengths = (joints[..., nr, :] - joints[..., par, :]).norm(dim=-1)  # (..., J-1)
    return torch.einsum("...k,ijk->...ij", lengths, p)


def bone_lengths(joints: torch.Tensor, bones: Sequence[tuple[int, int]] = BONES) -> torch.Tensor:
    """Length of each bone (..., n_bones), metres, from joints (..., J, 3)."""
    check_last(joints, "joints", 3)
    idx = torch.as_tensor(_as_tuples(bones), dtype=torch.long, device=joints.device)
    return (joints[..., idx[:, 1], :] - joints[..., idx[:, 0], :]).norm(dim=-1)


def point_to_joint_geodesic(
    bone_idx: torch.Tensor,
    u: torch.Tensor,
    joints: torch.Tensor,
    bones: Sequence[tuple[int, int]] = BONES,
    parents: Sequence[int] = EXTENDED_PARENTS,
) -> torch.Tensor:
    """Geodesic distance from points on bones to every joint.

    Args:
        bone_idx: (..., R) long, index into ``bones`` of the bone holding each point.
        u: (..., R) fraction along the bone, in [0, 1] (0 at ``bones[i][0]``).
        joints: (..., J, 3) joint positions, metres; its leading dims broadcast
            against the queries' leading dims (before ``R``).
        bones: (a, b) pairs, each an edge of the tree (default ``skeleton.BONES``).
        parents: the tree (default ``skeleton.EXTENDED_PARENTS``).

    Returns:
        (..., R, J) distances in metres along the skeleton.
    """
    bones_t = _as_tuples(bones)
    parents = tuple(int(p) for p in parents)
    _check_bones(bones_t, parents)
    _check_joints(joints, parents)
    if bone_idx.dim() < 1 or bone_idx.shape != u.shape:
        raise DdfhoError(
            f"bone_idx {tuple(bone_idx.shape)} and u {tuple(u.shape)} must have the same shape (..., R); "
            "pass them as closest_bone returns them"
        )
    if bone_idx.is_floating_point():
        raise DdfhoError("bone_idx must be an integer tensor; pass closest_bone(...).bone")
    n_j = len(parents)
    D = joint_geodesic_matrix(joints, parents)  # (...j, J, J)
    L = bone_lengths(joints, bones_t)  # (...j, nb)
    batch = broadcast_batch("queries", bone_idx.shape[:-1], "joints", joints.shape[:-2])
    R = bone_idx.shape[-1]
    idx = torch.as_tensor(bones_t, dtype=torch.long, device=joints.device)
    bone_idx = bone_idx.to(joints.device).long().expand(batch + (R,))
    u = u.to(joints.dtype).expand(batch + (R,))
    a = idx[bone_idx, 0]
    b = idx[bone_idx, 1]
    D_e = D[..., None, :, :].expand(batch + (R, n_j, n_j))
    d_a = torch.gather(D_e, -2, a[..., None, None].expand(batch + (R, 1, n_j)))[..., 0, :]
    d_b = torch.gather(D_e, -2, b[..., None, None].expand(batch + (R, 1, n_j)))[..., 0, :]
    length = torch.gather(L.expand(batch + (L.shape[-1],)), -1, bone_idx)[..., None]
    uu = u[..., None]
    return torch.minimum(uu * length + d_a, (1.0 - uu) * length + d_b)


class NearestJoints(NamedTuple):
    """The k joints nearest along the skeleton, nearest first."""

    indices: torch.Tensor  #: (..., R, k) long, extended joint ids
    distances: torch.Tensor  #: (..., R, k) geodesic distances, metres, ascending


def nearest_joints_geodesic(
    bone_idx: torch.Tensor,
    u: torch.Tensor,
    joints: torch.Tensor,
    k: int = 8,
    candidate_joints: Sequence[int] = range(NUM_JOINTS),
    bones: Sequence[tuple[int, int]] = BONES,
    parents: Sequence[int] = EXTENDED_PARENTS,
) -> NearestJoints:
    """The ``k`` candidate joints nearest (along the skeleton) to points on bones.

    The paper's ``K_3D = 8`` joints nearest to ``P^D``, among the 16 MANO joints by
    default. Arguments as in :func:`point_to_joint_geodesic`; ties keep the order of
    ``candidate_joints`` (stable sort).

    Returns:
        :class:`NearestJoints` ``(indices (..., R, k), distances (..., R, k))``.
    """
    cand = [int(c) for c in candidate_joints]
    if not 1 <= int(k) <= len(cand):
        raise DdfhoError(f"k = {k} must be between 1 and the number of candidate joints ({len(cand)}); lower k")
    if any(not 0 <= c < len(parents) for c in cand):
        raise DdfhoError(f"candidate_joints {cand} index outside the {len(parents)} joints; pass joint ids of the tree")
    dist = point_to_joint_geodesic(bone_idx, u, joints, bones, parents)
    cand_t = torch.as_tensor(cand, dtype=torch.long, device=dist.device)
    dist = dist[..., cand_t]
    vals, order = torch.sort(dist, dim=-1, stable=True)
    return NearestJoints(cand_t[order[..., : int(k)]], vals[..., : int(k)])
