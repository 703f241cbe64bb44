"""Hand frame, world frame and the normalised (IHOI / DDF-HO) frame.

Hand frame (``h``)
    MANO's model frame *before* the global rotation and translation, metres.
    MANO poses a hand as::

        x_world = R_g (x_hand - j0) + j0 + transl

    with ``R_g`` the rotation of the axis-angle ``global_orient``, ``j0`` the
    root (wrist) joint of the *rest* (shaped, unposed) hand in the hand frame, and
    ``transl`` the translation. :func:`hand_to_world` builds that 4x4 transform.
    ("world" is whatever frame ``transl`` is given in, e.g. the camera frame when
    a dataset stores MANO parameters in camera coordinates.)

Normalised frame (``n``)
    The frame the DDF is learnt in: ``x_n = (x_h - c) / 0.2`` with
    ``c = index-MCP joint (MANO joint 1, hand frame) + (0, -0.08, 0)`` metres.
    Directions are unchanged (a uniform scale keeps them; they stay unit) and
    distances along a ray scale by ``1 / 0.2``.

Point sets carry an explicit points axis: ``points (..., N, 3)`` with a transform
``T (..., 4, 4)`` or centre ``c (..., 3)`` whose leading dims broadcast against
the points' leading dims (the ``...`` before ``N``).
"""

from __future__ import annotations

import torch

from ddfho.errors import DdfhoError
from ddfho.geometry._checks import check_last
from ddfho.geometry.camera import invert_transform, make_transform
from ddfho.geometry.rotations import axis_angle_to_matrix

#: Scale of the normalised frame: x_n = (x_h - c) / NORMALISED_SCALE (metres per unit).
NORMALISED_SCALE = 0.2
#: Offset (metres, hand frame) from the index-MCP joint to the normalised frame's centre.
CENTER_OFFSET = (0.0, -0.08, 0.0)
#: MANO joint id whose position defines the normalised centre (index MCP).
CENTER_JOINT = 1


def _check_points(p: torch.Tensor, name: str) -> None:
    check_last(p, name, 3)
    if p.dim() < 2:
        raise DdfhoError(f"{name} has shape {tuple(p.shape)}, expected (..., N, 3); add a points axis with {name}[None]")


def hand_to_world(global_orient: torch.Tensor, transl: torch.Tensor, root_joint: torch.Tensor) -> torch.Tensor:
    """4x4 transform (..., 4, 4) taking hand-frame points to the world frame.

    Args:
        global_orient: (..., 3) MANO global rotation, axis-angle, radians.
        transl: (..., 3) MANO translation, metres.
        root_joint: (..., 3) rest-pose root (wrist) joint ``j0`` in the hand frame, metres.

    Returns:
        ``[[R_g, j0 + transl - R_g j0], [0, 1]]`` so that
        ``x_world = R_g (x_hand - j0) + j0 + transl``. Differentiable.
    """
    check_last(global_orient, "global_orient", 3)
    check_last(transl, "transl", 3)
    check_last(root_joint, "root_joint", 3)
    Rg = axis_angle_to_matrix(global_orient)
    t = root_joint + transl - (Rg @ root_joint[..., None])[..., 0]
    return make_transform(Rg, t)


def world_to_hand(global_orient: torch.Tensor, transl: torch.Tensor, root_joint: torch.Tensor) -> torch.Tensor:
    """Inverse of :func:`hand_to_world` (..., 4, 4): world points -> hand frame."""
    return invert_transform(hand_to_world(global_orient, transl, root_joint))


def transform_points(T: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """Apply a 4x4 affine transform. T (..., 4, 4), points (..., N, 3) -> (..., N, 3)."""
    check_last(T, "T", 4, 4)
    _check_points(points, "points")
    return points @ T[..., :3, :3].transpose(-1, -2) + T[..., None, :3, 3]


def transform_directions(T: torch.Tensor, dirs: torch.Tensor) -> torch.Tensor:
    """Rotate directions by T's 3x3 block (no translation). T (..., 4, 4), dirs (..., N, 3) -> (..., N, 3).

    For a rigid ``T`` unit directions stay unit (no renormalisation is done).
    """
    check_last(T, "T", 4, 4)
    _check_points(dirs, "dirs")
    return dirs @ T[..., :3, :3].transpose(-1, -2)


def normalised_center(index_mcp_hand: torch.Tensor) -> torch.Tensor:
    """Normalised-frame centre ``c = index_mcp + CENTER_OFFSET``. (..., 3) metres -> (..., 3) metres.

    Args:
        index_mcp_hand: MANO joint 1 (index MCP) in the **hand** frame, metres.
    """
    check_last(index_mcp_hand, "index_mcp_hand", 3)
    return index_mcp_hand + index_mcp_hand.new_tensor(CENTER_OFFSET)


def hand_to_normalised(points: torch.Tensor, center: torch.Tensor) -> torch.Tensor:
    """``x_n = (x_h - c) / 0.2``. points (..., N, 3) metres, center (..., 3) metres -> (..., N, 3)."""
    _check_points(points, "points")
    check_last(center, "center", 3)
    return (points - center[..., None, :]) / NORMALISED_SCALE


def normalised_to_hand(points_n: torch.Tensor, center: torch.Tensor) -> torch.Tensor:
    """``x_h = 0.2 x_n + c``. points_n (..., N, 3), center (..., 3) metres -> (..., N, 3) metres."""
    _check_points(points_n, "points_n")
    check_last(center, "center", 3)
    return points_n * NORMALISED_SCALE + center[..., None, :]


def hand_to_normalised_directions(dirs: torch.Tensor, eps: float = 1e-12) -> torch.Tensor:
    """Directions (..., 3) in the hand frame -> normalised frame: same direction, unit length.

    The normalised frame only translates and scales uniformly, so a direction is
    unchanged; it is renormalised so it stays unit. Zero vectors stay zero.
    """
    check_last(dirs, "dirs", 3)
    return dirs / dirs.norm(dim=-1, keepdim=True).clamp_min(eps)


def normalised_to_hand_directions(dirs_n: torch.Tensor, eps: float = 1e-12) -> torch.Tensor:
    """Inverse of :func:`hand_to_normalised_directions` (also the identity up to renormalisation)."""
    return hand_to_normalised_directions(dirs_n, eps)


def hand_to_normalised_distance(dist: torch.Tensor) -> torch.Tensor:
    """A length in metres (hand frame) -> normalised units (``dist / 0.2``), any shape."""
    return dist / NORMALISED_SCALE


def normalised_to_hand_distance(dist_n: torch.Tensor) -> torch.Tensor:
    """A length in normalised units -> metres (``dist_n * 0.2``), any shape."""
    return dist_n * NORMALISED_SCALE
