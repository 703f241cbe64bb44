"""Reflective symmetry of an object: the best mirror plane and whether it is one.

The paper counts an object as symmetric when the Chamfer distance between its
surface and its mirror image is below 1e-3.  The Chamfer distance follows the
IHOI convention (``REFERENCE_NOTES.md``): mean squared nearest-neighbour distance
in each direction, the two directions summed.  It is measured **on the object
rescaled to unit bounding-sphere radius** (sphere centred at the bounding-box
centre, radius = the farthest vertex from it), so the threshold does not depend
on the object's size: 1e-3 corresponds to an RMS mismatch of about 2 % of the
object's radius.

Candidate planes pass through the area-weighted surface centroid, perpendicular
to the canonical x, y, z axes and to the three principal axes of the surface.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ddfho.errors import DdfhoError

#: The paper's threshold on the (unit-radius) Chamfer distance.
SYMMETRY_THRESHOLD = 1e-3
#: The reference surface is sampled this many times more densely than the probes.
_DENSE_FACTOR = 16
#: The screen uses this many probes per direction and caps distances at _NEAR
#: (unit-radius frame); planes screening above _SCREEN_MARGIN x the best exact
#: value are not evaluated exactly.
_SCREEN_PROBES = 512
_NEAR = 0.1
_SCREEN_MARGIN = 3.0


@dataclass(frozen=True, eq=False)
class Symmetry:
    """A mirror plane ``normal · x = offset`` and how well the object matches it.

    Attributes:
        normal: (3,) unit normal of the plane (sign: largest component positive).
        offset: plane offset ``d`` in metres, in the object's frame.
        chamfer: Chamfer distance between the surface and its reflection, computed on
            the object scaled to unit bounding-sphere radius (unit-less).
        symmetric: ``chamfer < threshold``.
    """

    normal: np.ndarray
    offset: float
    chamfer: float
    symmetric: bool

    def reflect_points(self, points) -> np.ndarray:
        """Mirror (..., 3) points (metres) across the plane."""
        p = np.asarray(points, dtype=np.float64)
        return p - 2.0 * (p @ self.normal - self.offset)[..., None] * self.normal

    def reflect_directions(self, directions) -> np.ndarray:
        """Mirror (..., 3) direction vectors across the plane (offset does not apply)."""
        v = np.asarray(directions, dtype=np.float64)
        return v - 2.0 * (v @ self.normal)[..., None] * self.normal


def surface_moments(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact area-weighted centroid (3,) and covariance (3, 3) of a triangle surface."""
    tri = vertices[faces]  # (F, 3, 3)
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    total = area.sum()
    if not total > 0:
        raise DdfhoError("the mesh has no surface area (all faces degenerate); give a mesh with real triangles")
    centroid = (area[:, None] * tri.mean(axis=1)).sum(axis=0) / total
    rel = tri - centroid
    s = rel.sum(axis=1)
    # Integral of x x^T over a triangle = A/12 (sum_i v_i v_i^T + s s^T), s = sum_i v_i.
    second = np.einsum("f,fij,fik->jk", area, rel, rel) + np.einsum("f,fj,fk->jk", area, s, s)
    return centroid, second / (12.0 * total)


def _candidate_normals(covariance: np.ndarray) -> np.ndarray:
    """(K, 3) unit normals: x, y, z, then principal axes not already in the list."""
    _, axes = np.linalg.eigh(covariance)
    normals = [np.eye(3)[i] for i in range(3)]
    for i in range(2, -1, -1):  # largest principal axis first
        n = axes[:, i] / np.linalg.norm(axes[:, i])
        if all(abs(n @ m) < 1.0 - 1e-6 for m in normals):
            normals.append(n)
    return np.array(normals)


def _canonical_sign(n: np.ndarray) -> np.ndarray:
    return n if n[np.argmax(np.abs(n))] > 0 else -n


def find_symmetry(vertices, faces, threshold: float = SYMMETRY_THRESHOLD, n_points: int = 4096, rng=0) -> Symmetry:
    """Best reflective plane of a triangle surface.

    Args:
        vertices: (V, 3) float, any unit (metres in ddfho).
        faces: (F, 3) int.
        threshold: symmetric when the unit-radius Chamfer distance is below this.
        n_points: surface samples per Chamfer direction; the reference surface gets
            16x as many, so sampling noise stays near 1e-4 (well under 1e-3).
        rng: seed or numpy Generator for the surface samples (deterministic per seed).

    Returns:
        :class:`Symmetry` with the normal, the offset in the input's units, the
        Chamfer distance of that plane and the verdict.
    """
    import trimesh
    from scipy.spatial import cKDTree

    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces)
    if v.ndim != 2 or v.shape[1] != 3 or len(v) == 0 or not np.all(np.isfinite(v)):
        raise DdfhoError(f"vertices must be a finite (V, 3) array, got shape {v.shape}; pass mesh.vertices")
    if f.ndim != 2 or f.shape[1] != 3 or len(f) == 0 or f.min() < 0 or f.max() >= len(v):
        raise DdfhoError(f"faces must be a (F, 3) array of vertex indices, got shape {f.shape}; pass mesh.faces")
    if int(n_points) < 16:
        raise DdfhoError(f"n_points={n_points} is too few to compare surfaces; use at least 16 (default 4096)")

    used = v[np.unique(f)]
    center = 0.5 * (used.min(axis=0) + used.max(axis=0))
    radius = float(np.linalg.norm(used - center, axis=1).max())
    if not radius > 0:
        raise DdfhoError("the mesh has zero size; give a mesh with real extent")
    unit = (v - center) / radius
    centroid, covariance = surface_moments(unit, f)
    normals = _candidate_normals(covariance)

    gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    mesh = trimesh.Trimesh(unit, f, process=False)
    probes_a = trimesh.sample.sample_surface(mesh, int(n_points), seed=gen)[0]
    probes_b = trimesh.sample.sample_surface(mesh, int(n_points), seed=gen)[0]
    tree = cKDTree(trimesh.sample.sample_surface(mesh, _DENSE_FACTOR * int(n_points), seed=gen)[0])

    def chamfer(n: np.ndarray, count: int, cap: float) -> float:
        """Chamfer of the plane with normal n from the first ``count`` probes of each set;
        nearest-neighbour distances are capped at ``cap`` (inf = exact)."""
        d = centroid @ n
        total = 0.0
        for probes in (probes_a[:count], probes_b[:count]):
            # Surface -> mirrored surface equals mirrored probes -> surface (a reflection
            # is an isometry), so both directions query the one tree of the original.
            dist = tree.query(probes - 2.0 * (probes @ n - d)[:, None] * n, distance_upper_bound=cap)[0]
            total += float(np.mean(np.minimum(dist, cap) ** 2))
        return total

    # A cheap screen (few probes, capped distances) ranks the planes; exact values are
    # computed only for planes that could plausibly beat the best (poor planes send
    # probes far from the surface, where nearest-neighbour search is slow).
    screen = np.array([chamfer(n, _SCREEN_PROBES, _NEAR) for n in normals])
    best, best_score = -1, np.inf
    for k in np.argsort(screen, kind="stable"):
        if best >= 0 and screen[k] > _SCREEN_MARGIN * best_score + 0.1 * threshold:
            break
        score = chamfer(normals[k], len(probes_a), np.inf)
        if score < best_score:
            best, best_score = int(k), score
    n = _canonical_sign(normals[best])
    offset = float((centroid * radius + center) @ n)
    return Symmetry(normal=n, offset=offset, chamfer=float(best_score), symmetric=bool(best_score < threshold))
