"""Objects to hold: procedural generators for the eight ObMan categories, user-mesh
loading and normalisation, and the reflective-symmetry test.

All lengths are metres.  Every object comes in a canonical frame (bounding box
centred at the origin; see ``docs/shapes.md``) as an :class:`ObjectMesh`.

- :func:`generate` (category, seed) -> a watertight, randomised procedural object.
- :func:`load_object`, :func:`scan_objects`: user meshes (OBJ/PLY/STL/GLB/GLTF/OFF).
- :class:`ObjectSource`: objects by (index, seed), procedural or from a folder.
- :func:`find_symmetry` -> :class:`Symmetry`: best mirror plane and the paper's
  Chamfer < 1e-3 verdict (on the object scaled to unit bounding-sphere radius).
"""

from ddfho.shapes.categories import CATEGORIES, GENERIC_SIZE_RANGE, SIZE_RANGES
from ddfho.shapes.generate import generate
from ddfho.shapes.object_mesh import ObjectMesh, save_object
from ddfho.shapes.source import ObjectSource
from ddfho.shapes.symmetry import SYMMETRY_THRESHOLD, Symmetry, find_symmetry
from ddfho.shapes.user_mesh import SUPPORTED_SUFFIXES, load_object, scan_objects

__all__ = [
    "CATEGORIES",
    "SIZE_RANGES",
    "GENERIC_SIZE_RANGE",
    "SUPPORTED_SUFFIXES",
    "SYMMETRY_THRESHOLD",
    "ObjectMesh",
    "ObjectSource",
    "Symmetry",
    "find_symmetry",
    "generate",
    "load_object",
    "save_object",
    "scan_objects",
]
