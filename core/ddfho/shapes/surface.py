"""A user mesh's own appearance (texture image + UVs, or vertex colours), read from
the file and carried onto the faces ddfho keeps (after merging, hole filling or a
volumetric rebuild).  No bpy here; :mod:`ddfho.render.object_material` turns an
:class:`ObjectSurface` into a Blender material.

Everything is stored per face corner, aligned with the object's ``faces``: corner
``k`` of face ``i`` is ``[i, k]``.  UVs follow the OBJ / Blender convention (origin at
the image's bottom-left, v up); images are rows top to bottom (as PIL reads them);
colours are sRGB in 0..1.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Textures larger than this (pixels a side) are scaled down when read: renders are
#: a few hundred pixels across, and a 2K image keeps Blender's upload quick.
MAX_TEXTURE_SIZE = 2048


@dataclass(eq=False)
class ObjectSurface:
    """The file's own look, per face corner.

    kind: ``"texture"`` (``corner_uv`` + ``image``) or ``"colors"`` (``corner_color``).
    corner_uv: (F, 3, 2) float32 UVs, or None.
    image: (H, W, 4) uint8 RGBA, sRGB, rows top to bottom, or None.
    corner_color: (F, 3, 4) float32 sRGB RGBA in 0..1, or None.
    """

    kind: str
    corner_uv: np.ndarray | None = None
    image: np.ndarray | None = None
    corner_color: np.ndarray | None = None

    @property
    def num_faces(self) -> int:
        return len(self.corner_uv if self.kind == "texture" else self.corner_color)

    def corners(self) -> np.ndarray:
        """(F, 3, C) the per-corner attribute being carried (UVs or colours)."""
        return self.corner_uv if self.kind == "texture" else self.corner_color

    def with_corners(self, values: np.ndarray) -> ObjectSurface:
        if self.kind == "texture":
            return ObjectSurface("texture", corner_uv=values.astype(np.float32), image=self.image)
        return ObjectSurface("colors", corner_color=np.clip(values, 0.0, 1.0).astype(np.float32))

    def corner_colors(self) -> np.ndarray:
        """(F, 3, 3) sRGB 0..1 colour shown at each face corner (texture: nearest texel)."""
        if self.kind == "colors":
            return self.corner_color[..., :3]
        h, w = self.image.shape[:2]
        uv = self.corner_uv % 1.0
        px = np.clip((uv[..., 0] * w).astype(int), 0, w - 1)
        py = np.clip(((1.0 - uv[..., 1]) * h).astype(int), 0, h - 1)
        return self.image[py, px, :3] / 255.0


def _rgba(image) -> np.ndarray:
    from PIL import Image

    im = image.convert("RGBA")
    if max(im.size) > MAX_TEXTURE_SIZE:
        scale = MAX_TEXTURE_SIZE / max(im.size)
        im = im.resize((max(1, round(im.size[0] * scale)), max(1, round(im.size[1] * scale))), Image.LANCZOS)
    return np.asarray(im, dtype=np.uint8).copy()


def _to_linear(c: np.ndarray) -> np.ndarray:
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def _to_srgb(c: np.ndarray) -> np.ndarray:
    c = np.clip(c, 0.0, 1.0)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * c ** (1 / 2.4) - 0.055)


def _factor(material) -> np.ndarray | None:
    """glTF baseColorFactor as (4,) float 0..1 when it is not white, else None."""
    f = getattr(material, "baseColorFactor", None)
    if f is None:
        return None
    f = np.asarray(f, dtype=np.float64)
    if f.max() > 1.0:
        f = f / 255.0
    return None if np.allclose(f, 1.0) else f


def read_surface(mesh) -> ObjectSurface | None:
    """The appearance a trimesh read with ``process=False`` carries, or None (no
    texture image with UVs, no vertex/face colours: the render then uses a procedural
    material).  glTF's ``baseColorFactor`` multiplies the texture (in linear light)."""
    visual = getattr(mesh, "visual", None)
    if visual is None:
        return None
    faces = np.asarray(mesh.faces, dtype=np.int64)
    kind = getattr(visual, "kind", None)
    if kind == "texture":
        material = getattr(visual, "material", None)
        image = getattr(material, "baseColorTexture", None) or getattr(material, "image", None)
        uv = getattr(visual, "uv", None)
        if image is None or uv is None or len(uv) != len(mesh.vertices):
            return None
        rgba = _rgba(image)
        factor = _factor(material)
        if factor is not None:
            lin = _to_linear(rgba[..., :3] / 255.0) * factor[:3]
            rgba[..., :3] = np.clip(np.rint(255.0 * _to_srgb(lin)), 0, 255).astype(np.uint8)
        return ObjectSurface("texture", corner_uv=np.asarray(uv, dtype=np.float32)[faces], image=rgba)
    if kind in ("vertex", "face"):
        if kind == "vertex":
            colors = np.asarray(visual.vertex_colors, dtype=np.float32)[faces] / 255.0
        else:
            colors = np.repeat(np.asarray(visual.face_colors, dtype=np.float32)[:, None] / 255.0, 3, axis=1)
        if np.ptp(colors[..., :3].reshape(-1, 3), axis=0).max() < 1e-6 and np.allclose(colors[0, 0, :3], 102 / 255):
            return None  # trimesh's default grey, not the file's colour
        return ObjectSurface("colors", corner_color=colors.astype(np.float32))
    return None


