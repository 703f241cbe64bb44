"""Last step of every procedural object: canonical placement, exact size, checks."""

from __future__ import annotations

import numpy as np


def finish(mesh, size: float) -> tuple[np.ndarray, np.ndarray]:
    """Centre the bounding box at the origin and scale the largest extent to ``size`` metres.

    Args:
        mesh: closed trimesh built by a category module (any orientation of winding).
        size: target largest bounding-box extent, metres.
    Returns:
        vertices (V, 3) float64 metres, faces (F, 3) int64 with outward winding.
    Raises:
        RuntimeError: the construction produced an open or inside-out mesh (a bug).
    """
    if mesh.volume < 0:
        mesh.invert()
    v = np.asarray(mesh.vertices, dtype=np.float64)
    lo, hi = v.min(axis=0), v.max(axis=0)
    v = (v - 0.5 * (lo + hi)) * (size / float((hi - lo).max()))
    mesh.vertices = v
    if not (mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0):
        raise RuntimeError("internal error: a procedural object came out open or inside out")
    return np.ascontiguousarray(mesh.vertices, dtype=np.float64), np.ascontiguousarray(mesh.faces, dtype=np.int64)
