"""DDF to mesh by depth fusion: every orthographic query view of the DDF is a depth map
with a visibility map; the views are fused into one truncated signed distance volume
whose zero level set is the mesh.

Query views (:func:`view_grids`): ``views`` directions ``v`` (Fibonacci lattice); for
each, a ``size x size`` grid of parallel rays with direction ``-v`` over the square
``centre + [-half, half]^2`` of the plane through ``centre`` perpendicular to ``v``.
Each ray starts where its line enters the domain ball (lines that miss the ball are
not asked).  ``centre = 0, half = domain radius`` is the whole ball; a smaller square
around a first, coarse pass's hits spends the rays on the object (see
:mod:`ddfho.recon.reconstruct`).

Fusion (:func:`fuse_views`), on a voxel grid (voxel ``h``) over a box:

- View ``k`` gives, per ray, the probability ``p`` that it hits and the *height* ``Z``
  of its hit above the view's plane (``z = (x - centre) . v``, positive towards the
  viewer).  Both are interpolated bilinearly at each voxel's footprint (``Z`` weighted
  by ``p``, so a silhouette does not mix hit and miss depths).
- A voxel whose footprint and its neighbouring rays all have ``p`` below the hit
  threshold lies on rays that miss: **free** (value +1).  Where ``p`` is above it
  its signed height ``s = z - Z`` says: in front of the surface (``s > 0``: value
  ``min(s / T, 1)``), near behind it (``-T_b < s <= 0``: value ``s / T_b``), or
  **occluded** (``s <= -T_b``): the view says nothing about it, nor about a voxel next
  to a silhouette (a ray beside a hit may miss a part thinner than the rays' spacing).
- Views vote with weight ``w`` = the cosine between the view direction and the depth
  map's normal (grazing views are the least sure), at least ``min_weight``; free votes
  weigh 1.  The field is the weighted mean of the votes; a voxel no view sees (occluded
  in every view) is inside (-1).  Outside the views' squares and the domain ball a
  voxel is free.
- ``T`` (front truncation) is a few voxels; ``T_b`` (back band) is short, so that the
  two sides of a thin part (a knife blade) do not cancel: a part thinner than ``T_b``
  comes out about ``2 T_b`` thick instead of vanishing.

The field is smoothed lightly and its zero level set taken by
``skimage.measure.marching_cubes``; the grid is padded with free voxels, so the mesh
is closed.  Stray hits of one view are outvoted by the views that see through them;
a stray miss of one ray carves at most a thin tunnel, which the hygiene step
(:mod:`ddfho.recon.hygiene`) and the smoothing mostly close.

Where the views disagree more than that (a part some views hit and others see
through), the vote can carve away a part the DDF's point cloud holds; given that point
cloud, the points more than 8 mm (and two voxels) outside the fused solid are added back as a
thin slab around them (:func:`keep_uncovered_points`), so the mesh covers what its
points cover.

Limits: details smaller than about a voxel or than the rays' spacing are lost;
concavities no view looks into (a deep narrow cavity) are filled; where the model is
unsure, the vote follows the majority of views, not the photo.
"""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from ddfho.errors import DdfhoError

__all__ = ["ViewGrids", "view_grids", "fuse_views", "FusedField", "MIN_HITS", "keep_uncovered_points"]

#: Fewest visible hits the fusion accepts (fewer: the model saw no object).
MIN_HITS = 20


@dataclass
class ViewGrids:
    """Orthographic query views of the domain ball.

    dirs: (V, 3) unit ray direction of each view (``-v``); axes_a, axes_b: (V, 3) the
    image axes; centre: (3,) point the views look at; half: half side of each view's
    square (normalised units); size: rays per side; mask: (V, size, size) which grid
    rays enter the ball (the rays asked); origins, directions: (N, 3) those rays, in
    mask order (view, row, column); height0: (N,) height of each origin above its
    view's plane through ``centre``; radius: the domain ball's radius.
    """

    dirs: np.ndarray
    axes_a: np.ndarray
    axes_b: np.ndarray
    centre: np.ndarray
    half: float
    size: int
    mask: np.ndarray
    origins: np.ndarray
    directions: np.ndarray
    height0: np.ndarray
    radius: float

    @property
    def spacing(self) -> float:
        """Distance between neighbouring rays of a view (normalised units)."""
        return 2.0 * self.half / max(self.size - 1, 1)

    def maps(self, values: np.ndarray, fill: float = 0.0) -> np.ndarray:
        """(V, size, size) map of per-ray ``values`` (N,), ``fill`` where no ray was asked."""
        out = np.full(self.mask.shape, fill, dtype=np.float64)
        out[self.mask] = values
        return out