def _barycentric(points: np.ndarray, tris: np.ndarray) -> np.ndarray:
    """(N, 3) barycentric coordinates of points (N, 3) projected onto triangles
    (N, 3, 3), clamped into the triangle (non-negative, summing to one)."""
    a, b, c = tris[:, 0], tris[:, 1], tris[:, 2]
    v0, v1, v2 = b - a, c - a, points - a
    d00 = np.einsum("ij,ij->i", v0, v0)
    d01 = np.einsum("ij,ij->i", v0, v1)
    d11 = np.einsum("ij,ij->i", v1, v1)
    d20 = np.einsum("ij,ij->i", v2, v0)
    d21 = np.einsum("ij,ij->i", v2, v1)
    den = d00 * d11 - d01 * d01
    ok = np.abs(den) > 1e-30
    den = np.where(ok, den, 1.0)
    v = np.where(ok, (d11 * d20 - d01 * d21) / den, 1 / 3)
    w = np.where(ok, (d00 * d21 - d01 * d20) / den, 1 / 3)
    bary = np.clip(np.stack([1.0 - v - w, v, w], axis=1), 0.0, None)
    return bary / np.maximum(bary.sum(1, keepdims=True), 1e-12)


def transfer_surface(surface: ObjectSurface, source_triangles: np.ndarray, triangles: np.ndarray,
                     source_face: np.ndarray | None = None) -> ObjectSurface:
    """Carry ``surface`` (aligned with ``source_triangles`` (F0, 3, 3)) onto new faces
    ``triangles`` (F, 3, 3) in the same frame.

    Each new face takes one source face (``source_face[i]`` when given and >= 0, else
    the source face nearest its centroid) and interpolates that face's corner values
    at its own corners' barycentric coordinates (clamped into the source triangle), so
    a face never mixes two UV islands.
    """
    from scipy.spatial import cKDTree

    n = len(triangles)
    src = np.full(n, -1, dtype=np.int64) if source_face is None else np.asarray(source_face, dtype=np.int64).copy()
    missing = src < 0
    if missing.any():
        import trimesh

        soup = trimesh.Trimesh(source_triangles.reshape(-1, 3), np.arange(3 * len(source_triangles)).reshape(-1, 3),
                               process=False)
        pts, fid = trimesh.sample.sample_surface(soup, 200000, seed=0)
        pts = np.vstack([pts, source_triangles.mean(axis=1)])
        fid = np.concatenate([fid, np.arange(len(source_triangles))])
        _, nearest = cKDTree(pts).query(triangles[missing].mean(axis=1), workers=-1)
        src[missing] = fid[nearest]
    corners = surface.corners()[src]  # (F, 3, C) the source face's values
    tris = source_triangles[src]
    out = np.empty((n, 3, corners.shape[-1]), dtype=np.float64)
    for k in range(3):
        bary = _barycentric(triangles[:, k], tris)
        out[:, k] = np.einsum("ij,ijc->ic", bary, corners)
    return surface.with_corners(out)
