"""User meshes: find them in a folder, read, repair and normalise them like the
procedural objects (``docs/shapes.md``).

Normalisation: the bounding box is centred at the origin.  With a given ``scale``
(metres per file unit, or a unit name: m, cm, mm, in, ft) the mesh is scaled by it;
without one, a mesh whose largest extent is already in [0.02, 0.6] is taken to be in
metres and keeps its size, and anything else (ShapeNet's unit-normalised models,
millimetres, ...) is rescaled so that its largest extent is drawn from the
category's size range.

A mesh the light repair leaves open, inconsistently wound or made of overlapping
closed parts is rebuilt closed (:func:`ddfho.shapes.watertight.rebuild_watertight`);
its texture or vertex colours are carried onto the faces kept
(:mod:`ddfho.shapes.surface`).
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
from ddfho.shapes.surface import read_surface, transfer_surface
from ddfho.shapes.symmetry import find_symmetry
from ddfho.shapes.watertight import rebuild_reason, rebuild_watertight

logger = logging.getLogger(__name__)

#: File types read (case-insensitive).
SUPPORTED_SUFFIXES: tuple[str, ...] = (".obj", ".ply", ".stl", ".glb", ".gltf", ".off")
#: Largest extents (m) taken to be metres already.
METRE_RANGE: tuple[float, float] = (0.02, 0.6)
#: Largest extents (m) accepted for a mesh scaled by an explicit ``scale``.
SCALED_RANGE: tuple[float, float] = (0.01, 1.0)
#: Unit names accepted for ``scale`` (metres per unit).
UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001, "in": 0.0254, "ft": 0.3048}
#: A mesh thinner than this fraction of its largest extent along some axis is flat.
FLAT_FRACTION = 1e-4
#: Axis names accepted for ``up``.
_AXES = {"x": 0, "y": 1, "z": 2}


def parse_scale(scale) -> float | None:
    """Metres per file unit from a number, a numeric string or a unit name
    (:data:`UNITS`); None / "auto" for the automatic size rule."""
    if scale is None or (isinstance(scale, str) and scale.strip().lower() in ("", "auto")):
        return None
    if isinstance(scale, str):
        key = scale.strip().lower()
        if key in UNITS:
            return UNITS[key]
        try:
            scale = float(key)
        except ValueError:
            raise DdfhoError(f"scale '{scale}' is neither a number nor a unit; use metres per file unit "
                             f"(e.g. 0.001) or one of {', '.join(UNITS)}, or auto") from None
    if isinstance(scale, bool) or not isinstance(scale, (int, float, np.integer, np.floating)) \
            or not np.isfinite(scale) or scale <= 0:
        raise DdfhoError(f"scale {scale!r} must be a positive number of metres per file unit (e.g. 0.001 for mm)")
    return float(scale)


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


def normalise(vertices: np.ndarray, size_range: tuple[float, float], rng: np.random.Generator,
              scale: float | None = None) -> tuple[np.ndarray, float, np.ndarray]:
    """Centre the bounding box at the origin and fix the units (see module docstring).

    Args:
        vertices: (V, 3) float, file units.
        size_range: (lo, hi) metres for the largest extent when rescaling.
        rng: draws the target size (only used when rescaling).
        scale: metres per file unit (from :func:`parse_scale`); None: automatic.
    Returns:
        ``(v, k, c)``: (V, 3) float64 metres ``v = k (vertices - c)``, the factor ``k``
        and the (3,) centre ``c`` (file units).
    """
    v = np.asarray(vertices, dtype=np.float64)
    lo, hi = v.min(axis=0), v.max(axis=0)
    c = 0.5 * (lo + hi)
    v = v - c
    largest = float((hi - lo).max())
    if not largest > 0:
        raise DdfhoError("the mesh has zero size (all vertices coincide); give a mesh with real extent")
    if scale is not None:
        size = largest * scale
        if not SCALED_RANGE[0] <= size <= SCALED_RANGE[1]:
            raise DdfhoError(f"at scale {scale:g} m per unit the object is {size:.4g} m across, outside "
                             f"{SCALED_RANGE[0]}-{SCALED_RANGE[1]} m; check the file's units (e.g. scale mm) "
                             "or leave the scale out to size it automatically")
        return v * scale, scale, c
    if METRE_RANGE[0] <= largest <= METRE_RANGE[1]:
        return v, 1.0, c
    k = float(rng.uniform(*size_range)) / largest
    return v * k, k, c


def load_object(path: str | os.PathLike, category: str | None = None, rng=None, up: str = "z",
                scale=None) -> ObjectMesh:
    """Read, repair (rebuilding it closed when needed) and normalise a user mesh.

    Args:
        path: .obj, .ply, .stl, .glb, .gltf or .off file.
        category: its category (aliases allowed); if None, the parent folder's name is
            used when it names a category, else the category is ``"unknown"``.
        rng: int seed or numpy Generator for the size drawn when the units are rescaled;
            None seeds from the file name (deterministic).
        up: the file's up axis (``"y"`` for ShapeNet / glTF); it is turned to +z.
        scale: metres per file unit, or a unit name ("mm", "cm", "in", ...); None or
            "auto": the automatic size rule (module docstring).

    Returns:
        :class:`ObjectMesh` (vertices metres, bounding box centred, closed, outward
        winding); ``rebuilt`` says why it was rebuilt, ``surface`` holds the file's
        texture or vertex colours.
    Raises:
        DdfhoError: the file is missing, empty, unreadable, holds no (non-degenerate)
            triangles or is flat; the scale makes it implausibly small or large.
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
    scale = parse_scale(scale)

    raw = read_mesh(path)
    try:
        surface = read_surface(raw)
    except Exception as exc:  # a texture trimesh cannot decode: render procedurally
        logger.warning("%s: its texture/colours could not be read (%s); a procedural material is used", path, exc)
        surface = None
    mesh, source = repair(raw, return_source=True)
    if len(mesh.faces) == 0:
        raise DdfhoError(f"object file '{path}' holds only degenerate triangles; export a real mesh")
    extents = mesh.extents
    if extents.min() <= FLAT_FRACTION * extents.max():
        axis = "xyz"[int(np.argmin(extents))]
        raise DdfhoError(f"object file '{path}' is flat (no thickness along {axis}), so it has no volume; give it "
                         "thickness (e.g. Blender's Solidify modifier) and export it again")
    reason = rebuild_reason(mesh)
    if reason is not None:
        mesh, info = rebuild_watertight(mesh, reason)
        source = None
        logger.info("%s: %s after light repair; rebuilt closed on a %.3g-unit grid in %.1f s (%d faces)",
                    path, reason, info.cell, info.seconds, len(mesh.faces))
    if surface is not None:
        raw_tris = np.asarray(raw.vertices, dtype=np.float64)[np.asarray(raw.faces, dtype=np.int64)]
        surface = transfer_surface(surface, raw_tris, np.asarray(mesh.triangles), source)
    turned = np.asarray(mesh.vertices, dtype=np.float64)
    if rotation is not None:
        turned = turned @ rotation.T
    vertices, k, centre = normalise(turned, _size_range(category), rng, scale)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    file_to_object = np.eye(4)
    file_to_object[:3, :3] = k * (np.eye(3) if rotation is None else rotation)
    file_to_object[:3, 3] = -k * centre
    return ObjectMesh(
        vertices=vertices,
        faces=faces,
        category=category or "unknown",
        instance_id=path.stem,
        symmetry=find_symmetry(vertices, faces),
        source=str(path),
        watertight=True,
        rebuilt=reason,
        surface=surface,
        file_to_object=file_to_object,
    )
