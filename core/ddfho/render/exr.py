"""Read the multilayer EXR that Blender writes for a render's passes.

Blender 5.0 writes a multilayer render as a *multi-part* OpenEXR file, one part per
``<view layer>.<pass>`` with channels ``<view layer>.<pass>.<channel>`` (for example
``ViewLayer.Depth.Z``, ``ViewLayer.Object Index.X``). Neither ``bpy.data.images``
nor Pillow can pick a pass out of such a file, so it is read with the ``OpenEXR``
package (rows top to bottom, as images are).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ddfho.errors import DdfhoError


def read_exr_channels(path) -> dict[str, np.ndarray]:
    """All channels of all parts of an EXR file: ``{full channel name: (H, W) float32}``."""
    try:
        import OpenEXR
    except ImportError:
        raise DdfhoError("reading render passes needs the OpenEXR package; run `pip install OpenEXR`") from None
    path = Path(path)
    if not path.is_file():
        raise DdfhoError(f"render pass file '{path}' was not written; check the disk and Blender's log")
    out: dict[str, np.ndarray] = {}
    with OpenEXR.File(str(path), separate_channels=True) as f:
        for part in f.parts:
            for name, ch in part.channels.items():
                out[name] = np.asarray(ch.pixels, dtype=np.float32)
    return out
