"""Turn the visible hits of a DDF into a closed triangle mesh.

Method (:func:`mesh_from_points`), all on a regular voxel grid over the points'
bounding box plus a margin, voxel size ``h = longest side / resolution``:

1. **Voxelise**: mark every voxel that holds a point.
2. **Dilate** by ``close_radius`` (a Euclidean ball, via a distance transform) so the
   marked voxels of neighbouring points join into one shell without gaps.
3. **Fill** the interior: every background region that cannot reach the border of the
   grid (6-connected; the same rule as ``scipy.ndimage.binary_fill_holes``) becomes
   inside.  ``fill="slices"`` additionally fills every closed cross-section of the
   axis-aligned slices (see *Limits*).
4. **Erode** back by the same radius (so 2-4 together are a morphological closing).
5. Keep the **largest connected component(s)**: those with at least
   ``min_component_fraction`` of the largest one's voxels.
6. **Gaussian-smooth** the occupancy (``smooth_sigma`` voxels) and run
   ``skimage.measure.marching_cubes`` at level 0.5.  The grid is padded with empty
   voxels, so the surface is always closed (watertight).
7. Optionally (``refine=True``, the default) move each vertex along its normal onto
   the mean of its nearest input points (at most ``1.5 h``), which removes the
   half-voxel outward bias of the level set.

Vertices come back in the units and frame of the input points; faces are wound so
normals point outwards.

Limits:
- Details thinner than about two voxels survive only as thin sheets, and gaps between
  points wider than ``2 * close_radius`` are not bridged.
- A hole through the object (a mug handle, a ring) is kept when it is wider than
  about ``2 * close_radius``; narrower holes are closed.
- A **partial** point cloud (a side of the object never hit by a ray, with an
  opening wider than ``2 * close_radius``) cannot be filled by step 3, and the erosion
  would remove the open shell; those parts of the dilated shell are kept instead.  The
  result is still a closed mesh, but a closed sheet about ``2 * close_radius`` thick
  that wraps the visible points, with nothing behind it.  ``fill="slices"`` closes such
  open sides with the flat caps of the slice fills (a visible hemisphere becomes a
  half ball) at the price of also filling concavities whose cross-sections close
  (a bowl's cavity, a ring's hole along the slicing axis): use it only for shapes
  known to be solid.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from ddfho.errors import DdfhoError

__all__ = ["SurfaceMesh", "mesh_from_points", "points_from_ddf", "MIN_POINTS"]

#: Fewest surface points :func:`mesh_from_points` accepts.
MIN_POINTS = 20


class SurfaceMesh(NamedTuple):
    """A triangle mesh: ``vertices`` (V, 3) float64, ``faces`` (F, 3) int64 (outward
    winding), ``normals`` (V, 3) unit outward vertex normals."""

    vertices: np.ndarray
    faces: np.ndarray
    normals: np.ndarray


def remove_outliers(points: np.ndarray, radius: float, min_neighbours: int = 8) -> np.ndarray:
    """Drop isolated points: keep those with at least ``min_neighbours`` others within
    ``radius`` (same units as the points).  Stray hits of rays that should have missed
    are isolated; the object's surface is dense."""
    points = np.asarray(points, dtype=np.float64)
    return points[not_isolated(points, radius, min_neighbours)]


def not_isolated(points: np.ndarray, radius: float, min_neighbours: int = 8) -> np.ndarray:
    """(N,) bool: which ``points`` (N, 3) have more than ``min_neighbours`` others
    within ``radius`` (what :func:`remove_outliers` keeps)."""
    from scipy.spatial import cKDTree

    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(points) == 0:
        return np.zeros(0, dtype=bool)
    counts = cKDTree(points).query_ball_point(points, radius, return_length=True)
    return counts > min_neighbours


