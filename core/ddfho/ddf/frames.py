"""Object meshes into the hand's normalised frame, and unit conversions (numpy).

Thin numpy wrappers over :mod:`ddfho.geometry.frames` (the one place the normalised
frame is defined): ``x_n = (x_h - c) / 0.2`` with ``c = index MCP + (0, -0.08, 0)`` m.
"""

from __future__ import annotations

import numpy as np
import torch
import trimesh

from ddfho.errors import DdfhoError
from ddfho.geometry.frames import (
    NORMALISED_SCALE,
    hand_to_normalised,
    hand_to_normalised_distance,
    normalised_center,
    normalised_to_hand_distance,
)


def _vec3(x, name: str) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if a.shape != (3,):
        raise DdfhoError(f"{name} has shape {a.shape}, expected (3,)")
    if not np.isfinite(a).all():
        raise DdfhoError(f"{name} contains NaN or inf")
    return a


def hand_to_normalised_matrix(index_mcp_hand) -> np.ndarray:
    """4x4 float64 ``T`` with ``x_n = T [x_h; 1]``: scale ``1/0.2`` about ``c``.

    Args:
        index_mcp_hand: (3,) MANO joint 1 (index MCP), hand frame, metres.
    """
    mcp = _vec3(index_mcp_hand, "index_mcp_hand")
    c = normalised_center(torch.from_numpy(mcp)).numpy()
    T = np.eye(4)
    T[:3, :3] /= NORMALISED_SCALE
    T[:3, 3] = -c / NORMALISED_SCALE
    return T


def object_to_normalised(vertices_hand, faces=None, index_mcp_hand=None) -> tuple[trimesh.Trimesh, np.ndarray]:
    """Map an object mesh from the hand frame (metres) into the normalised frame.

    Args:
        vertices_hand: (V, 3) object vertices in the hand frame, metres, or a
            :class:`trimesh.Trimesh` in the hand frame (then ``faces`` is None).
        faces: (F, 3) integer triangles.
        index_mcp_hand: (3,) MANO joint 1 (index MCP), hand frame, metres.

    Returns:
        ``(mesh_n, T)``: the mesh in the normalised frame (vertex order kept,
        ``process=False``) and the 4x4 hand->normalised transform. For an object
        given in its own frame with pose ``T_obj_to_hand``, ``T @ T_obj_to_hand`` is
        the object->normalised transform :func:`ddfho.ddf.symmetry.plane_in_frame` needs.
    """
    if isinstance(vertices_hand, trimesh.Trimesh):
        if faces is not None:
            raise DdfhoError("pass either a trimesh (faces=None) or vertices and faces, not both")
        faces = vertices_hand.faces
        vertices_hand = vertices_hand.vertices
    if index_mcp_hand is None:
        raise DdfhoError("index_mcp_hand is required: the normalised frame is centred on the hand's index MCP")
    v = np.asarray(vertices_hand, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 3 or len(v) == 0:
        raise DdfhoError(f"object vertices have shape {v.shape}, expected (V, 3) with V > 0")
    if not np.isfinite(v).all():
        raise DdfhoError("object vertices contain NaN or inf")
    if faces is None:
        raise DdfhoError("faces are required with a vertex array")
    f = np.asarray(faces)
    if f.ndim != 2 or f.shape[1] != 3 or len(f) == 0 or not np.issubdtype(f.dtype, np.integer):
        raise DdfhoError(f"faces have shape {f.shape} and dtype {f.dtype}, expected (F, 3) integers with F > 0")
    if f.min() < 0 or f.max() >= len(v):
        raise DdfhoError(f"faces index vertices outside 0..{len(v) - 1}")
    mcp = _vec3(index_mcp_hand, "index_mcp_hand")
    c = normalised_center(torch.from_numpy(mcp))
    vn = hand_to_normalised(torch.from_numpy(v), c).numpy()
    return trimesh.Trimesh(vn, f, process=False), hand_to_normalised_matrix(mcp)


def distances_to_metres(dist_n) -> np.ndarray:
    """Normalised-frame distances -> metres (``x 0.2``), float64 array, any shape."""
    return np.asarray(normalised_to_hand_distance(np.asarray(dist_n, dtype=np.float64)))


def distances_to_normalised(dist_m) -> np.ndarray:
    """Metres -> normalised-frame distances (``/ 0.2``), float64 array, any shape."""
    return np.asarray(hand_to_normalised_distance(np.asarray(dist_m, dtype=np.float64)))
