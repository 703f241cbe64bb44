"""Smoothness of a reconstructed surface: how far its normals turn from the true ones.

``normal_angle``: sample points on the predicted mesh (area-uniform), take each
sample's face normal and the true surface's face normal at the true surface point
nearest to it (a KD-tree on dense samples of the true surface), and average the angle
between them in degrees (0 = the same orientation everywhere, 90 = unrelated; lower is
better).  Both meshes must be wound outwards.  A lumpy surface scores high even where
it lies close to the truth, which the distance metrics (CD, F-score) do not see.
"""

from __future__ import annotations

import numpy as np

from ddfho.errors import DdfhoError

__all__ = ["normal_angle"]


def _oriented_samples(vertices, faces, n: int, seed: int):
    import trimesh

    mesh = trimesh.Trimesh(np.asarray(vertices, dtype=np.float64), np.asarray(faces, dtype=np.int64), process=False)
    if len(mesh.faces) == 0 or not mesh.area > 0:
        raise DdfhoError("cannot measure normals on a mesh with no surface area; check the mesh has faces")
    pts, tri = trimesh.sample.sample_surface(mesh, int(n), seed=seed)
    return np.asarray(pts), np.asarray(mesh.face_normals)[tri]


def normal_angle(pred_vertices, pred_faces, gt_vertices, gt_faces, n: int = 12000, seed: int = 0,
                 n_gt: int = 50000) -> float:
    """Mean angle (degrees) between the predicted mesh's normals and the true surface's
    normals at the nearest true points (module docstring)."""
    from scipy.spatial import cKDTree

    p, pn = _oriented_samples(pred_vertices, pred_faces, n, seed)
    g, gn = _oriented_samples(gt_vertices, gt_faces, n_gt, seed + 1)
    _, nearest = cKDTree(g).query(p, k=1, workers=-1)
    cos = np.clip(np.einsum("ij,ij->i", pn, gn[nearest]), -1.0, 1.0)
    return float(np.degrees(np.arccos(cos)).mean())
