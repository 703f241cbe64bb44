"""The object mesh record every part of ddfho passes around, and saving it."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ddfho.shapes.symmetry import Symmetry


@dataclass(eq=False)
class ObjectMesh:
    """A triangle mesh of one object in its canonical frame (``docs/shapes.md``).

    Attributes:
        vertices: (V, 3) float64, metres; the bounding box is centred at the origin.
        faces: (F, 3) int64 vertex indices, counter-clockwise seen from outside
            (normals point outward).
        category: one of :data:`ddfho.shapes.CATEGORIES`, or ``"unknown"`` for a user
            mesh whose category was not given and not found in its folder name.
        instance_id: a name for this instance (e.g. ``"bottle-42"`` or a file stem).
        symmetry: the best reflective plane (:func:`ddfho.shapes.find_symmetry`), or None.
        source: ``"procedural"`` or the path of the user file it was loaded from.
        watertight: always True for what ddfho builds (kept for older callers).
        rebuilt: why a user mesh was rebuilt volumetrically (``"open"``,
            ``"overlapping parts"``, ...; :mod:`ddfho.shapes.watertight`), or None.
        surface: the file's own appearance per face corner
            (:class:`ddfho.shapes.surface.ObjectSurface`), or None (procedural look).
        file_to_object: (4, 4) similarity taking the user file's coordinates to
            ``vertices`` (up axis turned, centred, scaled), or None (procedural).
    """

    vertices: np.ndarray
    faces: np.ndarray
    category: str
    instance_id: str
    symmetry: Symmetry | None
    source: str
    watertight: bool = True
    rebuilt: str | None = None
    surface: object | None = None
    file_to_object: np.ndarray | None = None

    def __post_init__(self):
        self.vertices = np.ascontiguousarray(self.vertices, dtype=np.float64)
        self.faces = np.ascontiguousarray(self.faces, dtype=np.int64)

    @property
    def extents(self) -> np.ndarray:
        """(3,) bounding-box size along x, y, z in metres."""
        return self.vertices.max(axis=0) - self.vertices.min(axis=0)

    def to_trimesh(self):
        """A :class:`trimesh.Trimesh` over copies of the arrays (no processing)."""
        import trimesh

        return trimesh.Trimesh(self.vertices.copy(), self.faces.copy(), process=False)


def save_object(obj: ObjectMesh, path: str | os.PathLike) -> Path:
    """Write ``obj``'s mesh atomically; the format follows the suffix (.ply, .obj, .stl, .glb, .off).

    Metadata (category, symmetry) is not stored.  Returns the path written.
    """
    from ddfho.io_utils import write_mesh

    return write_mesh(path, obj.vertices, obj.faces)
