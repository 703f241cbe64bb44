"""Image loading (every PIL mode to 8-bit RGB) and colour jitter.

Conversions done by :func:`load_rgb` (documented in ``docs/datasets.md``):

===============  =================================================================
PIL mode         conversion to (H, W, 3) uint8 RGB
===============  =================================================================
RGB              unchanged
L, 1             grey value copied to R, G and B
I;16, I;16B/L/N  16-bit grey: ``round(v / 257)`` (65535 -> 255), copied to R, G, B
I (32-bit int)   treated as 16-bit grey (PNG readers return 16-bit PNGs as "I"):
                 clipped to [0, 65535], then ``round(v / 257)``
F (float)        clipped to [0, 1] and scaled by 255
RGBA, LA, PA     **composited on black**: ``rgb * alpha / 255`` (rounded); a fully
                 opaque image is unchanged, transparent pixels become black, like
                 the zero padding outside a crop
P (palette)      palette looked up; a palette with transparency is composited on
                 black like RGBA
CMYK, YCbCr, ..  PIL's own ``convert("RGB")``
===============  =================================================================

16-bit RGB PNGs are reduced to 8 bits by PIL when it opens them (most significant
byte).  A file that is missing, truncated or not an image raises
:class:`~ddfho.errors.DdfhoError` naming the file.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ddfho.errors import DdfhoError

if TYPE_CHECKING:  # image loading is torch-free: the worker and the CLI read photos before torch is needed
    import torch


def _open(path):
    from PIL import Image, UnidentifiedImageError

    path = Path(path)
    if not path.is_file():
        raise DdfhoError(f"image {path} is missing; check the dataset folder (docs/datasets.md)")
    try:
        img = Image.open(path)
        img.load()
    except (UnidentifiedImageError, OSError, SyntaxError, ValueError) as exc:
        raise DdfhoError(f"cannot read image {path} ({exc}); the file is damaged or not an image: "
                         "replace it or drop the sample") from None
    return img


def _composite(rgb: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    out = rgb.astype(np.float32) * (alpha.astype(np.float32)[..., None] / 255.0)
    return np.clip(np.round(out), 0, 255).astype(np.uint8)


def to_rgb8(img) -> np.ndarray:
    """A PIL image of any mode as (H, W, 3) uint8 RGB (module table)."""
    mode = img.mode
    if mode == "RGB":
        return np.asarray(img, dtype=np.uint8).copy()
    if mode in ("L", "1"):
        g = np.asarray(img.convert("L"), dtype=np.uint8)
        return np.repeat(g[..., None], 3, axis=2)
    if mode.startswith("I;16") or mode == "I":
        v = np.asarray(img).astype(np.float64)
        if mode == "I":
            v = np.clip(v, 0, 65535)
        g = np.clip(np.round(v / 257.0), 0, 255).astype(np.uint8)
        return np.repeat(g[..., None], 3, axis=2)
    if mode == "F":
        v = np.nan_to_num(np.asarray(img, dtype=np.float64))
        g = np.round(np.clip(v, 0.0, 1.0) * 255.0).astype(np.uint8)
        return np.repeat(g[..., None], 3, axis=2)
    if mode == "P":
        if "transparency" in img.info:
            img = img.convert("RGBA")
            mode = "RGBA"
        else:
            return np.asarray(img.convert("RGB"), dtype=np.uint8).copy()
    if mode in ("RGBA", "LA", "PA", "RGBa", "La"):
        a = np.asarray(img.convert("RGBA"), dtype=np.uint8)
        if mode in ("RGBa", "La"):  # already premultiplied
            return a[..., :3].copy()
        return _composite(a[..., :3], a[..., 3])
    return np.asarray(img.convert("RGB"), dtype=np.uint8).copy()


def load_rgb(path) -> np.ndarray:
    """(H, W, 3) uint8 RGB from an image file of any mode (module table)."""
    img = _open(path)
    try:
        return to_rgb8(img)
    except (OSError, ValueError) as exc:
        raise DdfhoError(f"cannot convert image {path} (mode {img.mode}) to RGB ({exc}); "
                         "save it as an 8-bit RGB PNG or JPEG") from None


def load_raw(path) -> np.ndarray:
    """The stored values of an image (labels, masks, depth): (H, W) or (H, W, C) array, no conversion."""
    img = _open(path)
    if img.mode == "P":
        return np.asarray(img)  # palette indices are the labels
    return np.asarray(img)


def color_jitter(image: torch.Tensor, strength: float, rng: np.random.Generator) -> torch.Tensor:
    """Brightness, contrast and saturation jitter of a (3, H, W) image in [0, 1].

    Each factor is drawn uniformly from ``[1 - strength, 1 + strength]`` with ``rng``
    and applied in this order: brightness ``x b``; contrast: blend with the image's
    mean grey; saturation: blend with each pixel's grey (ITU-R 601 luma).  The result
    is clipped to [0, 1].  ``strength = 0`` returns the image unchanged.
    """
    if strength <= 0:
        return image
    b, c, s = rng.uniform(1.0 - strength, 1.0 + strength, 3)
    w = image.new_tensor([0.299, 0.587, 0.114])[:, None, None]
    x = image * float(b)
    x = x.clamp(0, 1)
    mean = (x * w).sum(0).mean()
    x = ((x - mean) * float(c) + mean).clamp(0, 1)
    grey = (x * w).sum(0, keepdim=True)
    x = ((x - grey) * float(s) + grey).clamp(0, 1)
    return x