def view_grids(views: int, size: int, centre=(0.0, 0.0, 0.0), half: float | None = None,
               radius: float = 1.0, disc: bool = True) -> ViewGrids:
    """The query views (see the module docstring); ``half`` defaults to ``radius``.
    ``disc``: ask only the rays within ``half`` of the centre line (the silhouette of
    the ball of radius ``half`` around ``centre``), not the square's corners."""
    from ddfho.ddf.sampling import fibonacci_sphere

    views, size = int(views), int(size)
    if views < 1 or size < 2:
        raise DdfhoError(f"query views need at least 1 view and 2 rays per side, got {views} and {size}")
    c = np.asarray(centre, dtype=np.float64).reshape(3)
    half = float(radius if half is None else half)
    if not half > 0:
        raise DdfhoError(f"the views' half side must be positive, got {half}")
    v = fibonacci_sphere(views)
    helper = np.where(np.abs(v[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    a = np.cross(v, helper)
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    b = np.cross(v, a)
    g = np.linspace(-half, half, size)
    gu, gw = np.meshgrid(g, g, indexing="ij")  # (S, S)
    # points of each view's plane through c, then where the line along v meets the ball
    q = c + gu[None, ..., None] * a[:, None, None] + gw[None, ..., None] * b[:, None, None]  # (V, S, S, 3)
    qv = np.einsum("vijk,vk->vij", q, v)
    disc_ = qv**2 - (np.einsum("vijk,vijk->vij", q, q) - radius**2)
    mask = disc_ > 0
    if disc:
        mask &= gu**2 + gw**2 <= half**2 * (1.0 + 1e-9)
    lam = -qv + np.sqrt(np.maximum(disc_, 0.0))  # entry point q + lam v, lam >= 0 towards the viewer
    origins = (q + lam[..., None] * v[:, None, None])[mask]
    directions = np.broadcast_to(-v[:, None, None], q.shape)[mask]
    height0 = np.broadcast_to(lam, mask.shape)[mask]
    return ViewGrids(-v, a, b, c, half, size, mask, np.ascontiguousarray(origins),
                     np.ascontiguousarray(directions), np.ascontiguousarray(height0), float(radius))


@dataclass
class FusedField:
    """The fused signed field on a grid: ``values`` (X, Y, Z) float32, negative inside;
    voxel (i, j, k) is at ``origin + h * (i, j, k)``."""

    values: np.ndarray
    origin: np.ndarray
    h: float


def _weighted_depth_maps(grids: ViewGrids, vis: np.ndarray, dist: np.ndarray, threshold: float):
    """Per-view maps, (V, 5, S, S): visibility, visibility x hit height, visibility x
    vote weight (cosine of the depth map's normal to the view, from its gradient), the
    largest visibility of the 3 x 3 neighbourhood, and 1 where a ray was asked."""
    p = grids.maps(vis)
    height = grids.maps(grids.height0 - dist)
    hit = p > threshold
    # gradient of the height map where both neighbours hit (central, else one-sided, else 0)
    grad2 = np.zeros_like(p)
    step = grids.spacing
    for axis in (1, 2):
        fwd = np.zeros_like(p)
        bwd = np.zeros_like(p)
        ok_f = np.zeros_like(hit)
        ok_b = np.zeros_like(hit)
        sl_a = [slice(None)] * 3
        sl_b = [slice(None)] * 3
        sl_a[axis], sl_b[axis] = slice(0, -1), slice(1, None)
        diff = (height[tuple(sl_b)] - height[tuple(sl_a)]) / step
        both = hit[tuple(sl_a)] & hit[tuple(sl_b)]
        fwd[tuple(sl_a)], ok_f[tuple(sl_a)] = diff, both
        bwd[tuple(sl_b)], ok_b[tuple(sl_b)] = diff, both
        g = np.where(ok_f & ok_b, 0.5 * (fwd + bwd), np.where(ok_f, fwd, np.where(ok_b, bwd, 0.0)))
        grad2 += g * g
    cos = 1.0 / np.sqrt(1.0 + grad2)
    pm = np.where(grids.mask, p, 0.0)
    # a ray next to a hit may miss a part thinner than the rays' spacing: only rays whose
    # neighbourhood misses too carve free space
    near = ndimage.maximum_filter(pm, size=(1, 3, 3), mode="constant", cval=0.0)
    asked = grids.mask.astype(np.float64)
    return np.stack([pm, pm * np.where(hit, height, 0.0), pm * cos, near, asked], axis=1), hit


def _votes(grids: ViewGrids, maps, x: np.ndarray, h: float, threshold: float, front: float,
           back: float, min_weight: float, free_weight: float) -> np.ndarray:
    """The fused field at points ``x`` (M, 3), normalised frame (module docstring)."""
    import torch

    with _one_thread():
        return _votes_body(torch, grids, maps, x, h, threshold, front, back, min_weight, free_weight)


@contextmanager
def _one_thread():
    """torch on one thread: these element-wise passes are memory bound, and on a busy
    machine torch's thread pool made them 5x slower (measured, 2 cores at load 13)."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def _votes_body(torch, grids, maps, x, h, threshold, front, back, min_weight, free_weight) -> np.ndarray:

    rel = torch.from_numpy((x - grids.centre).astype(np.float32))
    u = rel @ torch.from_numpy(grids.axes_a.T.astype(np.float32))  # (M, V)
    w = rel @ torch.from_numpy(grids.axes_b.T.astype(np.float32))
    z = -(rel @ torch.from_numpy(grids.dirs.T.astype(np.float32)))
    # grid_sample coordinates in [-1, 1] over the square (align_corners: -1 = first ray)
    coords = torch.stack([w.T, u.T], dim=-1)[:, None] / grids.half  # (V, 1, M, 2): (column, row)
    sampled = torch.nn.functional.grid_sample(maps, coords, mode="bilinear", padding_mode="zeros",
                                              align_corners=True)[:, :, 0]  # (V, 5, M)
    p, ph, pc, near, asked = sampled.unbind(1)
    T, Tb = front * h, back * h
    seen = p >= threshold
    pz = p.clamp_min(1e-6)
    s = z.T - ph / pz
    free = (near < threshold) | (asked < 0.5) | (seen & (s > T))
    band = seen & ~free & (s > -Tb)
    weight = (pc / pz).clamp(min_weight, 1.0) * band
    free = free.float() * free_weight
    total = (free + weight).sum(0)
    # in front up to +1 at T, behind down to -1 at T_b: a view's "inside" counts as much
    # as another's "outside" (measured on val: CD 7.8 -> 6.8 against s / T both sides)
    value = torch.where(s > 0, s / T, s / Tb)
    num = (free + weight * value).sum(0)
    field = num / total.clamp_min(1e-12)
    field[total <= 0] = -1.0  # no view sees it: inside
    field = field.numpy()
    field[np.einsum("ij,ij->i", x, x) > grids.radius**2] = 1.0  # outside the domain ball
    return field


def fuse_views(grids: ViewGrids, vis, dist, lo, hi, h: float, threshold: float = 0.5,
               front: float = 3.0, back: float = 1.5, min_weight: float = 0.1,
               free_weight: float = 0.25) -> FusedField:
    """The fused field (module docstring) on the box ``[lo, hi]`` (normalised units),
    voxel ``h``, padded by two free voxels.

    vis, dist: (N,) visibility probability and hit distance of ``grids``' rays;
    threshold: visibility that counts as a hit; front, back: the truncation ``T`` and
    the back band ``T_b`` in voxels; min_weight: the least weight of a near-surface
    vote; free_weight: the weight of a free-space vote.

    Coarse to fine: the field is first computed on voxels of ``2 h``; only fine voxels
    whose coarse neighbourhood is not all deep inside (-1) or free (+1) are computed,
    the others take the coarse value (the level set lies only where votes disagree).
    """
    import torch

    vis = np.asarray(vis, dtype=np.float64).reshape(-1)
    dist = np.asarray(dist, dtype=np.float64).reshape(-1)
    if len(vis) != len(grids.origins) or len(dist) != len(vis):
        raise DdfhoError(f"fusion needs one visibility and one distance per query ray ({len(grids.origins)}), "
                         f"got {len(vis)} and {len(dist)}")
    lo = np.asarray(lo, dtype=np.float64) - 2 * h
    hi = np.asarray(hi, dtype=np.float64) + 2 * h
    dims = np.maximum(np.ceil((hi - lo) / h).astype(int) + 1, 4)
    dims += dims % 2  # even, so that the coarse grid (every other voxel) covers it
    if int(np.prod(dims)) > 320**3:
        raise DdfhoError(f"fusion grid {tuple(dims)} is too large; use a coarser voxel")
    maps, _ = _weighted_depth_maps(grids, vis, dist, threshold)
    maps = torch.from_numpy(maps.astype(np.float32))
    args = (h, threshold, front, back, min_weight, free_weight)

    def points(shape, step, offset=0.0):
        axes = [lo[i] + offset + step * np.arange(shape[i]) for i in range(3)]
        return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)

    cdims = dims // 2
    coarse = _votes(grids, maps, points(cdims, 2 * h, 0.5 * h), *args).reshape(tuple(cdims))
    # coarse voxel (i, j, k) sits between fine voxels 2i, 2i + 1 (its centre is at 2i + 1/2)
    sure = (np.abs(coarse) >= 0.999) & (np.sign(coarse) == np.sign(ndimage.minimum_filter(coarse, 3))) & \
        (np.sign(coarse) == np.sign(ndimage.maximum_filter(coarse, 3)))
    field = np.repeat(np.repeat(np.repeat(coarse, 2, 0), 2, 1), 2, 2)
    todo = ~np.repeat(np.repeat(np.repeat(sure, 2, 0), 2, 1), 2, 2)
    idx = np.nonzero(todo)
    if len(idx[0]):
        x = lo + h * np.stack(idx, -1)
        field[idx] = _votes(grids, maps, x, *args)
    field = field.astype(np.float32)
    # two free voxels of padding all round: the level set is closed
    field[[0, 1, -2, -1], :, :] = 1.0
    field[:, [0, 1, -2, -1], :] = 1.0
    field[:, :, [0, 1, -2, -1]] = 1.0
    return FusedField(field, lo, float(h))


def _with_neighbours(points: np.ndarray, radius: float, k: int) -> np.ndarray:
    """The points with at least ``k`` others within ``radius``."""
    from scipy.spatial import cKDTree

    if len(points) <= k:
        return points[:0]
    d, _ = cKDTree(points).query(points, k=k + 1, distance_upper_bound=radius, workers=-1)
    return points[np.isfinite(d[:, k])]


def keep_uncovered_points(values: np.ndarray, origin: np.ndarray, h: float, points: np.ndarray,
                          far: float = 2.0, radius: float = 1.0,
                          smooth_sigma: float = 0.75) -> tuple[np.ndarray, np.ndarray]:
    """``values`` (X, Y, Z), the fused field (negative inside, voxel ``h``, voxel (0, 0, 0)
    at ``origin``), with the ``points`` (M, 3) that lie more than ``far`` voxels outside
    its solid added back as a slab of half thickness ``radius`` voxels around them.

    Where the views disagree about a part (a bowl's wall, a flat phone seen edge-on),
    the votes of the views that see through it can carve it away although the DDF's
    point cloud holds it; the Chamfer distance is two-sided, so a part the mesh drops
    costs more than the points it comes from.  The slab value is ``(d - radius) / 3``
    (``d``: voxels to the nearest such point; the fused field's scale, 1 = 3 voxels),
    smoothed like the field and joined by ``min`` (a union of solids).  Points inside
    the solid or near its surface change nothing.  Returns (the field, a bool mask of
    the added points' voxels), so that the hygiene keeps a part the points hold even
    when it is small and apart from the rest.
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    dims = np.array(values.shape)
    idx = np.round((points - origin) / h).astype(int)
    # the padding (two voxels all round) stays free, so the level set stays closed
    ok = np.all((idx >= 2) & (idx <= dims - 3), axis=1)
    idx = idx[ok]
    inside = values < 0
    none = np.zeros(values.shape, dtype=bool)
    if not len(idx):
        return values, none
    if inside.any():
        d_out = ndimage.distance_transform_edt(~inside)  # voxels to the solid
        idx = idx[d_out[tuple(idx.T)] > far]
        if not len(idx):
            return values, none
    mark = np.ones(values.shape, dtype=bool)
    mark[tuple(idx.T)] = False
    slab = np.clip((ndimage.distance_transform_edt(mark) - radius) / 3.0, -1.0, 1.0)
    if smooth_sigma > 0:
        slab = ndimage.gaussian_filter(slab, float(smooth_sigma))
    return np.minimum(values, slab.astype(values.dtype)), ~mark


#: Gaussian smoothing of the fused field, voxels. 1.5 against the earlier 0.75, on 32 val samples
#: at draft (docs/BENCHMARKS.md, "Smoothing the fused field"): mesh F@5mm 0.368 -> 0.392 and normals
#: 74.5 -> 61.8 deg off for a near-miss-trained model, 0.357 -> 0.363 and 55.0 -> 42.9 deg for the
#: first default model (its CD 5.64 -> 6.29).
FUSION_SMOOTH_SIGMA = 1.5


def mesh_from_views(grids: ViewGrids, vis, dist, resolution: int = 96, threshold: float = 0.5,
                    smooth_sigma: float = FUSION_SMOOTH_SIGMA, hand=None, max_faces: int | None = None,
                    min_component_fraction: float = 0.1, points=None, cover: float = 2.0,
                    cover_min: float = 0.04, slab: float = 0.6, **fusion):
    """Closed, outward-wound mesh of the DDF asked on ``grids`` (normalised frame).

    vis, dist: (N,) visibility probability and distance of each query ray;
    resolution: voxels along the longest side of the hits' box; threshold: the
    visibility of a hit; smooth_sigma: Gaussian smoothing of the fused field (voxels);
    hand: optional (vertices (V, 3), faces (F, 3)) of the hand in the same frame: the
    object is cut back to the hand's skin where it enters it; max_faces: decimate to at
    most this many faces; points: optional (M, 3) the DDF's point cloud (same frame):
    those more than ``cover`` voxels and ``cover_min`` (normalised units; 0.04 = 8 mm in
    the hand's normalised frame) outside the fused solid are kept as a slab of half
    thickness ``slab`` ray spacings (at least a voxel) (:func:`keep_uncovered_points`).
    Returns :class:`ddfho.recon.meshing.SurfaceMesh`.  Raises
    DdfhoError when fewer than :data:`MIN_HITS` rays hit.
    """
    from ddfho.recon.hygiene import carve_hand, clean_solid, level_set_mesh
    from ddfho.recon.meshing import SurfaceMesh

    vis = np.asarray(vis, dtype=np.float64).reshape(-1)
    dist = np.asarray(dist, dtype=np.float64).reshape(-1)
    if len(vis) != len(grids.origins) or len(dist) != len(vis):
        raise DdfhoError(f"fusion needs one visibility and one distance per query ray ({len(grids.origins)}), "
                         f"got {len(vis)} and {len(dist)}")
    hit = vis > threshold
    n_hit = int(hit.sum())
    if n_hit < MIN_HITS:
        raise DdfhoError(f"the model found no object surface: {n_hit} of {len(vis)} rays hit (need at least "
                         f"{MIN_HITS}); check the hand pose and the camera K, or use another checkpoint")
    pts = grids.origins[hit] + dist[hit, None] * grids.directions[hit]
    # the box of the hits that have neighbours (a stray hit must not blow it up)
    core = _with_neighbours(pts, 4.0 * grids.spacing, 4)
    box = core if len(core) >= MIN_HITS else pts
    lo, hi = box.min(axis=0), box.max(axis=0)
    extent = float((hi - lo).max())
    if not extent > 0:
        raise DdfhoError("the model's hits all coincide: no object surface to mesh; check the inputs")
    h = extent / int(resolution)
    field = fuse_views(grids, vis, dist, lo - 3 * h, hi + 3 * h, h, threshold=threshold, **fusion)
    values = field.values
    if smooth_sigma > 0:
        values = ndimage.gaussian_filter(values, float(smooth_sigma))
    kept = None
    if points is not None and cover is not None:
        values, kept = keep_uncovered_points(values, field.origin, h, points, far=max(cover, cover_min / h),
                                       radius=max(1.0, slab * grids.spacing / h))  # its own, lighter smoothing:
        # the field's would melt a slab one or two voxels thick (a knife blade, a fin)
    if hand is not None:
        values = carve_hand(values, field.origin, h, np.asarray(hand[0]), np.asarray(hand[1]), truncation=3.0 * h)
    values = clean_solid(values, min_component_fraction, keep=kept)
    if not values.min() < 0:
        raise DdfhoError("the fused DDF has no inside; the model's hits do not agree on an object")
    return SurfaceMesh(*level_set_mesh(values, field.origin, h, max_faces))