def points_from_ddf(origins, dirs, vis_prob, dist, threshold: float = 0.5):
    """Surface points ``P + D * theta`` of the rays whose visibility exceeds ``threshold``.

    ``origins`` and ``dirs`` are (..., 3), ``vis_prob`` and ``dist`` (...) or (..., 1);
    ``dirs`` are assumed unit length (``D`` is a distance along the ray).  Returns (N, 3)
    points, a torch tensor for torch input (differentiable in ``dist``), otherwise a
    float64 numpy array.
    """
    is_torch = any(hasattr(x, "detach") for x in (origins, dirs, vis_prob, dist))
    if is_torch:
        import torch

        def conv(x):
            return x if torch.is_tensor(x) else torch.as_tensor(np.asarray(x))

        o, d, v, t = (conv(x) for x in (origins, dirs, vis_prob, dist))
    else:
        o, d, v, t = (np.asarray(x, dtype=np.float64) for x in (origins, dirs, vis_prob, dist))
    if o.shape[-1:] != (3,) or tuple(d.shape) != tuple(o.shape):
        raise DdfhoError(
            f"points_from_ddf needs origins and dirs of the same shape (..., 3), got {tuple(o.shape)} and {tuple(d.shape)}"
        )
    lead = tuple(o.shape[:-1])
    n = int(np.prod(lead)) if lead else 1

    def flat(x, name):
        shape = tuple(x.shape)
        if shape == lead + (1,):
            shape = lead
        if shape != lead:
            raise DdfhoError(f"points_from_ddf: {name} must have shape {lead} or {lead + (1,)}, got {tuple(x.shape)}")
        return x.reshape(n)

    v = flat(v, "vis_prob")
    t = flat(t, "dist")
    o = o.reshape(n, 3)
    d = d.reshape(n, 3)
    keep = v > threshold
    return o[keep] + t[keep][:, None] * d[keep]


def _fill_interior(solid: np.ndarray) -> np.ndarray:
    """``solid`` plus every background region that does not touch the grid border
    (6-connected background, like ``binary_fill_holes`` but with one labelling pass)."""
    from ddfho.recon.hygiene import enclosed

    return solid | enclosed(~solid)


def _fill_slices(solid: np.ndarray) -> np.ndarray:
    """Union of the 2-D hole fills of every axis-aligned slice."""
    out = solid.copy()
    for axis in range(3):
        moved = np.moveaxis(solid, axis, 0)
        filled = np.stack([ndimage.binary_fill_holes(s) for s in moved])
        out |= np.moveaxis(filled, 0, axis)
    return out


