"""Volumetric rebuild of meshes that the light repair (:mod:`ddfho.shapes.repair`)
leaves open, wound inconsistently, or made of closed parts that overlap.

The rebuild works on a grid of cell ``h`` (``cells`` cells across the largest
extent), with distances to the surface taken from a dense surface sample (spacing
``h / 3``, scipy ``cKDTree``), so the rebuilt surface sits within a few hundredths of
a cell of the original where the original is closed:

1. **Outside by flood fill.** Grid points farther than ``t = SEAL_CELLS * h`` from
   the surface (a distance transform of the voxelised sample) and connected to the
   grid's border are *outside*; cracks and holes narrower than about ``2 t`` do not
   let the flood in, so a scan with small holes comes out solid.  A point is *behind
   a wall* when its distance to the outside exceeds ``t``.
2. **Sheets.** A face with the outside on both of its sides (two cells off the face
   each way) is a sheet: a single-sheet bowl, the wall of an uncapped tube, a blade
   thinner than two cells.  It gets a closed shell of half-thickness ``s`` (at least
   one cell, :data:`SHELL_FRACTION` of the largest extent), so a wide opening stays
   open, as a thin wall, instead of being filled, and thin parts stay solid.
3. **Signed field.** ``phi = -d`` behind walls and ``+d`` elsewhere; within two cells
   of the surface ``d`` is the exact distance to the nearest sample's triangle and
   the side is read two cells further along the way from that triangle to the
   point; ``phi = min(phi, d - s)`` near sheets.  Where the original bounds a volume
   the zero set is the original surface (concave corners get a fillet of radius
   about ``t``; faces inside overlapping parts vanish, giving their union).
4. ``skimage.measure.marching_cubes`` on ``phi``; decimation to about
   :data:`TARGET_FACES` that keeps the mesh closed (quadric decimation, or libigl's
   edge collapse from point-cloud-utils where that breaks a crease); outward winding.

Units: whatever the mesh is in (the rebuild is scale-free: everything is relative to
the largest extent).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ddfho.errors import DdfhoError

#: Grid cells across the largest extent.
GRID_CELLS = 192
#: Flood-fill seal radius in cells: openings narrower than about twice this are closed.
SEAL_CELLS = 3.0
#: Half-thickness of the shell given to open sheets, as a fraction of the largest extent
#: (never under one cell).
SHELL_FRACTION = 0.004
#: Face count the rebuilt mesh is decimated towards (procedural objects have 6K-21K).
TARGET_FACES = 20000
#: Surface samples per cell side (sample spacing h / SAMPLES_PER_CELL).
SAMPLES_PER_CELL = 2.5
#: Upper bound on the surface sample (memory / time).
MAX_SAMPLES = 2_500_000


@dataclass
class RebuildInfo:
    """What :func:`rebuild_watertight` did.

    reason: why the mesh was rebuilt ("open", "inconsistent winding", "overlapping parts").
    cell: grid cell size (mesh units); shell: half-thickness given to sheets (mesh units).
    sheet_fraction: share of the input's area that was an open sheet (given a shell).
    faces_before_decimation: marching-cubes face count.
    seconds: wall time.
    """

    reason: str
    cell: float
    shell: float
    sheet_fraction: float
    faces_before_decimation: int
    seconds: float


def overlapping_parts(mesh, samples: int = 4000) -> bool:
    """True when a closed mesh has parts that overlap (surface points of one part lie
    inside another): ray parity and casting from inside would then be wrong, so such a
    mesh is rebuilt into the parts' union.  Parts nested inside others count too."""
    import trimesh

    parts = mesh.split(only_watertight=False)
    if len(parts) < 2:
        return False
    bounds = np.array([p.bounds for p in parts])
    margin = 1e-6 * float(np.linalg.norm(mesh.extents))
    for i, a in enumerate(parts):
        pts = np.vstack([a.vertices, trimesh.sample.sample_surface(a, samples, seed=0)[0]])
        for j, b in enumerate(parts):
            if i == j or not b.is_watertight:
                continue
            lo, hi = bounds[j][0] + margin, bounds[j][1] - margin
            cand = pts[np.all((pts > lo) & (pts < hi), axis=1)]
            if len(cand) and np.count_nonzero(b.ray.contains_points(cand[:2000])) >= 3:
                return True
    return False


