"""Ray sets on disk: one compressed ``.npz`` per object, written atomically.

Keys (format version 1):

``format`` ("ddfho-rayset"), ``format_version`` (int, 1), ``origins`` (N, 3) float32,
``dirs`` (N, 3) float32, ``kind`` (N,) uint8, ``domain_radius`` (float64 scalar),
``has_gt`` (bool scalar) and, when ``has_gt``, ``hit`` (N,) bool and ``dist`` (N,)
float32 (normalised units, 0 for misses). Everything is in the hand's normalised
frame. Loading never unpickles; a file of another version, with keys missing or
with inconsistent shapes raises :class:`~ddfho.errors.DdfhoError`.

:func:`compact_rays_of` serves training: a synthetic sample's ``rays.npz`` through an
uncompressed float16 copy (``DIR/cache/rays16/<id>.npz``), so a step does not
decompress 1.4 MB per sample.
"""

from __future__ import annotations

import os
import zipfile
from pathlib import Path

import numpy as np

from ddfho.ddf.rayset import RaySet
from ddfho.errors import DdfhoError
from ddfho.io_utils import atomic_path

FORMAT_NAME = "ddfho-rayset"
FORMAT_VERSION = 1
_REQUIRED = ("format", "format_version", "origins", "dirs", "kind", "domain_radius", "has_gt")


def save_rayset(path: str | os.PathLike, rays: RaySet) -> Path:
    """Write ``rays`` to ``path`` (compressed npz; the file is complete or absent)."""
    if not isinstance(rays, RaySet):
        raise DdfhoError(f"save_rayset needs a RaySet, got {type(rays).__name__}")
    arrays = {
        "format": np.array(FORMAT_NAME),
        "format_version": np.array(FORMAT_VERSION, dtype=np.int64),
        "origins": rays.origins,
        "dirs": rays.dirs,
        "kind": rays.kind,
        "domain_radius": np.array(rays.domain_radius, dtype=np.float64),
        "has_gt": np.array(rays.has_gt),
    }
    if rays.has_gt:
        arrays["hit"] = rays.hit
        arrays["dist"] = rays.dist
    path = Path(path)
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:  # a file object: numpy won't append ".npz" to the name
            np.savez_compressed(fh, **arrays)
    return path


def load_rayset(path: str | os.PathLike) -> RaySet:
    """Read a ray set written by :func:`save_rayset`."""
    path = Path(path)
    if not path.is_file():
        raise DdfhoError(f"ray file {path} does not exist; generate it with ddfho.ddf.generate_ground_truth")
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (zipfile.BadZipFile, OSError, ValueError, EOFError) as exc:
        raise DdfhoError(f"{path} is not a readable ray file (.npz): {exc}; regenerate it") from None
    missing = [k for k in _REQUIRED if k not in data]
    if missing:
        raise DdfhoError(f"{path} is missing {', '.join(missing)}; it is not a ddfho ray file, regenerate it")
    if str(data["format"]) != FORMAT_NAME:
        raise DdfhoError(f"{path} has format {str(data['format'])!r}, expected {FORMAT_NAME!r}; regenerate it")
    try:
        version = int(data["format_version"])
    except (TypeError, ValueError):
        version = None
    if version != FORMAT_VERSION:
        raise DdfhoError(
            f"{path} is ray-file format version {version}, this ddfho reads version {FORMAT_VERSION}; regenerate it"
        )
    hit = dist = None
    if bool(data["has_gt"]):
        gone = [k for k in ("hit", "dist") if k not in data]
        if gone:
            raise DdfhoError(f"{path} says it has ground truth but lacks {', '.join(gone)}; regenerate it")
        hit, dist = data["hit"], data["dist"]
    try:
        return RaySet(data["origins"], data["dirs"], data["kind"], hit, dist, float(data["domain_radius"]))
    except DdfhoError as exc:
        raise DdfhoError(f"{path}: {exc}; regenerate it") from None


# ----------------------------------------------------------------------------- compact training copies
#: Version of the compact copies written by :func:`compact_rays_of`.
COMPACT_VERSION = 1


def _source_stamp(path: Path) -> np.ndarray:
    st = path.stat()
    return np.array([st.st_size, st.st_mtime_ns], dtype=np.int64)


def _compact(arrays: dict) -> dict:
    """Floating arrays as float16 (origins, directions and distances are normalised units, |x| < 4:
    at most 2e-3 off, 0.4 mm); the rest unchanged."""
    return {k: (v.astype(np.float16) if np.issubdtype(v.dtype, np.floating) else v) for k, v in arrays.items()}


def _expand(arrays: dict) -> dict:
    """A compact copy read back: float32, directions renormalised to unit length."""
    out = {}
    for k, v in arrays.items():
        if v.dtype == np.float16:
            v = v.astype(np.float32)
            if k.endswith("dirs"):
                v = v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)
        out[k] = v
    return out


def compact_rays_of(source: str | os.PathLike, copy: str | os.PathLike | None) -> dict:
    """The arrays of a sample's ``rays.npz`` as training reads them, through a compact copy.

    The copy (an uncompressed ``.npz`` of float16 arrays, about 60 % of the compressed
    file's size) is read without decompression; it records the size and modification
    time of ``source`` and is rewritten (atomically) when they change, e.g. after
    ``ddfho rays`` added kinds. The values returned are always those of the copy
    (float16, widened to float32, unit directions), whether it was just written or read,
    so a run sees the same rays with or without the copies. ``copy`` None, or a folder
    that cannot be written: the same values, from ``source`` each time.
    """
    source = Path(source)
    stamp = _source_stamp(source)
    if copy is not None and Path(copy).is_file():
        try:
            with np.load(copy, allow_pickle=False) as z:
                if int(z["compact_version"]) == COMPACT_VERSION and np.array_equal(z["source_stamp"], stamp):
                    return _expand({k: z[k] for k in z.files if k not in ("compact_version", "source_stamp")})
        except (zipfile.BadZipFile, OSError, ValueError, EOFError, KeyError):
            pass  # damaged or foreign: rewrite it below
    try:
        with np.load(source, allow_pickle=False) as z:
            arrays = _compact({k: z[k] for k in z.files})
    except (zipfile.BadZipFile, OSError, ValueError, EOFError) as exc:
        raise DdfhoError(f"{source} is not a readable ray file (.npz): {exc}; re-render that sample") from None
    if copy is not None:
        try:
            with atomic_path(Path(copy)) as tmp:
                with open(tmp, "wb") as fh:
                    np.savez(fh, compact_version=np.array(COMPACT_VERSION), source_stamp=stamp, **arrays)
        except OSError:
            pass  # a read-only dataset: read the source every time
    return _expand(arrays)