def mesh_from_points(
    points,
    resolution: int = 96,
    close_radius: float | None = None,
    smooth_sigma: float = 1.0,
    fill: str = "volume",
    min_component_fraction: float = 0.1,
    refine: bool = True,
) -> SurfaceMesh:
    """Closed triangle mesh around a cloud of surface points (see the module docstring).

    points: (N, 3) surface points (any units, e.g. metres or the normalised frame).
    resolution: voxels along the longest side of the points' bounding box.
    close_radius: dilation / erosion radius in the points' units; ``None`` picks
        ``max(2 voxels, 1 voxel + the 95th percentile of the distance from a point to
        its 8th nearest neighbour)``, which bridges the gaps of a uniform sampling.
    smooth_sigma: Gaussian smoothing of the occupancy, in voxels (0 = none).
    fill: ``"volume"`` (3-D fill of enclosed space, keeps holes) or ``"slices"``
        (also fills closed 2-D cross-sections: closes open sides of partial clouds).
    min_component_fraction: keep components with at least this share of the
        largest component's voxels.
    refine: snap vertices along their normals onto the nearest input points.
    """
    if hasattr(points, "detach"):
        points = points.detach().cpu().numpy()
    p = np.asarray(points, dtype=np.float64)
    if p.size == 0:
        p = p.reshape(0, 3)
    if p.ndim != 2 or p.shape[1] != 3:
        raise DdfhoError(f"mesh_from_points needs (N, 3) surface points, got shape {tuple(p.shape)}")
    p = p[np.isfinite(p).all(axis=1)]
    if len(p) < MIN_POINTS:
        raise DdfhoError(
            f"cannot build a mesh from too few surface points ({len(p)}); the model saw no object "
            f"(need at least {MIN_POINTS} rays with visibility above the threshold)"
        )
    if fill not in ("volume", "slices"):
        raise DdfhoError(f"unknown fill '{fill}'; use 'volume' or 'slices'")
    resolution = int(resolution)
    if resolution < 8:
        raise DdfhoError(f"meshing resolution must be at least 8 voxels, got {resolution}")

    lo, hi = p.min(axis=0), p.max(axis=0)
    extent = float((hi - lo).max())
    if not extent > 0:
        raise DdfhoError("cannot build a mesh: all surface points coincide; the model saw no object")
    h = extent / resolution
    tree = cKDTree(p)
    if close_radius is None:
        # The widest gap in the sampling is about the 95th percentile of the distance
        # to the 8th neighbour; add a voxel for the quantisation.
        k = min(9, len(p))
        nn, _ = tree.query(p, k=k, workers=-1)
        gap = float(np.percentile(nn[:, k - 1], 95))
        close_radius = max(2.0 * h, gap + h)
    close_radius = float(close_radius)
    if not close_radius > 0:
        raise DdfhoError(f"close_radius must be positive, got {close_radius}")
    r_vox = close_radius / h
    pad = int(np.ceil(r_vox + 3.0 * smooth_sigma)) + 2
    origin = lo - pad * h
    dims = np.ceil((hi - lo) / h).astype(int) + 1 + 2 * pad
    if int(np.prod(dims)) > 400**3:
        raise DdfhoError(
            f"meshing grid {tuple(dims)} is too large (close_radius {close_radius:g} is {r_vox:.0f} voxels); "
            "lower resolution or close_radius"
        )

    idx = np.clip(np.rint((p - origin) / h).astype(int), 0, dims - 1)
    occ = np.zeros(tuple(dims), dtype=bool)
    occ[idx[:, 0], idx[:, 1], idx[:, 2]] = True

    # Closing: dilate (distance to the nearest marked voxel <= r), fill, erode.
    dilated = ndimage.distance_transform_edt(~occ) <= r_vox
    filled = _fill_interior(dilated) if fill == "volume" else _fill_interior(_fill_slices(dilated))
    depth = ndimage.distance_transform_edt(filled)
    solid = depth > r_vox
    # Where the shell was open (nothing to fill) the erosion removes it, up to thin
    # fragments: parts of the dilated shell far from any thick eroded core are kept as
    # they are, a sheet about 2 * close_radius thick.
    core = depth > r_vox + 2.0
    if core.any():
        d_core = ndimage.distance_transform_edt(~core)
        solid &= d_core <= 3.0
        open_part = dilated & (d_core > r_vox + 3.0)
    else:
        solid[:] = False
        open_part = dilated
    solid |= open_part | occ  # never lose a voxel that holds a point (thin parts)

    labels, n = ndimage.label(solid, structure=np.ones((3, 3, 3)))
    if n == 0:
        raise DdfhoError("meshing found no solid; the surface points are too sparse for close_radius")
    if n > 1:
        sizes = np.bincount(labels.ravel())[1:]
        keep = np.zeros(n + 1, dtype=bool)
        keep[1:] = sizes >= min_component_fraction * sizes.max()
        solid = keep[labels]

    field = solid.astype(np.float32)
    if smooth_sigma > 0:
        field = ndimage.gaussian_filter(field, sigma=float(smooth_sigma))
    if field.max() <= 0.5:
        # Everything thinner than the smoothing: mesh the unsmoothed occupancy.
        field = solid.astype(np.float32)

    from skimage.measure import marching_cubes

    verts, faces, normals, _ = marching_cubes(field, level=0.5, spacing=(h, h, h), gradient_direction="descent", allow_degenerate=False)
    verts = verts.astype(np.float64) + origin
    faces = faces.astype(np.int64)
    normals = normals.astype(np.float64)

    # Outward winding: the signed volume of a closed outward mesh is positive.
    a, b, c = verts[faces[:, 0]], verts[faces[:, 1]], verts[faces[:, 2]]
    if np.einsum("ij,ij->i", a, np.cross(b, c)).sum() < 0:
        faces = faces[:, ::-1].copy()

    if refine:
        verts = _snap_to_points(verts, normals, p, tree, h)
    return SurfaceMesh(verts, faces, normals)


def _snap_to_points(verts, normals, points, tree, h, k: int = 8, max_move: float = 1.5):
    """Move each vertex along its normal by the mean signed offset of its ``k`` nearest
    input points (those within ``2 h``), clamped to ``max_move * h``."""
    n = normals / np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
    k = min(k, len(points))
    dist, nb = tree.query(verts, k=k, workers=-1, distance_upper_bound=2.0 * h)
    if k == 1:
        dist, nb = dist[:, None], nb[:, None]
    ok = np.isfinite(dist)
    nb = np.where(ok, nb, 0)
    offs = np.einsum("vkj,vj->vk", points[nb] - verts[:, None, :], n)
    cnt = ok.sum(axis=1)
    mean = np.where(cnt > 0, (offs * ok).sum(axis=1) / np.maximum(cnt, 1), 0.0)
    mean = np.clip(mean, -max_move * h, max_move * h)
    return verts + mean[:, None] * n