def rebuild_reason(mesh) -> str | None:
    """Why ``mesh`` (after light repair) needs a volumetric rebuild, or None if it is a
    clean closed surface already."""
    if not mesh.is_watertight:
        return "open"
    if not mesh.is_winding_consistent:
        return "inconsistent winding"
    if mesh.volume <= 0:
        return "inside-out or zero volume"
    if overlapping_parts(mesh):
        return "overlapping parts"
    return None


def _grid(bounds: np.ndarray, h: float, pad: float):
    lo = bounds[0] - pad
    shape = np.ceil((bounds[1] + pad - lo) / h).astype(int) + 1
    return lo, shape


def _surface_sample(mesh, spacing: float, seed: int = 0):
    """(N, 3) points and (N,) face ids, about one point per ``spacing**2`` of area, plus
    the vertices (so that edges and corners are sampled exactly)."""
    import trimesh

    n = int(min(MAX_SAMPLES, max(20000, mesh.area / spacing**2)))
    points, faces = trimesh.sample.sample_surface(mesh, n, seed=seed)
    vf = mesh.vertex_faces[:, 0]
    keep = vf >= 0
    return np.vstack([points, mesh.vertices[keep]]), np.concatenate([faces, vf[keep]])


def rebuild_watertight(mesh, reason: str = "open", cells: int = GRID_CELLS, target_faces: int = TARGET_FACES):
    """A closed, consistently outward-wound copy of ``mesh`` (a trimesh) rebuilt on a
    grid (see the module docstring).

    Returns:
        ``(trimesh.Trimesh, RebuildInfo)``.
    Raises:
        DdfhoError: nothing closed could be built (e.g. the mesh has no area).
    """
    import trimesh
    from scipy import ndimage
    from scipy.spatial import cKDTree
    from skimage.measure import marching_cubes

    t0 = time.perf_counter()
    largest = float(mesh.extents.max())
    if not largest > 0 or not mesh.area > 0:
        raise DdfhoError("the mesh has no area; give a mesh with real triangles")
    h = largest / cells
    t = SEAL_CELLS * h
    s = max(h, SHELL_FRACTION * largest)
    # a pad that is not a whole number of cells keeps axis-aligned faces off grid planes
    lo, shape = _grid(mesh.bounds, h, pad=t + s + 4.37 * h)

    points, point_faces = _surface_sample(mesh, h / SAMPLES_PER_CELL)

    # coarse unsigned distance: EDT of the voxelised sample (error under a cell)
    occupied = np.zeros(shape, dtype=bool)
    ijk = np.clip(np.rint((points - lo) / h).astype(np.int64), 0, shape - 1)
    occupied[ijk[:, 0], ijk[:, 1], ijk[:, 2]] = True
    d = ndimage.distance_transform_edt(~occupied).astype(np.float32) * np.float32(h)
    del occupied

    # 1. outside: the components of {d > t} that touch the grid's border
    labels, _ = ndimage.label(d > t)
    border = np.unique(np.concatenate([labels[[0, -1]].ravel(), labels[:, [0, -1]].ravel(),
                                       labels[:, :, [0, -1]].ravel()]))
    outside = np.isin(labels, border[border > 0])
    del labels
    # distance to the outside: about t - d on the outer side of a wall, t + d behind it
    d_out = ndimage.distance_transform_edt(~outside).astype(np.float32) * np.float32(h)

    def behind_wall(x: np.ndarray) -> np.ndarray:
        """(N,) True where points (N, 3) at least ~2 cells off the surface are inside."""
        return ndimage.map_coordinates(d_out, ((x - lo) / h).T, order=1, mode="nearest") > t

    # 2. sheets: faces with the outside on both sides (``delta`` off the face each way)
    delta = 2.0 * h
    centres, normals = mesh.triangles_center, mesh.face_normals
    sheet = ~behind_wall(centres + delta * normals) & ~behind_wall(centres - delta * normals)
    sheet_fraction = float(mesh.area_faces[sheet].sum() / mesh.area)

    # 3. signed field: -d inside, +d outside; near the surface (where the coarse distance
    # cannot tell the sides apart) the exact distance to the nearest sample's triangle,
    # signed by looking ``delta`` further along the way from that triangle to the point
    phi = np.where(d_out > t, -d, d).astype(np.float32)
    near = np.argwhere(d <= max(delta, s) + 1.5 * h)  # holds the shell's outer side too
    x = lo + h * near
    _, nearest = cKDTree(points).query(x, workers=-1)
    faces = point_faces[nearest]
    closest = trimesh.triangles.closest_point(mesh.triangles[faces], x)
    offset = x - closest
    dist = np.linalg.norm(offset, axis=1)
    away = np.where(dist[:, None] > 1e-12 * largest, offset / np.maximum(dist, 1e-300)[:, None], normals[faces])
    inside = behind_wall(closest + delta * away)
    value = np.where(inside, -dist, dist)
    # a shell of half-thickness s around sheet faces (union with the solid)
    on_sheet = sheet[faces]
    value[on_sheet] = np.minimum(value[on_sheet], dist[on_sheet] - s)
    phi[near[:, 0], near[:, 1], near[:, 2]] = value.astype(np.float32)
    del d, d_out

    # 4. surface, decimation, winding
    phi[phi == 0] = np.float32(1e-6 * h)  # exact zeros make marching cubes emit coincident vertices
    if not (phi < 0).any():
        raise DdfhoError("the mesh has no volume and no sheet the grid can resolve; give it real extent")
    vv, ff, _, _ = marching_cubes(phi, level=0.0, spacing=(h, h, h), allow_degenerate=False)
    out = _drop_specks(trimesh.Trimesh(vv + lo, ff, process=True))
    n_mc = len(out.faces)
    out = _decimate(out, target_faces)
    trimesh.repair.fix_normals(out, multibody=True)
    if not (out.is_watertight and out.is_winding_consistent and out.volume > 0):
        raise DdfhoError("the volumetric rebuild did not close; report this mesh to the ddfho developers")
    info = RebuildInfo(reason=reason, cell=h, shell=s, sheet_fraction=sheet_fraction, faces_before_decimation=n_mc,
                       seconds=time.perf_counter() - t0)
    return out, info


