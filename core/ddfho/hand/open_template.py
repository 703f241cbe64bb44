"""The open hand: ddfho's own skinned right hand, needing no licensed files.

Building the mesh takes about 3 s, so the result is cached on disk (in
``$DDFHO_CACHE_DIR``, default ``~/.cache/ddfho``) under a key made of the builder's
source code and the versions of the libraries it uses; any change rebuilds it.
"""

from __future__ import annotations

import functools
import hashlib
import os
from pathlib import Path

import numpy as np
import torch

from ddfho.hand import skeleton, template_mesh, template_skeleton
from ddfho.hand.model import HandModel


def cache_dir() -> Path:
    """Where ddfho keeps derived files it can rebuild (never user data)."""
    return Path(os.environ.get("DDFHO_CACHE_DIR") or Path.home() / ".cache" / "ddfho")


def _cache_key() -> str:
    import skimage
    import trimesh

    h = hashlib.sha256()
    for module in (template_mesh, template_skeleton, skeleton):
        h.update(Path(module.__file__).read_bytes())
    h.update(f"{np.__version__} {skimage.__version__} {trimesh.__version__}".encode())
    return h.hexdigest()[:16]


def _build() -> dict[str, np.ndarray]:
    joints = template_skeleton.rest_extended_joints()
    verts, faces = template_mesh.build_template_mesh()
    weights = template_mesh.skinning_weights(verts, faces, joints)
    return {"joints": joints, "verts": verts, "faces": faces, "weights": weights}


@functools.lru_cache(maxsize=1)
def _assets() -> dict[str, np.ndarray]:
    path = cache_dir() / f"open_hand-{_cache_key()}.npz"
    try:
        with np.load(path) as data:
            return {k: data[k] for k in ("joints", "verts", "faces", "weights")}
    except Exception:  # noqa: BLE001 - a missing or damaged cache (any error) means rebuild
        pass
    assets = _build()
    try:
        from ddfho.io_utils import atomic_path

        with atomic_path(path) as tmp:
            with open(tmp, "wb") as fh:
                np.savez(fh, **assets)
    except OSError:
        pass  # a read-only home only costs the rebuild next time
    return assets


def open_hand(dtype: torch.dtype = torch.float32) -> HandModel:
    """ddfho's open template as a :class:`HandModel` (about 6K vertices, 12K faces)."""
    a = _assets()
    return HandModel(
        name="open-hand",
        v_template=a["verts"],
        faces=a["faces"],
        weights=a["weights"],
        j_template=a["joints"][: skeleton.NUM_JOINTS],
        tip_rest=a["joints"][skeleton.NUM_JOINTS:],
        dtype=dtype,
    )
