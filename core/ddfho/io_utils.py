"""Atomic file writing: a file is either absent or complete, never half-written."""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def default_mode(directory: bool = False) -> int:
    """Permissions a normally created file (or folder) gets under the current umask;
    ``tempfile`` creates private ones (0600 / 0700), which would be wrong to keep."""
    return (0o777 if directory else 0o666) & ~_umask()


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike):
    """Yield a temporary path beside ``path``; on success it replaces ``path`` atomically.

    The temporary file keeps ``path``'s suffix so writers that pick a format from the
    extension work.  On error the temporary file is removed and ``path`` is untouched.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=f".tmp{path.suffix}", dir=path.parent)
    os.close(fd)
    os.chmod(tmp, default_mode())
    try:
        yield Path(tmp)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


MESH_SUFFIXES = ("obj", "ply", "stl", "glb", "gltf", "off")


def check_mesh_path(path: str | os.PathLike) -> str:
    """The mesh format of ``path`` (its suffix, lower case); a DdfhoError naming the
    formats when it is not one :func:`write_mesh` writes (check before long work)."""
    from ddfho.errors import DdfhoError

    path = Path(path)
    fmt = path.suffix.lower().lstrip(".")
    if fmt not in MESH_SUFFIXES:
        raise DdfhoError(f"cannot write a mesh as '{path.suffix or path.name}'; use .obj, .ply, .stl, .glb or .off")
    return fmt


def write_mesh(path: str | os.PathLike, vertices, faces, colours=None) -> Path:
    """Write a triangle mesh atomically; the format follows the suffix (obj, ply, stl, glb, off).
    ``colours``: optional (V, 3 or 4) uint8 vertex colours (kept by ply, glb and obj)."""
    import numpy as np
    import trimesh

    path = Path(path)
    fmt = check_mesh_path(path)
    mesh = trimesh.Trimesh(np.asarray(vertices, dtype=np.float64), np.asarray(faces), process=False,
                           vertex_colors=None if colours is None else np.asarray(colours, dtype=np.uint8))
    with atomic_path(path) as tmp:
        mesh.export(tmp, file_type=fmt)
    return path


def hold_folder_lock(folder: str | os.PathLike, job: str):
    """Lock ``folder`` for this process (``folder/.lock``, an advisory ``flock``) and
    return the open lock file; the lock lasts until it is closed or the process ends,
    so a crashed job never leaves a stale lock.  A second job on the same folder gets a
    one-line error instead of both writing the same files.
    """
    import fcntl

    from ddfho.errors import DdfhoError

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    handle = open(folder / ".lock", "a+")
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        handle.seek(0)
        holder = handle.read().strip() or "another process"
        handle.close()
        raise DdfhoError(f"{folder} is in use by {holder}; wait for that {job} to end or choose another "
                         "output folder") from None
    handle.seek(0)
    handle.truncate()
    handle.write(f"{job} (pid {os.getpid()})\n")
    handle.flush()
    return handle