def _drop_specks(mesh, min_area_fraction: float = 1e-4):
    """``mesh`` without the slivers marching cubes leaves where the field just touches
    zero (pairs of back-to-back triangles, parts of a negligible area)."""
    import trimesh

    if mesh.is_watertight:
        return mesh
    parts = mesh.split(only_watertight=False)
    if len(parts) < 2:
        return mesh
    total = sum(p.area for p in parts)
    keep = [p for p in parts if len(p.faces) >= 4 and p.area >= min_area_fraction * total and p.is_watertight]
    return trimesh.util.concatenate(keep) if keep else mesh


def _decimate(mesh, target_faces: int):
    """Decimation towards ``target_faces`` that keeps the mesh closed: quadric
    decimation (fast_simplification: quick, but it does not check the link condition,
    so sharp creases can come out non-manifold), else libigl's edge collapse
    (point-cloud-utils: slower, keeps a closed mesh closed), else the input."""
    import fast_simplification
    import trimesh

    if len(mesh.faces) <= target_faces:
        return mesh
    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces, dtype=np.int64)
    dv, df = fast_simplification.simplify(v, f, target_reduction=1.0 - target_faces / len(f))
    out = trimesh.Trimesh(dv, df, process=True)
    if out.is_watertight and out.is_winding_consistent:
        return out
    try:
        import point_cloud_utils as pcu
    except ImportError:  # an environment without it: keep the full mesh
        return mesh
    try:
        dv, df, _, _ = pcu.decimate_triangle_mesh(v, f.astype(np.int32), int(target_faces))
    except ValueError:  # it refuses meshes with a non-manifold vertex
        return mesh
    out = trimesh.Trimesh(dv, df, process=True)
    return out if out.is_watertight else mesh
