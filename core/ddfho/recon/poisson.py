"""DDF to mesh by Poisson surface reconstruction of the query views' oriented hits.

Every query view (:mod:`ddfho.recon.fusion`) is a depth map: its hits lie on the
height field ``z = H(u, w)`` over the view's plane (``z`` towards the viewer ``v``,
``u, w`` along the image axes ``a, b``).  The surface element of one ray of that map
has the outward normal ``n ~ v - H_u a - H_w b`` and covers ``s^2 / cos`` of surface
(``s``: the rays' spacing, ``cos = n . v``), so its orientation is free: it faces the
viewer that saw it.

The views overlap: a surface element with normal ``n`` is seen by every view with
``n . v_k > 0``, each with ``cos_k / s^2`` rays per unit area.  Each ray therefore
carries the area vector ``s^2 n / c(n)``, ``c(n) = sum_k max(n . v_k, 0)``, which makes
the views' sum the surface's own area vector.  Views that cannot see the element (their
depth map holds a surface well in front of it there: the inside of a bowl from below)
are left out of ``c``.

The oriented elements are splatted (trilinearly) onto a voxel grid as a vector field
``V``; the indicator ``chi`` of the solid (1 inside) falls across the outward
elements, ``grad(chi) ~ -V``, so it solves ``Laplace(chi) = -div(V)`` (Kazhdan, Bolitho
and Hoppe 2006), here by FFT on the grid (a Gaussian of
``smooth_sigma`` voxels smooths it).  The periodic solution differs from the
indicator by a constant only, so a margin of a few voxels suffices.  Kazhdan et al. take
the level set at the mean of ``chi`` over the hits; a part about as thin as the
smoothing (a knife's blade) peaks lower than that, so here the level is local: the
mean of ``chi`` over the hits within about :data:`LOCAL_ISO_SIGMA` voxels (the global
mean where there are none).  Marching cubes takes it on the signed field
``iso - chi`` (scaled so that 1 is about three voxels), after the hygiene shared with
the other meshings (:mod:`ddfho.recon.hygiene`); an inside part that holds at least
1 % of the hits stays whatever its volume (a thin part the smoothing cut off).

A part about as thin as the DDF's distance error (a knife's blade, a phone) can come
back with its sides crossed: a view's hits land beyond the opposite view's, on the far
side, each still facing its own viewer, so the two sides enclose the part inside out,
the indicator cancels there and its level sinks to the background's (the mesh balloons
around the part).  A hit with opposite-facing hits near it (within
:data:`CROSSED_RADIUS` ray spacings) most of which lie on its outer side is turned
round (:func:`resolve_crossed`): the two sides then bound the solid between them,
whichever viewer each came from.

Unlike the depth fusion it never carves a part that some views see through: only
hits count, misses say nothing, which suits a model whose visibility is right where
it says "hit" more often than where it says "miss".  Stray hits far from the rest
make small indicator bumps below the iso-value or small parts the hygiene drops.

Limits: a side that no view hits is closed smoothly (a dome, not a copy of the other
side); parts thinner than about a voxel blur into the level set; sharp edges are
rounded by the smoothing.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from ddfho.errors import DdfhoError
from ddfho.recon.fusion import MIN_HITS, ViewGrids

__all__ = ["oriented_hits", "resolve_crossed", "indicator_field", "mesh_by_poisson", "POISSON_SMOOTH_SIGMA",
           "CROSSED_RADIUS"]

#: Gaussian smoothing of the indicator, voxels.
POISSON_SMOOTH_SIGMA = 1.0

#: Reach of the local iso-level (Gaussian, voxels).  3 against one global level, on 48
#: val samples at draft (docs/BENCHMARKS.md, "Meshing: Poisson"): mesh F@5mm 0.412 ->
#: 0.420, normals 41 -> 49 deg off; the true DDF of the knife example meshes to F@5mm
#: 0.59 -> 0.95 at draft (its blade is about two voxels thick).
LOCAL_ISO_SIGMA = 3.0

#: Reach of the crossed-sides test (ray spacings of the query views).  On the overfit
#: check's 8 samples (tests/train/test_overfit.py) a model whose thin parts came back
#: crossed meshed to F@10mm 0.788 without it and 0.910 with it; the same 8 from a model
#: without crossings 0.957 -> 0.964 (docs/BENCHMARKS.md, "Crossed thin parts").
CROSSED_RADIUS = 2.0

#: Opposite-facing hits a hit needs within :data:`CROSSED_RADIUS` before it can be
#: turned round (fewer: an edge or a stray hit, not a thin part's other side).
CROSSED_MIN_OPPOSITE = 3

#: Largest slope of a depth map that a normal is taken from (a grazing ray's gradient
#: across a silhouette is not a surface's).
MAX_SLOPE = 10.0


def oriented_hits(grids: ViewGrids, vis, dist, threshold: float):
    """The hits of the query views and their area vectors.

    vis, dist: (N,) visibility probability and hit distance of ``grids``' rays;
    threshold: the visibility of a hit.  Returns (points (H, 3), area vectors (H, 3),
    ray index (H,) into ``grids.origins``); units: the normalised frame (area vectors
    in units²), each divided by its normal's view coverage ``c(n)`` (module docstring).
    """
    vis = np.asarray(vis, dtype=np.float64).reshape(-1)
    dist = np.asarray(dist, dtype=np.float64).reshape(-1)
    hit_ray = vis > threshold
    hit = grids.maps(hit_ray.astype(np.float64)) > 0.5  # (V, S, S)
    height = grids.maps(grids.height0 - dist)
    step = grids.spacing
    grads = []
    for axis in (1, 2):  # d height / d u (rows, along a), d height / d w (columns, along b)
        lo = [slice(None)] * 3
        hi = [slice(None)] * 3
        lo[axis], hi[axis] = slice(0, -1), slice(1, None)
        diff = np.zeros(hit.shape + (2,))
        ok = np.zeros(hit.shape + (2,), dtype=bool)
        d = (height[tuple(hi)] - height[tuple(lo)]) / step
        both = hit[tuple(lo)] & hit[tuple(hi)]
        diff[tuple(lo) + (0,)], ok[tuple(lo) + (0,)] = d, both  # forward difference
        diff[tuple(hi) + (1,)], ok[tuple(hi) + (1,)] = d, both  # backward difference
        # the smaller of the two one-sided slopes: a jump to a farther surface on one
        # side (an occluding edge) does not tilt the normal
        pick = np.where(ok[..., 0] & ok[..., 1],
                        np.where(np.abs(diff[..., 0]) <= np.abs(diff[..., 1]), diff[..., 0], diff[..., 1]),
                        np.where(ok[..., 0], diff[..., 0], np.where(ok[..., 1], diff[..., 1], 0.0)))
        grads.append(np.clip(pick, -MAX_SLOPE, MAX_SLOPE))
    gu, gw = grads[0][grids.mask], grads[1][grids.mask]  # (N,) per asked ray, mask order
    view = np.broadcast_to(np.arange(len(grids.dirs))[:, None, None], grids.mask.shape)[grids.mask]
    v = -grids.dirs[view]  # towards the viewer
    normal = v - gu[:, None] * grids.axes_a[view] - gw[:, None] * grids.axes_b[view]
    rays = np.nonzero(hit_ray)[0]
    n = normal[rays] / np.linalg.norm(normal[rays], axis=1, keepdims=True)
    points = grids.origins[rays] + dist[rays, None] * grids.directions[rays]
    cos = np.clip(n @ (-grids.dirs).T, 0.0, None)  # (H, V)
    coverage = (cos * ~_occluded(grids, hit, height, points)).sum(axis=1)  # c(n): (H,)
    # a ray covers s^2 / cos of surface and the views cover it c / cos times over: s^2 n / c
    area = step**2 * n / np.maximum(coverage, 0.1)[:, None]
    return points, area, rays


def resolve_crossed(points: np.ndarray, area: np.ndarray, spacing: float, radius: float = CROSSED_RADIUS,
                    min_opposite: int = CROSSED_MIN_OPPOSITE) -> tuple[np.ndarray, np.ndarray]:
    """The area vectors with a thin part's crossed sides turned round (module docstring).

    points, area: (H, 3) hits and area vectors (:func:`oriented_hits`); spacing: the
    query views' ray spacing (normalised units); radius: reach in spacings; min_opposite:
    the opposite-facing hits (normals over 120 degrees apart) a hit needs within reach.
    A hit is turned round when more than half of those lie on its outer side (beyond its
    plane along its normal).  The test is symmetric (two opposite-facing hits lie on
    each other's outer sides or on neither's), so both sides of a crossed part turn
    together.  Returns (area (H, 3), turned (H,) bool); the magnitudes are kept.
    """
    from scipy.spatial import cKDTree

    area = np.asarray(area, dtype=np.float64)
    turned = np.zeros(len(points), dtype=bool)
    if len(points) < 2:
        return area.copy(), turned
    n = area / np.maximum(np.linalg.norm(area, axis=1, keepdims=True), 1e-300)
    pairs = cKDTree(points).query_pairs(float(radius) * float(spacing), output_type="ndarray")
    if len(pairs):
        i, j = pairs[:, 0], pairs[:, 1]
        opposite = np.einsum("ij,ij->i", n[i], n[j]) < -0.5
        i, j = i[opposite], j[opposite]
        gap = points[j] - points[i]
        outer_i = np.einsum("ij,ij->i", gap, n[i]) > 0  # j beyond i's plane, on i's outer side
        outer_j = np.einsum("ij,ij->i", -gap, n[j]) > 0
        count = np.bincount(i, minlength=len(points)) + np.bincount(j, minlength=len(points))
        outer = (np.bincount(i, weights=outer_i, minlength=len(points))
                 + np.bincount(j, weights=outer_j, minlength=len(points)))
        turned = (count >= int(min_opposite)) & (outer > 0.5 * count)
    out = area.copy()
    out[turned] *= -1.0
    return out, turned


def _occluded(grids: ViewGrids, hit: np.ndarray, height: np.ndarray, points: np.ndarray,
              tolerance: float = 2.5) -> np.ndarray:
    """(H, V) bool: view ``k`` cannot see hit ``p``, because every hit of its depth map
    around the point's footprint (3 x 3 rays) lies more than ``tolerance`` ray spacings
    in front of it (the outside of a bowl hides its inside from the views below).  A
    view that misses there or hits behind the point disagrees rather than is blocked,
    and counts as seeing it."""
    step = grids.spacing
    front = np.where(hit, height, np.inf)
    lowest = ndimage.minimum_filter(front, size=(1, 3, 3), mode="constant", cval=np.inf)  # (V, S, S)
    rel = points - grids.centre
    u = rel @ grids.axes_a.T  # (H, V)
    w = rel @ grids.axes_b.T
    z = rel @ (-grids.dirs).T
    i = np.clip(np.rint((u + grids.half) / step).astype(int), 0, grids.size - 1)
    j = np.clip(np.rint((w + grids.half) / step).astype(int), 0, grids.size - 1)
    k = np.broadcast_to(np.arange(len(grids.dirs))[None], i.shape)
    there = hit[k, i, j]
    return there & np.isfinite(lowest[k, i, j]) & (lowest[k, i, j] > z + tolerance * step)


def _splat(points: np.ndarray, values: np.ndarray, origin: np.ndarray, h: float, dims) -> np.ndarray:
    """Trilinear splat of ``values`` (H, C) at ``points`` (H, 3) onto a (C, X, Y, Z) grid."""
    g = (points - origin) / h
    i0 = np.floor(g).astype(np.int64)
    f = g - i0
    out = np.zeros((values.shape[1],) + tuple(dims))
    for corner in range(8):
        o = np.array([(corner >> k) & 1 for k in range(3)])
        idx = i0 + o
        w = np.prod(np.where(o, f, 1.0 - f), axis=1)
        ok = np.all((idx >= 0) & (idx < np.asarray(dims)), axis=1)
        flat = np.ravel_multi_index(tuple(idx[ok].T), dims)
        for c in range(values.shape[1]):
            out[c].reshape(-1)[:] += np.bincount(flat, weights=w[ok] * values[ok, c], minlength=int(np.prod(dims)))
    return out


def indicator_field(points: np.ndarray, area: np.ndarray, origin: np.ndarray, h: float, dims,
                    smooth_sigma: float = POISSON_SMOOTH_SIGMA) -> np.ndarray:
    """(X, Y, Z) indicator ``chi`` (about 1 inside, 0 outside, up to a constant) of the
    oriented elements (``points`` (H, 3), ``area`` (H, 3) area vectors) on the grid
    ``origin + h * (i, j, k)``: ``Laplace(chi) = -div(V)`` solved by FFT."""
    dims = tuple(int(d) for d in dims)
    field = _splat(points, area, origin, h, dims) / h**3  # area per volume: the indicator's gradient
    k = [np.fft.fftfreq(d) * 2 * np.pi for d in dims[:2]] + [np.fft.rfftfreq(dims[2]) * 2 * np.pi]
    kx, ky, kz = np.meshgrid(*k, indexing="ij")  # radians per voxel
    k2 = kx**2 + ky**2 + kz**2
    k2[0, 0, 0] = 1.0
    # grad(chi) = -V (chi falls across the outward-facing elements): chi^ = i h (k . V^) / |k|^2
    chi_hat = 1j * h * (kx * np.fft.rfftn(field[0]) + ky * np.fft.rfftn(field[1]) + kz * np.fft.rfftn(field[2])) / k2
    chi_hat[0, 0, 0] = 0.0
    if smooth_sigma > 0:
        chi_hat *= np.exp(-0.5 * float(smooth_sigma) ** 2 * k2)
    return np.fft.irfftn(chi_hat, s=dims, axes=(0, 1, 2))


def _sample(field: np.ndarray, points: np.ndarray, origin: np.ndarray, h: float) -> np.ndarray:
    return ndimage.map_coordinates(field, ((points - origin) / h).T, order=1, mode="nearest")


def _parts_with_hits(values: np.ndarray, points: np.ndarray, origin: np.ndarray, h: float,
                     fraction: float) -> np.ndarray:
    """Bool mask (the field's shape) of the inside parts that hold at least ``fraction``
    of the hits (and :data:`MIN_HITS`): a thin part that the smoothing cut off from the
    rest is surface the views agree on, a speck of a few stray hits is not."""
    labels, n = ndimage.label(values < 0, structure=np.ones((3, 3, 3)))
    if n == 0:
        return np.zeros(values.shape, dtype=bool)
    idx = np.clip(np.rint((points - origin) / h).astype(int), 0, np.array(values.shape) - 1)
    # a hit lies on the surface: count it for the part of any inside voxel next to it
    near = ndimage.maximum_filter(labels, size=3)[tuple(idx.T)]
    counts = np.bincount(near, minlength=n + 1)
    good = counts >= max(MIN_HITS, fraction * len(points))
    good[0] = False
    return good[labels]


def mesh_by_poisson(grids: ViewGrids, vis, dist, resolution: int = 96, threshold: float = 0.5,
                    smooth_sigma: float = POISSON_SMOOTH_SIGMA, hand=None, max_faces: int | None = None,
                    min_component_fraction: float = 0.1, outlier_radius: float | None = 0.05,
                    min_neighbours: int = 8, margin: int = 6, local_iso: float | None = LOCAL_ISO_SIGMA,
                    min_hit_fraction: float = 0.01, crossed_radius: float | None = CROSSED_RADIUS):
    """Closed, outward-wound mesh of the DDF asked on ``grids`` (normalised frame), by
    Poisson reconstruction of its oriented hits (module docstring).

    vis, dist: (N,) visibility probability and distance of each query ray; resolution:
    voxels along the longest side of the hits' box; threshold: the visibility of a hit;
    smooth_sigma: Gaussian smoothing of the indicator (voxels); hand: optional
    (vertices (V, 3), faces (F, 3)) of the hand in the same frame (the object is cut
    back to the hand's skin); max_faces: decimate to at most this many faces;
    min_component_fraction: inside parts smaller than this share of the largest go,
    unless they hold ``min_hit_fraction`` of the hits; outlier_radius, min_neighbours:
    hits with at most ``min_neighbours`` others within ``outlier_radius`` (normalised
    units) are left out, as from the DDF's point cloud
    (:func:`ddfho.recon.meshing.remove_outliers`; ``None``: all hits count); margin:
    free voxels around the hits' box; local_iso: reach of the local iso-level (voxels;
    ``None``: one global level); crossed_radius: reach of the crossed-sides test
    (:func:`resolve_crossed`, ray spacings; ``None``: every hit faces its viewer).  Returns
    :class:`ddfho.recon.meshing.SurfaceMesh`.  Raises DdfhoError when fewer than
    :data:`ddfho.recon.fusion.MIN_HITS` rays hit.
    """
    from ddfho.recon.hygiene import carve_hand, clean_solid, level_set_mesh
    from ddfho.recon.meshing import SurfaceMesh, not_isolated

    vis = np.asarray(vis, dtype=np.float64).reshape(-1)
    if len(vis) != len(grids.origins) or np.size(dist) != len(vis):
        raise DdfhoError(f"meshing needs one visibility and one distance per query ray ({len(grids.origins)}), "
                         f"got {len(vis)} and {np.size(dist)}")
    points, area, _ = oriented_hits(grids, vis, dist, threshold)
    n_hit = len(points)
    if outlier_radius is not None:
        keep = not_isolated(points, outlier_radius, min_neighbours)
        points, area = points[keep], area[keep]
    if len(points) < MIN_HITS:
        isolated = f", {n_hit - len(points)} of them isolated" if n_hit > len(points) else ""
        raise DdfhoError(f"the model found no object surface: {n_hit} of {len(vis)} rays hit{isolated} (need at "
                         f"least {MIN_HITS}); check the hand pose and the camera K, or use another checkpoint")
    if crossed_radius is not None:
        area, _ = resolve_crossed(points, area, grids.spacing, crossed_radius)
    lo, hi = points.min(axis=0), points.max(axis=0)
    extent = float((hi - lo).max())
    if not extent > 0:
        raise DdfhoError("the model's hits all coincide: no object surface to mesh; check the inputs")
    h = extent / int(resolution)
    origin = lo - margin * h
    dims = np.ceil((hi - lo) / h).astype(int) + 1 + 2 * margin
    dims += dims % 2
    chi = indicator_field(points, area, origin, h, dims, smooth_sigma)
    at_points = _sample(chi, points, origin, h)
    iso = float(np.mean(at_points))
    if local_iso:
        # the level through the nearby hits (a thin part's indicator peaks lower than a
        # thick one's): chi's mean at the hits within about local_iso voxels, the global
        # mean where there are none
        num = ndimage.gaussian_filter(_splat(points, at_points[:, None], origin, h, dims)[0], local_iso)
        den = ndimage.gaussian_filter(_splat(points, np.ones((len(points), 1)), origin, h, dims)[0], local_iso)
        eps = 0.05 * float(np.median(_sample(den, points, origin, h)))
        iso = (num + eps * iso) / (den + eps)
    # scale: the indicator's slope at the hits, so that 1 is about three voxels (as the
    # hygiene's hand carving expects)
    gx, gy, gz = np.gradient(chi, h)
    slope = float(np.median(np.sqrt(_sample(gx, points, origin, h) ** 2 + _sample(gy, points, origin, h) ** 2
                                    + _sample(gz, points, origin, h) ** 2)))
    if not slope > 0:
        raise DdfhoError("the model's hits do not agree on an object surface; check the inputs")
    values = np.clip((iso - chi) / (slope * 3.0 * h), -1.0, 1.0).astype(np.float32)
    values[[0, -1], :, :] = 1.0  # a free border: the level set is closed
    values[:, [0, -1], :] = 1.0
    values[:, :, [0, -1]] = 1.0
    if hand is not None:
        values = carve_hand(values, origin, h, np.asarray(hand[0]), np.asarray(hand[1]), truncation=3.0 * h)
    values = clean_solid(values, min_component_fraction,
                         keep=_parts_with_hits(values, points, origin, h, min_hit_fraction))
    if not values.min() < 0:
        raise DdfhoError("the model's hits enclose no solid; the model saw no object")
    return SurfaceMesh(*level_set_mesh(values, origin, h, max_faces))
