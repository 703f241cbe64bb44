"""User meshes: find them in a folder, read, repair and normalise them like the
procedural objects (``docs/shapes.md``).

Normalisation: the bounding box is centred at the origin.  A mesh whose largest
extent is already in [0.02, 0.6] is taken to be in metres and keeps its size;
anything else (ShapeNet's unit-normalised models, millimetres, ...) is rescaled so
that its largest extent is drawn from the category's size range.
"""

from __future__ import annotations

import logging
import os
import zlib
from pathlib import Path

import numpy as np

from ddfho.errors import DdfhoError
from ddfho.shapes.categories import GENERIC_SIZE_RANGE, SIZE_RANGES, canonical_category, match_category
from ddfho.shapes.object_mesh import ObjectMesh
from ddfho.shapes.repair import repair
from ddfho.shapes.seeding import as_generator
from ddfho.shapes.symmetry import find_symmetry

logger = logging.getLogger(__name__)

#: File types read (case-insensitive).
SUPPORTED_SUFFIXES: tuple[str, ...] = (".obj", ".ply", ".stl", ".glb", ".gltf", ".off")
#: Largest extents (m) taken to be metres already.
METRE_RANGE: tuple[float, float] = (0.02, 0.6)
#: Axis names accepted for ``up``.
_AXES = {"x": 0, "y": 1, "z": 2}


def scan_objects(directory: str | os.PathLike) -> list[Path]:
    """Mesh files under ``directory`` (recursive, hidden entries skipped), sorted by
    relative path.  Raises :class:`DdfhoError` if the folder is missing or holds none."""
    root = Path(directory)
    if not root.is_dir():
        raise DdfhoError(f"object folder '{root}' does not exist; pass the folder that holds your mesh files")
    files = [
        p for p in root.rglob("*")
        if p.suffix.lower() in SUPPORTED_SUFFIXES and p.is_file()
        and not any(part.startswith(".") for part in p.relative_to(root).parts)
    ]
    if not files:
        raise DdfhoError(f"object folder '{root}' holds no meshes; put {', '.join(SUPPORTED_SUFFIXES)} files in it")
    return sorted(files, key=lambda p: p.relative_to(root).as_posix())


def read_mesh(path: str | os.PathLike):
    """Read a file as one triangle mesh (a scene's parts are concatenated, with their
    transforms), without any processing.  Raises :class:`DdfhoError` naming the file
    when it is missing, empty, unreadable or holds no triangles."""
    import trimesh

    path = Path(path)
    if not path.is_file():
        raise DdfhoError(f"object file '{path}' does not exist; check the path")
    if path.suffix.lower() not in SUPPORTED_SUFFIXES:
        raise DdfhoError(f"cannot read '{path}': '{path.suffix}' is not a mesh format; use {', '.join(SUPPORTED_SUFFIXES)}")
    if path.stat().st_size == 0:
        raise DdfhoError(f"object file '{path}' is empty; export the mesh again")
    try:
        mesh = trimesh.load(path, force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types for corrupt files
        reason = " ".join(f"{type(exc).__name__}: {exc}".split())[:160]
        raise DdfhoError(f"cannot read object file '{path}' ({reason}); export it again as {path.suffix.lower()}") from exc
    faces = getattr(mesh, "faces", None)
    if faces is None or len(faces) == 0:
        raise DdfhoError(f"object file '{path}' holds no triangles; export a triangle mesh")
    if not np.all(np.isfinite(np.asarray(mesh.vertices))):
        raise DdfhoError(f"object file '{path}' has NaN or infinite vertex coordinates; fix the mesh and export it again")
    return mesh


def _rotation_to_z(up: str) -> np.ndarray | None:
    """3x3 rotation taking the named axis ("x", "-y", ...) to +z; None for "z"."""
    key = str(up).strip().lower()
    sign = -1.0 if key.startswith("-") else 1.0
    axis = _AXES.get(key.lstrip("+-"))
    if axis is None:
        raise DdfhoError(f"up axis '{up}' is not one of x, y, z, -x, -y, -z; use e.g. up='y' for ShapeNet or glTF models")
    if axis == 2 and sign > 0:
        return None
    import trimesh

    a = np.zeros(3)
    a[axis] = sign
    return trimesh.geometry.align_vectors(a, [0.0, 0.0, 1.0])[:3, :3]


def _size_range(category: str | None) -> tuple[float, float]:
    return SIZE_RANGES.get(category, GENERIC_SIZE_RANGE)


def normalise(vertices: np.ndarray, size_range: tuple[float, float], rng: np.random.Generator) -> np.ndarray:
    """Centre the bounding box at the origin and fix the units (see module docstring).

    Args:
        vertices: (V, 3) float, file units.
        size_range: (lo, hi) metres for the largest extent when rescaling.
        rng: draws the target size (only used when rescaling).
    Returns:
        (V, 3) float64 metres.
    """
    v = np.asarray(vertices, dtype=np.float64)
    lo, hi = v.min(axis=0), v.max(axis=0)
    v = v - 0.5 * (lo + hi)
    largest = float((hi - lo).max())
    if not largest > 0:
        raise DdfhoError("the mesh has zero size (all vertices coincide); give a mesh with real extent")
    if METRE_RANGE[0] <= largest <= METRE_RANGE[1]:
        return v
    return v * (float(rng.uniform(*size_range)) / largest)


def load_object(path: str | os.PathLike, category: str | None = None, rng=None, up: str = "z") -> ObjectMesh:
    """Read, repair and normalise a user mesh.

    Args:
        path: .obj, .ply, .stl, .glb, .gltf or .off file.
        category: its category (aliases allowed); if None, the parent folder's name is
            used when it names a category, else the category is ``"unknown"``.
        rng: int seed or numpy Generator for the size drawn when the units are rescaled;
            None seeds from the file name (deterministic).
        up: the file's up axis (``"y"`` for ShapeNet / glTF); it is turned to +z.

    Returns:
        :class:`ObjectMesh` (vertices metres, bounding box centred).  A mesh that stays
        open after repair is kept with ``watertight=False`` and a logged warning.
    Raises:
        DdfhoError: the file is missing, empty, unreadable or holds no triangles.
    """
    path = Path(path)
    if category is not None:
        category = canonical_category(category)
    else:
        category = match_category(path.parent.name)
    if rng is None:
        rng = np.random.default_rng(zlib.crc32(path.name.encode("utf-8")))
    else:
        rng = as_generator(rng)[0]
    rotation = _rotation_to_z(up)

    mesh = repair(read_mesh(path))
    if len(mesh.faces) == 0:
        raise DdfhoError(f"object file '{path}' holds only degenerate triangles; export a real mesh")
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    if rotation is not None:
        vertices = vertices @ rotation.T
    vertices = normalise(vertices, _size_range(category), rng)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    watertight = bool(mesh.is_watertight and mesh.is_winding_consistent)
    if not watertight:
        logger.warning("%s: mesh is still open after repair; kept with watertight=False "
                       "(inside tests and volumes on it are unreliable)", path)
    return ObjectMesh(
        vertices=vertices,
        faces=faces,
        category=category or "unknown",
        instance_id=path.stem,
        symmetry=find_symmetry(vertices, faces),
        source=str(path),
        watertight=watertight,
    )
