"""Implicit solids: signed-distance primitives, smooth unions, marching cubes.

Parts are combined on a regular grid (per-axis spacing, so thin objects get fine
voxels only across their thickness) with a smooth minimum, which rounds the seams
the way moulded objects look and needs no mesh booleans.  The zero level set is
extracted with ``skimage.measure.marching_cubes`` and decimated with quadric
error metrics (``fast_simplification`` through trimesh).

Conventions: distances in metres, negative inside.  Primitive functions take
broadcastable coordinate arrays ``x, y, z`` (e.g. the sparse axes of the grid) and
return the broadcast shape.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

Sdf = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]


def smin(a: np.ndarray, b: np.ndarray, k: float) -> np.ndarray:
    """Polynomial smooth minimum (union) with blend radius ``k`` metres."""
    if k <= 0:
        return np.minimum(a, b)
    h = np.clip(k - np.abs(a - b), 0.0, None) / k
    return np.minimum(a, b) - h * h * (k * 0.25)


def smax(a: np.ndarray, b: np.ndarray, k: float) -> np.ndarray:
    """Polynomial smooth maximum (intersection; ``smax(a, -b)`` subtracts b)."""
    return -smin(-a, -b, k)


def round_rect(u: np.ndarray, v: np.ndarray, hu, hv, r) -> np.ndarray:
    """Signed distance to a 2-D rectangle of half sizes (hu, hv) with corner radius r."""
    qu = np.abs(u) - (hu - r)
    qv = np.abs(v) - (hv - r)
    outside = np.sqrt(np.maximum(qu, 0.0) ** 2 + np.maximum(qv, 0.0) ** 2)
    return outside + np.minimum(np.maximum(qu, qv), 0.0) - r


def extrude(d2: np.ndarray, w: np.ndarray, hw, r) -> np.ndarray:
    """Extrude a 2-D distance ``d2`` along coordinate ``w`` (half length hw), edges rounded by r."""
    a = d2 + r
    b = np.abs(w) - (hw - r)
    outside = np.sqrt(np.maximum(a, 0.0) ** 2 + np.maximum(b, 0.0) ** 2)
    return outside + np.minimum(np.maximum(a, b), 0.0) - r


def slab(x, y, z, hx, hy, hz, corner, edge) -> np.ndarray:
    """Rounded slab: rectangle (hx, hz) in the x-z plane with corner radius ``corner``,
    thickness 2*hy along y with edges rounded by ``edge``.  hx, hy may vary with z
    (a mild taper keeps the field close to a distance)."""
    return extrude(round_rect(x, z, hx, hz, corner), y, hy, edge)


def round_box(x, y, z, hx, hy, hz, r) -> np.ndarray:
    """Exact distance to a box of half sizes (hx, hy, hz) with all edges rounded by r."""
    qx, qy, qz = np.abs(x) - (hx - r), np.abs(y) - (hy - r), np.abs(z) - (hz - r)
    outside = np.sqrt(np.maximum(qx, 0.0) ** 2 + np.maximum(qy, 0.0) ** 2 + np.maximum(qz, 0.0) ** 2)
    return outside + np.minimum(np.maximum(np.maximum(qx, qy), qz), 0.0) - r


def cylinder(u, v, w, radius, half_length, r=0.0) -> np.ndarray:
    """Capped cylinder with axis along ``w`` (u, v across it), edges rounded by r."""
    return extrude(np.sqrt(u * u + v * v) - radius, w, half_length, r)


def ellipsoid(x, y, z, rx, ry, rz) -> np.ndarray:
    """Approximate distance to an axis-aligned ellipsoid with semi-axes (rx, ry, rz)."""
    k0 = np.sqrt((x / rx) ** 2 + (y / ry) ** 2 + (z / rz) ** 2)
    k1 = np.sqrt((x / rx**2) ** 2 + (y / ry**2) ** 2 + (z / rz**2) ** 2)
    return k0 * (k0 - 1.0) / np.maximum(k1, 1e-12)


class Field:
    """A signed-distance volume on an axis-aligned grid, built part by part.

    Args:
        lo, hi: (3,) corners of the sampled box (metres); the object must stay at
            least two voxels inside it so the extracted surface is closed.
        spacing: (3,) voxel size along x, y, z (metres).
    """

    def __init__(self, lo, hi, spacing):
        self.spacing = np.asarray(spacing, dtype=np.float64)
        # Shift the grid off the round numbers parts are built with, so that no flat
        # face lies exactly on a grid plane (marching cubes would leave slivers there).
        lo = np.asarray(lo, dtype=np.float64) - 0.3719 * self.spacing
        count = np.ceil((np.asarray(hi, dtype=np.float64) - lo) / self.spacing).astype(int) + 1
        self.lo = lo
        self.axes = [(lo[i] + self.spacing[i] * np.arange(count[i])).astype(np.float32) for i in range(3)]
        self.values = np.full(tuple(count), np.inf, dtype=np.float32)

    def _window(self, lo, hi):
        """Slices of the grid covering the box [lo, hi] and the sparse coordinates there."""
        slices, coords = [], []
        for i, ax in enumerate(self.axes):
            a = int(np.searchsorted(ax, lo[i], side="left"))
            b = int(np.searchsorted(ax, hi[i], side="right"))
            a, b = max(a - 1, 0), min(b + 1, len(ax))
            slices.append(slice(a, b))
            shape = [1, 1, 1]
            shape[i] = b - a
            coords.append(ax[a:b].reshape(shape))
        return tuple(slices), coords

    def add(self, sdf: Sdf, lo=None, hi=None, blend: float = 0.0) -> Field:
        """Smooth union with a part whose surface lies inside the box [lo, hi].

        Only the box grown by ``blend`` plus two voxels is evaluated: outside it the
        part is farther than the blend radius, where a smooth union changes nothing.
        Omit lo/hi to evaluate everywhere (the first part).
        """
        if lo is None:
            sl, c = self._window(np.full(3, -np.inf), np.full(3, np.inf))
        else:
            pad = blend + 2.0 * self.spacing.max()
            sl, c = self._window(np.asarray(lo) - pad, np.asarray(hi) + pad)
        part = np.asarray(sdf(*c), dtype=np.float32)
        self.values[sl] = smin(self.values[sl], np.broadcast_to(part, self.values[sl].shape), blend)
        return self

    def cut(self, sdf: Sdf, lo, hi, blend: float = 0.0) -> Field:
        """Smooth subtraction of a part inside the box [lo, hi] (a recess)."""
        pad = blend + 2.0 * self.spacing.max()
        sl, c = self._window(np.asarray(lo) - pad, np.asarray(hi) + pad)
        part = np.asarray(sdf(*c), dtype=np.float32)
        self.values[sl] = smax(self.values[sl], -np.broadcast_to(part, self.values[sl].shape), blend)
        return self

    def to_mesh(self, target_faces: int):
        """Closed, outward-facing triangle mesh of the zero level set, decimated to about
        ``target_faces`` faces (see :func:`decimate`)."""
        from skimage.measure import marching_cubes

        values = np.minimum(self.values, 1.0)  # also clears parts of the grid no part reached
        values[np.abs(values) < 1e-9] = 1e-9  # no samples exactly on the surface
        values[[0, -1], :, :] = values[:, [0, -1], :] = values[:, :, [0, -1]] = 1.0  # closes the surface
        verts, faces, _, _ = marching_cubes(values, level=0.0, spacing=tuple(self.spacing))
        verts, faces = largest_component(verts.astype(np.float64) + self.lo, faces.astype(np.int64))
        return decimate(verts, faces, target_faces)


def largest_component(verts: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Keep the connected piece with the most faces (drops marching-cubes specks)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    n = len(verts)
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]]])
    graph = coo_matrix((np.ones(len(edges), dtype=np.int8), (edges[:, 0], edges[:, 1])), shape=(n, n))
    count, labels = connected_components(graph, directed=False)
    if count == 1:
        return verts, faces
    face_label = labels[faces[:, 0]]
    keep = face_label == np.argmax(np.bincount(face_label))
    faces = faces[keep]
    used, faces = np.unique(faces, return_inverse=True)
    return verts[used], faces.reshape(-1, 3)


#: (face budget as a multiple of the target, aggressiveness) tried in turn; agg 3
#: pinched no surface in 75 trial objects, the default 7 pinched one in four.
_ATTEMPTS = ((1.0, 3.0), (1.0, 2.0), (1.15, 3.0), (0.87, 2.0), (1.3, 5.0))


def decimate(verts: np.ndarray, faces: np.ndarray, target_faces: int):
    """Quadric decimation (``fast_simplification``) to about ``target_faces``.

    Decimation now and then pinches two close sheets into a non-manifold edge; the
    next attempt in ``_ATTEMPTS`` is tried until the result is closed, else the input
    is returned whole.
    """
    import fast_simplification
    import trimesh

    for factor, agg in _ATTEMPTS:
        count = int(target_faces * factor)
        if count >= len(faces):
            break
        v, f = fast_simplification.simplify(verts, faces, target_count=count, agg=agg)
        mesh = trimesh.Trimesh(v, f, process=False)
        if mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0:
            mesh.remove_unreferenced_vertices()
            return mesh
    return trimesh.Trimesh(verts, faces, process=False)
