"""Ground truth a reader does not store, computed once per sample and cached on disk.

``CACHE_DIR/rays/<key>.npz``: DDF rays (and mirrored pairs for objects with a
reflective symmetry) cast on the object in the normalised frame
(``ddfho.ddf.ground_truth.ground_truth_arrays``); ``CACHE_DIR/sdf/<key>.npz``: SDF
query points near the surface and uniform in the unit ball with their signed
distances (the SDF baseline). Each file records the cache version, the
object->normalised transform and the count it was made for, and is recomputed when
they no longer match. Draws are seeded by the sample's cache key. A read-only
dataset folder works without the cache (recomputed every time, with a warning).
"""

from __future__ import annotations

import logging
import zlib
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ddfho.data.record import Record
from ddfho.io_utils import atomic_path

if TYPE_CHECKING:  # trimesh (and networkx with it) loads only where a mesh is built
    import trimesh

log = logging.getLogger(__name__)

CACHE_VERSION = 1


def _seed_of(key: str) -> int:
    return zlib.crc32(key.encode())


def _load_cache(path: Path, check: dict) -> dict | None:
    if path is None or not path.is_file():
        return None
    try:
        with np.load(path) as z:
            data = {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError):
        return None
    for k, v in check.items():
        if k not in data or data[k].shape != np.shape(v) or not np.allclose(data[k], v, atol=1e-6):
            return None
    return data


def _save_cache(path: Path | None, data: dict) -> None:
    if path is None:
        return
    try:
        with atomic_path(path) as tmp:
            with open(tmp, "wb") as fh:
                np.savez(fh, **data)
    except OSError as exc:  # read-only dataset folder: work without the cache
        log.warning("cannot write cache file %s (%s); recomputing it every time", path, exc)


class GroundTruthCache:
    """Ground-truth rays and SDF points of records, cached per sample.

    Args:
        gt_rays: rays cast per sample when a reader has none.
        gt_pairs: mirrored pairs per symmetric object.
        sdf_pool: SDF points per sample.
    """

    def __init__(self, gt_rays: int = 48000, gt_pairs: int = 4096, sdf_pool: int = 16384):
        self.gt_rays, self.gt_pairs, self.sdf_pool = int(gt_rays), int(gt_pairs), int(sdf_pool)

    def object_normalised(self, rec: Record, obj_to_n: np.ndarray) -> trimesh.Trimesh:
        """The record's object mesh in the normalised frame (winding kept outward under a reflection)."""
        import trimesh

        m = rec.load_mesh()
        v = np.asarray(m.vertices, dtype=np.float64) @ obj_to_n[:3, :3].T + obj_to_n[:3, 3]
        f = np.asarray(m.faces)
        if np.linalg.det(obj_to_n[:3, :3]) < 0:
            f = f[:, [0, 2, 1]]
        return trimesh.Trimesh(v, f, process=False)

    def _cache_path(self, rec: Record, kind: str) -> Path | None:
        if rec.cache_dir is None or rec.cache_key is None:
            return None
        return Path(rec.cache_dir) / kind / f"{rec.cache_key}.npz"

    def rays(self, rec: Record, obj_to_n: np.ndarray) -> dict:
        """Ground-truth rays (synthetic ``rays.npz`` keys): given, cached, or cast now."""
        if rec.rays is not None:
            return rec.rays
        from ddfho.ddf.ground_truth import ground_truth_arrays
        from ddfho.shapes import find_symmetry

        path = self._cache_path(rec, "rays")
        check = {"version": np.array(CACHE_VERSION), "object_to_normalised": obj_to_n,
                 "n": np.array(self.gt_rays)}
        data = _load_cache(path, check)
        if data is not None:
            return data
        mesh_n = self.object_normalised(rec, obj_to_n)
        rng = np.random.default_rng([_seed_of(rec.cache_key or str(rec.index)), 1])
        sym = find_symmetry(mesh_n.vertices, mesh_n.faces, rng=0)
        plane = (sym.normal, sym.offset) if sym.symmetric else None
        data = {**check, **ground_truth_arrays(mesh_n, rng, self.gt_rays, plane, self.gt_pairs)}
        _save_cache(path, data)
        return data

    def sdf_points(self, rec: Record, obj_to_n: np.ndarray) -> dict:
        """SDF query points (pool, 3) and GT (pool,) in the normalised frame, cached."""
        from ddfho.ddf.sampling import surface_points, uniform_ball
        from ddfho.geometry.frames import NORMALISED_SCALE
        from ddfho.grasp.sdf import ObjectSDF

        path = self._cache_path(rec, "sdf")
        check = {"version": np.array(CACHE_VERSION), "object_to_normalised": obj_to_n,
                 "n": np.array(self.sdf_pool)}
        data = _load_cache(path, check)
        if data is not None:
            return data
        mesh_n = self.object_normalised(rec, obj_to_n)
        rng = np.random.default_rng([_seed_of(rec.cache_key or str(rec.index)), 2])
        n = self.sdf_pool
        n_coarse, n_fine = int(0.4 * n), int(0.4 * n)
        n_uni = n - n_coarse - n_fine
        surf, _ = surface_points(mesh_n, rng, n_coarse + n_fine)
        s = NORMALISED_SCALE
        sigma = np.concatenate([np.full(n_coarse, 0.01 / s), np.full(n_fine, 0.002 / s)])[:, None]
        pts = np.concatenate([surf + rng.standard_normal(surf.shape) * sigma, uniform_ball(rng, n_uni, 1.0)])
        pts = pts[rng.permutation(len(pts))]
        import trimesh

        mesh_m = trimesh.Trimesh(mesh_n.vertices * s, mesh_n.faces, process=False)  # metres (shifted frame)
        field_ = ObjectSDF(mesh_m, max_cells=4, surface_samples=60000, seed=0)
        sdf = field_.exact(pts * s, truncate=10.0) / s
        data = {**check, "points": pts.astype(np.float32), "sdf": sdf.astype(np.float32)}
        _save_cache(path, data)
        return data
