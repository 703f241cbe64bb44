"""Ground-truth ray casting: first hit of a ray with a triangle mesh.

:class:`RayCaster` wraps trimesh's Embree intersector
(:class:`trimesh.ray.ray_pyembree.RayMeshIntersector`, Embree through ``embreex``)
and turns its "index of the first triangle hit" into a visibility ``hit`` and a
distance ``dist`` per ray.

Semantics (what the tests check):

- A ray is ``origin + t * dir`` with ``t >= 0``; ``dir`` is normalised here (float64)
  so ``dist`` is the Euclidean distance ``|hit point - origin|`` in the mesh's units.
- Both faces count: triangles are hit from the front and from the back (Embree as
  built for trimesh does no back-face culling), so rays starting inside a closed mesh
  hit its far side.
- **Hits closer than ``t_min`` are ignored** (``t_min = 1e-5 * mesh.scale`` unless
  given; ``mesh.scale`` is the bounding-box diagonal). A ray whose origin lies on the
  surface therefore reports the *next* surface crossing beyond ``t_min`` (for a
  closed convex mesh: the far side when it points inward, a miss when it points
  outward), never a spurious ``t = 0`` self-hit. The same holds for an origin closer
  than ``t_min`` to the surface. ``t_min`` is about 2 micrometres for a mesh in the
  normalised frame (1e-5 units), about 100x Embree's float32 round-off there.
  Implementation: Embree is asked from ``origin + t_min * dir``; when the face it
  returns lies closer than ``t_min`` (the origin's own face, found again through
  round-off), the start is pushed off that face's plane, to the side the ray
  travels, and the ray is cast again (a few times at most).
- Rays within about half a degree of tangent to the face their origin lies on are
  numerically ambiguous in float32 and may be misclassified; from ~1 degree on,
  on-surface origins behave exactly as above (tested).
- Misses report ``hit = False`` and ``dist = 0``.
- Embree works in float32. The distance is recomputed in float64 from the hit
  triangle's plane (clamped to the triangle's extent along the ray, which keeps
  grazing hits finite), so for a non-grazing hit on a flat face it is exact to
  ~1e-12 relative; which triangle is hit near an edge is decided in float32.

``engine="triangle"`` uses trimesh's pure-Python intersector instead (about 500
rays/s, for comparisons); the default ``"embree"`` never falls back to it silently.
"""

from __future__ import annotations

import importlib

import numpy as np
import trimesh

from ddfho.errors import DdfhoError

#: Default number of rays sent to the intersector at once (bounds the memory used).
DEFAULT_CHUNK = 1 << 18
#: Default ``t_min`` relative to the mesh's bounding-box diagonal.
T_MIN_RELATIVE = 1e-5
#: How many times a ray whose hit fell below ``t_min`` is re-cast from further along.
_RETRIES = 6

ENGINES = ("embree", "triangle")


def _as_rays(origins, dirs) -> tuple[np.ndarray, np.ndarray]:
    o = np.asarray(origins, dtype=np.float64)
    d = np.asarray(dirs, dtype=np.float64)
    if o.ndim != 2 or o.shape[1] != 3:
        raise DdfhoError(f"origins has shape {o.shape}, expected (N, 3); reshape with origins.reshape(-1, 3)")
    if d.shape != o.shape:
        raise DdfhoError(f"dirs has shape {d.shape} but origins has {o.shape}; pass one direction per origin")
    if not (np.isfinite(o).all() and np.isfinite(d).all()):
        raise DdfhoError("origins or dirs contain NaN or inf; drop or fix those rays before casting")
    norm = np.linalg.norm(d, axis=1)
    if (norm < 1e-12).any():
        raise DdfhoError(f"{int((norm < 1e-12).sum())} ray directions have zero length; give every ray a direction")
    return o, d / norm[:, None]


def check_mesh(mesh) -> trimesh.Trimesh:
    """Return ``mesh`` if it is a usable, non-empty :class:`trimesh.Trimesh`, else raise DdfhoError."""
    if not isinstance(mesh, trimesh.Trimesh):
        raise DdfhoError(f"expected a trimesh.Trimesh, got {type(mesh).__name__}; load it with trimesh.load(path, force='mesh')")
    if len(mesh.faces) == 0:
        raise DdfhoError("the mesh has no faces; ray casting needs a triangle mesh")
    if not np.isfinite(mesh.vertices).all():
        raise DdfhoError("the mesh has NaN or inf vertices; fix or remove them")
    return mesh


