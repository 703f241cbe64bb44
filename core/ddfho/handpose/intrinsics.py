"""The camera intrinsics K of a photo whose camera is not given.

In order of preference:

1. ``--focal F`` (pixels) from the user;
2. the photo's EXIF: ``FocalLengthIn35mmFilm`` (f35, mm) gives
   ``f = f35 * diagonal_px / 43.27`` (43.27 mm is the 35 mm frame's diagonal), else
   ``FocalLength`` (mm) with ``FocalPlaneXResolution`` / ``FocalPlaneResolutionUnit``
   (pixels per inch / cm / mm on the sensor), scaled to the photo's width when the
   EXIF image width differs;
3. :data:`DEFAULT_FOV_DEG` across the photo's longer side (a typical phone's main
   camera, about 26 mm equivalent, sees ~ 65 degrees across its longer side).

The principal point is the image centre, ((W - 1) / 2, (H - 1) / 2) in ddfho's pixel
convention (docs/conventions.md); pixels are square.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ddfho.errors import DdfhoError

DEFAULT_FOV_DEG = 65.0
_FRAME_DIAGONAL_MM = 43.27

# EXIF tag ids
_EXIF_IFD = 0x8769
_FOCAL = 0x920A
_FOCAL_35 = 0xA405
_PLANE_X_RES = 0xA20E
_PLANE_UNIT = 0xA210
_PIXEL_X = 0xA002
_UNIT_MM = {2: 25.4, 3: 10.0, 4: 1.0, 5: 0.001}  # inch, cm, mm, micrometre


def k_from_focal(focal_px: float, width: int, height: int) -> np.ndarray:
    """(3, 3) K with focal length ``focal_px`` and the principal point at the image centre."""
    if not (focal_px > 0 and math.isfinite(focal_px)):
        raise DdfhoError(f"focal length must be a positive number of pixels, got {focal_px}")
    return np.array([[focal_px, 0.0, (width - 1) / 2], [0.0, focal_px, (height - 1) / 2], [0.0, 0.0, 1.0]])


def exif_focal_px(path: str | Path, width: int, height: int) -> float | None:
    """The focal length (pixels) the photo's EXIF implies, or None when it has none."""
    from PIL import Image

    try:
        with Image.open(path) as img:
            exif = img.getexif()
    except OSError:
        return None
    tags = dict(exif)
    try:
        tags.update(exif.get_ifd(_EXIF_IFD))
    except (KeyError, AttributeError, OSError):
        pass
    f35 = _number(tags.get(_FOCAL_35))
    if f35:
        return f35 * math.hypot(width, height) / _FRAME_DIAGONAL_MM
    f_mm, res, unit = _number(tags.get(_FOCAL)), _number(tags.get(_PLANE_X_RES)), tags.get(_PLANE_UNIT, 2)
    if f_mm and res and unit in _UNIT_MM:
        f_px = f_mm * res / _UNIT_MM[unit]
        exif_width = _number(tags.get(_PIXEL_X))
        return f_px * (width / exif_width if exif_width else 1.0)
    return None


def _number(v) -> float | None:
    try:
        x = float(v)
    except (TypeError, ValueError, ZeroDivisionError):
        return None
    return x if x > 0 and math.isfinite(x) else None


def photo_intrinsics(path, width: int, height: int, focal: float | None = None) -> tuple[np.ndarray, str]:
    """(K (3, 3), where it came from: "--focal" | "EXIF" | "default field of view")."""
    if focal is not None:
        return k_from_focal(float(focal), width, height), "--focal"
    f = exif_focal_px(path, width, height) if path is not None else None
    if f is not None:
        return k_from_focal(f, width, height), "EXIF"
    f = (max(width, height) / 2) / math.tan(math.radians(DEFAULT_FOV_DEG) / 2)
    return k_from_focal(f, width, height), f"default field of view ({DEFAULT_FOV_DEG:g} deg)"
