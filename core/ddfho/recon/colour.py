"""Vertex colours of a reconstructed object from the photo it came from.

:func:`vertex_colours`, all in the OpenCV camera frame (metres) of the photo:

1. Each vertex is projected with ``K`` (pixel centres at integer coordinates,
   docs/conventions.md) and the photo sampled there bilinearly.
2. A vertex takes that colour only where the photo **sees** it: in front of the camera,
   inside the image, facing the camera (its normal within about 84 degrees of the view
   ray), and not hidden: the first hit of the ray from the camera centre towards it,
   against the object itself and the occluders (the hand's mesh), is the vertex itself
   (Embree ray casting).  So the hand's skin is never painted on the object.
3. Every other vertex (the far side, parts behind the fingers) takes the colour of the
   nearest seen vertex (3-D distance), a plausible fill for the mostly uniform or
   rotationally repeated colours of held objects.  With no vertex seen, all are grey.

Returns RGBA uint8 per vertex (alpha 255), as ``.ply`` and ``.glb`` store them.
"""

from __future__ import annotations

import numpy as np

from ddfho.errors import DdfhoError

__all__ = ["vertex_colours", "seen_vertices", "UNSEEN_GREY"]

#: Colour of every vertex when the photo sees none of them.
UNSEEN_GREY = (160, 160, 160, 255)


def seen_vertices(vertices: np.ndarray, faces: np.ndarray, normals: np.ndarray, K: np.ndarray, width: int,
                  height: int, occluders=(), min_facing: float = 0.1, tolerance: float = 1.5e-3):
    """Which vertices the photo sees (module docstring, step 2) and their pixel
    coordinates: (seen (V,) bool, uv (V, 2) float64).  ``occluders``: (vertices,
    faces) meshes in the camera frame that may hide the object (the hand);
    ``tolerance``: metres by which a first hit may fall short of the vertex."""
    import trimesh

    from ddfho.ddf.casting import RayCaster

    v = np.asarray(vertices, dtype=np.float64)
    n = np.asarray(normals, dtype=np.float64)
    K = np.asarray(K, dtype=np.float64)
    z = v[:, 2]
    safe_z = np.where(z > 1e-9, z, 1.0)
    uv = np.stack([K[0, 0] * v[:, 0] / safe_z + K[0, 1] * v[:, 1] / safe_z + K[0, 2],
                   K[1, 1] * v[:, 1] / safe_z + K[1, 2]], axis=1)
    dist = np.linalg.norm(v, axis=1)
    view = v / np.maximum(dist, 1e-12)[:, None]
    ok = (z > 1e-9) & (uv[:, 0] >= -0.5) & (uv[:, 0] <= width - 0.5) & (uv[:, 1] >= -0.5) & (uv[:, 1] <= height - 0.5)
    ok &= -np.einsum("ij,ij->i", n, view) > min_facing
    if ok.any():
        parts = [(v, np.asarray(faces, dtype=np.int64))] + [(np.asarray(a, dtype=np.float64), np.asarray(b))
                                                            for a, b in occluders]
        verts = np.concatenate([p[0] for p in parts])
        offsets = np.cumsum([0] + [len(p[0]) for p in parts[:-1]])
        tris = np.concatenate([p[1] + o for p, o in zip(parts, offsets)])
        scene = trimesh.Trimesh(verts, tris, process=False)
        idx = np.nonzero(ok)[0]
        hit, first = RayCaster(scene, t_min=0.0).cast(np.zeros((len(idx), 3)), view[idx])
        ok[idx] = ~hit | (first >= dist[idx] - tolerance)
    return ok, uv


def _bilinear(image: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """(N, C) samples of ``image`` (H, W, C) at pixel coordinates ``uv`` (N, 2)."""
    from scipy.ndimage import map_coordinates

    img = np.asarray(image, dtype=np.float64)
    coords = np.stack([uv[:, 1], uv[:, 0]])
    return np.stack([map_coordinates(img[..., c], coords, order=1, mode="nearest") for c in range(img.shape[2])], 1)


def vertex_colours(vertices, faces, normals, image, K, occluders=(), min_facing: float = 0.1) -> np.ndarray:
    """(V, 4) uint8 RGBA colour per vertex from the photo (module docstring).

    vertices, normals: (V, 3) camera frame (metres, OpenCV), unit outward normals;
    faces: (F, 3); image: (H, W, 3) uint8 RGB, the photo ``K`` belongs to;
    occluders: (vertices, faces) meshes in the camera frame (the hand).
    """
    from scipy.spatial import cKDTree

    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] < 3:
        raise DdfhoError(f"colours need an (H, W, 3) RGB photo, got shape {img.shape}")
    v = np.asarray(vertices, dtype=np.float64)
    out = np.empty((len(v), 4), dtype=np.uint8)
    out[:] = UNSEEN_GREY
    if len(v) == 0:
        return out
    seen, uv = seen_vertices(v, faces, normals, K, img.shape[1], img.shape[0], occluders, min_facing)
    if not seen.any():
        return out
    rgb = np.clip(np.rint(_bilinear(img[..., :3], uv[seen])), 0, 255).astype(np.uint8)
    out[seen, :3] = rgb
    if (~seen).any():
        _, nearest = cKDTree(v[seen]).query(v[~seen], k=1, workers=-1)
        out[~seen, :3] = rgb[nearest]
    return out