class RayCaster:
    """First-hit ray casting against one mesh.

    Args:
        mesh: the triangle mesh (any units; distances come back in the same units).
        engine: ``"embree"`` (default; needs ``embreex``) or ``"triangle"`` (trimesh's
            pure-Python intersector, slow, for comparison only).
        t_min: hits with ``t < t_min`` are ignored (see the module docstring);
            default ``1e-5 * mesh.scale``.
        chunk_size: rays per intersector call.
    """

    def __init__(self, mesh: trimesh.Trimesh, engine: str = "embree", t_min: float | None = None,
                 chunk_size: int = DEFAULT_CHUNK):
        self.mesh = check_mesh(mesh)
        if engine not in ENGINES:
            raise DdfhoError(f"unknown ray engine {engine!r}; use one of {', '.join(ENGINES)}")
        self.engine = engine
        if engine == "embree":
            try:
                ray_pyembree = importlib.import_module("trimesh.ray.ray_pyembree")
            except ImportError as exc:  # embreex missing or broken
                raise DdfhoError(
                    f"Embree ray casting needs the embreex package ({exc}); install it with "
                    "`pip install embreex`, or pass engine='triangle' for the slow pure-Python intersector"
                ) from None
            self._intersector = ray_pyembree.RayMeshIntersector(self.mesh)
        else:
            from trimesh.ray import ray_triangle

            self._intersector = ray_triangle.RayMeshIntersector(self.mesh)
        scale = float(self.mesh.scale)
        self.t_min = float(T_MIN_RELATIVE * scale if t_min is None else t_min)
        if not (np.isfinite(self.t_min) and self.t_min >= 0):
            raise DdfhoError(f"t_min must be a finite number >= 0, got {t_min}")
        if int(chunk_size) < 1:
            raise DdfhoError(f"chunk_size must be >= 1, got {chunk_size}")
        self.chunk_size = int(chunk_size)
        tris = np.asarray(self.mesh.triangles, dtype=np.float64)  # (F, 3, 3)
        self._v0, self._v1, self._v2 = (np.ascontiguousarray(tris[:, k]) for k in range(3))
        self._normals = np.ascontiguousarray(self.mesh.face_normals, dtype=np.float64)  # (F, 3), 0 if degenerate

    def cast(self, origins, dirs) -> tuple[np.ndarray, np.ndarray]:
        """First hit with ``t >= t_min`` per ray.

        Args:
            origins: (N, 3) ray origins, mesh units.
            dirs: (N, 3) directions (normalised here; need not be unit).

        Returns:
            ``hit`` (N,) bool and ``dist`` (N,) float64: the distance from the origin
            to the first hit, ``0`` for misses.
        """
        o, d = _as_rays(origins, dirs)
        n = len(o)
        hit = np.zeros(n, dtype=bool)
        dist = np.zeros(n, dtype=np.float64)
        for start in range(0, n, self.chunk_size):
            sl = slice(start, min(start + self.chunk_size, n))
            hit[sl], dist[sl] = self._cast_chunk(o[sl], d[sl])
        return hit, dist

    __call__ = cast

    # ------------------------------------------------------------------ internals
    def _first_triangle(self, o: np.ndarray, d: np.ndarray) -> np.ndarray:
        if len(o) == 0:
            return np.zeros(0, dtype=np.int64)
        return np.asarray(self._intersector.intersects_first(o, d), dtype=np.int64)

    def _distance(self, tri: np.ndarray, o: np.ndarray, d: np.ndarray) -> np.ndarray:
        """Float64 distance along unit ``d`` from ``o`` to triangle ``tri``'s plane,
        clamped to the triangle's extent along the ray."""
        rel0 = self._v0[tri] - o
        a0 = np.einsum("mj,mj->m", rel0, d)  # vertex projections on the ray
        a1 = np.einsum("mj,mj->m", self._v1[tri] - o, d)
        a2 = np.einsum("mj,mj->m", self._v2[tri] - o, d)
        lo = np.minimum(np.minimum(a0, a1), a2)
        hi = np.maximum(np.maximum(a0, a1), a2)
        nrm = self._normals[tri]
        denom = np.einsum("mj,mj->m", nrm, d)
        num = np.einsum("mj,mj->m", nrm, rel0)
        ok = np.abs(denom) > 1e-12
        t = np.where(ok, num / np.where(ok, denom, 1.0), 0.5 * (lo + hi))
        return np.clip(t, lo, hi)

    def _cast_chunk(self, o: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        n = len(o)
        hit = np.zeros(n, dtype=bool)
        dist = np.zeros(n, dtype=np.float64)
        todo = np.arange(n)
        start = o + self.t_min * d  # where the intersector's ray starts
        for attempt in range(_RETRIES + 1):
            if len(todo) == 0:
                break
            tri = self._first_triangle(start[todo], d[todo])
            got = tri >= 0
            idx, tri = todo[got], tri[got]
            t = self._distance(tri, o[idx], d[idx])
            good = t >= self.t_min
            hit[idx[good]] = True
            dist[idx[good]] = t[good]
            # A hit below t_min is the face the origin lies on (or one micrometres
            # away), found again through float32 round-off: push the start off that
            # face's plane, to the side the ray travels, and cast again.
            todo, tri = idx[~good], tri[~good]
            if attempt < _RETRIES and len(todo):
                nrm = self._normals[tri]
                side = np.sign(np.einsum("mj,mj->m", nrm, d[todo]))
                side[side == 0] = 1.0
                step = self.t_min * 2.0**attempt
                start[todo] += step * (side[:, None] * nrm + d[todo])
        return hit, dist
