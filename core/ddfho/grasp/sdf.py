"""Signed distance to an object, for grasp search (fast, on a grid) and for the
reported grasp figures (accurate, from dense surface samples).

Sign convention: negative inside the object, metres.
"""

from __future__ import annotations

import numpy as np
import torch
import trimesh
from scipy.spatial import cKDTree


class ObjectSDF:
    """Signed distance field of a closed mesh.

    ``grid`` queries interpolate a precomputed grid (differentiable, torch, about
    0.5 mm error near the surface at the default resolution); ``exact`` queries use a
    KD-tree over dense surface samples and Embree containment (about 0.2 mm error).

    Args:
        mesh: a watertight mesh, metres.
        margin: how far (m) the grid reaches beyond the mesh's bounding box; queries
            outside the grid are clamped to its border (they are far from the object).
        max_cells: grid points along the longest side.
        surface_samples: points sampled on the surface for distances.
        seed: surface sampling seed (the field is deterministic for a given mesh).
    """

    def __init__(self, mesh: trimesh.Trimesh, margin: float = 0.05, max_cells: int = 72,
                 surface_samples: int = 60000, seed: int = 0):
        self.mesh = mesh
        points, faces = trimesh.sample.sample_surface(mesh, surface_samples, seed=seed)
        self._tree = cKDTree(points)
        self._sample_faces = faces
        lo = mesh.bounds[0] - margin
        hi = mesh.bounds[1] + margin
        self.spacing = float((hi - lo).max() / (max_cells - 1))
        shape = np.ceil((hi - lo) / self.spacing).astype(int) + 1
        axes = [lo[i] + self.spacing * np.arange(shape[i]) for i in range(3)]
        grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
        values = self.exact(grid).reshape(shape)
        self.lo = lo
        self.size = self.spacing * (shape - 1)
        # grid_sample wants (N, C, D, H, W) with x indexing W: store as (z, y, x)
        self._grid = torch.as_tensor(values.transpose(2, 1, 0).copy(), dtype=torch.float32)[None, None]

    def exact(self, points: np.ndarray, candidates: int = 8, refine_within: float = 0.015,
              truncate: float = 0.04) -> np.ndarray:
        """Truncated signed distance (N,) of points (N, 3), metres, negative inside.

        Within ``refine_within`` of the surface the distance is exact to the triangles
        of the ``candidates`` nearest surface samples (which hold the nearest triangle
        in practice); farther away it is the distance to the nearest sample, and
        beyond ``truncate`` it is clamped to ``truncate`` (the grasp search only needs
        the field near the surface, and far queries are what make a KD-tree slow).
        """
        points = np.asarray(points, dtype=np.float64)
        dist, _ = self._tree.query(points, workers=-1, distance_upper_bound=truncate)
        dist = np.minimum(dist, truncate)
        near = np.nonzero(dist < refine_within)[0]
        if len(near):
            q = points[near]
            _, idx = self._tree.query(q, k=candidates, workers=-1)
            tris = self.mesh.triangles[self._sample_faces[idx.reshape(-1)]]
            rep = np.repeat(q, candidates, axis=0)
            closest = trimesh.triangles.closest_point(tris, rep)
            dist[near] = np.linalg.norm(closest - rep, axis=1).reshape(-1, candidates).min(1)
        inside = self.mesh.ray.contains_points(points)
        return np.where(inside, -dist, dist)

    def grid(self, points: torch.Tensor) -> torch.Tensor:
        """Interpolated signed distance (...,) of points (..., 3), float32, differentiable."""
        lo = torch.as_tensor(self.lo, dtype=points.dtype, device=points.device)
        size = torch.as_tensor(self.size, dtype=points.dtype, device=points.device)
        g = (2.0 * (points - lo) / size - 1.0).reshape(1, 1, 1, -1, 3)
        grid = self._grid.to(points.device, points.dtype)
        out = torch.nn.functional.grid_sample(grid, g, mode="bilinear", padding_mode="border", align_corners=True)
        return out.reshape(points.shape[:-1])
