"""Mesh quality checks for posed hands: watertightness and self-intersection."""

from __future__ import annotations

import numpy as np


def self_intersection_fraction(verts: np.ndarray, faces: np.ndarray, offset: float = 0.0015) -> float:
    """Share of vertices buried inside another part of the same closed mesh.

    Each vertex is pushed ``offset`` metres outward along its normal and tested for
    containment by ray parity (Embree).  On a mesh without self-intersection no
    pushed vertex is inside; where a finger passes through the palm, the vertices of
    the buried part are.  Shallow creases (penetration below ``offset``) are ignored.

    Args:
        verts: (V, 3) metres; faces: (F, 3) of a watertight mesh.
    Returns:
        fraction in [0, 1].
    """
    import trimesh

    mesh = trimesh.Trimesh(np.asarray(verts, dtype=np.float64), np.asarray(faces), process=False)
    probes = mesh.vertices + offset * mesh.vertex_normals
    inside = mesh.ray.contains_points(probes)
    return float(np.mean(inside))
