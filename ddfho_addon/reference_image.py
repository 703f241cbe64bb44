"""The panel's reference image: which one it is, and its size (the one reader of it)."""

from __future__ import annotations

import os

import bpy
from ddfho.errors import DdfhoError


def panel_image(props) -> tuple[str, object | None]:
    """(absolute path, None) for a file source, or ("", image data-block) for a loaded image.

    Raises:
        DdfhoError: when the source is a loaded image and none is picked.
    """
    if props.image_source == "IMAGE":
        if props.image is None:
            raise DdfhoError("no reference image: pick a loaded image in the DDF-HO panel (or switch to File)")
        return "", props.image
    return (bpy.path.abspath(props.image_path) if props.image_path else ""), None


def read_image_size(path: str) -> tuple[int, int]:
    """(W, H) of an image file, read with Blender's ImBuf (creates no data-block).

    Raises:
        DdfhoError: when the file is missing or not a readable image.
    """
    import imbuf

    if not path:
        raise DdfhoError("no reference image: choose an image file or a loaded image in the DDF-HO panel")
    if not os.path.isfile(path):
        raise DdfhoError(f"the reference image {path} does not exist; choose an existing image file")
    try:
        buf = imbuf.load(path)
    except (OSError, ValueError, RuntimeError) as exc:
        raise DdfhoError(f"cannot read the reference image {path} ({exc}); use a PNG or JPEG file") from None
    try:
        w, h = buf.size
    finally:
        buf.free()
    if w < 8 or h < 8:
        raise DdfhoError(f"the reference image {path} is only {w}x{h} px; use a real photo")
    return int(w), int(h)
